"""Exact snapshots of an environment (physics, task, task RNG) for checkpoints and resume."""

from __future__ import annotations

import mujoco
import numpy as np

_PHYSICS_STATE = mujoco.mjtState.mjSTATE_INTEGRATION


def get_env_state(env) -> dict[str, np.ndarray]:
    """Arrays from which ``set_env_state`` restores ``env`` bit for bit."""
    physics = env.physics
    model, data = physics.model.ptr, physics.data.ptr
    state = np.empty(mujoco.mj_stateSize(model, _PHYSICS_STATE))
    mujoco.mj_getState(model, data, state, _PHYSICS_STATE)
    _, keys, position, has_gauss, cached_gaussian = env.task.random.get_state()
    return {
        "physics": state,
        "task": env.task.get_state(),
        "task_rng_keys": keys.copy(),
        "task_rng_rest": np.array([position, has_gauss, cached_gaussian], dtype=np.float64),
    }


def set_env_state(env, arrays: dict[str, np.ndarray]) -> None:
    physics = env.physics
    expected = mujoco.mj_stateSize(physics.model.ptr, _PHYSICS_STATE)
    if arrays["physics"].shape != (expected,):
        raise ValueError(
            f"snapshot holds a physics state of shape {arrays['physics'].shape}, "
            f"this model needs ({expected},): was it taken on another model?"
        )
    mujoco.mj_setState(physics.model.ptr, physics.data.ptr, arrays["physics"], _PHYSICS_STATE)
    mujoco.mj_forward(physics.model.ptr, physics.data.ptr)
    env.task.set_state(arrays["task"])
    position, has_gauss, cached_gaussian = arrays["task_rng_rest"]
    env.task.random.set_state(
        ("MT19937", arrays["task_rng_keys"], int(position), int(has_gauss), float(cached_gaussian))
    )

"""Exact snapshots for checkpoints and resume: of an environment (physics, task, task RNG), and
any state made of JSON values and numpy arrays as one safetensors file (nothing pickled)."""

from __future__ import annotations

import json
import os

import mujoco
import numpy as np
from safetensors import SafetensorError, safe_open
from safetensors.numpy import save_file

from twin.cli import InputError

_PHYSICS_STATE = mujoco.mjtState.mjSTATE_INTEGRATION
_ARRAY = "__array__"  # marks where an array stood in a saved state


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
        raise InputError(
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


def save_state(path: str | os.PathLike, state: dict) -> None:
    """``state`` (JSON values and numpy arrays, nested in dicts and lists) as one safetensors
    file: each array a tensor, named by where it stands, the rest JSON metadata that marks it."""
    arrays: dict[str, np.ndarray] = {}

    def strip(value, where: str):
        if isinstance(value, np.ndarray):
            arrays[where] = np.ascontiguousarray(value)
            return {_ARRAY: where}
        if isinstance(value, dict):
            return {key: strip(item, f"{where}.{key}") for key, item in value.items()}
        if isinstance(value, list | tuple):
            return [strip(item, f"{where}.{i}") for i, item in enumerate(value)]
        return value

    tree = strip(state, "state")
    save_file(arrays, path, metadata={"state": json.dumps(tree)})


def load_state(path: str | os.PathLike) -> dict:
    """The state ``save_state`` wrote (tuples come back as lists); InputError if ``path`` is
    not such a file."""
    try:
        with safe_open(path, "np") as file:
            arrays = {name: file.get_tensor(name) for name in file.keys()}
            tree = json.loads((file.metadata() or {})["state"])
    except (SafetensorError, KeyError, ValueError) as error:
        raise InputError(f"{path}: not a checkpoint's state ({error})") from None

    def fill(value):
        if isinstance(value, dict):
            if set(value) == {_ARRAY}:
                return arrays[value[_ARRAY]]
            return {key: fill(item) for key, item in value.items()}
        if isinstance(value, list):
            return [fill(item) for item in value]
        return value

    return fill(tree)

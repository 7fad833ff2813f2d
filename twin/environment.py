"""The twin as a dm_control environment: the rig's physics and the swing-up task at T_s."""

from __future__ import annotations

from pathlib import Path

from dm_control.mujoco import wrapper
from dm_control.rl import control

from twin import models
from twin.cli import InputError
from twin.config import ControlConfig
from twin.physics import RigPhysics
from twin.task import SwingUp
from twin.x_ref import PracticeSteps, XRefSchedule


def make_physics(model: str | Path = "long_rod", **model_params: float) -> RigPhysics:
    """The rig's physics for a named model or MJCF path, with parameters changed if given."""
    return RigPhysics.from_model(wrapper.MjModel(models.variant(model, **model_params)))


def make_env(
    model: str | Path = "long_rod",
    *,
    seed: int | None = None,
    config: ControlConfig = ControlConfig(),
    time_limit_s: float = 20.0,
    x_ref_m: float | XRefSchedule | PracticeSteps = 0.0,
    randomize_initial_state: bool = False,
    anywhere_share: float = 0.0,
    model_params: dict[str, float] | None = None,
    stated_rod_length_m: float | None = None,
) -> control.Environment:
    """The swing-up environment at the control step T_s = 1/f_s (20 ms).

    ``time_limit_s=float("inf")`` gives the continuing mode of training on the rig: the episode
    ends only at the hard shutdown |x| > x_max. ``x_ref_m`` is a constant, a schedule of
    steps or random steps to train on (twin.x_ref). ``anywhere_share`` of the episodes start
    anywhere rather than hanging (twin.task). With the ``rod`` observation the task
    states ``stated_rod_length_m``, by default ``model``'s own: the length a user states for
    the weight's position, whatever ``model_params`` make of the rig.
    """
    physics = make_physics(model, **(model_params or {}))
    if config.observation == "rod" and stated_rod_length_m is None:
        stated_rod_length_m = models.rod_length_m(models.load(model))
    task = SwingUp(
        config,
        x_ref_m=x_ref_m,
        randomize_initial_state=randomize_initial_state,
        anywhere_share=anywhere_share,
        stated_rod_length_m=stated_rod_length_m,
        random=seed,
    )
    try:
        return control.Environment(
            physics,
            task,
            time_limit=time_limit_s,
            control_timestep=config.dt_s,
            legacy_step=False,
        )
    except ValueError as error:  # the model's physics step does not divide the control step
        raise InputError(f"model {str(model)!r}: {error}") from None

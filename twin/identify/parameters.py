"""The parameters identification fits: a registry with units, typical sizes and bounds, and
how a set of their values becomes a model variant (``twin.models.variant``) or a plant."""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

from twin import models
from twin.replay import Plant, load_plant


@dataclass(frozen=True)
class Parameter:
    """One fitted parameter: unit, typical size (the search's unit) and bounds."""

    name: str
    unit: str
    scale: float
    lower: float
    upper: float


PARAMETERS = {
    p.name: p
    for p in (
        Parameter("hinge_damping_nms", "N·m·s/rad", 1e-3, 0.0, 0.02),
        Parameter("hinge_friction_nm", "N·m", 1e-3, 0.0, 0.05),
        Parameter("servo_time_constant_s", "s", 0.01, 0.003, 0.2),
        Parameter("servo_force_limit_n", "N", 5.0, 2.0, 100.0),
        Parameter("rod_length_m", "m", 0.02, 0.03, 1.0),
        Parameter("theta_offset_rad", "rad", 0.01, -0.2, 0.2),
        # MuJoCo reads a delayed command from the steps before: a delay in (0, 1 ms) acts as
        # one physics step (1 ms), so the fitted latency starts there.
        Parameter("servo_delay_s", "s", 0.005, 0.001, 0.1),
    )
}


def nominal_values(model: str | Path) -> dict[str, float]:
    """The identified parameters' values in a model."""
    compiled = models.load(model)
    hinge = compiled.joint("pole_hinge").dofadr[0]
    servo = compiled.actuator("cart_servo").id
    kp, kv = _servo_gains_of(model)
    return {
        "hinge_damping_nms": float(compiled.dof_damping[hinge]),
        "hinge_friction_nm": float(compiled.dof_frictionloss[hinge]),
        "servo_time_constant_s": float(kv / kp),
        "servo_force_limit_n": float(compiled.actuator_forcerange[servo, 1]),
        "rod_length_m": models.rod_length_m(compiled),
        "theta_offset_rad": models.theta_offset_rad(compiled),
        "servo_delay_s": float(compiled.actuator_delay[servo]),
    }


def model_params(model: str | Path, values: dict[str, float]) -> dict[str, float]:
    """``twin.models.variant`` parameters for identified values: τ scales the model's kp by
    (τ₀/τ)² and kv by τ₀/τ, keeping the loop's damping ratio; the others are the same."""
    params = {k: v for k, v in values.items() if k != "servo_time_constant_s"}
    if "servo_time_constant_s" in values:
        kp, kv = _servo_gains_of(model)
        ratio = (kv / kp) / values["servo_time_constant_s"]
        params |= {"servo_kp": kp * ratio**2, "servo_kv": kv * ratio}
    return params


def _servo_gains_of(model: str | Path) -> tuple[float, float]:
    """The speed loop's kp and kv in a model (read once per file version: the fit asks at
    every step)."""
    path = models.find(model)
    return _servo_gains(path, path.stat().st_mtime_ns)


@functools.lru_cache(maxsize=16)
def _servo_gains(path: Path, mtime_ns: int) -> tuple[float, float]:
    compiled = models.load(path)
    servo = compiled.actuator("cart_servo").id
    return float(compiled.actuator_gainprm[servo, 0]), float(-compiled.actuator_biasprm[servo, 2])


def plant_for(model: str | Path, values: dict[str, float]) -> Plant:
    """The plant with identified values (the others the model's)."""
    return load_plant(model, **model_params(model, values))

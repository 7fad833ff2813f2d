"""The fit: least squares (scipy) on the open-loop replay error of recordings.

θ errors count in units of ``theta_weight_rad`` and x errors in units of ``x_weight_m`` on
every measured row. The search works in units of each parameter's typical size; it grows the
fitted horizon (5 s, 10 s, 20 s, all), since a wrong swing frequency makes the error over a
long horizon a comb of local minima; it starts from the model's values and from
``starts − 1`` random guesses around them, and keeps the best. The uncertainty is the
standard error from the Jacobian at the optimum, σ² = diag((JᵀJ)⁻¹)·Σr²/(m − n): a lower
bound, since replay errors are correlated in time.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import optimize

from twin.config import ControlConfig
from twin.identify.parameters import PARAMETERS, nominal_values, plant_for
from twin.recorded_run import Recording
from twin.replay import Plant, replay_open_loop, wrapped_difference

_BOUND_MARGIN = 0.1  # least distance of a start from the bounds, in typical sizes


@dataclass(frozen=True)
class FitConfig:
    """What to fit and how."""

    parameters: tuple[str, ...] = tuple(PARAMETERS)
    theta_weight_rad: float = 0.01  # a θ error of this size weighs 1
    x_weight_m: float = 1e-3  # an x error of this size weighs 1
    horizons_s: tuple[float, ...] = (5.0, 10.0, 20.0)  # then the whole recordings
    starts: int = 2  # the model's values, then random guesses around them
    seed: int = 0
    max_nfev: int = 40  # per stage
    diff_step: float = 1e-2  # finite-difference step, in units of each parameter's scale

    def __post_init__(self) -> None:
        unknown = set(self.parameters) - set(PARAMETERS)
        if unknown or not self.parameters:
            raise ValueError(
                f"unknown or no parameters {sorted(unknown)}; known: {', '.join(PARAMETERS)}"
            )
        if self.starts < 1:
            raise ValueError(f"FitConfig.starts must be >= 1, got {self.starts}")
        if not (self.theta_weight_rad > 0 and self.x_weight_m > 0):
            raise ValueError("FitConfig weights must be > 0")


@dataclass(frozen=True)
class Fit:
    """The best fit over the starts, with standard errors and the correlation matrix."""

    values: dict[str, float]
    sigmas: dict[str, float]
    nominal: dict[str, float]
    correlation: list[list[float]]
    cost: float  # ½ Σ r² at the optimum
    residuals: int
    starts: list[dict]  # per start: initial and final values, cost, evaluations

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def fit(
    recordings: Sequence[Recording],
    model: str | Path,
    config: FitConfig = FitConfig(),
    control: ControlConfig = ControlConfig(),
) -> Fit:
    """Least squares on the replay error of ``recordings`` in ``model`` (see module doc)."""
    nominal = nominal_values(model)
    names = config.parameters
    specs = [PARAMETERS[n] for n in names]
    # The search runs in z = (value − the model's value) / typical size: every z is O(1), so
    # that one finite-difference step and one bound margin suit them all.
    origin = np.array([nominal[n] for n in names])
    scale = np.array([p.scale for p in specs])
    lower = (np.array([p.lower for p in specs]) - origin) / scale
    upper = (np.array([p.upper for p in specs]) - origin) / scale
    duration_s = max(r.duration_s for r in recordings)
    horizons = [h for h in config.horizons_s if h < duration_s] + [math.inf]
    rng = np.random.default_rng(config.seed)

    def values_of(z: np.ndarray) -> dict[str, float]:
        return {name: float(v) for name, v in zip(names, origin + z * scale, strict=True)}

    def residuals(z: np.ndarray, cropped: list[Recording]) -> np.ndarray:
        plant = plant_for(model, values_of(z))
        return np.concatenate([_residuals(r, plant, config, control) for r in cropped])

    objective = _Objective(residuals, config.diff_step, upper)
    results = []
    for start in range(config.starts):
        z0 = (_guess(names, nominal, rng) - origin) / scale if start else np.zeros(len(names))
        # Off the bounds: 'trf' scales a step by the distance to them, so a start on one
        # (a latency of 0) would never leave it.
        z = z0 = np.clip(z0, lower + _BOUND_MARGIN, upper - _BOUND_MARGIN)
        evaluations = 0
        for horizon_s in horizons:
            cropped = [r if math.isinf(horizon_s) else r.head(horizon_s) for r in recordings]
            result = optimize.least_squares(
                objective,
                z,
                jac=objective.jacobian,
                args=(cropped,),
                bounds=(lower, upper),
                x_scale=1.0,
                max_nfev=config.max_nfev,
                xtol=1e-6,
            )
            z = result.x
            evaluations += result.nfev + result.njev * len(names)
        results.append((result, values_of(z0), evaluations))
    best, _, _ = min(results, key=lambda entry: entry[0].cost)
    sigma_z, correlation = _uncertainty(best.jac, best.fun, len(names))
    values = values_of(best.x)
    return Fit(
        values=values,
        sigmas={n: float(s) for n, s in zip(names, sigma_z * scale, strict=True)},
        nominal={n: nominal[n] for n in names},
        correlation=correlation.round(4).tolist(),
        cost=float(best.cost),
        residuals=len(best.fun),
        starts=[
            {
                "initial": initial,
                "final": values_of(result.x),
                "cost": float(result.cost),
                "evaluations": evaluations,
                "status": result.message,
            }
            for result, initial, evaluations in results
        ],
    )


class _Objective:
    """Residuals of z, remembered for the Jacobian at the same z: forward differences with
    an absolute step in z (scipy's relative step vanishes at z = 0), backward at the upper
    bound."""

    def __init__(self, residuals, step: float, upper: np.ndarray):
        self.residuals, self.step, self.upper = residuals, step, upper
        self._last: tuple[bytes, int, np.ndarray] | None = None

    def __call__(self, z: np.ndarray, cropped: list[Recording]) -> np.ndarray:
        key = (z.tobytes(), id(cropped))
        if self._last is None or self._last[:2] != key:
            self._last = (*key, self.residuals(z, cropped))
        return self._last[2]

    def jacobian(self, z: np.ndarray, cropped: list[Recording]) -> np.ndarray:
        f0 = self(z, cropped)
        columns = []
        for i in range(len(z)):
            h = self.step if z[i] + self.step <= self.upper[i] else -self.step
            shifted = z.copy()
            shifted[i] += h
            columns.append((self.residuals(shifted, cropped) - f0) / h)
        return np.stack(columns, axis=1)


def _residuals(
    recording: Recording, plant: Plant, config: FitConfig, control: ControlConfig
) -> np.ndarray:
    """Weighted θ and x replay errors of every row; 0 where a row is not measured, large
    where the replay failed (so that the vector keeps its length)."""
    replay = replay_open_loop(recording, plant, control)
    theta = wrapped_difference(replay.theta_rad, recording.theta_rad)
    errors = np.r_[
        theta / config.theta_weight_rad, (replay.x_m - recording.x_m) / config.x_weight_m
    ]
    measured = np.r_[~recording.missing, ~recording.missing]
    return np.where(measured, np.nan_to_num(errors, nan=1e3), 0.0)


def _guess(names: Sequence[str], nominal: dict[str, float], rng) -> np.ndarray:
    """A random start around the model's values: ×/÷ up to 2 for friction and the servo,
    ±15 % for the rod length, an offset within ±0.05 rad, a latency up to 20 ms."""
    guess = []
    for name in names:
        value = nominal[name]
        if name == "rod_length_m":
            value *= rng.uniform(0.85, 1.15)
        elif name == "theta_offset_rad":
            value += rng.uniform(-0.05, 0.05)
        elif name == "servo_delay_s":
            value += rng.uniform(0.0, 0.02)
        else:
            value = max(value, PARAMETERS[name].scale * 0.1) * math.exp(
                rng.uniform(-1, 1) * math.log(2)
            )
        guess.append(value)
    return np.array(guess)


def _uncertainty(jac: np.ndarray, residuals: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Standard errors and correlations of the parameters from the Jacobian at the optimum."""
    dof = max(len(residuals) - n, 1)
    variance = float(residuals @ residuals) / dof
    covariance = variance * np.linalg.pinv(jac.T @ jac)
    sigma = np.sqrt(np.clip(np.diag(covariance), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        correlation = covariance / np.outer(sigma, sigma)
    return sigma, np.nan_to_num(correlation)

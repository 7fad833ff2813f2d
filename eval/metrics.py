"""Metrics of one trial from hanging rest, each defined here precisely (and in the README).

x_ref is the trial's own series (``Trial.x_ref_m``: a constant, or a schedule's steps).

- ``swing_up_time_s``, ``held``: see ``twin.trial.swing_up_time_s`` (|θ| < 0.2 rad from then on
  for 10 s, or to the end of the trial; held if the 10 s were reached).
- ``time_to_x_ref_s``: the first instant at or after the swing-up from which |x − x_ref| ≤ 1 cm
  (issue 13's band) for the rest of the trial; None if there is none (or no swing-up).
- ``rms_x_error_m``, ``rms_theta_rad``: RMS of x − x_ref and of θ over the upright stretch that
  starts at the swing-up (while held); None without a swing-up.
- ``safeguards``: per safeguard, how often it switched on and for how long it was active [s].
- ``peak_abs_x_m``: the largest |x| of the trial; ``hard_limit_hits``: 1 if the trial ended at
  |x| > x_max, else 0.
- ``region_share``: the share of steps rewarded in each region C, B, A.
- ``region_a_time_s``: the first instant at which the pole is within θ_thresh (the report's
  π/4, region A's band) of upright, where the swing-up's pumping ends and its catch begins
  (None if it never got there); ``half_swings_to_region_a``: the pole's swings until then,
  the reversals of its direction of travel plus one for the swing that reaches the band
  (None likewise). The swing-up time less ``region_a_time_s`` is the catch's, if the swing
  that reached A had the energy to stay up.
- ``half_swings_to_swing_up``: the pole's swings, counted so, until the swing-up (None without
  one): as many as to region A if the swing that reached it was caught; more if it turned back
  short of upright, or passed over, and the pole came round again (the short-rod agents' lost
  half-second, README "Where the swing-up time goes").
- ``x_ref_steps``: per step of x_ref during the trial (a change of its value, at t_s), over
  the stretch until the next step or the trial's end: ``from_m``, ``to_m``;
  ``settling_time_s``, the time after the step from which |x − x_ref| ≤ 1 cm to the
  stretch's end (None if x is outside at its end); ``overshoot_m``, how far x went past the
  new x_ref in the step's direction (≥ 0), and ``overshoot_percent`` of the step's size;
  ``pole_up``, whether |θ| < 0.2 rad held throughout the stretch.
"""

from __future__ import annotations

import numpy as np

from twin.config import ControlConfig
from twin.reward import Region
from twin.safeguard import Safeguard, count_activations
from twin.trial import UPRIGHT_RAD, Trial, swing_up_time_s
from twin.x_ref import settling_time_s

#: Region A's band about upright, θ_thresh of the report's Tab. symbollist [rad].
REGION_A_RAD = ControlConfig().theta_thresh_rad


def trial_metrics(trial: Trial) -> dict:
    """The metrics above for ``trial``, as plain JSON-able values."""
    dt_s = float(trial.t_s[1] - trial.t_s[0]) if len(trial.t_s) > 1 else 0.0
    swing_up_s, held = swing_up_time_s(trial.t_s, trial.theta_rad)
    steps = slice(1, None)  # row 0 is the reset: no action, no reward
    safeguard = trial.safeguard[steps]
    metrics = {
        "seconds": float(trial.t_s[-1]),
        "swing_up_time_s": swing_up_s,
        "held": held,
        "time_to_x_ref_s": None,
        "rms_x_error_m": None,
        "rms_theta_rad": None,
        "safeguards": {
            kind.name.lower(): {
                "activations": count_activations(safeguard == kind),
                "active_s": float(np.sum(safeguard == kind) * dt_s),
            }
            for kind in (Safeguard.POSITION, Safeguard.ANGULAR_SPEED)
        },
        "peak_abs_x_m": float(np.max(np.abs(trial.x_m))),
        "hard_limit_hits": int(trial.hard_limit_hit),
        "region_share": {
            r.name: float(np.mean(trial.region[steps] == r)) if len(safeguard) else 0.0
            for r in Region
        },
        "x_ref_steps": x_ref_steps(trial),
        **pumping(trial, swing_up_s),
    }
    if swing_up_s is None:
        return metrics
    start = int(np.searchsorted(trial.t_s, swing_up_s))
    fallen = np.flatnonzero(np.abs(trial.theta_rad[start:]) >= UPRIGHT_RAD)
    stop = start + (fallen[0] if len(fallen) else len(trial.t_s) - start)
    x_error = trial.x_m[start:stop] - trial.x_ref_m[start:stop]
    metrics["rms_x_error_m"] = float(np.sqrt(np.mean(x_error**2)))
    metrics["rms_theta_rad"] = float(np.sqrt(np.mean(trial.theta_rad[start:stop] ** 2)))
    to_x_ref_s = settling_time_s(trial.t_s[start:], trial.x_m[start:] - trial.x_ref_m[start:], 0.0)
    if to_x_ref_s is not None:
        metrics["time_to_x_ref_s"] = to_x_ref_s
    return metrics


def pumping(trial: Trial, swing_up_s: float | None) -> dict:
    """``region_a_time_s``, ``half_swings_to_region_a`` and ``half_swings_to_swing_up`` of
    ``trial``, whose swing-up is at ``swing_up_s`` (defined above)."""
    metrics = dict.fromkeys(
        ("region_a_time_s", "half_swings_to_region_a", "half_swings_to_swing_up")
    )
    in_a = np.flatnonzero(np.abs(trial.theta_rad) <= REGION_A_RAD)
    if len(in_a):
        metrics["region_a_time_s"] = float(trial.t_s[in_a[0]])
        metrics["half_swings_to_region_a"] = half_swings(trial.theta_rad[: in_a[0] + 1])
    if swing_up_s is not None:
        up = int(np.searchsorted(trial.t_s, swing_up_s))
        metrics["half_swings_to_swing_up"] = half_swings(trial.theta_rad[: up + 1])
    return metrics


def half_swings(theta_rad: np.ndarray) -> int:
    """The pole's swings in the wrapped angles ``theta_rad``: the reversals of its travel
    (unwrapped, so that passing through hanging or upright is no reversal), plus one."""
    travel = np.sign(np.diff(np.unwrap(theta_rad)))
    return int(np.count_nonzero(np.diff(travel[travel != 0]))) + 1


def x_ref_steps(trial: Trial) -> list[dict]:
    """The metrics of each step of x_ref in ``trial`` (``x_ref_steps`` above)."""
    x_ref = trial.x_ref_m
    starts = np.flatnonzero(np.diff(x_ref) != 0) + 1
    ends = np.append(starts, len(x_ref))[1:]
    steps = []
    for start, end in zip(starts, ends, strict=True):
        before, after = float(x_ref[start - 1]), float(x_ref[start])
        error = trial.x_m[start:end] - after
        overshoot_m = max(float(np.max(error * np.sign(after - before))), 0.0)
        steps.append(
            {
                "t_s": float(trial.t_s[start]),
                "from_m": before,
                "to_m": after,
                "settling_time_s": settling_time_s(
                    trial.t_s[start:end], error, float(trial.t_s[start])
                ),
                "overshoot_m": overshoot_m,
                "overshoot_percent": 100 * overshoot_m / abs(after - before),
                "pole_up": bool(np.all(np.abs(trial.theta_rad[start:end]) < UPRIGHT_RAD)),
            }
        )
    return steps

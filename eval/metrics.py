"""Metrics of one trial from hanging rest, each defined here precisely (and in the README).

- ``swing_up_time_s``, ``held``: see ``twin.trial.swing_up_time_s`` (|θ| < 0.2 rad from then on
  for 10 s, or to the end of the trial; held if the 10 s were reached).
- ``time_to_x_ref_s``: the first instant at or after the swing-up from which |x − x_ref| ≤ 2 cm
  for the rest of the trial; None if there is none (or no swing-up).
- ``rms_x_error_m``, ``rms_theta_rad``: RMS of x − x_ref and of θ over the upright stretch that
  starts at the swing-up (while held); None without a swing-up.
- ``safeguards``: per safeguard, how often it switched on and for how long it was active [s].
- ``peak_abs_x_m``: the largest |x| of the trial; ``hard_limit_hits``: 1 if the trial ended at
  |x| > x_max, else 0.
- ``region_share``: the share of steps rewarded in each region C, B, A.
"""

from __future__ import annotations

import numpy as np

from twin.reward import Region
from twin.safeguard import Safeguard, count_activations
from twin.trial import UPRIGHT_RAD, Trial, swing_up_time_s

X_REF_BAND_M = 0.02


def trial_metrics(trial: Trial, x_ref_m: float = 0.0) -> dict:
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
    }
    if swing_up_s is None:
        return metrics
    start = int(np.searchsorted(trial.t_s, swing_up_s))
    fallen = np.flatnonzero(np.abs(trial.theta_rad[start:]) >= UPRIGHT_RAD)
    stop = start + (fallen[0] if len(fallen) else len(trial.t_s) - start)
    x_error = trial.x_m[start:stop] - x_ref_m
    metrics["rms_x_error_m"] = float(np.sqrt(np.mean(x_error**2)))
    metrics["rms_theta_rad"] = float(np.sqrt(np.mean(trial.theta_rad[start:stop] ** 2)))
    outside = np.flatnonzero(np.abs(trial.x_m[start:] - x_ref_m) > X_REF_BAND_M)
    settle = start + (outside[-1] + 1 if len(outside) else 0)
    if settle < len(trial.t_s):
        metrics["time_to_x_ref_s"] = float(trial.t_s[settle])
    return metrics

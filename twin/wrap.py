"""θ drawn without its wrap: the line breaks where the angle jumps between +π and −π.

θ is kept wrapped to [−π, π) in every figure and recording (0 upright, the reference of the
reward, the upright band and the metrics), and the line is broken where consecutive samples
jump by more than π: a jump that large between two control steps is the wrap, not motion
(|ω| would have to exceed 150 rad/s at 50 Hz). Unwrapping instead would let a 30-minute run
drift by many turns and lose the meaning of the axis.
"""

from __future__ import annotations

import numpy as np


def break_at_wrap(t_s: np.ndarray, angle_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(t, angle) with a NaN sample inserted midway into every wrap, so that a line drawn
    through them (matplotlib, rerun's series lines) stops at one edge and resumes at the
    other instead of crossing the plot."""
    t_s = np.asarray(t_s, dtype=np.float64)
    angle_rad = np.asarray(angle_rad, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        wraps = np.flatnonzero(np.abs(np.diff(angle_rad)) > np.pi)
    return (
        np.insert(t_s, wraps + 1, (t_s[wraps] + t_s[wraps + 1]) / 2),
        np.insert(angle_rad, wraps + 1, np.nan),
    )

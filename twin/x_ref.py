"""x_ref as a command over time: a schedule of steps, "t:x,t:x,…" at the command line; and
random steps to train on.

The report's x_ref is "specified externally" (section Observation Design); a schedule makes it
a command at run time: x_ref(t) is the value of the last step at or before t, held until the
next. The first step is at t = 0 (the value the trial starts with).

The report trains at x_ref = 0 only, so its agents never see another x_ref and do not follow
one (a 0.1 m step leaves them oscillating about 0). ``PracticeSteps`` is x_ref for training:
0 while an episode's first hold lasts (the swing-up from rest, as every trial starts), then a
new value every hold, drawn uniformly within ±range by the task's seeded generator.

Issue 13's tracking test is here too, for the study to judge by and a validated run to choose
by: a trial from hanging rest whose x_ref steps by 0.1 m at 12 s (``X_REF_STEP``); the cart is
to stay within ±1 cm of x_ref (``X_REF_BAND_M``) from at most 4 s after the swing-up on, and the
step to settle to that band within 3 s with the pole kept up.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class XRefSchedule:
    """Steps (t_i [s], x_i [m]): x_ref = x_i from t_i on; t_0 = 0, times strictly ascending."""

    times_s: tuple[float, ...]
    x_m: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.times_s) != len(self.x_m) or not self.times_s:
            raise ValueError("an x_ref schedule needs one value per step, at least one step")
        if not all(math.isfinite(v) for v in (*self.times_s, *self.x_m)):
            raise ValueError("an x_ref schedule's times and positions must be finite")
        if self.times_s[0] != 0:
            raise ValueError(f"an x_ref schedule starts at t = 0, not {self.times_s[0]:g} s")
        if np.any(np.diff(self.times_s) <= 0):
            raise ValueError(f"an x_ref schedule's times must ascend, got {self.times_s}")

    @classmethod
    def constant(cls, x_m: float) -> XRefSchedule:
        return cls((0.0,), (float(x_m),))

    @classmethod
    def parse(cls, text: str) -> XRefSchedule:
        """ "t:x,t:x,…" (seconds, metres); ValueError naming what is wrong."""
        times, positions = [], []
        for item in text.split(","):
            t_text, sep, x_text = item.partition(":")
            try:
                if not sep:
                    raise ValueError
                times.append(float(t_text))
                positions.append(float(x_text))
            except ValueError:
                raise ValueError(
                    f"expected steps TIME_S:X_M separated by commas (e.g. 0:0,8:0.1), "
                    f"got {item!r} in {text!r}"
                ) from None
        return cls(tuple(times), tuple(positions))

    def __call__(self, t_s: float | np.ndarray) -> float | np.ndarray:
        """x_ref at time ``t_s`` (≥ 0), or at each of an array of times."""
        index = np.searchsorted(self.times_s, t_s, side="right") - 1
        values = np.asarray(self.x_m)[index]
        return float(values) if np.ndim(values) == 0 else values


@dataclass(frozen=True)
class PracticeSteps:
    """Random x_ref steps for training: 0 for the first ``hold_s`` of each episode, then every
    ``hold_s`` a value drawn uniformly from [−range_m, range_m] (twin.task.SwingUp draws it)."""

    range_m: float
    hold_s: float = 5.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.range_m) and self.range_m > 0):
            raise ValueError(f"x_ref practice needs a range > 0 m, got {self.range_m}")
        if not (math.isfinite(self.hold_s) and self.hold_s > 0):
            raise ValueError(f"x_ref practice needs a hold > 0 s, got {self.hold_s}")


#: The band about x_ref that the cart is to settle to [m] (issue 13).
X_REF_BAND_M = 0.01
#: The step trial's x_ref: 0.1 m at 12 s, the pole up from hanging rest by then.
X_REF_STEP = XRefSchedule((0.0, 12.0), (0.0, 0.1))
X_REF_STEP_TRIAL_S = 20.0
#: A step counts as followed when it settled to the band within this with the pole kept up.
X_REF_STEP_SETTLED_S = 3.0
#: A cart counts as at x_ref when it stays in the band from at most this long after the
#: swing-up on [s].
X_REF_REACHED_S = 4.0


def settles_at(error_m: np.ndarray, band_m: float = X_REF_BAND_M) -> int | None:
    """The first index from which |error_m| <= band_m to its end; None if its last is outside
    (or it is empty)."""
    outside = np.flatnonzero(np.abs(error_m) > band_m)
    if not len(error_m) or (len(outside) and outside[-1] == len(error_m) - 1):
        return None
    return int(outside[-1] + 1) if len(outside) else 0


def settling_time_s(t_s: np.ndarray, error_m: np.ndarray, from_s: float) -> float | None:
    """Seconds from ``from_s`` to the instant (of ``t_s``) from which ``error_m`` stays in the
    band (``settles_at``); None if it does not settle."""
    settle = settles_at(error_m)
    return None if settle is None else float(t_s[settle] - from_s)


def reached_x_ref(after_swing_up_s: float | None) -> bool:
    """Whether a cart that came to stay in the band ``after_swing_up_s`` after the swing-up
    (None: never) counts as at x_ref."""
    return after_swing_up_s is not None and after_swing_up_s <= X_REF_REACHED_S


def followed_step(settling_time_s: float | None, pole_up: bool) -> bool:
    """Whether a step that settled to the band in ``settling_time_s`` (None: never), the pole
    up throughout or not, counts as followed."""
    return pole_up and settling_time_s is not None and settling_time_s <= X_REF_STEP_SETTLED_S


def schedule_argument(text: str) -> XRefSchedule:
    """An argparse ``type=``: an x_ref schedule, or the parser's error saying what is allowed."""
    try:
        return XRefSchedule.parse(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None

"""Noise-free trials from hanging rest, and the swing-up time they are judged by.

A policy is any callable from the feature vector o_k to the normalised command a_k. The trial
records every control step, so that metrics, figures and recordings are computed afterwards.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

#: |θ| below this counts as upright [rad].
UPRIGHT_RAD = 0.2
#: How long |θ| must stay upright for a swing-up to count as held [s].
HOLD_S = 10.0

Policy = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class Trial:
    """Per-step series of one trial; index k is the state after k control steps (k = 0: reset)."""

    t_s: np.ndarray
    x_m: np.ndarray  # true cart position
    theta_rad: np.ndarray  # true pole angle, wrapped
    v_hat_m_s: np.ndarray
    omega_hat_rad_s: np.ndarray
    a: np.ndarray  # the policy's normalised command (NaN at k = 0)
    v_star_applied_m_s: np.ndarray  # after safeguards, clipped to ±v_max (as task and Recording)
    reward: np.ndarray  # r_k (NaN at k = 0)
    region: np.ndarray
    safeguard: np.ndarray
    x_ref_m: np.ndarray  # the cart's reference x_ref_k (a constant, or a schedule's steps)
    hard_limit_hit: bool

    SERIES = ("t_s", "x_m", "theta_rad", "v_hat_m_s", "omega_hat_rad_s", "a", "v_star_applied_m_s")
    SERIES += ("reward", "region", "safeguard", "x_ref_m")


def run_trial(env, policy: Policy, seconds: float) -> Trial:
    """Run ``policy`` in ``env`` from its reset state for ``seconds`` (or until the hard limit)."""
    steps = int(round(seconds / env.control_timestep()))
    rows = np.full((steps + 1, len(Trial.SERIES)), np.nan)
    step = env.reset()
    rows[0] = _row(step, 0.0)
    k = 0
    while k < steps and not step.last():
        step = env.step(policy(step.observation["features"]))
        k += 1
        rows[k] = _row(step, k * env.control_timestep())
    rows = rows[: k + 1]
    hard_limit_hit = step.last() and k < steps
    return Trial(*rows.T, hard_limit_hit=hard_limit_hit)


def _row(step, t_s: float) -> list[float]:
    o = step.observation
    x_m, _, theta_rad, _ = o["true_state"]
    a, v_star_applied = o["command"]
    reward = np.nan if step.reward is None else step.reward
    a = np.nan if step.first() else a
    estimates = o["estimates"]
    region, safeguard = o["region"], o["safeguard"]
    return [
        t_s,
        x_m,
        theta_rad,
        *estimates,
        a,
        v_star_applied,
        reward,
        region,
        safeguard,
        o["x_ref"],
    ]


def swing_up_time_s(t_s: np.ndarray, theta_rad: np.ndarray) -> tuple[float | None, bool]:
    """(swing-up time, held) of a trial.

    The swing-up time is the first instant after which |θ| < UPRIGHT_RAD holds for HOLD_S or
    until the trial ends, whichever comes first; None if there is none. It is *held* if the
    upright stretch starting there lasts at least HOLD_S.
    """
    upright = np.concatenate([[False], np.abs(theta_rad) < UPRIGHT_RAD, [False]]).astype(int)
    starts = np.flatnonzero(np.diff(upright) == 1)  # first index of each upright stretch
    ends = np.flatnonzero(np.diff(upright) == -1) - 1  # its last index
    for first, last in zip(starts, ends, strict=True):
        lasts_s = t_s[last] - t_s[first]
        if lasts_s >= HOLD_S or last == len(t_s) - 1:
            return float(t_s[first]), bool(lasts_s >= HOLD_S)
    return None, False


class BringDown:
    """The teacher's bring-down (the trainer's and the DSP emulator's): fires once the pole has
    been upright without a break for ``after_s`` (0: never), then counts afresh."""

    def __init__(self, after_s: float, dt_s: float):
        self.after_steps = round(after_s / dt_s) if after_s > 0 else None
        self.upright_steps = 0

    def __call__(self, observation) -> bool:
        """Count one step; True when the pole is to be brought down to hanging rest now."""
        upright = abs(observation["true_state"][2]) < UPRIGHT_RAD
        self.upright_steps = self.upright_steps + 1 if upright else 0
        if self.after_steps is not None and self.upright_steps >= self.after_steps:
            self.upright_steps = 0
            return True
        return False


class PlantRestarts:
    """Whether a continuing run restarts the twin from hanging rest after a step: at the hard
    limit (the episode's end) or at the bring-down, each counted into ``counters``
    (``hard_limit_hits``, ``bring_downs``)."""

    def __init__(self, bring_down_after_s: float, dt_s: float, counters: dict[str, int]):
        self.bring_down = BringDown(bring_down_after_s, dt_s)
        self.counters = counters
        for name in ("hard_limit_hits", "bring_downs"):
            counters.setdefault(name, 0)

    def __call__(self, time_step) -> bool:
        """Count the step ``time_step`` (a dm_env.TimeStep); True if the twin restarts now."""
        if time_step.last():
            self.counters["hard_limit_hits"] += 1
            return True
        if self.bring_down(time_step.observation):
            self.counters["bring_downs"] += 1
            return True
        return False

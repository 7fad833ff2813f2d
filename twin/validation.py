"""Validation trials: which of a run's actors to keep.

DDPG's actor does not settle: from one evaluation to the next a short-rod agent of
``fast_tracking`` swings up in 1.1 s, then in 1.7 s, then in 1.1 s again (README, "Keeping the
validated actor"), so the actor a run ends with is a draw among them. With
``TrainConfig.keep_actor = "validated"`` the run keeps, of its actors at the evaluations, the
one that does best on a few validation rigs: each a noise-free trial from hanging rest, as the
study's, on a rig drawn from the run's box (``validation_box``, else its ``randomize``, else
``default``) by a stream of the run's seed of its own, the same rigs at every evaluation. The
rigs are not the nominal model, so the study's trial on it stays a test the choice has not seen.
``validation_box = "model"`` validates on the model itself instead, each trial from its own
start near hanging rest (twin.task's randomised start: the cart within ±5 cm, the pole within
0.1 rad of hanging), the same start at every evaluation: the study's trial, from hanging rest
exactly, is none of them.

``validation_trial = "tracking"`` judges as issue 13 does: each trial is the study's x_ref step
trial (twin.x_ref's ``X_REF_STEP``: 0.1 m at 12 s of 20 s), and it fails too if the cart is not
within ±1 cm of x_ref by 4 s after the swing-up (and from then to the step), or the step does
not settle within 3 s with the pole up. The swing-up alone keeps actors that swing up fast and
wander off x_ref (README, "Keeping the validated actor").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import twin
from twin import boxes
from twin.config import ControlConfig
from twin.trial import UPRIGHT_RAD, Policy, Trial, run_trial, swing_up_time_s
from twin.x_ref import (
    X_REF_STEP,
    X_REF_STEP_TRIAL_S,
    followed_step,
    reached_x_ref,
    settling_time_s,
)

#: What a run keeps as its actor.safetensors: the last actor, or the validated one.
KEEP_ACTORS = ("last", "validated")
#: The box validation rigs are drawn from when the run draws none (TrainConfig.randomize).
DEFAULT_BOX = "default"
#: The validation "box" of the model itself, each trial from a start near hanging rest.
MODEL = "model"
#: What a validation trial judges: the swing-up (held, no safeguard), or that and the tracking.
VALIDATION_TRIALS = ("swing_up", "tracking")
#: Why a validation trial fails, judged in this order: the pole not held, the hard limit hit,
#: a safeguard acting, or (the tracking trial) the cart not at x_ref or the step not followed.
FAILURES = ("not_held", "hard_limit", "safeguard", "x_ref")


@dataclass(frozen=True)
class ValidationScore:
    """The trials of one actor: per rig its swing-up time, inf if it failed (not held, or a
    safeguard acted: issue 13 asks for both); their median, and how many failed; and why each
    failed trial failed (``FAILURES``, in the rigs' order), to tell what keeps actors out."""

    times_s: tuple[float, ...]
    failures: tuple[str, ...] = ()

    @property
    def median_s(self) -> float:
        return float(np.median(self.times_s))

    @property
    def failed(self) -> int:
        return sum(math.isinf(t) for t in self.times_s)

    def at_least_as_good_as(self, other: ValidationScore) -> bool:
        """A lower median, or as low with no more failures (a later actor wins a tie)."""
        return (self.median_s, self.failed) <= (other.median_s, other.failed)

    def to_dict(self) -> dict:
        median = self.median_s
        return {
            "median_swing_up_time_s": None if math.isinf(median) else median,
            "failed": self.failed,
            "rigs": len(self.times_s),
            "failed_by": {
                why: self.failures.count(why) for why in FAILURES if why in self.failures
            },
        }


class Validation:
    """``rigs`` rigs around ``model`` drawn from the box named ``box`` by ``seed`` (``MODEL``:
    the model itself, from as many starts), and the trials that score an actor on them: of
    ``seconds`` judging the swing-up, or (``trial`` "tracking") the x_ref step trials."""

    def __init__(
        self,
        model: str | Path,
        control: ControlConfig,
        box: str,
        rigs: int,
        seconds: float,
        seed: np.random.SeedSequence,
        trial: str = "swing_up",
    ):
        if not rigs >= 1:
            raise ValueError(f"validation needs at least 1 rig, got {rigs}")
        check_choice("validation_trial", trial, VALIDATION_TRIALS)
        self.tracking = trial == "tracking"
        x_ref_m = X_REF_STEP if self.tracking else 0.0
        rng = np.random.default_rng(seed)
        if box == MODEL:
            rig_options = [
                {"seed": int(rng.integers(2**31)), "randomize_initial_state": True}
                for _ in range(rigs)
            ]
        else:
            drawn_from = boxes.box(box)
            rig_options = [
                {"model_params": boxes.sample(drawn_from, model, rng)} for _ in range(rigs)
            ]
        self.envs = [
            twin.make_env(
                model, config=control, time_limit_s=float("inf"), x_ref_m=x_ref_m, **options
            )
            for options in rig_options
        ]
        # Each env's start draws as they stand: every evaluation starts its trial there.
        self._starts = [env.task.random.get_state() for env in self.envs]
        self.seconds = X_REF_STEP_TRIAL_S if self.tracking else seconds

    def score(self, policy: Policy) -> ValidationScore:
        """The trials of ``policy`` on every rig, each from its start."""
        times_s, failures = [], []
        for env, start in zip(self.envs, self._starts, strict=True):
            env.task.random.set_state(start)
            swing_up_s, failure = self._judge(env, policy)
            times_s.append(swing_up_s if failure is None else math.inf)
            if failure is not None:
                failures.append(failure)
        return ValidationScore(tuple(times_s), tuple(failures))

    def _judge(self, env, policy: Policy) -> tuple[float, str | None]:
        """The trial's swing-up time and why it failed (one of ``FAILURES``), or None."""
        trial = run_trial(env, policy, self.seconds)
        swing_up_s, held = swing_up_time_s(trial.t_s, trial.theta_rad)
        if not held:
            return swing_up_s, "not_held"
        if trial.hard_limit_hit:
            return swing_up_s, "hard_limit"
        if np.any(trial.safeguard != 0):
            return swing_up_s, "safeguard"
        if self.tracking and not tracks_x_ref(trial, swing_up_s):
            return swing_up_s, "x_ref"
        return swing_up_s, None


def tracks_x_ref(trial: Trial, swing_up_s: float) -> bool:
    """Whether a trial of ``X_REF_STEP`` swung up at ``swing_up_s`` meets issue 13's tracking:
    the cart at x_ref (twin.x_ref.reached_x_ref) between the swing-up and the step, and the
    step followed (twin.x_ref.followed_step)."""
    step_s = X_REF_STEP.times_s[1]
    swing_up, step = np.searchsorted(trial.t_s, (swing_up_s, step_s))
    if step >= len(trial.t_s):
        return False
    t_s, error_m = trial.t_s, trial.x_m - trial.x_ref_m
    reached_s = settling_time_s(t_s[swing_up:step], error_m[swing_up:step], swing_up_s)
    settled_s = settling_time_s(t_s[step:], error_m[step:], step_s)
    pole_up = bool(np.all(np.abs(trial.theta_rad[step:]) < UPRIGHT_RAD))
    return reached_x_ref(reached_s) and followed_step(settled_s, pole_up)


@dataclass(frozen=True)
class KeptActor:
    """The actor a validated run keeps so far: the minute of its evaluation, its score and
    its weights (DDPG.actor_snapshot)."""

    minute: float
    score: ValidationScore
    snapshot: np.ndarray

    def to_state(self) -> dict:
        """For a checkpoint (twin.snapshot.save_state: JSON values and arrays)."""
        times_s = np.array(self.score.times_s)
        failures = list(self.score.failures)
        return {
            "minute": self.minute,
            "times_s": times_s,
            "failures": failures,
            "snapshot": self.snapshot,
        }

    @classmethod
    def from_state(cls, state: dict) -> KeptActor:
        """A checkpoint's kept actor (one written before failures were kept has none)."""
        times_s = tuple(float(t) for t in state["times_s"])
        score = ValidationScore(times_s, tuple(state.get("failures", ())))
        return cls(state["minute"], score, state["snapshot"])


def check_choice(name: str, value: str, allowed: tuple[str, ...]) -> None:
    """ValueError unless ``value`` (of the option ``name``) is one of ``allowed``."""
    if value not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(allowed)}, got {value!r}")

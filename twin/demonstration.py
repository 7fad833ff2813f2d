"""Demonstrations: a swing-up's speed commands played while training, as a teacher would show
the rig one (learning from demonstrations, DDPGfD: Večerík et al. 2017).

A share of the twin's restarts from hanging rest replay the commands of a demonstration (the
time-optimal swing-up ``python -m eval.optimal`` writes into ``optimal.json``) open loop in
place of the agent's actions, until they run out; then the agent acts again. Their transitions
go into the replay memory as the agent's own do, so that the critic learns what a fast,
bang-bang swing-up is worth, which the agent's exploration does not find (README, "Reward
options, safeguards and x_ref"). The commands hold on the model they were computed for; on a
rig drawn from a box (``--randomize``) they pump as fast, but need not end upright.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from twin.cli import InputError
from twin.physics import RigPhysics
from twin.task import check_share

#: The key of the speed commands v*_k [m/s] in a demonstration file (eval.optimal's).
COMMANDS_KEY = "commands_m_s"
#: A restart is from hanging rest if the pole is this close to θ = π [rad] and still: the
#: task's randomised start (twin.task) puts it within 0.1 rad; a restart anywhere moves it.
HANGING_RAD = 0.2


def read_commands(path: str | Path, model: str, v_max_m_s: float) -> np.ndarray:
    """The normalised actions a = v* / v_max of the demonstration in ``path`` (eval.optimal's
    ``optimal.json``), which must be of ``model`` (by name: the file's model and ``model``
    name the same file stem); InputError naming what is wrong."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"demonstration {path}: no such file (eval.optimal writes one)")
    try:
        document = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise InputError(f"demonstration {path} is not JSON: {error}") from None
    if not isinstance(document, dict) or COMMANDS_KEY not in document:
        raise InputError(
            f"demonstration {path}: no {COMMANDS_KEY!r} (a list of speed commands in m/s, "
            "as eval.optimal writes into optimal.json)"
        )
    of_model = document.get("model")
    if not isinstance(of_model, str) or Path(of_model).stem != Path(model).stem:
        raise InputError(
            f"demonstration {path} is of model {of_model!r}, the run's is {model!r}: a "
            "swing-up's commands hold for the rig they were computed for"
        )
    try:
        commands_m_s = np.asarray(document[COMMANDS_KEY], dtype=float)
    except (TypeError, ValueError):
        commands_m_s = np.array([math.nan])
    if commands_m_s.ndim != 1 or not len(commands_m_s) or not np.isfinite(commands_m_s).all():
        raise InputError(
            f"demonstration {path}: {COMMANDS_KEY!r} must be a non-empty list of finite speed "
            "commands [m/s]"
        )
    return commands_m_s / v_max_m_s


def hanging_at_rest(physics: RigPhysics) -> bool:
    """Whether the rig stands as a demonstration starts: the pole hanging, cart and pole still."""
    hanging = abs(math.remainder(physics.pole_angle_rad() - math.pi, 2 * math.pi)) <= HANGING_RAD
    still = physics.pole_angular_velocity_rad_s() == 0 and physics.cart_velocity_m_s() == 0
    return hanging and still


class Demonstrations:
    """Which restarts play the demonstration ``actions``: each from hanging rest with
    probability ``share``, drawn by ``seed``; ``next_action`` then hands out its actions."""

    def __init__(self, actions: np.ndarray, share: float, seed: int | np.random.SeedSequence):
        check_share("share", share)
        self.actions, self.share = np.asarray(actions, float), share
        self._rng = np.random.default_rng(seed)
        self.played = 0  # demonstrations started
        self._next: int | None = None  # the next action's index while one plays

    def restarted(self, physics: RigPhysics) -> None:
        """The twin restarted (``physics`` as it now stands): maybe a demonstration begins."""
        self._next = None
        if hanging_at_rest(physics) and self._rng.uniform() < self.share:
            self._next, self.played = 0, self.played + 1

    def next_action(self) -> np.ndarray | None:
        """The playing demonstration's next action, or None if none plays (the agent acts)."""
        if self._next is None:
            return None
        action = self.actions[self._next : self._next + 1]
        self._next = self._next + 1 if self._next + 1 < len(self.actions) else None
        return action

    def get_state(self) -> dict:
        """The draws and the position in a playing demonstration, for a checkpoint."""
        return {"rng": self._rng.bit_generator.state, "played": self.played, "next": self._next}

    def set_state(self, state: dict) -> None:
        """As ``get_state`` found it."""
        self._rng.bit_generator.state = state["rng"]
        self.played, self._next = state["played"], state["next"]

"""Demonstrations: a swing-up's speed commands played while training, as a teacher would show
the rig one (learning from demonstrations: Večerík et al. 2017, Nair et al. 2018).

A share of the twin's restarts from hanging rest replay the commands of a demonstration open
loop in place of the agent's actions, until they run out; then the agent acts again. The
demonstration is the time-optimal swing-up that ``python -m eval.optimal`` writes into
``optimal.json`` (``optimal``: the one shipped for the model, ``models/demonstrations/``). A
run may also begin with some in a row, the twin restarted after each (on a rig drawn anew with
``--randomize``), as a teacher would show some swing-ups before the agent tries. Their
transitions go into the replay memory as the agent's own do, or into one of their own
(agents.DDPGConfig.demonstration_rows), so that the critic learns what a fast, bang-bang
swing-up is worth, which the agent's own exploration does not find (README, "Reward options,
safeguards and x_ref"). The commands hold on the model they were computed for; on a rig drawn
from a box they pump as fast, but need not end upright.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from twin.cli import InputError
from twin.models import MODELS_DIR
from twin.physics import RigPhysics
from twin.sensors import wrap_angle
from twin.task import check_share

#: The key of the speed commands v*_k [m/s] in a demonstration file (eval.optimal's).
COMMANDS_KEY = "commands_m_s"
#: The name of the shipped demonstration of a model (``SHIPPED_DIR``/<model>.json).
SHIPPED = "optimal"
#: Where the shipped demonstrations lie: eval.optimal's optimal.json of each model.
SHIPPED_DIR = MODELS_DIR / "demonstrations"
#: A restart is from hanging rest if the pole is this close to θ = π [rad] and still: the
#: task's randomised start (twin.task) puts it within 0.1 rad; a restart anywhere moves it.
HANGING_RAD = 0.2


def demonstration_file(name_or_path: str, model: str) -> Path:
    """The file of a demonstration: ``SHIPPED`` for the shipped one of ``model``, else a path;
    InputError if there is none."""
    if name_or_path != SHIPPED:
        return Path(name_or_path)
    path = SHIPPED_DIR / f"{Path(model).stem}.json"
    if not path.is_file():
        shipped = sorted(p.stem for p in SHIPPED_DIR.glob("*.json"))
        raise InputError(
            f"no shipped demonstration of {model!r} (shipped: {', '.join(shipped) or 'none'}); "
            f"make one with python -m eval.optimal --model {model} and name its optimal.json"
        )
    return path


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
    malformed = InputError(
        f"demonstration {path}: {COMMANDS_KEY!r} must be a non-empty list of finite speed "
        "commands [m/s]"
    )
    try:
        commands_m_s = np.asarray(document[COMMANDS_KEY], dtype=float)
    except (TypeError, ValueError):
        raise malformed from None
    if commands_m_s.ndim != 1 or not len(commands_m_s) or not np.isfinite(commands_m_s).all():
        raise malformed
    return commands_m_s / v_max_m_s


def hanging_at_rest(physics: RigPhysics) -> bool:
    """Whether the rig stands as a demonstration starts: the pole hanging, cart and pole still."""
    hanging = abs(wrap_angle(physics.pole_angle_rad() - math.pi)) <= HANGING_RAD
    still = physics.pole_angular_velocity_rad_s() == 0 and physics.cart_velocity_m_s() == 0
    return hanging and still


class Demonstrations:
    """Which restarts play the demonstration ``actions``: the ``first`` restarts from hanging
    rest, then each with probability ``share``, drawn by ``seed``; ``next_action`` then hands
    out its actions, and ``restart_wanted`` says when one of the first has ended."""

    def __init__(
        self,
        actions: np.ndarray,
        share: float,
        seed: int | np.random.SeedSequence,
        first: int = 0,
    ):
        check_share("share", share)
        if not first >= 0:
            raise ValueError(f"first must be >= 0 demonstrations, got {first}")
        self.actions, self.share = np.asarray(actions, float), share
        self._rng = np.random.default_rng(seed)
        self.played = 0  # demonstrations started
        self.first_left = first  # of the first, those not yet started
        self._next: int | None = None  # the next action's index while one plays
        self._ended = False  # the last action handed out ended a demonstration

    def restarted(self, physics: RigPhysics) -> None:
        """The twin restarted (``physics`` as it now stands): maybe a demonstration begins."""
        self._next, self._ended = None, False
        if not hanging_at_rest(physics):
            return
        if self.first_left:
            self.first_left -= 1
        elif not self._rng.uniform() < self.share:
            return
        self._next, self.played = 0, self.played + 1

    def next_action(self) -> np.ndarray | None:
        """The playing demonstration's next action, or None if none plays (the agent acts)."""
        if self._next is None:
            return None
        action = self.actions[self._next : self._next + 1]
        self._ended = self._next + 1 == len(self.actions)
        self._next = None if self._ended else self._next + 1
        return action

    def restart_wanted(self) -> bool:
        """Whether the twin should restart now: a demonstration has just ended and one of the
        first is still to come."""
        return self._ended and self.first_left > 0

    def get_state(self) -> dict:
        """The draws and the position in a playing demonstration, for a checkpoint."""
        return {
            "rng": self._rng.bit_generator.state,
            "played": self.played,
            "first_left": self.first_left,
            "next": self._next,
            "ended": self._ended,
        }

    def set_state(self, state: dict) -> None:
        """As ``get_state`` found it."""
        self._rng.bit_generator.state = state["rng"]
        self.played, self.first_left = state["played"], state["first_left"]
        self._next, self._ended = state["next"], state["ended"]

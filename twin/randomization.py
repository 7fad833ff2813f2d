"""Domain randomisation: a training twin whose rig is drawn anew at every restart.

``RandomizedTwin`` stands where a training run's environment stands (the direct trainer's,
the DSP emulator's): each ``reset`` (the run's start, a bring-down, a hard-limit reset) draws
a rig from an uncertainty box (``twin.boxes``), seeded, and puts the twin on it, a fresh
physics of that variant under the same task, the task's RNG carried on: still one continuous
run. Every draw is kept with the number of twin steps before it, for the run's records.
With the ``rod`` observation the twin states each drawn rig's rod length as it is: a user
who moved the weight states where it is (evaluations state the nominal model's instead).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

import twin
from twin import boxes
from twin.config import ControlConfig
from twin.x_ref import PracticeSteps


class RandomizedTwin:
    """The continuing twin of ``model`` (seeded with ``seed``, its task's x_ref ``x_ref_m`` and
    share of restarts anywhere ``anywhere_share``), its rig drawn from ``box`` at every
    ``reset`` by a generator seeded with ``seed`` too."""

    def __init__(
        self,
        model: str | Path,
        box: boxes.Box,
        seed: int,
        control: ControlConfig,
        x_ref_m: float | PracticeSteps = 0.0,
        anywhere_share: float = 0.0,
    ):
        self.model, self.box, self.seed, self.control = model, box, seed, control
        self.x_ref_m, self.anywhere_share = x_ref_m, anywhere_share
        self.rng = np.random.default_rng(seed)
        #: The rigs drawn: ``step``, the twin's steps before it, and its box values.
        self.draws: list[dict] = []
        self.steps = 0
        self._reported = 0
        self._env = self._env_on({})

    @property
    def physics(self):
        return self._env.physics

    @property
    def task(self):
        return self._env.task

    def control_timestep(self) -> float:
        return self._env.control_timestep()

    def step(self, action):
        self.steps += 1
        return self._env.step(action)

    def reset(self):
        """A rig drawn from the box, the twin put on it and reset (to hanging rest, or
        anywhere: ``anywhere_share``)."""
        values = boxes.draw(self.box, self.model, self.rng)
        self.draws.append({"step": self.steps, **values})
        self._put_on(values)
        return self._env.reset()

    def new_draws(self) -> list[dict]:
        """The draws since the last call (a minute's line of metrics.jsonl)."""
        new, self._reported = self.draws[self._reported :], len(self.draws)
        return new

    def series(self, times_s: np.ndarray) -> Iterator[tuple[str, np.ndarray, np.ndarray]]:
        """Each drawn parameter under /rig (train.rrd), at ``times_s[step]`` of its draw (the
        last time for a draw after it: a twin reset since)."""
        steps = np.array([draw["step"] for draw in self.draws])
        t_s = np.asarray(times_s)[np.minimum(steps, len(times_s) - 1)]
        for name in self.box.parameters:
            yield f"rig/{name}", t_s, np.array([draw[name] for draw in self.draws])

    def get_state(self) -> dict:
        """The generator, the draws and the steps (not the physics: ``snapshot`` has it)."""
        return {
            "rng": self.rng.bit_generator.state,
            "draws": self.draws,
            "steps": self.steps,
            "reported": self._reported,
        }

    def set_state(self, state: dict) -> None:
        """As ``get_state`` found it, on the rig last drawn: restore the physics and the task
        (``twin.snapshot.set_env_state``) after this."""
        self.rng.bit_generator.state = state["rng"]
        self.draws, self.steps, self._reported = state["draws"], state["steps"], state["reported"]
        self._put_on({k: v for k, v in self.draws[-1].items() if k != "step"})
        self._env.reset()  # the task's state exists from a reset on

    def _put_on(self, values: dict[str, float]) -> None:
        random_state = self._env.task.random.get_state()
        self._env = self._env_on(values)
        self._env.task.random.set_state(random_state)

    def _env_on(self, values: dict[str, float]):
        return twin.make_env(
            self.model,
            seed=self.seed,
            config=self.control,
            time_limit_s=float("inf"),
            x_ref_m=self.x_ref_m,
            anywhere_share=self.anywhere_share,
            model_params=boxes.variant_params(self.model, values),
            stated_rod_length_m=values.get("rod_length_m"),
        )

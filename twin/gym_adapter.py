"""A thin gymnasium adapter around the twin, for libraries that speak gymnasium (e.g. SB3).

Observations are the report's feature vector; the action box is ±``action_bound`` (the agents'
bounded actor output, so that region C stays reachable); rewards are the report's. The hard
limit ends an episode as truncated, never terminated (see ``twin.task``).
"""

from __future__ import annotations

from pathlib import Path

import gymnasium
import numpy as np

import twin


class TwinGymEnv(gymnasium.Env):
    """``twin.make_env`` behind the gymnasium API."""

    metadata = {"render_modes": []}

    def __init__(
        self,
        model: str | Path = "long_rod",
        *,
        time_limit_s: float = float("inf"),
        action_bound: float = 1.5,
        **make_env_kwargs,
    ):
        self._make = lambda seed: twin.make_env(
            model, seed=seed, time_limit_s=time_limit_s, **make_env_kwargs
        )
        self.env = self._make(None)
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (8,), np.float64)
        self.action_space = gymnasium.spaces.Box(-action_bound, action_bound, (1,), np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.env = self._make(seed)
        time_step = self.env.reset()
        return time_step.observation["features"], {}

    def step(self, action):
        time_step = self.env.step(np.asarray(action, dtype=np.float64))
        info = {"safeguard": int(time_step.observation["safeguard"])}
        return time_step.observation["features"], time_step.reward, False, time_step.last(), info

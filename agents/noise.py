"""Ornstein-Uhlenbeck exploration noise (report, Sec. Exploration Noise)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


class OUNoise:
    """n_k = (1 - μ T_s) n_{k-1} + σ √T_s N(0,1), starting from n = 0.

    σ is passed per sample because the report decays it over the training time. The process
    is stateful (its value and its seeded Generator), so that it excites the low-pass plant
    with correlated rather than white noise; `get_state`/`set_state` make it resumable.
    """

    def __init__(self, mu: float, dt_s: float, seed: int | np.random.SeedSequence) -> None:
        if not 0 < mu * dt_s < 2:
            raise ValueError(f"OUNoise: need 0 < mu·dt_s < 2 for a stable process, got {mu * dt_s}")
        self.mu = mu
        self.dt_s = dt_s
        self._decay = 1.0 - mu * dt_s
        self._sqrt_dt = math.sqrt(dt_s)
        self._rng = np.random.default_rng(seed)
        self.value = 0.0

    def sample(self, sigma: float) -> float:
        self.value = self._decay * self.value + sigma * self._sqrt_dt * self._rng.standard_normal()
        return self.value

    def stationary_variance(self, sigma: float) -> float:
        """Exact variance of the discrete AR(1) recursion above: σ²T_s / (1 - (1 - μT_s)²).

        It tends to the continuous OU value σ²/(2μ) as T_s -> 0 (at the report's μT_s = 0.04
        it is 2 % larger).
        """
        return sigma**2 * self.dt_s / (1.0 - self._decay**2)

    def get_state(self) -> dict[str, Any]:
        """JSON-serialisable state: the current value and the Generator's bit-generator state."""
        return {"value": self.value, "rng": self._rng.bit_generator.state}

    def set_state(self, state: dict[str, Any]) -> None:
        self.value = float(state["value"])
        self._rng.bit_generator.state = state["rng"]

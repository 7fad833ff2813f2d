"""The circular replay memory M of the report's Alg. (oldest experiences overwritten first)."""

from __future__ import annotations

from typing import Any

import numpy as np


class ReplayMemory:
    """Experiences E = {o_k, a_k, r_{k+1}, o_{k+1}} plus a discount d_{k+1} in one float array.

    Each row is [o_k | a_k | r_{k+1} | d_{k+1} | o_{k+1}] (see the column attributes `obs`,
    `action`, ...), so a batch is one gather into a caller-owned buffer. The report's task is
    continuing and d = 1 throughout; d = 0 marks a transition whose successor must not be
    bootstrapped (e.g. across a reset after the hard limit |x| > x_max), giving the target
    r + γ·d·q̃(o_{k+1}, ·).

    Batches are drawn uniformly with replacement from the filled rows by a seeded Generator.
    """

    def __init__(
        self,
        capacity: int,
        obs_dim: int,
        action_dim: int,
        seed: int | np.random.SeedSequence,
        dtype: type[np.floating] = np.float32,
    ) -> None:
        self.capacity = capacity
        self.obs = slice(0, obs_dim)
        self.obs_action = slice(0, obs_dim + action_dim)
        self.action = slice(obs_dim, obs_dim + action_dim)
        self.reward = obs_dim + action_dim
        self.discount = self.reward + 1
        self.next_obs = slice(self.discount + 1, self.discount + 1 + obs_dim)
        self.data = np.zeros((capacity, self.row_width(obs_dim, action_dim)), dtype=dtype)
        self.index = 0  # row written by the next add()
        self.size = 0
        self._rng = np.random.default_rng(seed)

    @staticmethod
    def row_width(obs_dim: int, action_dim: int) -> int:
        return 2 * obs_dim + action_dim + 2

    def __len__(self) -> int:
        return self.size

    def add(
        self,
        obs: np.ndarray,
        action: np.ndarray | float,
        reward: float,
        next_obs: np.ndarray,
        discount: float = 1.0,
    ) -> None:
        row = self.data[self.index]
        row[self.obs] = obs
        row[self.action] = action
        row[self.reward] = reward
        row[self.discount] = discount
        row[self.next_obs] = next_obs
        if not np.isfinite(row).all():
            raise ValueError(
                "ReplayMemory.add: a transition must be finite, got "
                f"obs={obs}, action={action}, reward={reward}, next_obs={next_obs}"
            )
        self.index = (self.index + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int, out: np.ndarray | None = None) -> np.ndarray:
        """Uniformly drawn rows (with replacement), written into `out` if given."""
        if self.size == 0:
            raise ValueError("ReplayMemory.sample: the memory is empty")
        rows = self._rng.integers(0, self.size, batch_size)
        return np.take(self.data, rows, axis=0, out=out)

    def get_state(self) -> dict[str, Any]:
        """JSON-serialisable bookkeeping; the rows themselves are `data`."""
        return {"index": self.index, "size": self.size, "rng": self._rng.bit_generator.state}

    def set_state(self, data: np.ndarray, state: dict[str, Any]) -> None:
        if data.shape != self.data.shape:
            raise ValueError(
                f"ReplayMemory: data of shape {data.shape} does not fit {self.data.shape}"
            )
        index, size = int(state["index"]), int(state["size"])
        if not (0 <= index < self.capacity and 0 <= size <= self.capacity):
            raise ValueError(f"ReplayMemory: index {index} / size {size} outside {self.capacity}")
        self.data[...] = data
        self.index = index
        self.size = size
        self._rng.bit_generator.state = state["rng"]

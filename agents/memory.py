"""The circular replay memory M of the report's Alg. (oldest experiences overwritten first),
optionally holding n-step transitions."""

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

    With ``n_step`` = n > 1 a row is an n-step transition (a departure from the report, which
    stores one step): o_k, a_k, the return r_{k+1} + γ r_{k+2} + … + γ^{n-1} r_{k+n}, the
    discount γ^{n-1}·d_{k+1}···d_{k+n} and o_{k+n}, so that the Alg.'s target r + γ·d·q̃(o', ·)
    bootstraps γ^n ahead: the reward of a swing-up reaches the critic in 1/n of the updates.
    The last steps wait in a window until n have arrived. A chain ends where a transition's
    o_k is not the previous one's o_{k+1} (a restart, a transition lost on the bus) or
    d = 0; what waits is then stored with the steps it has. The actions after a_k are the
    behaviour's, not the current policy's: uncorrected n-step returns, as in D4PG, biased
    towards the exploring policy, which for a small n is what they trade for speed.
    """

    def __init__(
        self,
        capacity: int,
        obs_dim: int,
        action_dim: int,
        seed: int | np.random.SeedSequence,
        dtype: type[np.floating] = np.float32,
        n_step: int = 1,
        gamma: float = 1.0,
    ) -> None:
        if n_step < 1:
            raise ValueError(f"ReplayMemory: n_step must be >= 1, got {n_step}")
        self.capacity = capacity
        self.n_step = n_step
        self.gamma = gamma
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
        self._window: list[np.ndarray] = []  # the last steps, not yet stored (n_step > 1)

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
        row = np.empty(self.data.shape[1], self.data.dtype)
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
        if self.n_step == 1:
            self._store(row)
            return
        window = self._window
        if window and not np.array_equal(window[-1][self.next_obs], row[self.obs]):
            self._store_window()
        window.append(row)
        if discount == 0:
            self._store_window()
        elif len(window) == self.n_step:
            self._store(self._n_step_row(window))
            window.pop(0)

    def _n_step_row(self, steps: list[np.ndarray]) -> np.ndarray:
        """The transition from the first of ``steps`` to the last one's successor."""
        row = steps[0].copy()
        powers = self.gamma ** np.arange(len(steps))
        row[self.reward] = powers @ [step[self.reward] for step in steps]
        row[self.discount] = powers[-1] * np.prod([step[self.discount] for step in steps])
        row[self.next_obs] = steps[-1][self.next_obs]
        return row

    def _store_window(self) -> None:
        """Store what waits, each step with the steps after it; empty the window."""
        for first in range(len(self._window)):
            self._store(self._n_step_row(self._window[first:]))
        self._window.clear()

    def _store(self, row: np.ndarray) -> None:
        self.data[self.index] = row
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
        return {
            "index": self.index,
            "size": self.size,
            "rng": self._rng.bit_generator.state,
            "window": [row.tolist() for row in self._window],
        }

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
        self._window = [np.array(row, self.data.dtype) for row in state.get("window", [])]

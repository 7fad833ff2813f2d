"""The circular replay memory M of the report's Alg. (oldest experiences overwritten first),
optionally holding n-step transitions and drawing batches by priority."""

from __future__ import annotations

from typing import Any

import numpy as np

#: ε of the priorities p = |δ| + ε: a row whose TD error is 0 is still drawn now and then.
PRIORITY_EPS = 1e-6
#: Rows of the demonstrations' memory (DDPGConfig.demonstration_rows): 200 s of them, some
#: hundred swing-ups, oldest overwritten first.
DEMONSTRATION_MEMORY_SIZE = 10_000


class ReplayMemory:
    """Experiences E = {o_k, a_k, r_{k+1}, o_{k+1}} plus a discount d_{k+1} in one float array.

    Each row is [o_k | a_k | r_{k+1} | d_{k+1} | o_{k+1}] (see the column attributes `obs`,
    `action`, ...), so a batch is one gather into a caller-owned buffer. The report's task is
    continuing and d = 1 throughout; d = 0 marks a transition whose successor must not be
    bootstrapped (e.g. across a reset after the hard limit |x| > x_max), giving the target
    r + γ·d·q̃(o_{k+1}, ·).

    Batches are drawn uniformly with replacement from the filled rows by a seeded Generator.

    With ``priority_exponent`` α > 0 (a departure from the report, which draws uniformly) rows
    are drawn by ``sample_prioritized`` instead: proportional prioritised replay (Schaul et al.
    2016), row i with probability P(i) = p_i^α / Σ_j p_j^α, where p_i = |δ_i| + ε is the last
    TD error the learner reported for it (``update_priorities``) and a new row gets the largest
    p seen so far, so that it is drawn at least once soon. The batch comes with the importance
    weights w_i = (N·P(i))^-β / max_j (N·P(j))^-β over the N filled rows, which undo the bias
    of the non-uniform draw for β = 1 and scale updates only downwards. The draws are
    independent (not stratified by segment as in the paper), found by a binary search in the
    running sum of p^α: two passes over the rows held per batch (the running sum and the
    smallest p^α), which need no sum tree and cost about a tenth of the update rate with
    10,000 rows held (``python -m agents.bench``).

    With ``n_step`` = n > 1 a row is an n-step transition (a departure from the report, which
    stores one step): o_k, a_k, the return r_{k+1} + γ r_{k+2} + … + γ^{n-1} r_{k+n}, the
    discount γ^{n-1}·d_{k+1}···d_{k+n} and o_{k+n}, so that the Alg.'s target r + γ·d·q̃(o', ·)
    bootstraps γ^n ahead: the reward of a swing-up reaches the critic in 1/n of the updates.
    The last steps wait in a window until n have arrived. A chain ends where a transition's
    o_k is not the previous one's o_{k+1} (a restart, a transition lost on the bus) or
    d = 0; what waits is then stored with the steps it has. The actions after a_k are the
    behaviour's, not the current policy's: uncorrected n-step returns, as in D4PG, biased
    towards the exploring policy, which for a small n is what they trade for speed.

    With ``mirror_signs`` s (a departure from the report) each drawn row is replaced by its
    mirror image with probability ½: o and o' multiplied by s feature by feature, a by -1, r
    and d as they are. For a plant that is symmetric under s (the rig: x -> -x, θ -> -θ, all
    speeds and commands negated, the reward even in each) the mirror of a transition is a
    transition it could have made, so every experience teaches both sides (invariant
    transform experience replay, Lin et al. 2020). Mirrored at the draw, not stored twice:
    n-step chains and priorities stay those of the rows stored.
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
        priority_exponent: float = 0.0,
        mirror_signs: np.ndarray | None = None,
    ) -> None:
        if n_step < 1:
            raise ValueError(f"ReplayMemory: n_step must be >= 1, got {n_step}")
        if not priority_exponent >= 0:
            raise ValueError(
                f"ReplayMemory: priority_exponent must be >= 0, got {priority_exponent}"
            )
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
        # What a drawn row is multiplied by to mirror it (None: no mirroring)
        self.mirror_row = None if mirror_signs is None else self._mirror_row(mirror_signs)
        self.index = 0  # row written by the next add()
        self.size = 0
        self._rng = np.random.default_rng(seed)
        self._window: list[np.ndarray] = []  # the last steps, not yet stored (n_step > 1)
        self.priority_exponent = priority_exponent
        # p_i^α of each row, and the largest p seen, which a new row gets (α > 0 only)
        self.priorities = np.zeros(capacity) if self.prioritized else None
        self.max_priority = 1.0

    @property
    def prioritized(self) -> bool:
        """Whether batches are drawn by priority (``sample_prioritized``)."""
        return self.priority_exponent > 0

    def _mirror_row(self, mirror_signs: np.ndarray) -> np.ndarray:
        signs = np.asarray(mirror_signs, self.data.dtype)
        if signs.shape != (self.obs.stop,) or not np.isin(signs, (-1, 1)).all():
            raise ValueError(
                f"ReplayMemory: mirror_signs must be {self.obs.stop} signs, each -1 or 1, "
                f"got {mirror_signs}"
            )
        row = np.ones(self.data.shape[1], self.data.dtype)
        row[self.obs], row[self.action], row[self.next_obs] = signs, -1, signs
        return row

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
        if self.priorities is not None:
            self.priorities[self.index] = self.max_priority**self.priority_exponent
        self.index = (self.index + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int, out: np.ndarray | None = None) -> np.ndarray:
        """Uniformly drawn rows (with replacement), written into `out` if given."""
        if self.size == 0:
            raise ValueError("ReplayMemory.sample: the memory is empty")
        rows = self._rng.integers(0, self.size, batch_size)
        return self._mirror_some(np.take(self.data, rows, axis=0, out=out))

    def sample_prioritized(
        self, batch_size: int, importance_exponent: float, out: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rows drawn with probability P(i) (with replacement), written into `out` if given;
        their indices, for ``update_priorities``; and their importance weights for β =
        ``importance_exponent``."""
        if self.priorities is None:
            raise ValueError("ReplayMemory.sample_prioritized: priority_exponent is 0")
        if self.size == 0:
            raise ValueError("ReplayMemory.sample_prioritized: the memory is empty")
        filled = self.priorities[: self.size]
        running_sum = np.cumsum(filled)
        total = running_sum[-1]
        drawn = self._rng.random(batch_size) * total
        rows = np.minimum(np.searchsorted(running_sum, drawn, side="right"), self.size - 1)
        # (N·P(i))^-β / (N·P_min)^-β = (P(i) / P_min)^-β
        weights = (filled[rows] / filled.min()) ** -importance_exponent
        return self._mirror_some(np.take(self.data, rows, axis=0, out=out)), rows, weights

    def _mirror_some(self, batch: np.ndarray) -> np.ndarray:
        """``batch`` with each row mirrored with probability ½ (in place), if mirroring."""
        if self.mirror_row is not None:
            batch[self._rng.random(len(batch)) < 0.5] *= self.mirror_row
        return batch

    def update_priorities(self, rows: np.ndarray, td_errors: np.ndarray) -> None:
        """p = |δ| + ε for the drawn ``rows`` (a row drawn twice keeps its last δ)."""
        if self.priorities is None:
            raise ValueError("ReplayMemory.update_priorities: priority_exponent is 0")
        priorities = np.abs(td_errors) + PRIORITY_EPS
        self.priorities[rows] = priorities**self.priority_exponent
        self.max_priority = max(self.max_priority, float(priorities.max()))

    def get_state(self) -> dict[str, Any]:
        """JSON-serialisable bookkeeping; the rows themselves are `data`."""
        return {
            "index": self.index,
            "size": self.size,
            "rng": self._rng.bit_generator.state,
            "window": [row.tolist() for row in self._window],
            "max_priority": self.max_priority,
        }

    def set_state(
        self, data: np.ndarray, state: dict[str, Any], priorities: np.ndarray | None = None
    ) -> None:
        """The rows, the bookkeeping of ``get_state`` and, if prioritized, the p_i^α."""
        if data.shape != self.data.shape:
            raise ValueError(
                f"ReplayMemory: data of shape {data.shape} does not fit {self.data.shape}"
            )
        if (priorities is None) != (self.priorities is None):
            raise ValueError("ReplayMemory: priorities are given if and only if it is prioritized")
        if priorities is not None and priorities.shape != self.priorities.shape:
            raise ValueError(
                f"ReplayMemory: priorities of shape {priorities.shape} do not fit "
                f"{self.priorities.shape}"
            )
        index, size = int(state["index"]), int(state["size"])
        if not (0 <= index < self.capacity and 0 <= size <= self.capacity):
            raise ValueError(f"ReplayMemory: index {index} / size {size} outside {self.capacity}")
        self.data[...] = data
        if priorities is not None:
            self.priorities[...] = priorities
        self.index = index
        self.size = size
        self._rng.bit_generator.state = state["rng"]
        self._window = [np.array(row, self.data.dtype) for row in state.get("window", [])]
        self.max_priority = float(state.get("max_priority", 1.0))

"""A fault-injecting python-can bus: drops, duplicates, reorders, delays and corrupts frames.

It wraps the bus a node sends on, so the faults happen between the node and the wire, as in
a faulty transceiver or gateway; what is received passes through unchanged. A corrupted
frame has one data bit flipped and still reaches the bus: on a real bus CAN's own CRC-15
would catch it, so this models the residual errors the protocol's CRCs are there for.
Every draw comes from one seeded generator: a run with the same seed injects the same faults.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass, fields

import can
import numpy as np

from twin.can.bus import frame_from_state, frame_state

FAULTS = ("drop", "corrupt", "delay", "reorder", "duplicate")


@dataclass(frozen=True)
class Faults:
    """Per-frame probabilities, drawn independently for each frame sent."""

    drop: float = 0.0  # the frame never reaches the bus
    corrupt: float = 0.0  # one random data bit is flipped
    delay: float = 0.0  # held back for delay_s, then sent
    reorder: float = 0.0  # held back and sent after the node's next frame
    duplicate: float = 0.0  # sent twice
    delay_s: float = 0.05
    seed: int = 0

    def __post_init__(self) -> None:
        for field in fields(self):
            value = getattr(self, field.name)
            if field.name in FAULTS and not 0 <= value <= 1:
                raise ValueError(f"Faults.{field.name} is a probability, got {value}")
        if not self.delay_s >= 0:
            raise ValueError(f"Faults.delay_s must be >= 0, got {self.delay_s}")

    @property
    def any(self) -> bool:
        return any(getattr(self, name) > 0 for name in FAULTS)


class FaultyBus(can.BusABC):
    """``inner`` with ``faults`` injected into what is sent; ``counts`` says how many of each.

    ``clock`` gives the current time for delays (the simulated bus's, or time.monotonic).
    Held frames leave at the first send or receive after they are due.
    """

    def __init__(self, inner: can.BusABC, faults: Faults, clock: Callable[[], float]):
        self.inner = inner
        self.faults = faults
        self.clock = clock
        self.counts = dict.fromkeys(FAULTS, 0)
        self._rng = np.random.default_rng(faults.seed)
        self._delayed: list[tuple[float, can.Message]] = []
        self._held: can.Message | None = None
        super().__init__(channel=inner.channel_info)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._release_delayed()
        draws = dict(zip(FAULTS, self._rng.random(len(FAULTS)), strict=True))
        hit = {name: bool(draws[name] < getattr(self.faults, name)) for name in FAULTS}
        for name in FAULTS:
            self.counts[name] += hit[name]
        if hit["drop"]:
            return
        if hit["corrupt"]:
            msg = self._flip_bit(msg)
        if hit["delay"]:
            self._delayed.append((self.clock() + self.faults.delay_s, msg))
            return
        if hit["reorder"] and self._held is None:
            self._held = msg
            return
        self.inner.send(msg)
        if hit["duplicate"]:
            self.inner.send(copy.deepcopy(msg))
        if self._held is not None:
            held, self._held = self._held, None
            self.inner.send(held)

    def get_state(self) -> dict:
        """Counts, the generator and the frames held back, for checkpoints."""
        return {
            "counts": dict(self.counts),
            "rng": self._rng.bit_generator.state,
            "delayed": [[at_s, frame_state(msg)] for at_s, msg in self._delayed],
            "held": None if self._held is None else frame_state(self._held),
        }

    def set_state(self, state: dict) -> None:
        self.counts = dict(state["counts"])
        self._rng.bit_generator.state = state["rng"]
        self._delayed = [(at_s, frame_from_state(msg)) for at_s, msg in state["delayed"]]
        self._held = None if state["held"] is None else frame_from_state(state["held"])

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        self._release_delayed()
        return self.inner.recv(timeout), False

    def shutdown(self) -> None:
        super().shutdown()
        self.inner.shutdown()

    def _release_delayed(self) -> None:
        if not self._delayed:
            return
        now_s = self.clock()
        due = [msg for at_s, msg in self._delayed if at_s <= now_s]
        self._delayed = [(at_s, msg) for at_s, msg in self._delayed if at_s > now_s]
        for msg in due:
            self.inner.send(msg)

    def _flip_bit(self, msg: can.Message) -> can.Message:
        corrupted = copy.deepcopy(msg)
        if corrupted.dlc:
            bit = int(self._rng.integers(8 * corrupted.dlc))
            corrupted.data[bit // 8] ^= 1 << (bit % 8)
        return corrupted

"""A classic CAN bus in simulated time, delivering through python-can's virtual interface.

python-can's virtual bus is unlimited: it hands every frame to every other node at once, in
send order. A real 1 Mbit/s bus is not: a frame occupies it for its length in bits, and when
the bus falls idle the pending frame with the lowest identifier wins arbitration (FIFO among
equal ids), without preempting the frame on the wire. ``SimulatedBus`` models exactly that
for every node attached to it, in simulated time (``advance``); a frame then reaches the
other nodes through a python-can virtual bus, stamped with the time its last bit left the
wire, and goes to the bus's python-can listeners (a BLF logger, say; called directly rather
than through one more virtual bus, which would copy every frame once more). Each node sees
an ordinary ``can.BusABC`` (``NodeBus``), so the same node code runs on
``can.Bus(interface="socketcan")`` against the rig.

The length of a frame is its worst case (all stuff bits), so the load reported is an upper
bound; python-can and cantools have no such helper, hence ``frame_bits``.
"""

from __future__ import annotations

import collections
import dataclasses
import heapq
import uuid
from dataclasses import dataclass, field

import can

BITRATE_BPS = 1_000_000


def frame_bits(data_bytes: int) -> int:
    """Worst-case bits of a classic 11-bit data frame with n data bytes, stuffing and the 3-bit
    intermission included: 8n + 47 + ⌊(34 + 8n − 1)/4⌋ (135 bits for 8 bytes)."""
    if not 0 <= data_bytes <= 8:
        raise ValueError(f"a classic CAN frame carries 0..8 data bytes, not {data_bytes}")
    return 8 * data_bytes + 47 + (34 + 8 * data_bytes - 1) // 4


def frame_state(frame: can.Message) -> list:
    """A classic frame as JSON values, for checkpoints: [timestamp, id, data as hex]."""
    return [frame.timestamp, frame.arbitration_id, bytes(frame.data).hex()]


def frame_from_state(state: list) -> can.Message:
    timestamp, arbitration_id, data = state
    return can.Message(
        timestamp=timestamp,
        arbitration_id=arbitration_id,
        data=bytes.fromhex(data),
        is_extended_id=False,
    )


@dataclass
class BusStats:
    """What the bus carried: totals, busy time per window, worst queueing delay per frame id."""

    window_s: float
    frames: int = 0
    bits: int = 0
    busy_s: float = 0.0
    busy_per_window_s: list[float] = field(default_factory=list)
    max_wait_s: dict[int, float] = field(default_factory=dict)
    max_queued: int = 0

    def load(self, elapsed_s: float) -> float:
        """Share of ``elapsed_s`` the bus was busy (worst-case frame lengths)."""
        return self.busy_s / elapsed_s if elapsed_s > 0 else 0.0

    def window_loads(self) -> list[float]:
        return [busy / self.window_s for busy in self.busy_per_window_s]


class SimulatedBus:
    """One CAN bus in simulated time; ``attach`` gives each node its python-can bus.

    Nodes send at the bus's current time ``now_s``; ``advance(t)`` carries the bus to t,
    transmitting and delivering every frame whose last bit is out by then, to the other
    nodes and to each of ``listeners``.
    """

    def __init__(
        self,
        bitrate_bps: int = BITRATE_BPS,
        *,
        channel: str | None = None,
        epoch_s: float = 0.0,
        window_s: float = 1.0,
    ):
        if not bitrate_bps > 0 or not window_s > 0:
            raise ValueError("bitrate_bps and window_s must be > 0")
        self.bitrate_bps = bitrate_bps
        self.channel = channel or f"co3620-sim-{uuid.uuid4().hex[:12]}"
        self.epoch_s = epoch_s  # timestamp of simulated time 0 on the frames
        self.now_s = 0.0
        self.stats = BusStats(window_s)
        self.listeners: list[can.Listener] = []
        self._nodes: list[NodeBus] = []
        self._free_at_s = 0.0
        self._sequence = 0  # of the next frame queued: FIFO among equal ids
        self._arrivals: collections.deque = collections.deque()  # (t, seq, frame, sender)
        self._ready: list = []  # heap of (id, seq, t, frame, sender): candidates for arbitration
        self._on_wire: tuple | None = None  # (end_s, frame, sender)

    def attach(self) -> NodeBus:
        self._nodes.append(NodeBus(self))
        return self._nodes[-1]

    @property
    def queued(self) -> int:
        """Frames waiting for the bus (not counting the one on the wire)."""
        return len(self._arrivals) + len(self._ready)

    def enqueue(self, frame: can.Message, sender: NodeBus) -> None:
        """Queue ``frame`` from the node ``sender``, at the current time."""
        if frame.is_extended_id or frame.is_fd or len(frame.data) > 8:
            raise ValueError(f"not a classic 11-bit frame: {frame}")
        self._arrivals.append((self.now_s, self._sequence, frame, sender))
        self._sequence += 1
        self.stats.max_queued = max(self.stats.max_queued, self.queued)

    def get_state(self) -> dict:
        """What ``set_state`` needs to go on bit for bit: the clock, the statistics and every
        frame queued, on the wire, or delivered to a node and not yet received by it."""
        node = self._nodes.index
        on_wire = self._on_wire
        return {
            "now_s": self.now_s,
            "epoch_s": self.epoch_s,
            "free_at_s": self._free_at_s,
            "sequence": self._sequence,
            "stats": dataclasses.asdict(self.stats)
            | {"max_wait_s": [*self.stats.max_wait_s.items()]},
            "arrivals": [[t, seq, frame_state(f), node(n)] for t, seq, f, n in self._arrivals],
            "ready": [[i, seq, t, frame_state(f), node(n)] for i, seq, t, f, n in self._ready],
            "on_wire": None
            if on_wire is None
            else [on_wire[0], frame_state(on_wire[1]), node(on_wire[2])],
            "delivered": [[frame_state(f) for f in n.delivered()] for n in self._nodes],
        }

    def set_state(self, state: dict) -> None:
        """The bus as ``get_state`` found it, on a bus with as many nodes attached, in order."""
        nodes = self._nodes
        self.now_s, self.epoch_s = state["now_s"], state["epoch_s"]
        self._free_at_s, self._sequence = state["free_at_s"], state["sequence"]
        stats = state["stats"]
        self.stats = BusStats(**stats | {"max_wait_s": dict(stats["max_wait_s"])})
        self._arrivals = collections.deque(
            (t, seq, frame_from_state(f), nodes[n]) for t, seq, f, n in state["arrivals"]
        )
        self._ready = [  # in the saved order, which is a heap
            (i, seq, t, frame_from_state(f), nodes[n]) for i, seq, t, f, n in state["ready"]
        ]
        if (on_wire := state["on_wire"]) is not None:
            on_wire = (on_wire[0], frame_from_state(on_wire[1]), nodes[on_wire[2]])
        self._on_wire = on_wire
        for node, frames in zip(nodes, state["delivered"], strict=True):
            node.deliver_again([frame_from_state(f) for f in frames])

    def advance(self, until_s: float) -> None:
        """Run the bus up to ``until_s``: arbitrate, transmit and deliver in time order."""
        if until_s < self.now_s:
            raise ValueError(f"time runs forward: {until_s} < {self.now_s}")
        while True:
            if self._on_wire is not None:
                end_s, frame, sender = self._on_wire
                if end_s > until_s:
                    break
                self._on_wire = None
                frame.timestamp = self.epoch_s + end_s
                sender.wire.send(frame)
                for listener in self.listeners:
                    listener.on_message_received(frame)
                continue
            if not self._ready and not self._arrivals:
                break
            start_s = self._free_at_s
            if not self._ready:
                start_s = max(start_s, self._arrivals[0][0])
            while self._arrivals and self._arrivals[0][0] <= start_s:
                t_s, sequence, frame, sender = self._arrivals.popleft()
                heapq.heappush(self._ready, (frame.arbitration_id, sequence, t_s, frame, sender))
            _, _, queued_s, frame, sender = heapq.heappop(self._ready)
            self._transmit(frame, sender, start_s, queued_s)
        self.now_s = until_s

    def _transmit(self, frame: can.Message, sender, start_s: float, queued_s: float) -> None:
        bits = frame_bits(len(frame.data))
        duration_s = bits / self.bitrate_bps
        self._free_at_s = start_s + duration_s
        self._on_wire = (self._free_at_s, frame, sender)
        stats = self.stats
        stats.frames += 1
        stats.bits += bits
        stats.busy_s += duration_s
        window = int(start_s / stats.window_s)
        if window >= len(stats.busy_per_window_s):
            stats.busy_per_window_s.extend([0.0] * (window + 1 - len(stats.busy_per_window_s)))
        stats.busy_per_window_s[window] += duration_s
        wait_s = start_s - queued_s
        if wait_s > stats.max_wait_s.get(frame.arbitration_id, -1.0):
            stats.max_wait_s[frame.arbitration_id] = wait_s


class NodeBus(can.BusABC):
    """A node's python-can bus on a ``SimulatedBus``: ``send`` queues the frame for arbitration;
    what the bus delivers arrives through the node's own python-can virtual bus.

    ``connected`` False takes the node off the bus (its cable pulled): what it sends is lost
    and what the others send does not reach it, until it is True again."""

    def __init__(self, medium: SimulatedBus):
        self._medium = medium
        self.connected = True
        #: The node's own python-can virtual bus: what it sends reaches the other nodes.
        self.wire = can.Bus(interface="virtual", channel=medium.channel, preserve_timestamps=True)
        super().__init__(channel=medium.channel)
        self.channel_info = f"simulated {medium.bitrate_bps} bit/s CAN on {medium.channel}"

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.connected:
            self._medium.enqueue(msg, self)

    def delivered(self) -> list[can.Message]:
        """The frames delivered to this node that it has not received yet (its virtual bus's
        receive queue, read in place)."""
        return list(self.wire.queue.queue)

    def deliver_again(self, frames: list[can.Message]) -> None:
        """Put ``frames`` back into the receive queue, as ``delivered`` listed them."""
        if not self.wire.queue.empty():
            raise ValueError("deliver_again: the node has frames waiting already")
        for frame in frames:
            self.wire.queue.put(frame)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        while (frame := self.wire.recv(timeout)) is not None and not self.connected:
            pass  # delivered while off the bus: never reached the node
        return frame, False

    def shutdown(self) -> None:
        super().shutdown()
        self.wire.shutdown()

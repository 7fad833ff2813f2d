"""Actor weights over CAN: the ECD's sender and the DSP's double-buffered receiver.

A transfer is a WeightsBegin (version, parameter count, format), the numbered chunks of the
weight image (6 bytes each), and a WeightsCommit (version, CRC-32 of the image). The image
is the actor's flat parameter vector (agents.dense order P0, b0, P1, b1, ...) as little-endian
float32 or float16. The receiver fills a pending buffer, separate from the actor in use, and
hands out a new set only when every chunk is in and the CRC-32 matches; anything else leaves
the actor in use as it is. Chunks a commit finds missing are asked for again with
WeightsNack; a commit for a set it has no begin for, or a set that fails its checks, asks for
the whole transfer again (Count 0) — except a set whose begin was invalid (wrong size or
format): sending it again would not help.
"""

from __future__ import annotations

import collections
import zlib
from dataclasses import dataclass

import can
import numpy as np

from twin.can import protocol
from twin.can.protocol import CHUNK_BYTES, Format

_BEGIN, _COMMIT = -1, -2  # queue items besides chunk numbers


class WeightSetError(ValueError):
    """A weight set the DSP cannot use: wrong size or format, CRC-32 mismatch, not finite."""


def weight_image(params: np.ndarray, fmt: Format) -> bytes:
    """The bytes a transfer carries for a flat parameter vector."""
    return np.ascontiguousarray(params, dtype=fmt.dtype).tobytes()


def chunk_count(image_bytes: int) -> int:
    return -(-image_bytes // CHUNK_BYTES)


@dataclass(frozen=True)
class WeightSet:
    """A complete, checked set: what the DSP switches its actor to."""

    version: int
    params: np.ndarray  # float32, a fresh array (not the receive buffer)
    begun_s: float  # when its WeightsBegin arrived


@dataclass
class _Pending:
    """The set being received: its buffer, which chunks are in, and the commit's CRC-32."""

    version: int
    fmt: Format
    image_bytes: int
    buffer: bytearray
    received: np.ndarray
    begun_s: float
    crc32: int | None = None  # set by the commit


@dataclass
class _Transfer:
    version: int
    image: bytes
    fmt: Format
    n_params: int
    crc32: int
    started_s: float
    queue: collections.deque
    idle_since_s: float | None = None  # when the queue last ran empty


class WeightSender:
    """The ECD side: one transfer at a time, sent as the caller's frame budget allows.

    After the commit, the transfer waits for the DSP to report the version active (``done``);
    a NACK queues the chunks again, and without any answer for ``ack_timeout_s`` the commit is
    sent again (the DSP answers with NACKs or switches).
    """

    def __init__(self, ack_timeout_s: float = 0.3):
        self.ack_timeout_s = ack_timeout_s
        self.transfer: _Transfer | None = None

    def start(self, version: int, params: np.ndarray, fmt: Format, now_s: float) -> None:
        image = weight_image(params, fmt)
        chunks = chunk_count(len(image))
        if chunks > protocol.MAX_CHUNKS:
            raise WeightSetError(f"{chunks} chunks do not fit a 16-bit chunk index")
        self.transfer = _Transfer(
            version, image, fmt, len(params), zlib.crc32(image), now_s, _whole_set(chunks)
        )

    def frames(self, budget: int, now_s: float) -> list[can.Message]:
        """Up to ``budget`` frames of the transfer in progress, in order."""
        transfer = self.transfer
        if transfer is None:
            return []
        if not transfer.queue:
            if transfer.idle_since_s is None:
                transfer.idle_since_s = now_s
            if now_s - transfer.idle_since_s < self.ack_timeout_s:
                return []
            transfer.queue.append(_COMMIT)
        transfer.idle_since_s = None
        count = min(budget, len(transfer.queue))
        return [self._frame(transfer, transfer.queue.popleft()) for _ in range(count)]

    def nack(self, version: int, index: int, count: int) -> None:
        """Queue chunks [index, index + count) again, or everything for count 0."""
        transfer = self.transfer
        if transfer is None or version != transfer.version:
            return
        chunks = chunk_count(len(transfer.image))
        if count == 0:
            transfer.queue = _whole_set(chunks)
        else:
            if transfer.queue and transfer.queue[-1] == _COMMIT:
                transfer.queue.pop()
            transfer.queue.extend(range(index, min(index + count, chunks)))
            transfer.queue.append(_COMMIT)
        transfer.idle_since_s = None

    def get_state(self) -> dict | None:
        """The transfer in progress (None: none), for checkpoints."""
        t = self.transfer
        if t is None:
            return None
        image = np.frombuffer(t.image, dtype=np.uint8).copy()
        return {
            "version": t.version,
            "image": image,
            "format": int(t.fmt),
            "n_params": t.n_params,
            "crc32": t.crc32,
            "started_s": t.started_s,
            "queue": list(t.queue),
            "idle_since_s": t.idle_since_s,
        }

    def set_state(self, state: dict | None) -> None:
        if state is None:
            self.transfer = None
            return
        self.transfer = _Transfer(
            state["version"],
            state["image"].tobytes(),
            Format(state["format"]),
            state["n_params"],
            state["crc32"],
            state["started_s"],
            collections.deque(state["queue"]),
            state["idle_since_s"],
        )

    def done(self, version: int) -> _Transfer | None:
        """The transfer, finished, if the DSP now runs ``version``; else None."""
        transfer = self.transfer
        if transfer is None or version != transfer.version:
            return None
        self.transfer = None
        return transfer

    @staticmethod
    def _frame(transfer: _Transfer, item: int) -> can.Message:
        if item == _BEGIN:
            signals = {"Version": transfer.version, "Params": transfer.n_params}
            return protocol.encode("WeightsBegin", signals | {"Format": transfer.fmt})
        if item == _COMMIT:
            signals = {"Version": transfer.version, "Crc32": transfer.crc32}
            return protocol.encode("WeightsCommit", signals)
        data = transfer.image[item * CHUNK_BYTES : (item + 1) * CHUNK_BYTES]
        return protocol.encode("WeightsChunk", {"Index": item, "Data": _as_int(data)})


class WeightReceiver:
    """The DSP side: a pending buffer apart from the actor in use, switched in only whole.

    ``begin``, ``chunk`` and ``commit`` return the new ``WeightSet`` when it is complete and
    checked, else None; a set that fails its checks raises WeightSetError (and is dropped,
    and the whole transfer asked for again). ``nacks`` says which chunks to ask for.
    """

    def __init__(self, n_params: int, nack_period_s: float = 0.1, nacks_per_period: int = 32):
        self.n_params = n_params
        self.nack_period_s = nack_period_s
        self.nacks_per_period = nacks_per_period
        self.active_version = 0
        self.stray_frames = 0  # chunks or commits of no transfer in progress
        self._pending: _Pending | None = None
        self._refused: int | None = None  # a set whose begin was invalid: resending is futile
        self._restarts: list[int] = []  # versions to ask for again from the begin
        self._next_nack_s = 0.0

    def begin(self, version: int, params: int, fmt: int, now_s: float) -> None:
        pending = self._pending
        if pending is not None and (pending.version, pending.fmt) == (version, fmt):
            return  # a repeated begin must not throw away the chunks already in
        self._pending = None
        self._refused = version
        if version == 0 or fmt not in tuple(Format):
            raise WeightSetError(f"weight set v{version}: invalid version or format {fmt}")
        if params != self.n_params:
            raise WeightSetError(
                f"weight set v{version} has {params} parameters, this actor needs {self.n_params}"
            )
        self._refused = None
        image_bytes = params * np.dtype(Format(fmt).dtype).itemsize
        chunks = chunk_count(image_bytes)
        self._pending = _Pending(
            version,
            Format(fmt),
            image_bytes,
            bytearray(chunks * CHUNK_BYTES),
            np.zeros(chunks, dtype=bool),
            now_s,
        )

    def chunk(self, index: int, data: int) -> WeightSet | None:
        pending = self._pending
        if pending is None:
            self.stray_frames += 1
            return None
        if index >= len(pending.received):
            self._drop(pending)
            raise WeightSetError(
                f"weight set v{pending.version}: chunk {index} beyond its {len(pending.received)}"
            )
        start = index * CHUNK_BYTES
        pending.buffer[start : start + CHUNK_BYTES] = data.to_bytes(CHUNK_BYTES, "little")
        pending.received[index] = True
        return self._complete(pending)

    def commit(self, version: int, crc32: int) -> WeightSet | None:
        pending = self._pending
        if pending is None or pending.version != version:
            if version not in (self.active_version, self._refused):
                self.stray_frames += 1
                self._restarts.append(version)
            return None
        pending.crc32 = crc32
        self._next_nack_s = 0.0  # ask for what is missing at once
        return self._complete(pending)

    def nacks(self, now_s: float) -> list[dict[str, int]]:
        """WeightsNack signals due now: restarts, then the first missing runs of chunks."""
        requests = [{"Version": v, "Index": 0, "Count": 0} for v in self._restarts]
        self._restarts.clear()
        pending = self._pending
        if pending is not None and pending.crc32 is not None and now_s >= self._next_nack_s:
            edges = np.diff(np.concatenate([[0], (~pending.received).astype(np.int8), [0]]))
            starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
            for start, end in list(zip(starts, ends, strict=True))[: self.nacks_per_period]:
                requests.append(
                    {"Version": pending.version, "Index": int(start), "Count": int(end - start)}
                )
            self._next_nack_s = now_s + self.nack_period_s
        return requests

    def get_state(self) -> dict:
        """The active version, the set being received and what is to be asked for again."""
        p = self._pending
        pending = None
        if p is not None:
            pending = {
                "version": p.version,
                "format": int(p.fmt),
                "image_bytes": p.image_bytes,
                "buffer": np.frombuffer(p.buffer, dtype=np.uint8).copy(),
                "received": p.received.copy(),
                "begun_s": p.begun_s,
                "crc32": p.crc32,
            }
        return {
            "active_version": self.active_version,
            "stray_frames": self.stray_frames,
            "pending": pending,
            "refused": self._refused,
            "restarts": list(self._restarts),
            "next_nack_s": self._next_nack_s,
        }

    def set_state(self, state: dict) -> None:
        self.active_version, self.stray_frames = state["active_version"], state["stray_frames"]
        p = state["pending"]
        self._pending = None
        if p is not None:
            self._pending = _Pending(
                p["version"],
                Format(p["format"]),
                p["image_bytes"],
                bytearray(p["buffer"].tobytes()),
                p["received"].copy(),
                p["begun_s"],
                p["crc32"],
            )
        self._refused, self._restarts = state["refused"], list(state["restarts"])
        self._next_nack_s = state["next_nack_s"]

    def _complete(self, pending: _Pending) -> WeightSet | None:
        if pending.crc32 is None or not pending.received.all():
            return None
        image = bytes(pending.buffer[: pending.image_bytes])
        if zlib.crc32(image) != pending.crc32:
            self._drop(pending)
            raise WeightSetError(
                f"weight set v{pending.version}: CRC-32 of the received image is "
                f"{zlib.crc32(image):08x}, the commit says {pending.crc32:08x}"
            )
        params = np.frombuffer(image, dtype=pending.fmt.dtype).astype(np.float32)
        if not np.isfinite(params).all():
            self._drop(pending)
            raise WeightSetError(f"weight set v{pending.version} holds non-finite parameters")
        self._pending = None
        self.active_version = pending.version
        return WeightSet(pending.version, params, pending.begun_s)

    def _drop(self, pending: _Pending) -> None:
        self._pending = None
        self._restarts.append(pending.version)


def _whole_set(chunks: int) -> collections.deque:
    return collections.deque([_BEGIN, *range(chunks), _COMMIT])


def _as_int(data: bytes) -> int:
    return int.from_bytes(data.ljust(CHUNK_BYTES, b"\0"), "little")

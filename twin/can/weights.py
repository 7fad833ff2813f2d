"""Actor weights over CAN: the ECD's sender and the DSP's double-buffered receiver.

A transfer is a WeightsBegin (version, parameter count, format), the numbered chunks of the
weight image (6 bytes each) in blocks of 16, each block followed by a WeightsBlock with the
CRC-32 of its chunks, and a WeightsCommit (version, CRC-32 of the whole image). The image is
the actor's flat parameter vector (agents.dense order P0, b0, P1, b1, ...) as little-endian
float32, float16, or int8 in groups of 32 with a float16 scale each (``Format``). The
receiver fills a pending buffer, separate from the actor in use, and hands out a new set
only when every block has passed its check and the whole image's CRC-32 matches; anything
else leaves the actor in use as it is.

A bad frame costs its block, not the set: a block whose chunks do not match its check, or
that is incomplete when its check arrives, is asked for again at once with a WeightsNack
naming the block and the chunks to send (the sender then sends its check again too); after
the commit every block not yet checked is asked for every ``nack_period_s``. A chunk or
block number beyond the set is discarded. A commit for a set it has no begin for, or a set
that fails the whole image's checks, asks for the whole transfer again (Restart) — except a
set whose begin was invalid (wrong size or format): sending it again would not help.
"""

from __future__ import annotations

import collections
import zlib
from dataclasses import dataclass

import can
import numpy as np

from twin.can import protocol
from twin.can.protocol import BLOCK_CHUNKS, CHUNK_BYTES, INT8_GROUP, Format

#: Queue items of a transfer besides ("chunk", i) and ("block", b).
_BEGIN, _COMMIT = ("begin", 0), ("commit", 0)


class WeightSetError(ValueError):
    """A weight set the DSP cannot use: wrong size or format, CRC-32 mismatch, not finite."""


_FLOATS = {Format.FLOAT32: np.dtype("<f4"), Format.FLOAT16: np.dtype("<f2")}
_INT8_RECORD = np.dtype([("scale", "<f2"), ("q", "i1", INT8_GROUP)])  # one group's bytes


def image_bytes(n_params: int, fmt: Format) -> int:
    """The size of the weight image of ``n_params`` parameters in ``fmt``."""
    if fmt is Format.INT8:
        return n_params + -(-n_params // INT8_GROUP) * _INT8_RECORD["scale"].itemsize
    return n_params * _FLOATS[fmt].itemsize


def weight_image(params: np.ndarray, fmt: Format) -> bytes:
    """The bytes a transfer carries for a flat parameter vector.

    INT8 is symmetric per group, as GGML's Q8_0: d = max|p|/127 as float16, q = round(p/d),
    so a parameter is off by at most d/2, 0.4 % of its group's largest. A non-finite
    parameter makes its group's scale non-finite: the DSP refuses the set, as a float one."""
    params = np.asarray(params, dtype=np.float32)
    if fmt is not Format.INT8:
        return params.astype(_FLOATS[fmt]).tobytes()
    groups = np.zeros(-(-len(params) // INT8_GROUP) * INT8_GROUP, dtype=np.float32)
    groups[: len(params)] = params
    groups = groups.reshape(-1, INT8_GROUP)
    records = np.zeros(len(groups), dtype=_INT8_RECORD)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        records["scale"] = np.max(np.abs(groups), axis=1) / 127
        scale = records["scale"].astype(np.float32)[:, None]
        quantised = np.where(scale > 0, np.rint(groups / scale), 0)
    records["q"] = np.clip(np.nan_to_num(quantised), -127, 127)
    return records.tobytes()[: image_bytes(len(params), fmt)]  # the last group as long as it is


def image_params(image: bytes, fmt: Format) -> np.ndarray:
    """The float32 parameter vector a weight image holds (``weight_image`` undone)."""
    if fmt is not Format.INT8:
        return np.frombuffer(image, dtype=_FLOATS[fmt]).astype(np.float32)
    groups = -(-len(image) // _INT8_RECORD.itemsize)
    records = np.frombuffer(image.ljust(groups * _INT8_RECORD.itemsize, b"\0"), _INT8_RECORD)
    with np.errstate(invalid="ignore"):  # inf · 0: the set is refused as non-finite
        params = records["scale"].astype(np.float32)[:, None] * records["q"]
    return params.ravel()[: len(image) - groups * _INT8_RECORD["scale"].itemsize]


def chunk_count(image_bytes: int) -> int:
    return -(-image_bytes // CHUNK_BYTES)


def block_count(chunks: int) -> int:
    return -(-chunks // BLOCK_CHUNKS)


def block_chunks(block: int, chunks: int) -> range:
    """The chunk numbers of ``block`` in a set of ``chunks`` (the last block may be short)."""
    return range(block * BLOCK_CHUNKS, min((block + 1) * BLOCK_CHUNKS, chunks))


def block_crc32(padded: bytes | bytearray, block: int) -> int:
    """WeightsBlock.Crc32: CRC-32 of the block's chunk payloads in the zero-padded image."""
    size = BLOCK_CHUNKS * CHUNK_BYTES
    return zlib.crc32(padded[block * size : (block + 1) * size])


@dataclass(frozen=True)
class WeightSet:
    """A complete, checked set: what the DSP switches its actor to."""

    version: int
    params: np.ndarray  # float32, a fresh array (not the receive buffer)
    begun_s: float  # when its WeightsBegin arrived


@dataclass
class _Pending:
    """The set being received: its buffer, which chunks are in, each block's check and whether
    it passed, and the commit's CRC-32."""

    version: int
    fmt: Format
    image_bytes: int
    buffer: bytearray  # whole chunks: the image zero-padded
    received: np.ndarray  # per chunk
    block_crc: np.ndarray  # per block: its WeightsBlock's CRC-32, -1 for none yet
    checked: np.ndarray  # per block: its chunks are in and match the check (then kept)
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

    def __post_init__(self) -> None:
        self.chunks = chunk_count(len(self.image))
        self.padded = self.image.ljust(self.chunks * CHUNK_BYTES, b"\0")

    def block_crc(self, block: int) -> int:
        return block_crc32(self.padded, block)


class WeightSender:
    """The ECD side: one transfer at a time, sent as the caller's frame budget allows.

    After the commit, the transfer waits for the DSP to report the version active (``done``);
    a NACK queues its block's chunks and check again (before the commit), and without any
    answer for ``ack_timeout_s`` the commit is sent again (the DSP answers with NACKs or
    switches). ``counts``: restarts, blocks and chunks sent again, over all transfers.
    """

    def __init__(self, ack_timeout_s: float = 0.3):
        self.ack_timeout_s = ack_timeout_s
        self.transfer: _Transfer | None = None
        self.counts = dict.fromkeys(("restarts", "blocks_resent", "chunks_resent"), 0)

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

    def nack(self, signals: dict) -> None:
        """Answer a WeightsNack (its decoded signals): the block's chunks asked for and its
        check, before the commit; or, for Restart, the whole transfer."""
        transfer = self.transfer
        if transfer is None or signals["Version"] != transfer.version:
            return
        if signals["Restart"]:
            self.restart()
            return
        block, mask = signals["Block"], signals["Chunks"]
        chunks = block_chunks(block, transfer.chunks)
        if not chunks:
            return  # a block beyond the set
        resend = [("chunk", i) for c, i in enumerate(chunks) if mask >> c & 1]
        queue = transfer.queue
        if queue and queue[-1] == _COMMIT:
            queue.pop()
        queue.extend([*resend, ("block", block), _COMMIT])
        transfer.idle_since_s = None
        self.counts["blocks_resent"] += 1
        self.counts["chunks_resent"] += len(resend)

    def restart(self) -> None:
        """The transfer in progress again from its begin (the DSP lost it)."""
        transfer = self.transfer
        if transfer is not None:
            transfer.queue = _whole_set(transfer.chunks)
            transfer.idle_since_s = None
            self.counts["restarts"] += 1

    def get_state(self) -> dict:
        """The transfer in progress (None: none) and the counts, for checkpoints."""
        t = self.transfer
        transfer = None
        if t is not None:
            transfer = {
                "version": t.version,
                "image": np.frombuffer(t.image, dtype=np.uint8).copy(),
                "format": int(t.fmt),
                "n_params": t.n_params,
                "crc32": t.crc32,
                "started_s": t.started_s,
                "queue": [list(item) for item in t.queue],
                "idle_since_s": t.idle_since_s,
            }
        return {"transfer": transfer, "counts": dict(self.counts)}

    def set_state(self, state: dict) -> None:
        self.counts = dict(state["counts"])
        t = state["transfer"]
        self.transfer = None
        if t is not None:
            self.transfer = _Transfer(
                t["version"],
                t["image"].tobytes(),
                Format(t["format"]),
                t["n_params"],
                t["crc32"],
                t["started_s"],
                collections.deque(tuple(item) for item in t["queue"]),
                t["idle_since_s"],
            )

    def done(self, version: int) -> _Transfer | None:
        """The transfer, finished, if the DSP now runs ``version``; else None."""
        transfer = self.transfer
        if transfer is None or version != transfer.version:
            return None
        self.transfer = None
        return transfer

    @staticmethod
    def _frame(transfer: _Transfer, item: tuple[str, int]) -> can.Message:
        kind, number = item
        version = transfer.version
        if kind == "chunk":
            data = transfer.padded[number * CHUNK_BYTES : (number + 1) * CHUNK_BYTES]
            return protocol.encode_chunk(number, data)
        if kind == "block":
            signals = {"Version": version, "Block": number}
            return protocol.encode("WeightsBlock", signals | {"Crc32": transfer.block_crc(number)})
        if kind == "begin":
            signals = {"Version": version, "Params": transfer.n_params, "Format": transfer.fmt}
            return protocol.encode("WeightsBegin", signals)
        return protocol.encode("WeightsCommit", {"Version": version, "Crc32": transfer.crc32})


class WeightReceiver:
    """The DSP side: a pending buffer apart from the actor in use, switched in only whole.

    ``begin``, ``chunk``, ``block`` and ``commit`` return the new ``WeightSet`` when it is
    complete and checked, else None; a set that fails the whole image's checks raises
    WeightSetError (and is dropped, and the whole transfer asked for again). ``nacks`` says
    which blocks to ask for. ``counts``: frames of no transfer in progress (``stray_frames``),
    chunk or block numbers beyond their set (``out_of_range``), blocks that failed their
    check (``bad_blocks``).
    """

    def __init__(self, n_params: int, nack_period_s: float = 0.1, nacks_per_period: int = 32):
        self.n_params = n_params
        self.nack_period_s = nack_period_s
        self.nacks_per_period = nacks_per_period
        self.active_version = 0
        self.counts = dict.fromkeys(("stray_frames", "out_of_range", "bad_blocks"), 0)
        self._pending: _Pending | None = None
        self._refused: int | None = None  # a set whose begin was invalid: resending is futile
        self._restarts: list[int] = []  # versions to ask for again from the begin
        self._asks: dict[int, None] = {}  # blocks to ask for at once, in order
        self._next_nack_s = 0.0

    def begin(self, version: int, params: int, fmt: int, now_s: float) -> None:
        pending = self._pending
        if pending is not None and (pending.version, pending.fmt) == (version, fmt):
            return  # a repeated begin must not throw away the chunks already in
        self._pending = None
        self._asks.clear()
        self._refused = version
        if version == 0 or fmt not in tuple(Format):
            raise WeightSetError(f"weight set v{version}: invalid version or format {fmt}")
        if params != self.n_params:
            raise WeightSetError(
                f"weight set v{version} has {params} parameters, this actor needs {self.n_params}"
            )
        self._refused = None
        size = image_bytes(params, Format(fmt))
        chunks = chunk_count(size)
        blocks = block_count(chunks)
        self._pending = _Pending(
            version,
            Format(fmt),
            size,
            bytearray(chunks * CHUNK_BYTES),
            np.zeros(chunks, dtype=bool),
            np.full(blocks, -1, dtype=np.int64),
            np.zeros(blocks, dtype=bool),
            now_s,
        )

    def chunk(self, index: int, data: int) -> WeightSet | None:
        pending = self._pending
        if pending is None:
            self.counts["stray_frames"] += 1
            return None
        if index >= len(pending.received):
            self.counts["out_of_range"] += 1
            return None
        block = index // BLOCK_CHUNKS
        if pending.checked[block]:
            return None  # a late copy: the block is in and checked
        start = index * CHUNK_BYTES
        pending.buffer[start : start + CHUNK_BYTES] = data.to_bytes(CHUNK_BYTES, "little")
        pending.received[index] = True
        if pending.block_crc[block] >= 0 and self._block_in(pending, block):
            self._check(pending, block)
        return self._complete(pending)

    def block(self, version: int, block: int, crc32: int) -> WeightSet | None:
        """A WeightsBlock: check the block now if its chunks are in, else ask for them."""
        pending = self._pending
        if pending is None or pending.version != version:
            self.counts["stray_frames"] += 1
            return None
        if block >= len(pending.checked):
            self.counts["out_of_range"] += 1
            return None
        if pending.checked[block]:
            return None
        pending.block_crc[block] = crc32
        if self._block_in(pending, block):
            self._check(pending, block)
        else:
            self._asks[block] = None
        return self._complete(pending)

    def commit(self, version: int, crc32: int) -> WeightSet | None:
        pending = self._pending
        if pending is None or pending.version != version:
            if version not in (self.active_version, self._refused):
                self.counts["stray_frames"] += 1
                self._restarts.append(version)
            return None
        pending.crc32 = crc32
        # Ask for what is missing at once: a commit follows the blocks sent before it, those
        # sent again after a NACK too, so whatever is still missing is lost.
        self._next_nack_s = 0.0
        return self._complete(pending)

    def nacks(self, now_s: float) -> list[dict[str, int]]:
        """WeightsNack signals due now, at most ``nacks_per_period``: restarts, the blocks
        found bad or incomplete since the last call, and after the commit, every
        ``nack_period_s``, the other blocks not checked yet."""
        requests = [{"Version": v, "Restart": 1} for v in self._restarts]
        self._restarts.clear()
        pending = self._pending
        if pending is None:
            return requests
        asks = self._asks
        if pending.crc32 is not None and now_s >= self._next_nack_s:
            asks.update(dict.fromkeys(np.flatnonzero(~pending.checked).tolist()))
            self._next_nack_s = now_s + self.nack_period_s
        wanted = [block for block in asks if not pending.checked[block]]
        for block in wanted[: max(0, self.nacks_per_period - len(requests))]:
            chunks = block_chunks(block, len(pending.received))
            missing = ~pending.received[chunks.start : chunks.stop]
            mask = int(np.sum(missing.astype(np.int64) << np.arange(len(missing))))
            requests.append({"Version": pending.version, "Block": block, "Chunks": mask})
        asks.clear()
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
                "block_crc": p.block_crc.copy(),
                "checked": p.checked.copy(),
                "begun_s": p.begun_s,
                "crc32": p.crc32,
            }
        return {
            "active_version": self.active_version,
            "counts": dict(self.counts),
            "pending": pending,
            "refused": self._refused,
            "restarts": list(self._restarts),
            "asks": list(self._asks),
            "next_nack_s": self._next_nack_s,
        }

    def set_state(self, state: dict) -> None:
        self.active_version, self.counts = state["active_version"], dict(state["counts"])
        p = state["pending"]
        self._pending = None
        if p is not None:
            self._pending = _Pending(
                p["version"],
                Format(p["format"]),
                p["image_bytes"],
                bytearray(p["buffer"].tobytes()),
                p["received"].copy(),
                p["block_crc"].copy(),
                p["checked"].copy(),
                p["begun_s"],
                p["crc32"],
            )
        self._refused, self._restarts = state["refused"], list(state["restarts"])
        self._asks = dict.fromkeys(state["asks"])
        self._next_nack_s = state["next_nack_s"]

    @staticmethod
    def _block_in(pending: _Pending, block: int) -> bool:
        chunks = block_chunks(block, len(pending.received))
        return bool(pending.received[chunks.start : chunks.stop].all())

    def _check(self, pending: _Pending, block: int) -> None:
        """A block with all its chunks and its check: kept if they match, else asked for."""
        if block_crc32(pending.buffer, block) == pending.block_crc[block]:
            pending.checked[block] = True
            return
        self.counts["bad_blocks"] += 1
        chunks = block_chunks(block, len(pending.received))
        pending.received[chunks.start : chunks.stop] = False
        pending.block_crc[block] = -1
        self._asks[block] = None

    def _complete(self, pending: _Pending) -> WeightSet | None:
        if pending.crc32 is None or not pending.checked.all():
            return None
        image = bytes(pending.buffer[: pending.image_bytes])
        if zlib.crc32(image) != pending.crc32:
            self._drop(pending)
            raise WeightSetError(
                f"weight set v{pending.version}: CRC-32 of the received image is "
                f"{zlib.crc32(image):08x}, the commit says {pending.crc32:08x}"
            )
        params = image_params(image, pending.fmt)
        if not np.isfinite(params).all():
            self._drop(pending)
            raise WeightSetError(f"weight set v{pending.version} holds non-finite parameters")
        self._pending = None
        self.active_version = pending.version
        return WeightSet(pending.version, params, pending.begun_s)

    def _drop(self, pending: _Pending) -> None:
        self._pending = None
        self._asks.clear()
        self._restarts.append(pending.version)


def _whole_set(chunks: int) -> collections.deque:
    """Begin, each block's chunks followed by its check, commit."""
    queue = collections.deque([_BEGIN])
    for block in range(block_count(chunks)):
        queue.extend(("chunk", i) for i in block_chunks(block, chunks))
        queue.append(("block", block))
    queue.append(_COMMIT)
    return queue

"""Reading a recorded rig run (``twin.recorded_run.Recording``) from a CAN log.

A log is any file python-can's ``LogReader`` reads (BLF, ASC, candump ``.log``, TRC, CSV;
opened by ``twin.can.log_files``, which also tells a log cut short from a corrupt one). Its
frames are decoded with the project's DBC (``twin/can/co3620.dbc``): per control step k the
DSP sends DspMeasured (x_k, θ_k), DspEstimated (v̂_k, ω̂_k), DspSetpoints (the command applied
in step k−1, x_ref), in a run with the ``integral`` observation DspIntegral (I_k), DspAction
(a_k, mode, safeguard) and DspReward, all under the step counter k; every 100 ms a
DspHeartbeat names the actor version in use, and the weight transfers
(WeightsBegin/Chunk/Commit) say when it switched. Row k of a ``Recording`` is step k: the
state the DSP measured and the command it then applied for T_s, and I_k where the log has
it (NaN in a log without DspIntegral frames, as any value whose frame is missing).

Reading streams the file and keeps only the payload bytes of the frames it needs, 16 bytes a
frame; the signals, the E2E CRCs and the step counters are then decoded for all frames at
once with numpy from the DBC's signal definitions (the same numbers cantools decodes one frame
at a time, checked in the tests), so that an hour of traffic reads in seconds.

A synthetic recording (made by ``eval.make_recording``) says so in its file name and in the
JSON file beside it (same stem), which also holds how it was made.
"""

from __future__ import annotations

import array
import collections
import dataclasses
import json
import logging
import math
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np

from twin.can import protocol
from twin.can.log_files import Frames, RecordingError, format_name, open_log
from twin.can.protocol import STEP_FRAMES, STEP_MODULO
from twin.can.weights import WeightReceiver, WeightSetError
from twin.config import ControlConfig
from twin.recorded_run import Recording, RecordingInfo, Truncation

_LOG = logging.getLogger(__name__)
#: Frames the timeseries is built from.
_TIMESERIES_FRAMES = (*STEP_FRAMES, "DspHeartbeat")
_MESSAGES = {name: protocol.DATABASE.get_message_by_name(name) for name in _TIMESERIES_FRAMES}
#: Frames of the protocol that the timeseries does not use (mode, ECD heartbeat, weights).
_OTHER_IDS = {m.frame_id for m in protocol.DATABASE.messages} - {
    m.frame_id for m in _MESSAGES.values()
}
_WEIGHT_FRAMES = ("WeightsBegin", "WeightsChunk", "WeightsBlock", "WeightsCommit")
_BEGIN, _CHUNK, _BLOCK, _COMMIT = (
    protocol.DATABASE.get_message_by_name(name) for name in _WEIGHT_FRAMES
)
_HEADER_SIGNALS = {"Crc", "Step", "Boot"}
_LENGTHS = {message.frame_id: message.length for message in protocol.DATABASE.messages}
#: A step whose frames follow the previous step's by more than this many T_s is a time gap.
_TIME_GAP_STEPS = 1.5


def metadata_path(path: str | os.PathLike) -> Path:
    """The JSON file beside a log that describes how it was made (shared by its formats)."""
    return Path(path).with_suffix(".json")


def read_recording(
    path: str | os.PathLike, control: ControlConfig = ControlConfig(), *, strict: bool = False
) -> Recording:
    """The recording in a CAN log, or RecordingError naming the file and what it holds.

    A log cut short (``twin.can.log_files``) is read up to the cut and marked
    (``info.truncated``), with a warning saying how much was lost; ``strict`` refuses it.
    """
    path = Path(path)
    frames = _collect(path)
    cut = ""
    if frames.truncation is not None:
        cut = f"truncated {format_name(path)} log: {frames.truncation.describe()}"
    if cut and strict:
        raise RecordingError(f"{path}: {cut} (refused: strict)")
    decoded, rejected = {}, {}
    for name, sink in frames.sinks.items():
        decoded[name], bad = _decode(_MESSAGES[name], sink)
        if bad:
            rejected[name] = bad
    frames.sinks.clear()  # the raw payloads are decoded: free them before the rows are built
    if not len(decoded["DspMeasured"][0]):
        bad = f" (rejected, bad length or CRC: {rejected})" if rejected else ""
        cut = f"; {cut}" if cut else ""
        raise RecordingError(
            f"{path}: {frames.describe()}; no DspMeasured frame to build on{bad}{cut}"
        )
    metadata = _read_metadata(path)
    info = RecordingInfo(
        source=str(path),
        synthetic=bool(metadata.get("synthetic", False)) or "synthetic" in path.name,
        frames=frames.total,
        decoded_frames=sum(len(t) for t, _ in decoded.values()),
        other_frames=frames.other,
        unknown_ids=dict(sorted(frames.unknown.items())),
        rejected_frames=rejected,
        reader_warnings=frames.warnings,
        metadata=metadata,
        truncated=frames.truncation,
    )
    recording = _assemble(decoded, frames.transfers, info, control)
    if cut:
        _LOG.warning(
            "%s: %s; read %d frames, %d steps (%.2f s) up to the cut",
            path,
            cut,
            frames.total,
            len(recording),
            recording.duration_s,
        )
    return recording


def read_weight_sets(
    path: str | os.PathLike, versions: Iterable[int] | None = None
) -> dict[int, np.ndarray]:
    """The actor weight sets transferred in a log (all, or those ``versions``), as flat float32
    parameter vectors, reassembled as the DSP does: whole and CRC-checked, or not at all."""
    path = Path(path)
    wanted = None if versions is None else set(versions)
    ids = {message.frame_id for message in (_BEGIN, _CHUNK, _BLOCK, _COMMIT)}
    receiver, taking, sets = None, False, {}
    with open_log(path) as (log, _):
        for frame in Frames(log, _LENGTHS):
            if frame.is_extended_id or frame.arbitration_id not in ids:
                continue
            if frame.arbitration_id != _BEGIN.frame_id and not taking:
                continue  # a transfer not asked for: its chunks are not even decoded
            try:
                name, signals = protocol.decode(frame)
                if name == "WeightsBegin":
                    version, params = signals["Version"], signals["Params"]
                    taking = wanted is None or version in wanted
                    if taking and (receiver is None or receiver.n_params != params):
                        receiver = WeightReceiver(params)
                    if taking:
                        receiver.begin(version, params, signals["Format"], frame.timestamp)
                    continue
                if name == "WeightsChunk":
                    complete = receiver.chunk(signals["Index"], signals["Data"])
                elif name == "WeightsBlock":
                    complete = receiver.block(
                        signals["Version"], signals["Block"], signals["Crc32"]
                    )
                else:
                    complete = receiver.commit(signals["Version"], signals["Crc32"])
            except (protocol.FrameError, WeightSetError):
                continue
            if complete is not None:
                sets[complete.version] = complete.params
    return sets


@dataclass
class _Transfer:
    """A weight transfer seen in the log: when its frames went out (not its bytes)."""

    version: int
    begun_s: float
    last_chunk_s: float | None = None
    commits_s: list[float] = field(default_factory=list)

    def switch_s(self, before_s: float) -> float | None:
        """When the DSP could switch to this set, judged before ``before_s``: its first
        commit and its last chunk were in (None if not yet)."""
        commits = [t for t in self.commits_s if t <= before_s]
        if not commits:
            return None
        last_chunk_s = self.last_chunk_s if self.last_chunk_s is not None else -math.inf
        return min(max(commits[0], last_chunk_s), before_s)


@dataclass
class _Frames:
    """What streaming a log collected: per timeseries frame its timestamps and payloads, and
    the timing of the weight transfers."""

    sinks: dict[str, tuple[array.array, bytearray, array.array]]
    transfers: list[_Transfer] = field(default_factory=list)
    total: int = 0
    other: int = 0
    unknown: collections.Counter = field(default_factory=collections.Counter)
    warnings: int = 0
    truncation: Truncation | None = None

    def describe(self) -> str:
        if not self.total:
            return "no CAN frames at all (an empty log)"
        found = ", ".join(f"{key} ×{n}" for key, n in self.unknown.most_common(8))
        ours = sum(len(times) for times, _, _ in self.sinks.values()) + self.other
        protocol_share = f"{ours} of the CO3620 protocol" if ours else "none of the CO3620 protocol"
        return (
            f"{self.total} frames, {protocol_share}"
            + (f"; other identifiers: {found}" if found else "")
            + ("" if ours else " (a log of another bus?)")
        )


def _collect(path: Path) -> _Frames:
    """Stream the log, keeping 8 payload bytes, timestamp and length of each frame we use."""
    by_id = {}
    sinks = {}
    for name, message in _MESSAGES.items():
        sinks[name] = (array.array("d"), bytearray(), array.array("B"))
        by_id[message.frame_id] = sinks[name]
    frames = _Frames(sinks)
    unknown, transfers = frames.unknown, frames.transfers
    other = total = 0
    with open_log(path) as (log, warnings):
        stream = Frames(log, _LENGTHS)
        for message in stream:
            total += 1
            sink = by_id.get(message.arbitration_id)
            plain = not (
                message.is_extended_id or message.is_error_frame or message.is_remote_frame
            )
            if sink is None or not plain:
                if plain and message.arbitration_id in _OTHER_IDS:
                    other += 1
                    _note_transfer(transfers, message)
                else:
                    unknown[_unknown_key(message)] += 1
                continue
            data = message.data
            sink[0].append(message.timestamp)
            sink[2].append(len(data))
            sink[1].extend(data if len(data) == 8 else bytes(data[:8]).ljust(8, b"\0"))
    frames.total, frames.other, frames.warnings = total, other, warnings.count
    frames.truncation = stream.truncation
    return frames


def _unknown_key(message: can.Message) -> str:
    if message.is_extended_id:
        return f"0x{message.arbitration_id:08X} (29-bit)"
    kind = " (error frame)" if message.is_error_frame else ""
    kind = " (remote)" if message.is_remote_frame else kind
    return f"0x{message.arbitration_id:03X}{kind}"


def _note_transfer(transfers: list[_Transfer], message: can.Message) -> None:
    """Follow the weight transfers: a begin opens one, chunks and commits belong to the last."""
    frame_id = message.arbitration_id
    if frame_id == _BEGIN.frame_id and len(message.data) == _BEGIN.length:
        version = _BEGIN.decode(bytes(message.data))["Version"]
        transfers.append(_Transfer(version, message.timestamp))
    elif frame_id == _CHUNK.frame_id and transfers:
        transfers[-1].last_chunk_s = message.timestamp
    elif frame_id == _COMMIT.frame_id and transfers:
        transfers[-1].commits_s.append(message.timestamp)


def _decode(message, sink) -> tuple[tuple[np.ndarray, dict[str, np.ndarray]], int]:
    """(timestamps, signals) of the frames of ``message`` with the right length and a valid
    E2E CRC, decoded all at once; and how many were rejected."""
    times = np.frombuffer(sink[0], dtype=np.float64)
    payload = np.frombuffer(sink[1], dtype=np.uint8).reshape(-1, 8)
    good = np.frombuffer(sink[2], dtype=np.uint8) == message.length
    if any(signal.name == "Crc" for signal in message.signals):
        good &= _crc_ok(payload, message.length, message.frame_id & 0xFF)
    words = payload[good].view("<u8").ravel()
    return (times[good], _signals(message, words)), int(np.count_nonzero(~good))


def _signals(message, words: np.ndarray) -> dict[str, np.ndarray]:
    """The physical values of every signal of ``message`` in the little-endian 64-bit
    payloads ``words``, as the DBC defines them (start bit, length, sign, float, scale)."""
    values = {}
    for signal in message.signals:
        if signal.name == "Crc":  # checked before
            continue
        if signal.byte_order != "little_endian":
            raise NotImplementedError(f"{message.name}.{signal.name}: big-endian signal")
        raw = (words >> np.uint64(signal.start)) & np.uint64((1 << signal.length) - 1)
        if signal.is_float:  # IEEE-754 single or double
            bits, real = (np.uint32, np.float32) if signal.length == 32 else (np.uint64, np.float64)
            value = raw.astype(bits).view(real).astype(np.float64)
        else:
            value = raw.astype(np.int64)
            if signal.is_signed:
                value -= ((value >> (signal.length - 1)) & 1) << signal.length
        if signal.scale != 1 or signal.offset != 0:
            value = value * signal.scale + signal.offset
        values[signal.name] = value
    return values


def _crc8_table(polynomial: int = 0x2F) -> np.ndarray:
    """CRC-8/AUTOSAR's byte table (MSB first)."""
    table = np.zeros(256, dtype=np.uint8)
    for byte in range(256):
        register = byte
        for _ in range(8):
            register = ((register << 1) ^ polynomial) if register & 0x80 else register << 1
            register &= 0xFF
        table[byte] = register
    return table


_CRC8 = _crc8_table()


def _crc_ok(payload: np.ndarray, length: int, data_id: int) -> np.ndarray:
    """Whether byte 0 is the AUTOSAR E2E profile-2 CRC-8 of bytes 1..n−1 and the data id."""
    register = np.full(len(payload), 0xFF, dtype=np.uint8)
    for column in range(1, length):
        register = _CRC8[register ^ payload[:, column]]
    register = _CRC8[register ^ np.uint8(data_id)]
    return (register ^ 0xFF) == payload[:, 0]


def _assemble(
    decoded: dict, transfers: list[_Transfer], info: RecordingInfo, control: ControlConfig
) -> Recording:
    """Rows from the decoded step frames: one per step number of each boot session."""
    # One entry per step frame, in arrival order: compact types, since a log of an hour has a
    # million frames (the step counter is 16 bits, the boot counter 4).
    kinds, times, boots, steps = [], [], [], []
    for kind, name in enumerate(STEP_FRAMES):
        t, signals = decoded[name]
        kinds.append(np.full(len(t), kind, dtype=np.int8))
        times.append(t)
        boots.append(signals.pop("Boot").astype(np.int8))
        steps.append(signals.pop("Step").astype(np.int32))
    index = np.concatenate([np.arange(len(t), dtype=np.int32) for t in times])
    kind, t, boot, raw = (np.concatenate(x) for x in (kinds, times, boots, steps))
    del kinds, times, boots, steps
    order = np.argsort(t, kind="stable")
    kind, index, t, boot, raw = kind[order], index[order], t[order], boot[order], raw[order]
    del order

    new_session = np.r_[True, boot[1:] != boot[:-1]]
    session = np.cumsum(new_session) - 1
    firsts = np.flatnonzero(new_session)
    delta = np.zeros(len(raw), dtype=np.int64)
    delta[1:] = (raw[1:] - raw[:-1] + STEP_MODULO // 2) % STEP_MODULO - STEP_MODULO // 2
    delta[new_session] = 0
    climb = np.cumsum(delta)
    unwrapped = raw[firsts][session] + climb - climb[firsts][session]
    low = np.minimum.reduceat(unwrapped, firsts)
    high = np.maximum.reduceat(unwrapped, firsts)
    offsets = np.r_[0, np.cumsum(high - low + 1)]
    n = int(offsets[-1])
    row = offsets[session] + unwrapped - low[session]
    del new_session, session, delta, climb, unwrapped

    row_step = np.concatenate([np.arange(lo, hi + 1) for lo, hi in zip(low, high, strict=True)])
    row_boot = np.repeat(boot[firsts], high - low + 1)
    row_time = np.full(n, np.nan)
    have = np.zeros((len(STEP_FRAMES), n), dtype=bool)
    values = {}
    for k in reversed(range(len(STEP_FRAMES))):  # DspMeasured's timestamp wins
        mine = kind == k
        rows = row[mine]
        have[k, rows] = True
        row_time[rows] = t[mine]
        for signal, column in decoded[STEP_FRAMES[k]][1].items():
            if signal in _HEADER_SIGNALS:
                continue
            values[(k, signal)] = full = np.full(n, np.nan)
            full[rows] = column[index[mine]]
    known = np.flatnonzero(~np.isnan(row_time))
    row_time = np.interp(np.arange(n), known, row_time[known])

    measured, estimated, setpoints, integral, action, reward = range(len(STEP_FRAMES))
    session_start = np.zeros(n, dtype=bool)
    session_start[offsets[:-1]] = True
    has_state = have[measured] | have[estimated] | have[setpoints] | have[integral]
    terminal = has_state & ~have[action] & ~have[reward]
    start = session_start | np.r_[False, terminal[:-1]]
    applied_after = np.r_[values[(setpoints, "VApplied")][1:], np.nan]
    applied_after[np.r_[session_start[1:], True] | terminal] = np.nan

    missing = ~have[measured]
    follows_missing = np.r_[False, missing[:-1]] & ~missing & ~session_start
    late = np.r_[False, np.diff(row_time) > _TIME_GAP_STEPS * control.dt_s] & ~session_start
    late &= ~missing & ~np.r_[False, missing[:-1]]
    jumps = int(np.count_nonzero(follows_missing))
    info = dataclasses.replace(
        info,
        counter_jumps=jumps,
        time_gaps=int(np.count_nonzero(late)),
        start_time_s=float(row_time[0]),
    )
    a = values[(action, "A")]

    def integer(column: np.ndarray) -> np.ndarray:
        return np.where(np.isnan(column), -1, column).astype(np.int64)

    return Recording(
        t_s=row_time - row_time[0],
        step=row_step,
        boot=row_boot.astype(np.int64),
        x_m=values[(measured, "X")],
        theta_rad=values[(measured, "Theta")],
        v_hat_m_s=values[(estimated, "VHat")],
        omega_hat_rad_s=values[(estimated, "OmegaHat")],
        a=a,
        v_star_agent_m_s=a * control.v_max_m_s,
        v_star_applied_m_s=applied_after,
        x_ref_m=values[(setpoints, "XRef")],
        x_error_integral_m_s=values[(integral, "I")],
        safeguard=integer(values[(action, "Safeguard")]),
        mode=integer(values[(action, "Mode")]),
        reward=values[(reward, "R")],
        region=integer(values[(reward, "Region")]),
        actor_version=_actor_versions(decoded["DspHeartbeat"], transfers, row_time),
        missing=missing,
        gap=follows_missing | late,
        start=start,
        info=info,
    )


def _actor_versions(
    heartbeats: tuple, transfers: list[_Transfer], row_time: np.ndarray
) -> np.ndarray:
    """The actor version of each row: the heartbeats (every 100 ms) say which version runs;
    the switch to a version happened when the last of its transfer was in (the DSP switches
    at its next step), if the log holds the transfer, else at the heartbeat that first
    reports it. Before the first heartbeat, its version; −1 without heartbeats."""
    t, signals = heartbeats
    if not len(t):
        return np.full(len(row_time), -1, dtype=np.int64)
    order = np.argsort(t, kind="stable")
    t, reported = t[order], signals["ActiveVersion"][order].astype(np.int64)
    switches_s, versions = [-math.inf], [int(reported[0])]
    for heartbeat_s, version in zip(t[1:], reported[1:], strict=True):
        if version == versions[-1]:
            continue
        candidates = [
            transfer.switch_s(heartbeat_s)
            for transfer in transfers
            if transfer.version == version and transfer.begun_s <= heartbeat_s
        ]
        known = [s for s in candidates if s is not None and s > switches_s[-1]]
        switches_s.append(known[-1] if known else float(heartbeat_s))
        versions.append(int(version))
    latest = np.searchsorted(np.array(switches_s), row_time, side="right") - 1
    return np.array(versions, dtype=np.int64)[latest]


def _read_metadata(path: Path) -> dict:
    sidecar = metadata_path(path)
    if not sidecar.is_file():
        return {}
    try:
        return json.loads(sidecar.read_text())
    except (OSError, ValueError) as error:
        raise RecordingError(f"{sidecar}: unreadable metadata of {path.name}: {error}") from error

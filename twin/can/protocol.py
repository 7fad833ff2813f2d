"""The CO3620 CAN protocol: the frames of ``co3620.dbc`` as python-can messages, via cantools.

Encoding and decoding are cantools' (``Message.encode``/``decode`` on the DBC), but for
WeightsChunk (``encode_chunk``, and in ``decode``); the end-to-end CRC of the frames that
carry a ``Crc`` signal is cantools' AUTOSAR profile-2 CRC-8 with the frame id's low byte as
data id. Physical signals are clipped to their DBC range before
encoding (cantools raises otherwise); integer counters are not, so an out-of-range counter is
an error. A frame that cannot be used raises ``FrameError``, which names it and says why.
"""

from __future__ import annotations

import enum
from pathlib import Path

import can
import cantools
from cantools.autosar.end_to_end import apply_profile2_crc, check_profile2_crc

DBC_PATH = Path(__file__).with_name("co3620.dbc")
DATABASE = cantools.database.load_file(DBC_PATH)

STEP_MODULO = 1 << 16  # Step signals
BOOT_MODULO = 1 << 4  # Boot signals
VERSION_MODULO = 1 << 16  # weight-set versions; 0 means "no actor"
CHUNK_BYTES = 6  # image bytes per WeightsChunk
MAX_CHUNKS = 1 << 16  # WeightsChunk.Index is 16 bits
BLOCK_CHUNKS = 16  # chunks per WeightsBlock check; WeightsNack.Chunks has a bit for each

_REPORT_STATE_FRAMES = ("DspMeasured", "DspEstimated", "DspSetpoints")
#: The observations (ControlConfig.observation) the step frames carry, each with the frames
#: of the state o_k the DSP sends for it every control step: the report's three, and for
#: ``integral`` DspIntegral, its I_k (which the ECD cannot integrate itself: it would lose
#: it at every lost frame). No frame holds the ``rod`` observation's stated rod length.
_STATE_FRAMES = {
    "report": _REPORT_STATE_FRAMES,
    "integral": (*_REPORT_STATE_FRAMES, "DspIntegral"),
}
#: The frames of the command a_k and its reward, sent after the state's (none after a
#: terminal state).
COMMAND_FRAMES = ("DspAction", "DspReward")
#: Every frame a DSP sends in a control step under any of those observations: what the
#: ECD and a reader of a bus log take for a step frame.
STEP_FRAMES = (*_STATE_FRAMES["integral"], *COMMAND_FRAMES)


def state_frames(observation: str) -> tuple[str, ...]:
    """The frames of the state o_k a DSP sends each step of a run with ``observation``, in
    the order sent; ValueError for an observation the frames do not carry."""
    try:
        return _STATE_FRAMES[observation]
    except KeyError:
        raise ValueError(
            f"the step frames carry the {' and '.join(_STATE_FRAMES)} observations, not "
            f"{observation!r}: they hold the report's eight features and I_k, nothing else "
            "(twin/can/README.md)"
        ) from None


def step_frames(observation: str) -> tuple[str, ...]:
    """The frames a DSP sends each step of a run with ``observation``: state, then command."""
    return state_frames(observation) + COMMAND_FRAMES


class Mode(enum.IntEnum):
    """Where the DSP's command comes from (EcdMode.Mode, DspHeartbeat.Mode, DspAction.Mode)."""

    STOP = 0  # command 0: the speed loop holds the cart
    TRAIN = 1  # actor + exploration noise
    RUN = 2  # actor alone
    EXCITE = 3  # the ECD's EcdCommand: an identification experiment, no actor needed


class Format(enum.IntEnum):
    """How the parameters of a weight image are stored (WeightsBegin.Format), little-endian:
    one float per parameter, or INT8: groups of ``INT8_GROUP`` parameters, each a float16
    scale d followed by the group's int8 values q (the parameter is d·q)."""

    FLOAT32 = 0
    FLOAT16 = 1
    INT8 = 2


INT8_GROUP = 32  # parameters per scale of an INT8 image (the last group may be short)


class FrameError(ValueError):
    """A received frame that cannot be used: unknown id, wrong length, failed E2E check."""


_PROTECTED = {
    message.frame_id
    for message in DATABASE.messages
    if any(signal.name == "Crc" for signal in message.signals)
}
_CLIPPED = {
    message.name: {
        signal.name: (signal.minimum, signal.maximum)
        for signal in message.signals
        if signal.is_float or signal.scale != 1
    }
    for message in DATABASE.messages
}


def encode(name: str, signals: dict[str, float]) -> can.Message:
    """A classic 11-bit frame of DBC message ``name``; unnamed signals are 0, Crc is computed."""
    message = DATABASE.get_message_by_name(name)
    values = {signal.name: signals.get(signal.name, 0) for signal in message.signals}
    for signal, (low, high) in _CLIPPED[name].items():
        values[signal] = min(max(float(values[signal]), low), high)
    data = message.encode(values)
    if message.frame_id in _PROTECTED:
        data = apply_profile2_crc(data, message.frame_id & 0xFF)
    return can.Message(arbitration_id=message.frame_id, data=data, is_extended_id=False)


_CHUNK = DATABASE.get_message_by_name("WeightsChunk")


def encode_chunk(index: int, data: bytes) -> can.Message:
    """WeightsChunk ``index`` carrying the image bytes ``data``, packed by hand: its layout is
    the 16-bit index, then the six bytes as they are (the DBC's Data signal, little-endian).
    A set is thousands of chunks, and cantools' encoding (~60 µs a frame) was a fifth of a
    ``--link can`` run's time. The tests check that both give the same bytes."""
    if not 0 <= index < MAX_CHUNKS or len(data) != CHUNK_BYTES:
        raise ValueError(f"WeightsChunk {index} with {len(data)} bytes: 0..65535, 6 bytes")
    payload = index.to_bytes(2, "little") + bytes(data)
    return can.Message(arbitration_id=_CHUNK.frame_id, data=payload, is_extended_id=False)


def decode(frame: can.Message) -> tuple[str, dict[str, float]]:
    """(message name, raw-choice signal values) of a received frame, or FrameError."""
    if frame.is_extended_id or frame.is_remote_frame or frame.is_error_frame or frame.is_fd:
        raise FrameError(f"not a classic 11-bit data frame: {frame}")
    try:
        message = DATABASE.get_message_by_frame_id(frame.arbitration_id)
    except KeyError:
        raise FrameError(f"unknown frame id 0x{frame.arbitration_id:03X}") from None
    data = bytes(frame.data)
    if len(data) != message.length:
        raise FrameError(
            f"{message.name} (0x{message.frame_id:03X}) has {len(data)} data bytes, "
            f"expected {message.length}"
        )
    if message.frame_id in _PROTECTED and not check_profile2_crc(data, message.frame_id & 0xFF):
        raise FrameError(
            f"{message.name} (0x{message.frame_id:03X}) fails its E2E CRC: {data.hex()}"
        )
    if message is _CHUNK:  # by hand, as encode_chunk
        index, chunk = int.from_bytes(data[:2], "little"), int.from_bytes(data[2:], "little")
        return message.name, {"Index": index, "Data": chunk}
    return message.name, message.decode(data, decode_choices=False)


class Cycle:
    """When a cyclic frame is due: every cycle time of the DBC, keeping the cadence."""

    def __init__(self, name: str):
        self.period_s = DATABASE.get_message_by_name(name).cycle_time / 1000
        self._next_s: float | None = None

    def due(self, now_s: float) -> bool:
        """True at most once per period (at once the first time); a late call restarts it."""
        next_s = self._next_s
        if next_s is not None and now_s < next_s - 1e-9:
            return False
        on_time = next_s is not None and now_s < next_s + self.period_s
        self._next_s = (next_s if on_time else now_s) + self.period_s
        return True

    def get_state(self) -> float | None:
        """When the frame is next due (None: at once), for checkpoints."""
        return self._next_s

    def set_state(self, next_s: float | None) -> None:
        self._next_s = next_s


class EcdStatus:
    """The ECD's cyclic frames: EcdHeartbeat every 100 ms, EcdMode every 200 ms and at once
    on a change of mode, each with its alive counter."""

    def __init__(self):
        self._heartbeat, self._mode = Cycle("EcdHeartbeat"), Cycle("EcdMode")
        self._heartbeat_counter = self._mode_counter = 0
        self._mode_sent: Mode | None = None

    def frames(self, now_s: float, mode: Mode, sigma: float, updates: int) -> list[can.Message]:
        """What is due at ``now_s``: σ is the exploration noise (train mode), ``updates``
        the learner's update count."""
        frames = []
        if self._heartbeat.due(now_s):
            signals = {"Counter": self._heartbeat_counter, "Updates": updates % (1 << 24)}
            frames.append(encode("EcdHeartbeat", signals))
            self._heartbeat_counter = (self._heartbeat_counter + 1) % 256
        if self._mode.due(now_s) or mode != self._mode_sent:
            signals = {"Counter": self._mode_counter, "Mode": mode, "Sigma": sigma}
            frames.append(encode("EcdMode", signals))
            self._mode_sent = mode
            self._mode_counter = (self._mode_counter + 1) % 16
        return frames

    def get_state(self) -> dict:
        """The cycles, alive counters and the mode last sent, for checkpoints."""
        sent = None if self._mode_sent is None else int(self._mode_sent)
        return {
            "cycles": [self._heartbeat.get_state(), self._mode.get_state()],
            "counters": [self._heartbeat_counter, self._mode_counter],
            "mode_sent": sent,
        }

    def set_state(self, state: dict) -> None:
        for cycle, next_s in zip((self._heartbeat, self._mode), state["cycles"], strict=True):
            cycle.set_state(next_s)
        self._heartbeat_counter, self._mode_counter = state["counters"]
        sent = state["mode_sent"]
        self._mode_sent = None if sent is None else Mode(sent)


def unwrap(raw: int, reference: int, modulo: int) -> int:
    """The integer ≡ ``raw`` (mod ``modulo``) nearest to ``reference``: a counter's true value."""
    return reference + (raw - reference + modulo // 2) % modulo - modulo // 2


def next_version(version: int) -> int:
    """The weight-set version after ``version``: 1..65535 cyclically, 0 is never used."""
    return version % (VERSION_MODULO - 1) + 1

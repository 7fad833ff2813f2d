"""The CAN database and its codec: classic frames, round trips, E2E checks, documentation."""

import re
import struct
from pathlib import Path

import can
import cantools
import pytest
from cantools.autosar.end_to_end import check_profile2_crc
from hypothesis import given
from hypothesis import strategies as st

from twin.can import protocol
from twin.can.protocol import DATABASE, FrameError

README = Path(protocol.__file__).with_name("README.md")


def test_every_frame_is_classic_with_an_11_bit_id_and_at_most_8_bytes():
    assert len(DATABASE.messages) == 15
    for message in DATABASE.messages:
        assert not message.is_extended_frame and message.frame_id < 0x800, message.name
        assert 0 < message.length <= 8, message.name
        assert all(s.start + s.length <= 8 * message.length for s in message.signals)
        assert len(message.senders) == 1, message.name


def test_the_readme_documents_every_frame_and_signal_with_its_id_and_period():
    text = README.read_text()
    for message in DATABASE.messages:
        row = re.search(rf"^\| 0x{message.frame_id:03X} \| `{message.name}` \|(.*)$", text, re.M)
        assert row, f"no table row for {message.name}"
        period = f"{message.cycle_time} ms" if message.cycle_time else "event"
        assert period in row.group(1), (message.name, row.group(1))
        for signal in message.signals:
            assert f"| `{message.name}.{signal.name}` |" in text, (message.name, signal.name)


def sample_signals(message):
    """Mid-range values for every signal of ``message`` (a quarter of the way into its range)."""
    values = {}
    for signal in message.signals:
        low, high = signal.minimum, signal.maximum
        if signal.is_float:
            values[signal.name] = -0.123456
        else:
            raw = int((high - low) / signal.scale * 0.25)
            values[signal.name] = low + raw * signal.scale
    return values


@pytest.mark.parametrize("message", DATABASE.messages, ids=lambda m: m.name)
def test_every_frame_round_trips_through_python_can_and_cantools(message):
    values = sample_signals(message)
    frame = protocol.encode(message.name, values)
    assert isinstance(frame, can.Message) and not frame.is_extended_id
    assert frame.arbitration_id == message.frame_id and frame.dlc == message.length
    name, decoded = protocol.decode(frame)
    assert name == message.name
    for signal, value in values.items():
        if signal != "Crc":
            assert decoded[signal] == pytest.approx(value, rel=1e-6, abs=1e-9), signal


@given(index=st.integers(0, protocol.MAX_CHUNKS - 1), data=st.binary(min_size=6, max_size=6))
def test_a_chunk_packed_by_hand_is_the_dbcs_frame(index, data):
    """encode_chunk and decode's chunk path against cantools on the DBC's WeightsChunk."""
    message = DATABASE.get_message_by_name("WeightsChunk")
    frame = protocol.encode_chunk(index, data)
    by_cantools = protocol.encode(
        "WeightsChunk", {"Index": index, "Data": int.from_bytes(data, "little")}
    )
    assert bytes(frame.data) == bytes(by_cantools.data) and frame.arbitration_id == message.frame_id
    assert protocol.decode(frame) == ("WeightsChunk", message.decode(bytes(frame.data)))


@pytest.mark.parametrize(("index", "data"), [(-1, bytes(6)), (1 << 16, bytes(6)), (0, bytes(5))])
def test_a_chunk_out_of_its_range_is_refused(index, data):
    with pytest.raises(ValueError, match="WeightsChunk"):
        protocol.encode_chunk(index, data)


def test_physical_values_are_clipped_to_their_range_and_counters_are_not():
    frame = protocol.encode("DspEstimated", {"Step": 1, "OmegaHat": 99.0, "VHat": -99.0})
    decoded = protocol.decode(frame)[1]
    assert decoded["OmegaHat"] == pytest.approx(32.767)
    assert decoded["VHat"] == pytest.approx(-3.2768)
    with pytest.raises(cantools.database.EncodeError, match="Step"):
        protocol.encode("DspEstimated", {"Step": 1 << 16})


@pytest.mark.parametrize("name", ["EcdMode", *protocol.STEP_FRAMES])
def test_the_e2e_crc_catches_every_single_bit_flip(name):
    message = DATABASE.get_message_by_name(name)
    frame = protocol.encode(name, sample_signals(message))
    for bit in range(8 * frame.dlc):
        corrupted = bytearray(frame.data)
        corrupted[bit // 8] ^= 1 << (bit % 8)
        bad = can.Message(arbitration_id=frame.arbitration_id, data=corrupted, is_extended_id=False)
        with pytest.raises(FrameError, match="E2E CRC"):
            protocol.decode(bad)


def test_dsp_integral_carries_i_as_a_float32_after_the_step_header():
    """0x105 after DspReward; Crc, Step, Boot as every step frame; I a little-endian IEEE
    float32 in bytes 4-7, as DspAction.A; its CRC over bytes 1-7 and data id 0x05."""
    message = DATABASE.get_message_by_name("DspIntegral")
    assert message.frame_id == 0x105 and message.cycle_time == 20 and message.length == 8
    layout = {s.name: (s.start, s.length, s.is_float) for s in message.signals}
    assert layout == {
        "Crc": (0, 8, False),
        "Step": (8, 16, False),
        "Boot": (24, 4, False),
        "I": (32, 32, True),
    }
    assert message.get_signal_by_name("I").unit == "m.s"
    frame = protocol.encode("DspIntegral", {"Step": 0x1234, "Boot": 3, "I": -0.0123})
    data = bytes(frame.data)
    assert data[1:4] == bytes([0x34, 0x12, 0x03]) and data[4:] == struct.pack("<f", -0.0123)
    assert check_profile2_crc(data, 0x05) and not check_profile2_crc(data, 0x04)
    name, signals = protocol.decode(frame)
    assert name == "DspIntegral" and (signals["Step"], signals["Boot"]) == (0x1234, 3)
    assert signals["I"] == struct.unpack("<f", struct.pack("<f", -0.0123))[0]


def test_the_step_frames_of_an_observation_are_the_reports_and_for_integral_dsp_integral():
    report = ("DspMeasured", "DspEstimated", "DspSetpoints", "DspAction", "DspReward")
    assert protocol.step_frames("report") == report
    assert protocol.state_frames("integral") == (*report[:3], "DspIntegral")
    assert protocol.step_frames("integral") == (*report[:3], "DspIntegral", *report[3:])
    assert set(protocol.STEP_FRAMES) == set(protocol.step_frames("integral"))
    with pytest.raises(ValueError, match="report and integral observations, not 'rod'"):
        protocol.state_frames("rod")


def test_a_frame_under_another_protected_id_fails_its_crc():
    frame = protocol.encode("DspMeasured", {"Step": 7, "X": 0.1})
    frame.arbitration_id = DATABASE.get_message_by_name("DspEstimated").frame_id
    with pytest.raises(FrameError, match="DspEstimated"):
        protocol.decode(frame)


@pytest.mark.parametrize(
    ("frame", "match"),
    [
        (can.Message(arbitration_id=0x7FF, data=bytes(8), is_extended_id=False), "unknown"),
        (can.Message(arbitration_id=0x100, data=bytes(8), is_extended_id=True), "11-bit"),
        (can.Message(arbitration_id=0x100, data=bytes(7), is_extended_id=False), "7 data bytes"),
    ],
)
def test_unusable_frames_raise_a_clear_error(frame, match):
    with pytest.raises(FrameError, match=match):
        protocol.decode(frame)


def test_counters_unwrap_to_the_nearest_value():
    assert protocol.unwrap(3, 65534, 1 << 16) == 65539
    assert protocol.unwrap(65535, 2, 1 << 16) == -1
    assert protocol.unwrap(100, 90, 1 << 16) == 100


def test_versions_cycle_through_1_to_65535():
    assert protocol.next_version(0) == 1
    assert protocol.next_version(65535) == 1
    assert protocol.next_version(41) == 42

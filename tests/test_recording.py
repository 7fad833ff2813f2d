"""Reading CAN logs into recordings: every format, the decoding, and what a broken log gets."""

import copy
import dataclasses

import can
import numpy as np
import pytest
from cantools.autosar.end_to_end import apply_profile2_crc, check_profile2_crc

from eval import recording as recording_cli
from eval.bench import read_peak_bytes, write_traffic
from eval.make_recording import SyntheticRig, make_recording, true_parameters
from twin.can import protocol
from twin.can.bus_log import (
    RecordingError,
    _crc_ok,
    metadata_path,
    read_recording,
)
from twin.recorded_run import Recording

FORMATS = ("blf", "asc", "log", "trc", "csv")
SECONDS = 6.0
STEPS = int(SECONDS / 0.02)
#: Peak bytes a frame that reading may allocate: measured 94 (17 kept while streaming, the
#: rest sorting the frames into rows); holding the frames as can.Message objects would take
#: 265 for those alone.
BYTES_PER_FRAME = 150


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """One synthetic run of the identification experiment, logged in every format."""
    out = tmp_path_factory.mktemp("logs")
    rig = SyntheticRig(parameters=true_parameters("long_rod"), seed=3)
    paths = {suffix: out / f"synthetic-run.{suffix}" for suffix in FORMATS}
    metadata = make_recording(rig, list(paths.values()), seconds=SECONDS, epoch_s=1.7e9)
    metadata_path(paths["blf"]).write_text('{"synthetic": true, "true_parameters": {"x": 1}}')
    return paths, metadata


@pytest.fixture(scope="module")
def frames(logs):
    """The run's frames in memory (it is short), to break in the tests."""
    return list(can.LogReader(logs[0]["log"]))


def write(frames, path):
    with can.Logger(path) as logger:
        for frame in frames:
            logger.on_message_received(frame)
    return path


def step_of(frame) -> int | None:
    try:
        name, signals = protocol.decode(frame)
    except protocol.FrameError:
        return None
    return signals["Step"] if name in protocol.STEP_FRAMES else None


def same(a: Recording, b: Recording) -> None:
    for name in Recording.FLOAT_SERIES:
        tolerance = 1e-5 if name == "t_s" else 0.0  # text formats keep microseconds
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), atol=tolerance, err_msg=name)
    for name in Recording.INT_SERIES + Recording.BOOL_SERIES:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


@pytest.mark.parametrize("suffix", FORMATS)
def test_every_format_round_trips(logs, suffix):
    paths, metadata = logs
    recording = read_recording(paths[suffix])
    same(recording, read_recording(paths["blf"]))
    assert len(recording) == STEPS
    assert recording.info.frames == metadata["frames"]
    assert recording.info.decoded_frames + recording.info.other_frames == metadata["frames"]
    assert not recording.info.unknown_ids and not recording.info.rejected_frames
    assert not recording.missing.any() and not recording.gap.any()
    assert recording.start.sum() == 1 and recording.start[0]
    np.testing.assert_array_equal(recording.step, np.arange(STEPS))
    np.testing.assert_allclose(np.diff(recording.t_s), 0.02, atol=1e-3)
    # The DSP's first step precedes the ECD's first EcdMode: stop, then excite mode.
    assert recording.mode[0] == protocol.Mode.STOP
    assert (recording.mode[1:] == protocol.Mode.EXCITE).all()


def test_decoding_matches_cantools(logs, frames):
    """The vectorised decoding gives what cantools decodes frame by frame."""
    recording = read_recording(logs[0]["log"])
    checked = 0
    for frame in frames:
        name, signals = protocol.decode(frame)
        k = signals.get("Step")
        if name == "DspMeasured":
            assert recording.x_m[k] == pytest.approx(signals["X"], abs=1e-12)
            assert recording.theta_rad[k] == pytest.approx(signals["Theta"], abs=1e-12)
        elif name == "DspEstimated":
            assert recording.omega_hat_rad_s[k] == pytest.approx(signals["OmegaHat"], abs=1e-12)
        elif name == "DspAction":
            assert recording.a[k] == pytest.approx(signals["A"], abs=0)
            assert recording.safeguard[k] == signals["Safeguard"]
        elif name == "DspSetpoints" and k > 0:
            assert recording.v_star_applied_m_s[k - 1] == pytest.approx(signals["VApplied"])
        else:
            continue
        checked += 1
    assert checked > 3 * STEPS


def test_crc_check_matches_cantools():
    rng = np.random.default_rng(0)
    payload = rng.integers(0, 256, size=(500, 8), dtype=np.uint8)
    payload[:250] = [apply_profile2_crc(bytes(row), 0x03) for row in payload[:250]]
    expected = [check_profile2_crc(bytes(row), 0x03) for row in payload]
    np.testing.assert_array_equal(_crc_ok(payload, 8, 0x03), expected)
    assert all(expected[:250])


def test_synthetic_recordings_say_so(logs, tmp_path, frames):
    recording = read_recording(logs[0]["blf"])
    assert recording.info.synthetic and recording.info.metadata["true_parameters"] == {"x": 1}
    plain = read_recording(write(frames, tmp_path / "rig-run.blf"))
    assert not plain.info.synthetic and plain.info.metadata == {}


@pytest.mark.parametrize("suffix", ("blf", "asc", "log", "trc"))
def test_corrupt_logs_get_a_clear_error(logs, tmp_path, suffix):
    data = bytearray(logs[0][suffix].read_bytes())
    data[2000:2400] = np.random.default_rng(1).integers(128, 256, 400, dtype=np.uint8).tobytes()
    broken = tmp_path / f"broken.{suffix}"
    broken.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match=rf"broken\.{suffix}.*corrupt"):
        read_recording(broken)


def test_empty_missing_and_foreign_files_get_a_clear_error(tmp_path):
    (tmp_path / "empty.blf").write_bytes(b"")
    with pytest.raises(RecordingError, match=r"empty\.blf: empty file"):
        read_recording(tmp_path / "empty.blf")
    (tmp_path / "empty.log").write_bytes(b"")
    with pytest.raises(RecordingError, match=r"empty\.log: empty file"):
        read_recording(tmp_path / "empty.log")
    with pytest.raises(RecordingError, match=r"nowhere\.blf: no such file"):
        read_recording(tmp_path / "nowhere.blf")
    (tmp_path / "notes.txt").write_text("hello\n")
    with pytest.raises(RecordingError, match=r"notes\.txt: not a readable CAN log"):
        read_recording(tmp_path / "notes.txt")
    other = [
        can.Message(timestamp=i * 0.01, arbitration_id=0x7FF, data=b"\1" * 8, is_extended_id=False)
        for i in range(50)
    ]
    foreign = write(other, tmp_path / "other-bus.blf")
    with pytest.raises(
        RecordingError, match=r"other-bus\.blf: 50 frames, none of the CO3620 protocol; .*0x7FF ×50"
    ):
        read_recording(foreign)


def test_unknown_ids_are_skipped_and_counted(logs, frames, tmp_path):
    extra = []
    for frame in frames[:400]:
        extra.append(frame)
        extra.append(
            can.Message(
                timestamp=frame.timestamp,
                arbitration_id=0x7AB,
                data=b"\0" * 8,
                is_extended_id=False,
            )
        )
        extra.append(
            can.Message(
                timestamp=frame.timestamp,
                arbitration_id=0x100,
                data=bytes(frame.data),
                is_extended_id=True,
            )
        )
    recording = read_recording(write(extra + frames[400:], tmp_path / "mixed.blf"))
    same(recording, read_recording(logs[0]["blf"]))
    assert recording.info.unknown_ids == {"0x00000100 (29-bit)": 400, "0x7AB": 400}


def test_the_integral_is_read_from_dsp_integral_where_it_is_and_nan_elsewhere(
    logs, frames, tmp_path
):
    """The synthetic run's log has no DspIntegral (a report-observation run, as every log made
    before the frame existed): I is NaN. The same log with a DspIntegral beside each
    DspMeasured but step 50's: the other series as before, I as sent, NaN at step 50."""
    plain = read_recording(logs[0]["blf"])
    assert np.isnan(plain.x_error_integral_m_s).all()
    with_integral = []
    for frame in frames:
        with_integral.append(frame)
        if frame.arbitration_id == 0x100 and step_of(frame) not in (None, 50):
            signals = protocol.decode(frame)[1]
            header = {"Step": signals["Step"], "Boot": signals["Boot"]}
            integral = protocol.encode("DspIntegral", header | {"I": signals["Step"] * 1e-4})
            integral.timestamp = frame.timestamp
            with_integral.append(integral)
    recording = read_recording(write(with_integral, tmp_path / "integral.blf"))
    same(dataclasses.replace(recording, x_error_integral_m_s=plain.x_error_integral_m_s), plain)
    expected = (recording.step * 1e-4).astype(np.float32).astype(np.float64)
    expected[recording.step == 50] = np.nan
    np.testing.assert_array_equal(recording.x_error_integral_m_s, expected)
    assert not recording.missing.any() and not recording.info.rejected_frames


def test_gaps_counter_jumps_and_time_gaps_are_marked(frames, tmp_path):
    """Steps 100-104 lost whole, step 200's measurement lost, a 0.1 s pause before step 250."""
    pause_from_s = min(f.timestamp for f in frames if step_of(f) == 250)
    kept = []
    for frame in frames:
        k = step_of(frame)
        if k is not None and (100 <= k <= 104 or (k == 200 and frame.arbitration_id == 0x100)):
            continue
        if frame.timestamp >= pause_from_s:
            frame = copy.copy(frame)
            frame.timestamp += 0.1
        kept.append(frame)
    recording = read_recording(write(kept, tmp_path / "gaps.blf"))
    assert len(recording) == STEPS
    np.testing.assert_array_equal(np.flatnonzero(recording.missing), [100, 101, 102, 103, 104, 200])
    np.testing.assert_array_equal(np.flatnonzero(recording.gap), [105, 201, 250])
    assert recording.info.counter_jumps == 2 and recording.info.time_gaps == 1
    assert np.isnan(recording.x_m[100:105]).all() and np.isfinite(recording.v_hat_m_s[200])
    assert recording.start.sum() == 1


def test_terminal_state_restarts_the_plant(frames, tmp_path):
    command_ids = {
        protocol.DATABASE.get_message_by_name(n).frame_id for n in protocol.COMMAND_FRAMES
    }
    kept = [f for f in frames if not (step_of(f) == 150 and f.arbitration_id in command_ids)]
    recording = read_recording(write(kept, tmp_path / "restart.blf"))
    np.testing.assert_array_equal(np.flatnonzero(recording.start), [0, 151])
    assert np.isnan(recording.v_star_applied_m_s[150]) and np.isnan(recording.a[150])
    assert not recording.missing.any()


@pytest.mark.parametrize("copies_hit", [1, 2], ids=["one copy", "both copies"])
def test_corrupted_frames_are_rejected(frames, tmp_path, copies_hit):
    """The DSP sends each step frame twice: step 42 is missing only when both are bad."""
    broken, hit = [], 0
    for frame in frames:
        if step_of(frame) == 42 and frame.arbitration_id == 0x100 and hit < copies_hit:
            data = bytearray(frame.data)
            data[5] ^= 0x10
            frame = can.Message(
                timestamp=frame.timestamp, arbitration_id=0x100, data=data, is_extended_id=False
            )
            hit += 1
        broken.append(frame)
    recording = read_recording(write(broken, tmp_path / "flipped.blf"))
    assert recording.info.rejected_frames == {"DspMeasured": copies_hit}
    missing = np.flatnonzero(recording.missing)
    np.testing.assert_array_equal(missing, [42] if copies_hit == 2 else [])
    assert np.isfinite(recording.x_m[42]) == (copies_hit == 1)


def test_step_counter_wraps_and_reboots_start_a_session(logs, frames, tmp_path):
    """Steps 0..199 renumbered to wrap past 2^16; from step 200 on, a rebooted DSP (Boot 1)
    that counts from 0 again."""
    moved = []
    for frame in frames:
        name, signals = protocol.decode(frame)
        if "Step" in signals:
            k = signals["Step"]
            renumbered = (
                {"Step": (k + 65_500) % 65_536} if k < 200 else {"Step": k - 200, "Boot": 1}
            )
            timestamp = frame.timestamp
            frame = protocol.encode(name, signals | renumbered)
            frame.timestamp = timestamp
        moved.append(frame)
    recording = read_recording(write(moved, tmp_path / "wrapped.blf"))
    assert len(recording) == STEPS
    np.testing.assert_array_equal(recording.step[:200], np.arange(65_500, 65_700))
    np.testing.assert_array_equal(recording.step[200:], np.arange(STEPS - 200))
    np.testing.assert_array_equal(np.flatnonzero(recording.start), [0, 200])
    np.testing.assert_array_equal(recording.boot[[0, 199, 200]], [0, 0, 1])
    original = read_recording(logs[0]["blf"])
    for name in ("x_m", "theta_rad", "a", "v_star_applied_m_s"):
        rows = np.r_[0:199, 200:STEPS]  # row 199 ends a session: no applied command after it
        np.testing.assert_array_equal(getattr(recording, name)[rows], getattr(original, name)[rows])


@pytest.mark.slow
def test_an_hour_of_traffic_reads_in_bounded_memory(tmp_path):
    """180,000 control steps in BLF read in memory proportional to the frames, a few hundred
    bytes each at the peak: the frames are streamed, never all held as objects. How fast it
    reads is ``python -m eval.bench recording``'s figure."""
    path = tmp_path / "hour.blf"
    frames = write_traffic(path, 180_000)
    recording, peak_bytes = read_peak_bytes(path)
    assert len(recording) == 180_000 and not recording.missing.any()
    assert peak_bytes / frames < BYTES_PER_FRAME


def test_frames_lost_on_the_bus_show_as_missing_steps(tmp_path):
    path = tmp_path / "synthetic-lossy.log"
    rig = SyntheticRig(parameters=true_parameters("long_rod"), seed=5)
    make_recording(rig, [path], seconds=4.0, drop=0.3, epoch_s=1.7e9)  # both copies: 9 %
    recording = read_recording(path)
    assert len(recording) == 200 and recording.missing.any()
    assert recording.info.counter_jumps == np.count_nonzero(recording.gap) > 0
    np.testing.assert_array_equal(recording.step, np.arange(200))
    assert np.isnan(recording.x_m[recording.missing]).all()


def test_the_cli_summarises_exports_and_plots_a_recording(logs, tmp_path, capsys):
    blf = logs[0]["blf"]
    found = recording_cli.main(
        [str(blf), "--csv", str(tmp_path / "run.csv"), "--png", str(tmp_path / "run.png")]
    )
    read = read_recording(blf)
    assert found["rows"] == len(read) and found["synthetic"] is True
    modes, counts = np.unique(read.mode[read.mode >= 0], return_counts=True)
    assert found["steps_by_mode"] == {
        protocol.Mode(m).name.lower(): int(n) for m, n in zip(modes, counts, strict=True)
    }
    assert found["steps_by_mode"]  # the identification run has modes to count
    assert "duration_s" in capsys.readouterr().out
    table = np.genfromtxt(tmp_path / "run.csv", delimiter=",", names=True)
    assert table.dtype.names == recording_cli.CSV_COLUMNS
    np.testing.assert_array_equal(table["step"], read.step)
    np.testing.assert_allclose(table["theta_rad"], read.theta_rad, rtol=1e-8, equal_nan=True)
    assert (tmp_path / "run.png").stat().st_size > 10_000


def test_the_cli_names_a_bad_file(tmp_path, capsys):
    empty = tmp_path / "empty.blf"
    for path, said in ((tmp_path / "absent.blf", "no such file"), (empty, "empty.blf")):
        if path is empty:
            write([], empty)
        with pytest.raises(SystemExit) as stop:
            recording_cli.main([str(path)])
        assert stop.value.code == 2 and said in capsys.readouterr().err

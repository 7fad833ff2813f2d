"""Logs cut short (a logger killed mid-write) and logs of other buses: every complete frame up
to the cut is read, the recording is marked truncated with what was lost, ``strict`` refuses;
random cuts and byte flips give a Recording or a RecordingError, never another exception."""

import logging
import shutil
from datetime import timedelta
from pathlib import Path

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from eval import recording as recording_cli
from eval.make_recording import SyntheticRig, make_recording, true_parameters
from twin.can.bus_log import RecordingError, read_recording
from twin.recorded_run import Recording

FORMATS = ("blf", "asc", "log", "trc", "csv")
#: Small logs of python-can's own test data (tests/data/python-can/README.md).
SAMPLES_DIR = Path(__file__).parent / "data" / "python-can"
SAMPLES = sorted(p for p in SAMPLES_DIR.iterdir() if p.suffix in {".blf", ".asc", ".trc"})


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, Path]:
    """Two seconds of the identification experiment, logged in every format."""
    out = tmp_path_factory.mktemp("logs")
    paths = {suffix: out / f"run.{suffix}" for suffix in FORMATS}
    rig = SyntheticRig(parameters=true_parameters("long_rod"), seed=4)
    make_recording(rig, list(paths.values()), seconds=2.0, epoch_s=1.7e9)
    return paths


def cut(path: Path, out: Path, keep: float) -> Path:
    """About the first ``keep`` share of the file's bytes, as a logger killed there leaves
    it: a text log mid-line (nine bytes into the line), not where the header's length (it
    names the file) happens to put it. A text log cut at a line's end is a complete log."""
    data = path.read_bytes()
    end = int(len(data) * keep)
    if path.suffix != ".blf":
        end = data.rindex(b"\n", 0, end) + 10
    out.write_bytes(data[:end])
    return out


@pytest.mark.parametrize("suffix", FORMATS)
def test_a_log_cut_short_is_read_up_to_the_cut_and_marked(logs, tmp_path, suffix, caplog):
    whole = read_recording(logs[suffix])
    path = cut(logs[suffix], tmp_path / f"cut.{suffix}", 0.4)
    with caplog.at_level(logging.WARNING, logger="twin"):
        recording = read_recording(path)
    assert recording.info.truncated is not None
    n = len(recording)
    assert 0.3 * len(whole) < n < 0.5 * len(whole)
    for name in ("x_m", "theta_rad", "a", "v_star_applied_m_s"):  # the last rows may be partial
        np.testing.assert_array_equal(
            getattr(recording, name)[: n - 2], getattr(whole, name)[: n - 2]
        )
    assert not recording.info.rejected_frames  # a half-written frame is dropped, not rejected
    (warning,) = [r.getMessage() for r in caplog.records if r.name == "twin.can.bus_log"]
    assert f"cut.{suffix}: truncated {suffix.upper()} log" in warning and "lost" in warning
    with pytest.raises(RecordingError, match=rf"cut\.{suffix}: truncated .*strict"):
        read_recording(path, strict=True)


def test_what_was_lost_is_said_where_the_log_says_it(logs, tmp_path):
    """A BLF cut after it was closed: its header announces size, frames and stop time."""
    recording = read_recording(cut(logs["blf"], tmp_path / "cut.blf", 0.5))
    truncation = recording.info.truncated
    frames = read_recording(logs["blf"]).info.frames
    assert truncation.missing_frames == frames - recording.info.frames > 0
    assert (
        truncation.missing_bytes
        == logs["blf"].stat().st_size - (tmp_path / "cut.blf").stat().st_size
    )
    assert truncation.missing_s == pytest.approx(2.0 - recording.duration_s, abs=0.05)


def test_a_blf_whose_logger_was_killed_lacks_its_header_and_last_container(logs, tmp_path):
    frames = list(can.LogReader(logs["log"]))
    path = tmp_path / "killed.blf"
    writer = can.BLFWriter(tmp_path / "live.blf", max_container_size=4096)
    for frame in frames:
        writer.on_message_received(frame)
    writer.file.flush()
    shutil.copy(tmp_path / "live.blf", path)  # what the disk holds when the power goes
    writer.stop()
    recording = read_recording(path)
    assert recording.info.truncated.evidence[0].startswith("its header was never completed")
    assert 0 < recording.info.frames < len(frames)
    assert len(read_recording(tmp_path / "live.blf")) == len(read_recording(logs["log"]))


@pytest.mark.parametrize("suffix", ("asc", "log", "trc", "csv"))
def test_a_last_line_that_only_lacks_its_newline_is_complete(logs, tmp_path, suffix):
    path = tmp_path / f"no-newline.{suffix}"
    path.write_bytes(logs[suffix].read_bytes().rstrip(b"\r\n"))
    recording = read_recording(path)
    assert recording.info.truncated is None
    assert recording.info.frames == read_recording(logs[suffix]).info.frames


@pytest.mark.parametrize("suffix", ("asc", "trc"))
def test_a_last_line_cut_between_the_digits_of_a_byte_is_half_written(logs, tmp_path, suffix):
    """``… 4C B`` must not be read as a whole frame whose last byte is 0x0B."""
    data = logs[suffix].read_bytes()
    line_end = data.index(b"\n", len(data) // 2)
    line_end -= data[line_end - 1 : line_end] == b"\r"  # TRC lines end in CR LF
    assert data[line_end - 3 : line_end - 2] == b" "  # the line ends in a byte's two digits
    path = tmp_path / f"half-byte.{suffix}"
    path.write_bytes(data[: line_end - 1])
    recording = read_recording(path)
    truncation = recording.info.truncated
    assert truncation is not None and "its last line is half written" in truncation.evidence[0]
    assert not recording.info.rejected_frames  # the frame is dropped, not read with a bad byte
    before = tmp_path / f"line-before.{suffix}"
    before.write_bytes(data[: data.rindex(b"\n", 0, line_end) + 1])
    assert recording.info.frames == read_recording(before).info.frames


def test_an_asc_without_its_closing_line_is_truncated(logs, tmp_path):
    lines = logs["asc"].read_bytes().splitlines(keepends=True)
    assert lines[-1].strip() == b"End TriggerBlock"
    path = tmp_path / "open.asc"
    path.write_bytes(b"".join(lines[:-1]))
    truncation = read_recording(path).info.truncated
    assert truncation.evidence == ("it has no closing 'End TriggerBlock'",)


def test_the_summary_shows_the_cut_and_strict_refuses_it(logs, tmp_path, capsys):
    path = cut(logs["log"], tmp_path / "cut.log", 0.5)
    found = recording_cli.main([str(path)])
    assert found["truncated"].startswith("its last line is half written")
    assert "truncated" in capsys.readouterr().out
    with pytest.raises(SystemExit) as stop:
        recording_cli.main([str(path), "--strict"])
    err = capsys.readouterr().err.splitlines()
    assert stop.value.code == 2 and err[-1].startswith("python -m eval.recording: error: ")
    assert "truncated LOG log" in err[-1] and "Traceback" not in err
    assert recording_cli.main([str(logs["log"])])["truncated"] is None


@pytest.mark.parametrize("sample", SAMPLES, ids=lambda path: path.name)
def test_python_cans_sample_logs_are_named_foreign(sample):
    """Logs of other buses read, and are refused with the identifiers they hold."""
    assert len(list(can.LogReader(sample))) > 0
    with pytest.raises(RecordingError, match=r"frames, none of the CO3620 protocol; other identif"):
        read_recording(sample)


def fuzzed_inputs() -> list[str]:
    return [*FORMATS, *(path.name for path in SAMPLES)]


@pytest.mark.parametrize("source", fuzzed_inputs())
def test_random_cuts_and_byte_flips_give_a_recording_or_a_recording_error(
    logs, tmp_path_factory, source
):
    """Seeded (derandomised), bounded examples; the deadline only guards against a reader
    that hangs, it is no timing check."""
    original = logs[source] if source in logs else SAMPLES_DIR / source
    data = original.read_bytes()
    target = tmp_path_factory.mktemp("fuzz") / f"fuzzed{original.suffix}"

    @settings(derandomize=True, max_examples=40, deadline=timedelta(seconds=10), database=None)
    @given(
        keep=st.integers(0, len(data)),
        flips=st.lists(st.tuples(st.integers(0, len(data) - 1), st.integers(1, 255)), max_size=4),
    )
    def check(keep, flips):
        broken = bytearray(data)
        for position, mask in flips:
            broken[position] ^= mask
        target.write_bytes(bytes(broken[:keep]))
        try:
            result = read_recording(target)
        except RecordingError:
            return
        assert isinstance(result, Recording)

    check()

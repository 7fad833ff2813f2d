"""A `--link can` run: its outputs, and its bus.blf read back and decoded with the DBC."""

import json
import subprocess
import sys

import can
import pytest
from rerun.chunk import RrdReader

from twin import train
from twin.can import protocol
from twin.can.link import TICK_SERIES

SHORT = ["--model", "short_rod", "--seed", "2", "--minutes", "0.05", "--eval-every", "0.05"]
SHORT += ["--eval-seconds", "1", "--no-progress", "--link", "can"]
SHORT += ["--agent", "actor_hidden=[16,16]", "--agent", "critic_hidden=[32,32]"]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("can-run")
    train.main([*SHORT, "--out", str(out)])
    return out


def test_a_can_run_writes_the_trainer_outputs_and_the_bus(run_dir):
    names = ("config.json", "metrics.jsonl", "train.rrd", "actor.safetensors", "agent.safetensors")
    for name in (*names, "bus.blf", "bus.rrd"):
        assert (run_dir / name).is_file(), name
    assert not list(run_dir.glob(".*partial*")) and not (run_dir / "checkpoints").exists()
    assert json.loads((run_dir / "config.json").read_text())["link"]["ecd"]["float16"] is False
    (line,) = [json.loads(t) for t in (run_dir / "metrics.jsonl").read_text().splitlines()]
    bus = line["bus"]
    assert line["steps"] == 150 and 0.03 < bus["load"] < 1 and bus["actor_version"] >= 1
    assert 0 < bus["dsp_compute_mean_us"] <= bus["dsp_compute_max_us"]  # wall time: load-bound
    assert bus["dropped_frames"] == 0 and bus["lost_transitions"] == 0


def test_the_bus_recording_holds_its_series(run_dir):
    rows = {}
    for chunk in RrdReader(run_dir / "bus.rrd").stream():
        if not chunk.is_static and "Scalars:scalars" in chunk.to_record_batch().schema.names:
            rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    ticks = rows["/can/dsp/mode"]
    assert ticks > 150
    assert all(rows[f"/can/{name}"] == ticks for name in TICK_SERIES)
    assert rows["/can/bus/load"] >= ticks // 50 and rows["/can/weights/transfer_s"] >= 1


def test_every_frame_of_the_blf_reads_back_and_decodes_with_the_dbc(run_dir):
    frames = list(can.LogReader(run_dir / "bus.blf"))
    assert len(frames) > 5 * 150
    names = set()
    for frame in frames:
        assert not frame.is_extended_id
        protocol.DATABASE.decode_message(frame.arbitration_id, frame.data)  # as any reader would
        names.add(protocol.decode(frame)[0])  # and the E2E CRC holds where there is one
    assert names == {m.name for m in protocol.DATABASE.messages} - {"WeightsNack"}
    times = [frame.timestamp for frame in frames]
    assert times == sorted(times) and times[-1] - times[0] < 30


def test_a_candump_export_decodes_with_cantools_from_the_shell(run_dir, tmp_path):
    log = tmp_path / "bus.log"
    convert = [sys.executable, "-m", "can.logconvert", str(run_dir / "bus.blf"), str(log)]
    subprocess.run(convert, check=True, capture_output=True)
    lines = log.read_text().splitlines()
    assert len(lines) == len(list(can.LogReader(run_dir / "bus.blf")))
    decode = [sys.executable, "-m", "cantools", "decode", str(protocol.DBC_PATH)]
    with log.open() as stdin:
        result = subprocess.run(decode, stdin=stdin, capture_output=True, text=True, check=True)
    assert result.stdout.count(" ::\n") == len(lines)
    assert "Unknown" not in result.stdout and "DspReward(" in result.stdout


@pytest.mark.parametrize(
    "args", [["--realtime"], ["--link", "can", "--resume", "somewhere"]], ids=str
)
def test_options_that_need_the_other_link_are_refused(args):
    with pytest.raises(SystemExit):
        train.main(args)

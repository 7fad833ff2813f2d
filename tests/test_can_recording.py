"""A `--link can` run: its outputs, the /can series in train.rrd, bus.json, and its bus.blf
read back and decoded with the DBC."""

import collections
import json
import subprocess
import sys

import can
import numpy as np
import pytest
from rerun.chunk import RrdReader

from twin import train
from twin.can import protocol
from twin.can.bus_log import read_recording
from twin.can.link import TICK_SERIES

SHORT = ["--model", "short_rod", "--seed", "2", "--minutes", "0.05", "--eval-every", "0.05"]
SHORT += ["--eval-seconds", "1", "--no-progress", "--link", "can"]
SHORT += ["--agent", "actor_hidden=[16,16]", "--agent", "critic_hidden=[32,32]"]
SHORT += ["--ecd", "weight_period_s=2", "--ecd", "training_format=float16"]
SHORT += ["--dsp", "on_heartbeat_loss=stop"]
SHORT += ["--control", "observation=integral"]  # the tracking recipes': DspIntegral on the bus


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("can-run")
    train.main([*SHORT, "--out", str(out)])
    return out


def test_a_can_run_writes_the_trainer_outputs_and_the_bus(run_dir):
    names = ("config.json", "metrics.jsonl", "train.rrd", "trials.rrd")
    names += ("actor.safetensors", "agent.safetensors")
    for name in (*names, "bus.blf", "bus.json"):
        assert (run_dir / name).is_file(), name
    # The default recipe keeps its validated actor, and the last one beside it.
    expected = (*names, "actor-last.safetensors", "bus.blf", "bus.json", "checkpoints")
    saved = json.loads((run_dir / "config.json").read_text())
    assert saved["train"]["keep_actor"] == "validated"
    assert sorted(p.name for p in run_dir.iterdir()) == sorted(expected)
    link = saved["link"]
    assert link["ecd"]["training_format"] == "float16" and link["ecd"]["weight_period_s"] == 2.0
    assert link["dsp"]["on_heartbeat_loss"] == "stop" and link["dsp"]["noise_seed"] == 2
    (line,) = [json.loads(t) for t in (run_dir / "metrics.jsonl").read_text().splitlines()]
    bus = line["bus"]
    assert line["steps"] == 150 and 0.03 < bus["load"] < 1 and bus["actor_version"] >= 1
    assert 0 < bus["dsp_compute_mean_us"] <= bus["dsp_compute_max_us"]  # wall time: load-bound
    assert bus["dropped_frames"] == 0 and bus["lost_transitions"] == 0


def test_an_integral_run_sends_its_i_with_every_state_and_its_log_reads_it(run_dir):
    assert json.loads((run_dir / "config.json").read_text())["control"]["observation"] == "integral"
    sent = collections.Counter(frame.arbitration_id for frame in can.LogReader(run_dir / "bus.blf"))
    assert sent[0x105] == sent[0x100] > 2 * 150  # DspIntegral beside each DspMeasured
    recording = read_recording(run_dir / "bus.blf")
    assert np.isfinite(recording.x_error_integral_m_s).all()


def test_the_run_recording_holds_the_bus_series_beside_the_training_steps(run_dir):
    rows, times_s = {}, {}
    for chunk in RrdReader(run_dir / "train.rrd").stream():
        batch = chunk.to_record_batch()
        if not chunk.is_static and "sim_time" in batch.schema.names:
            rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
            sim_time = batch.column("sim_time").to_numpy() / np.timedelta64(1, "s")
            times_s.setdefault(chunk.entity_path, []).extend(sim_time)
    assert rows["/train/plant/x_m"] == 150
    ticks = rows["/can/dsp/mode"]
    assert ticks > 150
    assert all(rows[f"/can/{name}"] == ticks for name in TICK_SERIES)
    assert rows["/can/bus/load"] >= ticks // 50 and rows["/can/weights/transfer_s"] >= 1
    # One timeline: the start-up before the first actor is negative, the deployment after the end.
    can_s, train_s = times_s["/can/dsp/mode"], times_s["/train/plant/x_m"]
    assert min(can_s) < 0 < min(train_s) and max(can_s) > max(train_s) == pytest.approx(3.0)


def test_the_bus_log_is_marked_as_simulated_beside_it(run_dir):
    metadata = json.loads((run_dir / "bus.json").read_text())
    assert metadata["synthetic"] is True and metadata["files"] == ["bus.blf"]
    assert metadata["made_by"].startswith("python -m twin.train --model short_rod --seed 2")
    assert "--link can" in metadata["made_by"]
    assert metadata["model"] == "short_rod" and metadata["seed"] == 2
    link = json.loads((run_dir / "config.json").read_text())["link"]
    assert metadata["link"] == link
    recording = read_recording(run_dir / "bus.blf")
    assert recording.info.synthetic and recording.info.metadata == metadata


def test_every_frame_of_the_blf_reads_back_and_decodes_with_the_dbc(run_dir):
    frames = list(can.LogReader(run_dir / "bus.blf"))
    assert len(frames) > 5 * 150
    names = set()
    for frame in frames:
        assert not frame.is_extended_id
        protocol.DATABASE.decode_message(frame.arbitration_id, frame.data)  # as any reader would
        names.add(protocol.decode(frame)[0])  # and the E2E CRC holds where there is one
    assert names == {m.name for m in protocol.DATABASE.messages} - {
        "WeightsNack",
        "EcdCommand",
    }  # training has no excite mode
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


def test_faults_from_the_command_line_lose_frames_and_show_in_the_log(tmp_path):
    out = tmp_path / "faulty"
    faults = ["--faults", "drop=0.05", "--faults", "seed=3"]
    once = ["--dsp", "step_frame_copies=1"]  # so that steps go missing from the log
    train.main([*SHORT, *faults, *once, "--out", str(out)])
    assert json.loads((out / "config.json").read_text())["link"]["faults"]["drop"] == 0.05
    (line,) = [json.loads(t) for t in (out / "metrics.jsonl").read_text().splitlines()]
    assert line["bus"]["dropped_frames"] > 0 and line["bus"]["lost_transitions"] > 0
    assert 0 < line["bus"]["delivery_mean_s"] < 0.5  # the small actor's sets, some NACKed
    assert line["bus"]["weights"]["blocks_resent"] > 0
    assert read_recording(out / "bus.blf").missing.any()  # the DSP's lost frames

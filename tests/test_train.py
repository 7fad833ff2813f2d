"""The trainer's CLI: outputs, the rerun recording, and exact resume."""

import json
import shutil

import numpy as np
import pytest
from rerun.chunk import RrdReader
from safetensors.numpy import load_file

from twin import train, training_log

SHORT = ["--minutes", "0.1", "--eval-every", "0.05", "--checkpoint-every", "0.05"]
SHORT += ["--eval-seconds", "2", "--no-progress"]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    train.main(["--model", "short_rod", "--seed", "3", "--out", str(out), *SHORT])
    return out


def test_a_run_writes_every_output(run_dir):
    for name in (
        "config.json",
        "metrics.jsonl",
        "train.rrd",
        "actor.safetensors",
        "agent.safetensors",
    ):
        assert (run_dir / name).is_file(), name
    assert sorted(p.name for p in (run_dir / "checkpoints").iterdir()) == [
        "step-0000150",
        "step-0000300",
    ]
    assert not list(run_dir.glob("**/.partial*")) and not list(run_dir.glob("*.partial"))
    config = json.loads((run_dir / "config.json").read_text())
    assert config["agent"]["total_steps"] == 300 and config["agent"]["seed"] == 3
    assert config["control"]["x_safe_m"] == 0.17
    (line,) = [json.loads(text) for text in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert line["steps"] == 300 and line["minute"] == pytest.approx(0.1)
    assert set(line["region_share"]) == {"A", "B", "C"}
    assert line["eval"]["swing_up_time_s"] is None or line["eval"]["swing_up_time_s"] >= 0


def test_the_recording_holds_the_logged_series(run_dir):
    rows = {}
    for chunk in RrdReader(run_dir / "train.rrd").stream():
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        if "Scalars:scalars" in batch.schema.names:
            rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + batch.num_rows
    for name in training_log.STEP_SERIES:
        assert rows[f"/train/{name}"] == 300, name
    assert rows["/minute/critic_loss"] == 1
    assert rows["/eval/at_0006s/theta_rad"] == 101  # 2 s trial: reset + 100 steps


def test_resume_continues_bit_identically(run_dir, tmp_path):
    resumed = tmp_path / "resumed"
    shutil.copytree(run_dir, resumed)
    shutil.rmtree(resumed / "checkpoints" / "step-0000300")
    for name in ("actor.safetensors", "agent.safetensors", "train.rrd", "metrics.jsonl"):
        (resumed / name).unlink()
    train.main(["--resume", str(resumed), "--no-progress"])
    expected, found = (
        load_file(run_dir / "agent.safetensors"),
        load_file(resumed / "agent.safetensors"),
    )
    assert expected.keys() == found.keys()
    for name in expected:
        np.testing.assert_array_equal(found[name], expected[name], err_msg=name)

    def deterministic(path):
        lines = [json.loads(t) for t in (path / "metrics.jsonl").read_text().splitlines()]
        return [{k: v for k, v in line.items() if k != "steps_per_s"} for line in lines]

    assert deterministic(resumed) == deterministic(run_dir)


def test_bad_arguments_are_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="unknown model 'middle_rod'"):
        train.main(["--model", "middle_rod", "--out", str(tmp_path / "x"), *SHORT])
    with pytest.raises(SystemExit, match="unknown --agent field"):
        train.main(["--agent", "learning_rate=1", "--out", str(tmp_path / "y"), *SHORT])
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        train.main(["--resume", str(tmp_path)])

"""python -m eval.compare: the replay error, the rerun recording and the figure it writes."""

import json

import numpy as np
import pytest
from rerun.chunk import RrdReader

from eval import compare
from eval.make_recording import SyntheticRig, make_recording, true_parameters
from twin import identify
from twin.can.bus_log import RecordingError
from twin.excitation import Excitation

EXCITATION = Excitation(pulse_pause_s=1.5, chirp_s=4.0, decay_s=3.0)


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("compare") / "synthetic-compare.asc"
    rig = SyntheticRig(parameters=true_parameters("long_rod"))
    seconds = len(EXCITATION.commands(0.02)) * 0.02
    make_recording(rig, [path], seconds=seconds, excitation=EXCITATION, epoch_s=0.0)
    return path


def entities(path) -> set[str]:
    return {str(chunk.entity_path) for chunk in RrdReader(path).stream()}


def test_compare_writes_metrics_rerun_and_figure(recording, tmp_path):
    metrics = compare.main([str(recording), "--model", "long_rod", "--out", str(tmp_path)])
    assert {p.name for p in tmp_path.iterdir()} == {"metrics.json", "compare.rrd", "compare.png"}
    assert json.loads((tmp_path / "metrics.json").read_text()) == json.loads(json.dumps(metrics))
    assert metrics["synthetic"] and metrics["mode"] == "open"
    assert metrics["error"]["theta_rms_rad"] > 0.01  # the nominal model is not this rig
    written = entities(tmp_path / "compare.rrd")
    for root in ("recorded", "twin"):
        assert {f"/{root}/x_m", f"/{root}/theta_from_hanging_rad"} <= written
        assert {f"/rig/{root}/cart", f"/rig/{root}/cart/pole/weight"} <= written
    assert {"/error/theta_rad", "/error/x_m"} <= written


def test_compare_with_the_true_model_is_near_zero(recording, tmp_path):
    model = identify.write_model(
        "long_rod", true_parameters("long_rod"), tmp_path / "true_rig.xml", [str(recording)]
    )
    metrics = compare.main([str(recording), "--model", str(model), "--out", str(tmp_path / "c")])
    assert metrics["plant"]["latency_s"] == pytest.approx(0.008)
    assert metrics["plant"]["theta_offset_rad"] == pytest.approx(0.015)
    assert metrics["error"]["theta_rms_rad"] < 2e-3 and metrics["error"]["x_rms_m"] < 2e-4
    assert np.isfinite(metrics["error"]["theta_rms_window_rad"]).all()


def test_closed_loop_needs_an_actor_in_the_log(recording, tmp_path, capsys):
    with pytest.raises(RecordingError, match="no actor runs in this recording"):
        compare.compare(recording, "long_rod", mode="closed")
    with pytest.raises(SystemExit) as stop:
        compare.main([str(recording), "--mode", "closed", "--out", str(tmp_path)])
    assert stop.value.code == 2 and "no actor runs" in capsys.readouterr().err


def test_closed_loop_replay_of_a_can_training_run(tmp_path):
    """A `--link can` training run's bus.blf: four actor versions come over the bus, the DSP
    explores with them in train mode; the replay reproduces the run with the weights and the
    exploration noise read from the log."""
    from twin import train

    run = tmp_path / "run"
    small = ["--agent", "actor_hidden=[16,16]", "--agent", "critic_hidden=[32,32]"]
    train.main(
        [
            *("--config", "report"),  # the nominal rig, as the replay's model
            "--minutes",
            "0.1",
            "--eval-seconds",
            "1",
            "--no-progress",
            "--link",
            "can",
            *small,
            "--out",
            str(run),
        ]
    )
    out = tmp_path / "compare"
    args = [str(run / "bus.blf"), "--mode", "closed", "--agent-config", str(run / "config.json")]
    metrics = compare.main([*args, "--out", str(out)])
    assert metrics["mode"] == "closed"
    assert metrics["error"]["theta_rms_rad"] < 5e-3 and metrics["error"]["x_rms_m"] < 1e-3

"""eval.rollout writes its three outputs; policies resolve by path and name."""

import json

import pytest
from rerun.chunk import RrdReader

from agents.config import DDPGConfig
from agents.ddpg import DDPG
from eval import rollout
from eval.policies import make_policy


@pytest.fixture(scope="module")
def actor_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("actor") / "untrained.safetensors"
    DDPG(DDPGConfig(seed=1)).save_actor(path)
    return path


def test_rollout_writes_metrics_png_and_recording(actor_path, tmp_path):
    out = tmp_path / "rollout"
    args = ["--policy", str(actor_path), "--model", "short_rod", "--seconds", "3"]
    metrics = rollout.main([*args, "--out", str(out)])
    assert json.loads((out / "metrics.json").read_text()) == metrics
    assert metrics["seconds"] == pytest.approx(3.0) and metrics["model"] == "short_rod"
    assert (out / "timeseries.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    entities = {chunk.entity_path for chunk in RrdReader(out / "rollout.rrd").stream()}
    assert {"/rig/cart", "/rig/cart/pole", "/rig/rail", "/series/theta_rad"} <= entities


def test_a_rollout_with_x_ref_steps_and_no_safeguards(tmp_path):
    out = tmp_path / "steps"
    args = ["--policy", "energy_lqr", "--model", "long_rod", "--seconds", "1.2"]
    metrics = rollout.main(
        [*args, "--x-ref-steps", "0:0,1:0.05", "--no-safeguards", "--out", str(out)]
    )
    assert metrics["x_ref_schedule"] == [[0.0, 0.0], [1.0, 0.05]]
    assert metrics["safeguards_on"] is False
    (step,) = metrics["x_ref_steps"]
    assert (step["t_s"], step["from_m"], step["to_m"]) == (1.0, 0.0, 0.05)
    assert not step["pole_up"]  # still swinging up at 1 s
    assert metrics["safeguards"]["position"]["activations"] == 0
    entities = {chunk.entity_path for chunk in RrdReader(out / "rollout.rrd").stream()}
    assert "/series/x_ref_m" in entities


def test_unknown_policy_lists_what_is_known(tmp_path):
    with pytest.raises(ValueError, match="unknown policy 'nobody'.*reference controllers"):
        make_policy("nobody", "long_rod")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        make_policy(tmp_path / "missing.safetensors", "long_rod")

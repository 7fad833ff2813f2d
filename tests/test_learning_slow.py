"""Slow: a short training run of the ``fast`` recipe from scratch still learns to swing up and
hold (-m slow)."""

import json

import pytest

from twin import train


@pytest.mark.slow
def test_a_short_run_learns_to_swing_the_short_rod_up(tmp_path):
    out = tmp_path / "run"
    args = ["--config", "fast", "--model", "short_rod", "--seed", "0", "--minutes", "8"]
    args += ["--no-progress"]
    train.main([*args, "--out", str(out)])
    lines = [json.loads(text) for text in (out / "metrics.jsonl").read_text().splitlines()]
    final = lines[-1]["eval"]
    assert final["held"], final
    assert lines[-1]["mean_reward"] > lines[0]["mean_reward"]

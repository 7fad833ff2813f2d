"""eval.study --backend ray: the same agents, the same study, as the local worker processes."""

import json

from eval import study

TINY = ["--models", "short_rod", "--seeds", "2", "--minutes", "0.05"]
TINY += ["--train-arg=--eval-seconds=1"]


def test_a_study_on_ray_is_the_study_of_the_local_workers(local_ray, tmp_path):
    on_ray = study.main([*TINY, "--backend", "ray", "--out", str(tmp_path / "ray")])
    local = study.main([*TINY, "--workers", "2", "--out", str(tmp_path / "local")])
    assert on_ray == local
    assert [a["run"] for a in on_ray["agents"]] == ["short_rod-seed0", "short_rod-seed1"]
    assert on_ray["agents"][0]["mean_reward"] != on_ray["agents"][1]["mean_reward"]
    assert json.loads((tmp_path / "ray" / "study.json").read_text()) == on_ray
    assert (tmp_path / "ray" / "short_rod-seed1" / "agent.safetensors").is_file()

"""eval.robustness: seeded rigs give the same table; a rig far outside the box fails."""

import json

from eval import robustness


def test_the_same_seed_gives_the_same_rigs_and_table(tmp_path):
    def run(name, seed):
        out = tmp_path / name
        argv = ["--policy", "energy_lqr", "--model", "short_rod", "--rigs", "3", "--seed"]
        robustness.main([*argv, str(seed), "--seconds", "2", "--out", str(out), "--no-progress"])
        assert (out / "robustness.png").is_file()
        return json.loads((out / "robustness.json").read_text())

    first, again, other = run("a", 1), run("b", 1), run("c", 2)
    assert first["rigs"] == again["rigs"] and first["table"] == again["table"]
    assert len(first["rigs"]) == 3 and first["rigs"] != other["rigs"]
    assert set(first["rigs"][0]["values"]) == {r["parameter"] for r in first["box"]["ranges"]}


def test_a_rig_far_outside_the_box_shows_up_as_not_held_and_is_written_as_a_model(tmp_path):
    nominal, late = {}, {"servo_delay_s": 0.3}
    metrics = robustness.evaluate("energy_lqr", "long_rod", [nominal, late], seconds=14, workers=2)
    assert [m["held"] for m in metrics] == [True, False]
    result = {"model": "long_rod", "seed": 0, "box": {"name": "test"}}
    result["rigs"] = [
        {"variant": v, "metrics": m} for v, m in zip([nominal, late], metrics, strict=True)
    ]
    (written,) = robustness.write_rigs_not_held(result, tmp_path)
    assert written == tmp_path / "rig-01.xml"
    again = robustness.evaluate("energy_lqr", str(written), [{}], seconds=14, workers=1)
    assert again == metrics[1:]  # the written model is the rig that failed
    table = robustness.summary_table(metrics)
    assert table["held"] == 1 and table["held_share"] == 0.5
    assert table["swing_up_time_s"]["median"] == metrics[0]["swing_up_time_s"]


def test_a_fitted_box_draws_around_identifys_fit(tmp_path):
    fit = {"values": {"servo_delay_s": 0.01}, "sigmas": {"servo_delay_s": 0.001}}
    (tmp_path / "identify.json").write_text(json.dumps({"fit": fit}))
    out = tmp_path / "out"
    argv = ["--policy", "long_rod", "--box", f"fitted:{tmp_path}", "--rigs", "4", "--seconds", "1"]
    result = robustness.main([*argv, "--out", str(out), "--no-progress", "--workers", "1"])
    delays = [rig["values"]["servo_delay_s"] for rig in result["rigs"]]
    assert all(0.007 <= delay <= 0.013 for delay in delays) and len(set(delays)) == 4
    assert [rig["variant"]["servo_delay_s"] for rig in result["rigs"]] == delays

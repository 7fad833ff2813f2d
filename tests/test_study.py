"""eval.study's summary of finished agents: the success table, on fabricated summaries, and
the reruns of a final actor with and without the safeguards."""

import dataclasses
import json
from pathlib import Path

import pytest

from agents.config import DDPGConfig
from agents.ddpg import DDPG
from eval import study
from twin.config import ControlConfig
from twin.trainer import TrainConfig


def final(position=0, angular_speed=0, rms=None, to_x_ref=None, held=True, swing_up=2.0, pump=None):
    """A final trial's metrics; ``pump``: (region_a_time_s, half_swings_to_region_a,
    half_swings_to_swing_up)."""
    region_a_s, half_swings, to_up = pump or (None, None, None)
    return {
        "held": held,
        "swing_up_time_s": swing_up,
        "region_a_time_s": region_a_s,
        "half_swings_to_region_a": half_swings,
        "half_swings_to_swing_up": to_up,
        "safeguards": {
            "position": {"activations": position, "active_s": 0.1 * position},
            "angular_speed": {"activations": angular_speed, "active_s": 0.0},
        },
        "rms_x_error_m": rms,
        "time_to_x_ref_s": to_x_ref,
    }


def step(settling_time_s=None, pole_up=True):
    return {"t_s": 12.0, "to_m": 0.1, "settling_time_s": settling_time_s, "pole_up": pole_up}


def agent(model, swing_up, held, trial, unguarded, x_ref_step):
    return {
        "model": model,
        "swing_up_time_s": swing_up,
        "held": held,
        "final_trial": trial,
        "final_trial_without_safeguards": unguarded,
        "x_ref_step": x_ref_step,
    }


AGENTS = [
    agent(
        "long_rod",
        3.0,
        True,
        final(1, 0, 0.01, 9.0, pump=(2.5, 5, 5)),
        final(held=False),
        step(2.5),
    ),
    agent(
        "long_rod", 5.0, True, final(0, 0, 0.03, 4.5, pump=(2.0, 4, 6)), final(held=True), step(3.5)
    ),
    agent(
        "long_rod",
        9.0,
        False,
        final(3, 2, 0.06, pump=(3.1, 6, 7)),
        final(held=False),
        step(1.0, False),
    ),
    agent("short_rod", None, False, final(2, 1, None, None, held=False), final(held=False), step()),
]


def test_the_table_has_medians_of_guards_tracking_and_the_unguarded_trials():
    long_rod, short_rod = study.success_table(AGENTS)
    assert long_rod == {
        "model": "long_rod",
        "agents": 3,
        "swung_up": 3,
        "held": 2,
        "median_swing_up_time_s": 4.0,  # of the held ones
        "median_region_a_time_s": 2.5,  # of all that got there
        "median_half_swings_to_region_a": 5.0,
        "median_half_swings_to_swing_up": 6.0,  # the second agent's swing into A fell back
        "median_safeguard_activations": {"position": 1.0, "angular_speed": 0.0},
        "share_without_safeguard_use": pytest.approx(1 / 3),
        "median_rms_x_error_m": 0.03,
        "at_x_ref": 1,  # 2.5 s after the swing-up; 7 s is too late
        "median_time_to_x_ref_after_swing_up_s": 4.75,  # of those that reached it
        "held_without_safeguards": 1,
        "x_ref_steps_followed": 1,  # 3.5 s is too slow, and a pole that fell does not count
        "median_x_ref_step_settling_time_s": 2.5,
    }
    assert short_rod["median_swing_up_time_s"] is None
    assert (
        short_rod["median_region_a_time_s"]
        is short_rod["median_half_swings_to_region_a"]
        is short_rod["median_half_swings_to_swing_up"]
        is None
    )
    assert short_rod["median_rms_x_error_m"] is None
    assert short_rod["median_time_to_x_ref_after_swing_up_s"] is None and not short_rod["at_x_ref"]
    assert short_rod["share_without_safeguard_use"] == 0.0
    json.dumps([long_rod, short_rod])  # study.json takes it as it is


def test_a_step_trial_that_ended_before_its_step_is_a_step_not_followed():
    ended = agent("short_rod", None, False, final(held=False), final(held=False), None)
    (row,) = study.success_table([ended, {**ended, "x_ref_step": step(2.0)}])
    assert row["x_ref_steps_followed"] == 1 and row["median_x_ref_step_settling_time_s"] == 2.0


def test_the_printed_table_has_a_column_per_figure():
    header, long_rod, short_rod = study.table_text(study.success_table(AGENTS)).splitlines()
    assert header.split("  ")[0].strip() == "model"
    for name in ("swing-up [s]", "to A [s]", "half-swings", "to up", "guard x/ω", "guard-free"):
        assert name in header
    for name in ("RMS x [cm]", "to x_ref [s]"):
        assert name in header
    for name in ("x_ref ≤4 s", "step ≤3 s", "step [s]"):
        assert name in header
    assert long_rod.split()[:8] == ["long_rod", "3", "3", "2", "4.00", "2.50", "5.0", "6.0"]
    assert long_rod.split()[8:] == ["1.0/0.0", "33%", "3.0"] + [
        "1",
        "4.75",
        "1",
        "1",
        "2.50",
    ]
    assert short_rod.split()[4:] == [
        "-",
        "-",
        "-",
        "-",
        "2.0/1.0",
        "0%",
        "-",
        "0",
        "-",
        "0",
        "0",
        "-",
    ]
    assert len({len(line) for line in (header, long_rod, short_rod)}) == 1  # aligned


def untrained_run(tmp_path) -> Path:
    """A run folder whose actor is untrained: it drives into a safeguard."""
    run = tmp_path / "long_rod-seed0"
    run.mkdir()
    agent = DDPG(DDPGConfig(seed=4))
    agent.save_actor(run / "actor.safetensors")
    config = {
        "train": dataclasses.asdict(TrainConfig(eval_seconds=2.0)),
        "agent": json.loads(agent.config.to_json()),
        "control": dataclasses.asdict(ControlConfig(reward="guarded")),
    }
    (run / "config.json").write_text(json.dumps(config))
    return run


def test_a_final_actor_is_rerun_with_and_without_the_safeguards(tmp_path):
    trials = study.final_trials(untrained_run(tmp_path))
    guarded, unguarded = trials["final_trial"], trials["final_trial_without_safeguards"]
    assert guarded["seconds"] == pytest.approx(2.0)
    assert guarded["safeguards"]["position"]["activations"] == 1
    assert guarded["hard_limit_hits"] == 0
    assert all(v["activations"] == 0 for v in unguarded["safeguards"].values())
    assert unguarded["hard_limit_hits"] == 1  # without it the cart ends at the hard limit
    x_ref_step = trials["x_ref_step"]
    assert (x_ref_step["t_s"], x_ref_step["to_m"]) == (12.0, 0.1)
    assert x_ref_step["settling_time_s"] is None  # an untrained actor follows no step


def test_an_agent_is_judged_by_its_final_actor_not_by_the_trainers_last_trial(tmp_path):
    """With --keep-actor validated actor.safetensors need not be the actor of the trainer's
    last trial: here that trial swung up in 1.1 s, the saved actor is untrained."""
    run = untrained_run(tmp_path)
    line = {"minute": 1.0, "mean_reward": -0.1, "hard_limit_hits": 0}
    line["eval"] = {"minute": 1.0, "swing_up_time_s": 1.1, "held": True, "kept_minute": 0.5}
    (run / "metrics.jsonl").write_text(json.dumps(line) + "\n")
    summary = study.summarise(run)
    assert summary["swing_up_time_s"] is None and summary["held"] is False
    assert summary["trials"] == [line["eval"]]


def test_first_seed_moves_the_agents_seeds(tmp_path):
    """Seeds 100 and 101, as for tuning on seeds a reported study never uses."""
    tiny = ["--models", "short_rod", "--seeds", "2", "--minutes", "0.05", "--workers", "1"]
    found = study.main([*tiny, "--first-seed", "100", "--out", str(tmp_path)])
    assert [a["run"] for a in found["agents"]] == ["short_rod-seed100", "short_rod-seed101"]
    assert [a["seed"] for a in found["agents"]] == [100, 101]

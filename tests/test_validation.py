"""Validation trials and the actor a run keeps by them (twin.validation, --keep-actor)."""

import dataclasses
import json
import math

import numpy as np
import pytest
from safetensors.numpy import load_file

import twin
from agents.config import DDPGConfig
from agents.ddpg import DDPG
from agents.dense import named_views
from eval import bench
from eval.reference import REFERENCE_CONTROLLERS
from eval.rollout import rollout
from tests.test_train import SHORT, assert_resumes_bit_identically
from twin import train
from twin.config import ControlConfig
from twin.trainer import DirectSource, TrainConfig, Trainer
from twin.trial import swing_up_time_s
from twin.validation import MODEL, KeptActor, Validation, ValidationScore, tracks_x_ref
from twin.x_ref import X_REF_STEP, X_REF_STEP_TRIAL_S

INF = math.inf


def test_a_score_is_the_median_of_its_times_a_failure_counting_as_never():
    score = ValidationScore((1.2, INF, 1.0, 1.6, INF), ("x_ref", "safeguard"))
    assert score.median_s == 1.6 and score.failed == 2
    assert score.to_dict() == {
        "median_swing_up_time_s": 1.6,
        "failed": 2,
        "rigs": 5,
        "failed_by": {"safeguard": 1, "x_ref": 1},
    }
    most_failed = ValidationScore((1.0, INF, INF))
    assert math.isinf(most_failed.median_s)
    assert most_failed.to_dict()["median_swing_up_time_s"] is None


@pytest.mark.parametrize(
    ("times_s", "than_s", "expected"),
    [
        ((1.1, 1.2, 1.3), (1.6, 1.6, 1.6), True),  # a lower median
        ((1.6, 1.6, 1.6), (1.1, 1.2, 1.3), False),
        ((1.0, 1.2, INF), (1.1, 1.2, 1.3), False),  # as low a median, one failure more
        ((1.1, 1.2, 1.3), (1.0, 1.2, INF), True),
        ((1.0, 1.2, 1.4), (1.1, 1.2, 1.3), True),  # a tie: the later actor wins it
        ((INF, INF, 1.0), (INF, INF, INF), True),  # all but one failed beats all failed
    ],
)
def test_scores_compare_by_median_then_failures(times_s, than_s, expected):
    assert ValidationScore(times_s).at_least_as_good_as(ValidationScore(than_s)) is expected


def reference_validation(seed: int, rigs: int = 2) -> Validation:
    control = ControlConfig(observation="report")
    return Validation("short_rod", control, "default", rigs, 15.0, np.random.SeedSequence(seed))


def test_validation_rigs_are_the_boxs_draws_of_the_seed_and_not_the_model():
    def masses(validation):
        return [float(env.physics.model.body_mass.sum()) for env in validation.envs]

    first, again, other = (reference_validation(s, 3) for s in (5, 5, 6))
    nominal = float(twin.make_env("short_rod").physics.model.body_mass.sum())
    assert masses(first) == masses(again) != masses(other)
    assert len(set(masses(first))) == 3 and nominal not in masses(first)


def test_the_reference_swings_up_on_every_rig_and_doing_nothing_fails_on_all():
    validation = reference_validation(5)
    reference = REFERENCE_CONTROLLERS["energy_lqr"]("short_rod")
    swung = validation.score(reference)
    assert swung.failed == 0 and all(1.0 < t < 4.0 for t in swung.times_s)
    assert validation.score(reference) == swung  # noise-free trials: the same again
    idle = validation.score(lambda features: np.zeros(1))
    assert idle.failed == 2 and idle.failures == ("not_held", "not_held")


def test_validation_on_the_model_starts_each_trial_elsewhere_and_there_every_time():
    control = ControlConfig(observation="report")
    validation = Validation("short_rod", control, MODEL, 3, 2.0, np.random.SeedSequence(5))
    nominal = float(twin.make_env("short_rod").physics.model.body_mass.sum())
    assert all(env.physics.model.body_mass.sum() == nominal for env in validation.envs)
    seen = []

    def idle(features):
        seen.append(features.copy())
        return np.zeros(1)

    def first_observations():
        seen.clear()
        assert validation.score(idle).failed == 3
        return [seen[k] for k in (0, 100, 200)]  # 2 s trials: 100 steps each

    first = first_observations()
    assert not any(np.array_equal(a, b) for a, b in ((first[0], first[1]), (first[1], first[2])))
    again = first_observations()
    assert all(np.array_equal(a, b) for a, b in zip(first, again, strict=True))


def test_a_trial_in_which_a_safeguard_acts_fails():
    """Always full speed to one side: the position safeguard acts, and the pole never rises."""
    validation = reference_validation(5, 1)
    assert validation.score(lambda features: np.ones(1)).times_s == (INF,)


@pytest.fixture(scope="module")
def stepped_reference():
    """The reference's x_ref step trial on the short rod: swung up, at x_ref, the step followed."""
    trial, _ = rollout("energy_lqr", "short_rod", seconds=X_REF_STEP_TRIAL_S, x_ref_m=X_REF_STEP)
    swing_up_s, held = swing_up_time_s(trial.t_s, trial.theta_rad)
    assert held and swing_up_s < 3.0
    return trial, swing_up_s


def altered(trial, series: str, from_s: float, to_s: float, by: float):
    """``trial`` with ``by`` added to ``series`` over [from_s, to_s)."""
    values = getattr(trial, series).copy()
    values[(trial.t_s >= from_s) & (trial.t_s < to_s)] += by
    return dataclasses.replace(trial, **{series: values})


STEP_S = X_REF_STEP.times_s[1]


@pytest.mark.parametrize(
    ("series", "stretch_s", "by", "tracks"),
    [
        ("x_m", lambda up_s: (0, 0), 0.0, True),  # as it ran
        ("x_m", lambda up_s: (up_s, up_s + 3.9), 0.02, True),  # at x_ref 3.9 s after swing-up
        ("x_m", lambda up_s: (up_s, up_s + 4.1), 0.02, False),  # 4.1 s: late
        ("x_m", lambda up_s: (10.0, STEP_S), 0.015, False),  # off x_ref before the step
        ("x_m", lambda up_s: (STEP_S, STEP_S + 2.9), 0.02, True),  # step settled in 2.9 s
        ("x_m", lambda up_s: (STEP_S, STEP_S + 3.1), 0.02, False),  # in 3.1 s: late
        ("x_m", lambda up_s: (STEP_S, 99.0), 0.02, False),  # never settled
        ("theta_rad", lambda up_s: (17.0, 17.5), 0.25, False),  # the pole off upright
    ],
)
def test_tracking_is_at_x_ref_4_s_after_the_swing_up_and_the_step_settled_in_3_s(
    stepped_reference, series, stretch_s, by, tracks
):
    trial, swing_up_s = stepped_reference
    assert tracks_x_ref(altered(trial, series, *stretch_s(swing_up_s), by), swing_up_s) is tracks


def test_tracking_validation_fails_trials_that_hold_the_pole_beside_x_ref():
    """The reference tracks on the model (safeguards off: from these starts they act); made
    to believe the cart 2 cm short of where it is, it holds the pole 2 cm beside x_ref: the
    swing-up validation passes it, the tracking validation fails it."""
    control = ControlConfig(observation="report", safeguards=False)
    tracking, swing_up = (
        Validation("short_rod", control, MODEL, 3, 20.0, np.random.SeedSequence(2), trial)
        for trial in ("tracking", "swing_up")
    )
    assert tracking.seconds == X_REF_STEP_TRIAL_S
    reference = REFERENCE_CONTROLLERS["energy_lqr"]("short_rod")
    assert tracking.score(reference).failed == 0

    def beside(features):
        shifted = features.copy()
        shifted[0] -= 0.02 / control.x_max_m  # x_k / x_max
        shifted[7] += 0.02 / (2 * control.x_max_m)  # (x_ref - x_k) / (2 x_max)
        return reference(shifted)

    assert swing_up.score(beside).failed == 0
    assert tracking.score(beside).failures == ("x_ref",) * 3


def test_a_validated_run_keeps_the_actor_that_scored_best_and_the_last_beside_it(
    tmp_path, monkeypatch
):
    """Five evaluations scripted to score 2, 1.5, 1.5, 1.5 with a failure, and 3 s: the third
    (1.5 s, a tie won by the later; the fourth has a failure more) is kept, its weights
    actor.safetensors."""
    config = TrainConfig(
        model="short_rod",
        minutes=0.1,
        eval_every_minutes=0.02,
        eval_seconds=1.0,
        checkpoint_every_minutes=0.1,
        keep_actor="validated",
        validation_rigs=1,
    )
    agent = DDPG(DDPGConfig(batch_size=8, total_steps=300))
    trainer = Trainer(DirectSource(config, agent, ControlConfig()))
    scripted = iter([(2.0, 2.0, 2.0), (1.5,) * 3, (1.5,) * 3, (1.5, INF, 1.2), (3.0,) * 3])
    snapshots = []

    def score(policy):
        snapshots.append(agent.actor_snapshot())
        return ValidationScore(next(scripted))

    monkeypatch.setattr(trainer.validation, "score", score)
    trainer.run(tmp_path, progress=False)
    kept = [t["kept_minute"] for t in trainer.trials]
    assert kept == pytest.approx([0.02, 0.04, 0.06, 0.06, 0.06])
    assert not np.array_equal(snapshots[2], snapshots[4])
    sizes = agent.actor.sizes
    for name, snapshot in (("actor", snapshots[2]), ("actor-last", snapshots[4])):
        found = load_file(tmp_path / f"{name}.safetensors")
        for key, want in named_views("actor", sizes, snapshot).items():
            np.testing.assert_array_equal(found[key], want, err_msg=f"{name} {key}")
    (line,) = [json.loads(text) for text in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    expected = {"median_swing_up_time_s": 3.0, "failed": 0, "rigs": 3, "failed_by": {}}
    assert line["eval"]["validation"] == expected
    assert line["eval"]["kept_minute"] == pytest.approx(0.06)


def test_a_validated_run_resumes_bit_identically_and_keeps_the_same_actor(tmp_path, capsys):
    run_dir = tmp_path / "run"
    options = ["--keep-actor", "validated", "--validation-rigs", "1", "--model", "short_rod"]
    train.main(["--out", str(run_dir), "--seed", "4", *SHORT, *options])
    said = capsys.readouterr().out
    assert "actor.safetensors: the actor of minute " in said
    assert "the last is actor-last.safetensors" in said
    saved = json.loads((run_dir / "config.json").read_text())["train"]
    assert saved["keep_actor"] == "validated" and saved["validation_rigs"] == 1
    assert_resumes_bit_identically(run_dir, tmp_path, "step-0000300")
    resumed = tmp_path / "resumed"
    for name in ("actor.safetensors", "actor-last.safetensors"):
        expected, found = load_file(run_dir / name), load_file(resumed / name)
        for key in expected:
            np.testing.assert_array_equal(found[key], expected[key], err_msg=f"{name} {key}")


def test_a_run_that_keeps_its_last_actor_writes_no_actor_last(tmp_path):
    train.main(["--out", str(tmp_path), "--model", "short_rod", "--keep-actor", "last", *SHORT])
    assert not (tmp_path / "actor-last.safetensors").exists()


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (["--keep-actor", "best"], "argument --keep-actor: invalid choice: 'best'"),
        (["--validation-rigs", "0"], "argument --validation-rigs"),
        (["--validation-box", "nobox"], "--validation-box: unknown box 'nobox'; known: default"),
        (["--validation-trial", "step"], "argument --validation-trial: invalid choice: 'step'"),
    ],
)
def test_bad_validation_options_are_one_line_errors(options, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        train.main([*options, "--out", str(tmp_path / "z"), *SHORT])
    assert exit_.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "z").exists()


def test_the_config_refuses_an_unknown_choice_and_no_rigs():
    with pytest.raises(ValueError, match="keep_actor must be one of last, validated"):
        TrainConfig(keep_actor="best")
    with pytest.raises(ValueError, match="validation_rigs must be >= 1"):
        dataclasses.replace(TrainConfig(), validation_rigs=0)
    with pytest.raises(ValueError, match="validation_trial must be one of swing_up, tracking"):
        TrainConfig(validation_trial="step")


def test_the_validation_bench_times_a_run_keeping_each_actor(capsys):
    seconds = bench.bench_validation(0.05, 0.02, "short_rod", "fast_tracking")
    assert set(seconds) == {"last", "validated"} and all(s > 0 for s in seconds.values())
    said = capsys.readouterr().out
    assert said.count("actor.safetensors: the actor of minute ") == 1  # the validated run's
    assert "0.05 simulated min of short_rod (fast_tracking), a trial every 0.02 min" in said
    assert f"validated{seconds['validated']:>14.1f}" in said and "the validation adds " in said


@pytest.mark.parametrize(
    ("changes", "failure"),
    [
        ({}, None),
        ({"safeguard": 10.0}, "safeguard"),  # a safeguard acted once, at 10 s
        ({"x_m": 12.0}, "x_ref"),  # the cart 2 cm off x_ref from 12 s on: the step not followed
        ({"x_m": 12.0, "safeguard": 10.0}, "safeguard"),  # the earlier of the two judged
        ({"theta_rad": 0.0, "safeguard": 10.0}, "not_held"),  # the pole never up
        ({"hard_limit_hit": True, "safeguard": 10.0}, "hard_limit"),
    ],
)
def test_a_failed_trial_is_named_by_the_first_failure_judged(
    stepped_reference, monkeypatch, changes, failure
):
    trial, swing_up_s = stepped_reference
    for series, from_s in changes.items():
        if series == "hard_limit_hit":
            trial = dataclasses.replace(trial, hard_limit_hit=True)
        elif series == "safeguard":
            trial = altered(trial, "safeguard", from_s, from_s + 0.01, 1.0)
        else:
            trial = altered(trial, series, from_s, 99.0, {"x_m": 0.02, "theta_rad": 3.0}[series])
    monkeypatch.setattr("twin.validation.run_trial", lambda env, policy, seconds: trial)
    control = ControlConfig(observation="report")
    validation = Validation(
        "short_rod", control, MODEL, 1, 20.0, np.random.SeedSequence(0), "tracking"
    )
    score = validation.score(lambda features: np.zeros(1))
    assert score.failures == (() if failure is None else (failure,))
    assert score.times_s == ((swing_up_s,) if failure is None else (INF,))


def test_a_kept_actor_comes_back_from_its_state_with_why_its_trials_failed():
    score = ValidationScore((1.2, INF, 1.0), ("safeguard",))
    kept = KeptActor(3.5, score, np.arange(4.0))
    again = KeptActor.from_state(kept.to_state())
    assert (again.minute, again.score) == (3.5, score)
    np.testing.assert_array_equal(again.snapshot, kept.snapshot)
    older = {k: v for k, v in kept.to_state().items() if k != "failures"}  # before failures
    assert KeptActor.from_state(older).score == ValidationScore((1.2, INF, 1.0))

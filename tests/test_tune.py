"""eval.tune: tiny searches on local Ray, a resumed study, pruning, the best recipe's file."""

import json

import optuna
import pytest

from eval import tune
from twin import recipes, train
from twin.config import ControlConfig

TINY = ["--models", "short_rod", "--seeds", "1", "--minutes", "0.05", "--eval-every", "0.025"]
TINY += ["--eval-seconds", "1"]


def tiny(tmp_path, *options):
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    return [*TINY, "--storage", storage, "--out", str(tmp_path), *options]


def test_two_tiny_trials_then_a_resumed_study_continues_from_its_storage(
    local_ray, tmp_path, capsys
):
    study = tune.main(tiny(tmp_path, "--trials", "2", "--config", "tracking"))
    assert [t.state for t in study.trials] == [optuna.trial.TrialState.COMPLETE] * 2
    first = study.trials[0]
    assert sorted(first.intermediate_values) == [75, 150]  # each noise-free trial reported
    assert first.value == first.intermediate_values[150] and -0.01 <= first.value <= 1
    drawn = [t.params for t in study.trials]
    assert drawn[0] != drawn[1]
    out = tmp_path / "co3620"
    for name in ("best.json", "history.png", "parallel.png", "importances.png"):
        assert (out / name).is_file(), name
    run = out / "trial-0001" / "short_rod-seed100"
    assert (run / "agent.safetensors").is_file()
    saved = json.loads((run / "config.json").read_text())
    assert saved["control"]["gamma"] == saved["agent"]["gamma"] == drawn[1]["gamma"]
    assert saved["control"]["reward"] == "guarded_tracking"  # the base recipe's
    best = recipes.read(out / "best.json")
    assert best["train"]["minutes"] == 0.05
    assert best["control"] == recipes.named_or_read("tracking")["control"]
    assert best["agent"]["batch_size"] == study.best_params["batch_size"]
    parser = train.build_parser()  # twin.train takes it
    options = train.parse_args(parser, ["--config", str(out / "best.json")])
    _, agent, _ = train.configs(parser, options, ControlConfig())
    assert agent.updates_per_step == study.best_params["updates_per_step"]

    with pytest.raises(SystemExit) as refused:  # another base recipe: another study
        tune.main(tiny(tmp_path, "--trials", "1", "--config", "robust"))
    assert refused.value.code == 2 and "another --study-name" in capsys.readouterr().err
    resumed = tune.main(tiny(tmp_path, "--trials", "1", "--config", "tracking"))
    assert len(resumed.trials) == 3 and resumed.trials[2].state.is_finished()
    assert resumed.trials[2].params not in drawn


def test_a_trial_the_pruner_stops_ends_at_its_first_noise_free_trial(
    local_ray, tmp_path, monkeypatch
):
    monkeypatch.setattr(tune, "pruner", lambda: optuna.pruners.ThresholdPruner(lower=2.0))
    study = tune.main(tiny(tmp_path, "--trials", "1", "--first-seed", "7"))
    (pruned,) = study.trials
    assert pruned.state is optuna.trial.TrialState.PRUNED
    assert sorted(pruned.intermediate_values) == [75]
    run = tmp_path / "co3620" / "trial-0000" / "short_rod-seed7"
    assert (run / "config.json").is_file() and not (run / "agent.safetensors").exists()
    assert not (tmp_path / "co3620" / "best.json").exists()


def test_the_pruner_does_not_stop_a_trial_at_its_final_noise_free_trial(
    local_ray, tmp_path, monkeypatch
):
    monkeypatch.setattr(tune, "pruner", lambda: optuna.pruners.ThresholdPruner(lower=2.0))
    options = tiny(tmp_path, "--trials", "1")
    options[options.index("--eval-every") + 1] = "0.05"  # the only trial is the final one
    (trial,) = tune.main(options).trials
    assert trial.state is optuna.trial.TrialState.COMPLETE and sorted(
        trial.intermediate_values
    ) == [150]


def test_the_score_is_the_held_share_with_the_swing_up_time_as_tie_break():
    held = {"held": True, "swing_up_time_s": 2.0}
    lost = {"held": False, "swing_up_time_s": None}
    assert tune.score([held, lost], 10.0) == pytest.approx(0.5 - 0.01 * 0.6)
    faster = {"held": True, "swing_up_time_s": 1.0}
    assert (
        tune.score([faster, held], 10.0)
        > tune.score([held, held], 10.0)
        > tune.score([held, lost], 10.0)
    )


def test_every_drawn_field_is_a_recipe_field():
    for end in (0, -1):
        drawn = tune.space_end(end)
        recipe = tune.suggest(optuna.trial.FixedTrial(drawn), recipes.named_or_read("report"))
        assert recipes.checked(recipe, "the space") == recipe
        assert recipe["agent"]["updates_per_step"] == (2, 7)[end]
    assert recipe["agent"]["actor_lr_final"] == pytest.approx(recipe["agent"]["actor_lr_init"] / 10)


def test_the_drawn_fields_go_on_top_of_the_base_recipe_and_replace_its_own():
    base = recipes.named_or_read("tracking")
    recipe = tune.suggest(optuna.trial.FixedTrial(tune.space_end(0)), base)
    assert (
        recipe["control"] == base["control"] and recipe["control"]["reward"] == "guarded_tracking"
    )
    assert recipe["train"]["randomize"] == "default"  # the base's, not drawn
    assert recipe["agent"]["gamma"] == 0.95 != base["agent"]["gamma"]  # drawn, in its place
    assert base["agent"]["gamma"] == 0.98  # the base is left as it was


def test_only_the_fields_named_are_drawn_and_the_base_keeps_the_others():
    base = {"train": {"mirror": True}, "agent": {"updates_per_step": 4, "actor_lr_init": 1e-3}}
    base = recipes.checked(base, "a base")
    drawn = ("gamma", "critic_lr_init")
    params = tune.space_end(-1, drawn)
    assert params == {"gamma": 0.99, "critic_lr_init": 3e-3}
    recipe = tune.suggest(optuna.trial.FixedTrial(params), base, drawn)
    assert recipe["agent"] == {
        "updates_per_step": 4,  # the base's, not drawn
        "actor_lr_init": 1e-3,  # nor its final value set
        "gamma": 0.99,
        "critic_lr_init": 3e-3,
        "critic_lr_final": pytest.approx(3e-4),
    }
    assert recipe["train"] == {"mirror": True} and recipe["control"] == {}


def test_a_search_of_one_field_runs_the_base_first_draws_the_field_alone_and_keeps_that_setting(
    local_ray, tmp_path, capsys
):
    study = tune.main(tiny(tmp_path, "--trials", "1", "--config", "robust", "--draw", "kappa"))
    (trial,) = study.trials
    assert trial.state is optuna.trial.TrialState.COMPLETE and list(trial.params) == ["kappa"]
    assert trial.params == {"kappa": 0.15} and trial.user_attrs["base"]  # robust's own κ
    assert "the base recipe (robust): trial 0, complete, score" in capsys.readouterr().out
    best = recipes.read(tmp_path / "co3620" / "best.json")
    assert best["agent"] == {"gamma": 0.98, "kappa": trial.params["kappa"]}
    with pytest.raises(SystemExit) as refused:  # other fields drawn: another study
        tune.main(tiny(tmp_path, "--trials", "1", "--config", "robust", "--draw", "gamma"))
    assert refused.value.code == 2 and "another --study-name" in capsys.readouterr().err


def test_the_base_params_are_the_base_recipes_values_of_the_drawn_fields():
    fast = recipes.named_or_read("fast")
    params = tune.base_params(fast)
    assert set(params) == set(tune.NAMES)
    assert params["updates_per_step"] == 4 and params["n_step"] == 3 and params["mirror"] is True
    assert params["kappa"] == 0.15 and params["batch_size"] == 64  # DDPGConfig's defaults
    ran = tune.suggest(optuna.trial.FixedTrial(params), fast)
    assert all(tune._set_in(ran, s) == tune._set_in(fast, s) for s in recipes.SECTIONS)


@pytest.mark.parametrize(
    ("agent", "drawn"),
    [
        ({"updates_per_step": 1}, tune.NAMES),  # below SPACE's 2
        ({"batch_size": 100}, ("batch_size",)),  # not one of its choices
        ({"critic_lr_final": 1e-3}, ("critic_lr_init",)),  # a trial's final is a tenth
    ],
)
def test_no_trial_runs_a_base_recipe_outside_the_space(agent, drawn):
    base = {"train": {}, "agent": agent, "control": {}}
    assert tune.base_params(base, drawn) is None
    assert tune.base_params(base, ("kappa",)) == {"kappa": 0.15}  # kept, not drawn: it can


@pytest.mark.parametrize(
    ("agent", "named"),
    [
        ({"memory_size": 0}, "memory_size"),
        # the drawn penalty at its highest needs a bounded actor output
        ({"actor_output_bound": None}, "actor_preactivation_penalty"),
    ],
)
def test_a_base_recipe_twin_train_would_refuse_is_refused_before_any_trial(
    tmp_path, capsys, agent, named
):
    base = tmp_path / "base.json"
    base.write_text(json.dumps({"agent": agent}))
    with pytest.raises(SystemExit) as refused:
        tune.main(tiny(tmp_path, "--trials", "1", "--config", str(base)))
    error = capsys.readouterr().err
    assert refused.value.code == 2 and error.count("\n") == 1, error
    assert error.startswith("python -m eval.tune: error: --config") and named in error
    assert not (tmp_path / "study.db").exists()  # no study was opened


def test_a_trial_whose_runs_fail_is_told_failed_and_the_error_raised(local_ray, tmp_path):
    study = optuna.create_study(storage=f"sqlite:///{tmp_path / 's.db'}", direction="maximize")
    report = recipes.named_or_read("report")
    broken = tune.Settings(("no_such_model",), 1, 100, 0.05, 0.025, 1.0, report)  # main refuses it
    with pytest.raises(local_ray.exceptions.RayError):
        tune.search(study, broken, 1, tmp_path, local_ray)
    assert [t.state for t in study.trials] == [optuna.trial.TrialState.FAIL]


def test_a_search_that_names_no_base_searches_around_the_fast_recipe_not_the_default():
    assert tune.build_parser().parse_args([]).config == "fast" != recipes.DEFAULT

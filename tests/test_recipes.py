"""Recipe files (twin.recipes): twin.train --config FILE, its values beneath the options."""

import json

import pytest

from twin import recipes, train
from twin.cli import InputError
from twin.config import ControlConfig


def configs_of(argv):
    parser = train.build_parser()
    return train.configs(parser, train.parse_args(parser, argv), ControlConfig())


def test_a_recipe_sets_the_runs_defaults_and_the_options_override_them(tmp_path):
    path = tmp_path / "recipe.json"
    recipe = {
        "train": {"model": "short_rod", "minutes": 2, "bring_down_after_upright_s": 5.0},
        "agent": {"updates_per_step": 4, "kappa": 0.05, "actor_hidden": [16, 16]},
    }
    recipes.write(path, recipe)
    config, agent, _ = configs_of(["--config", str(path)])
    assert (config.model, config.minutes, config.bring_down_after_upright_s) == ("short_rod", 2, 5)
    assert (agent.updates_per_step, agent.kappa, agent.actor_hidden) == (4, 0.05, (16, 16))
    assert agent.total_steps == 6000  # set by the trainer from the recipe's minutes
    options = ["--config", str(path), "--minutes", "1", "--agent", "kappa=0.1"]
    config, agent, _ = configs_of(options)
    assert (config.minutes, config.model, agent.kappa, agent.updates_per_step) == (
        1,
        "short_rod",
        0.1,
        4,
    )
    assert configs_of([])[1] == configs_of(["--config", recipes.DEFAULT])[1]  # none carried over


@pytest.mark.parametrize("name", recipes.NAMED)
def test_each_named_recipe_is_a_recipe_and_sets_the_runs_defaults(name):
    recipe = recipes.NAMED[name]
    assert recipes.checked(recipe, name) == recipe
    parser = train.build_parser()
    control, config, agent, _ = train.new_run(parser, train.parse_args(parser, ["--config", name]))
    for section, made in {"control": control, "train": config, "agent": agent}.items():
        for field, value in recipe[section].items():
            assert getattr(made, field) == value


def test_the_report_recipe_is_the_reports_table_and_30_minutes():
    config, agent, _ = configs_of(["--config", "report"])
    assert (config.minutes, agent.updates_per_step, agent.n_step) == (30, 1, 1)
    assert (agent.critic_lr_init, agent.actor_lr_init, agent.batch_size) == (1e-3, 2.5e-3, 64)


def test_a_run_that_names_no_recipe_takes_the_validated_tracking_one():
    parser = train.build_parser()
    assert (
        train.new_run(parser, train.parse_args(parser, []))[:3]
        == (train.new_run(parser, train.parse_args(parser, ["--config", "validated_tracking"]))[:3])
    )


def test_a_parser_that_read_one_recipe_carries_none_of_it_into_the_next():
    parser = train.build_parser()
    train.parse_args(parser, ["--config", "fast"])
    args = train.parse_args(parser, ["--config", "report"])
    assert (args.minutes, args.mirror, args.randomize) == (30, False, None)


def test_the_fast_recipe_is_the_robust_one_in_3_minutes_with_its_three_levers():
    parser = train.build_parser()
    robust = ["--config", "robust", "--minutes", "3", "--mirror", "--checkpoint-every", "1"]
    robust += ["--agent", "updates_per_step=4", "--agent", "n_step=3"]
    assert (
        train.new_run(parser, train.parse_args(parser, ["--config", "fast"]))[:3]
        == (train.new_run(parser, train.parse_args(parser, robust))[:3])
    )


def test_a_recipe_that_is_neither_named_nor_a_file_names_both_kinds(tmp_path):
    with pytest.raises(InputError, match=r"neither a named recipe \(report.*\) nor a recipe file"):
        recipes.named_or_read(str(tmp_path / "nothing.json"))


def test_fine_tuning_scales_the_recipes_learning_rates_and_the_command_line_wins(tmp_path):
    path = tmp_path / "recipe.json"
    recipes.write(path, {"agent": {"actor_lr_init": 1e-3, "updates_per_step": 3}})
    prior = ["--init-from", "long_rod", "--config", str(path)]
    _, agent, _ = configs_of(prior)
    assert agent.actor_lr_init == pytest.approx(1e-3 * train.FINE_TUNING_LR_SCALE)
    assert (agent.updates_per_step, agent.ou_sigma_init) == (3, train.FINE_TUNING_SIGMA_INIT)
    _, agent, _ = configs_of([*prior, "--agent", "actor_lr_init=5e-4"])
    assert agent.actor_lr_init == 5e-4


def test_a_recipes_control_fields_set_the_runs_and_the_options_override_them(tmp_path):
    path = tmp_path / "recipe.json"
    control = {"reward": "guarded_tracking", "observation": "integral"}
    recipes.write(path, {"control": control, "agent": {"gamma": 0.98}})
    parser = train.build_parser()
    run = train.new_run(parser, train.parse_args(parser, ["--config", str(path)]))
    assert run[0] == ControlConfig(reward="guarded_tracking", observation="integral", gamma=0.98)
    assert run[2].obs_dim == 9  # the agent's input follows the recipe's observation
    options = ["--config", str(path), "--control", "reward=tracking"]
    assert train.new_run(parser, train.parse_args(parser, options))[0].reward == "tracking"
    default = train.new_run(parser, train.parse_args(parser, ["--config", recipes.DEFAULT]))
    assert train.new_run(parser, train.parse_args(parser, []))[0] == default[0]  # none carried


def test_a_recipes_gamma_is_the_rewards(tmp_path):
    path = tmp_path / "recipe.json"
    recipes.write(path, {"agent": {"gamma": 0.9}})
    parser = train.build_parser()
    assert (
        train.control_config(parser, train.parse_args(parser, ["--config", str(path)])).gamma == 0.9
    )


def test_a_recipe_is_written_whole_with_only_its_sections_that_set_fields(tmp_path):
    path = tmp_path / "recipe.json"
    recipes.write(path, {"train": {}, "agent": {"batch_size": 32}})
    assert json.loads(path.read_text()) == {"agent": {"batch_size": 32}}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["recipe.json"]
    with pytest.raises(InputError, match="unknown DDPGConfig field 'tau'"):
        recipes.write(path, {"agent": {"tau": 0.1}})
    assert json.loads(path.read_text()) == {"agent": {"batch_size": 32}}


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("{", "is not a recipe (JSON)"),
        ("[1]", "a recipe is a JSON object with sections train, agent, control"),
        ('{"plant": {}}', "unknown section 'plant'; allowed: train, agent, control"),
        ('{"control": {"gamma": 0.9}}', "ControlConfig.gamma is set by --agent gamma"),
        ('{"control": {"reward": 1}}', "control: ControlConfig.reward must be str, got 1"),
        ('{"agent": 3}', "section 'agent' must be an object of fields"),
        ('{"agent": {"tau": 1}}', "agent: unknown DDPGConfig field 'tau'; allowed: action_dim"),
        ('{"agent": {"seed": 1}}', "agent: DDPGConfig.seed is set by --seed, not by"),
        ('{"agent": {"batch_size": 6.5}}', "agent: DDPGConfig.batch_size must be int, got 6.5"),
        ('{"train": {"minutes": "x"}}', "train: TrainConfig.minutes must be float, got 'x'"),
    ],
)
def test_a_bad_recipe_is_named_with_what_is_wrong(tmp_path, text, message):
    path = tmp_path / "recipe.json"
    path.write_text(text)
    with pytest.raises(InputError, match="recipe.json") as error:
        recipes.read(path)
    assert message in str(error.value)


def test_the_tracking_recipe_is_the_robust_one_with_the_studied_control_options():
    parser = train.build_parser()
    studied = ["--config", "robust", "--control", "reward=guarded_tracking"]
    studied += ["--x-ref-practice", "0.1", "--control", "observation=integral"]
    named = train.new_run(parser, train.parse_args(parser, ["--config", "tracking"]))
    assert named == train.new_run(parser, train.parse_args(parser, studied))
    assert named[2].obs_dim == 9


def test_the_fast_tracking_recipe_is_the_fast_one_with_the_tracking_ones_options_in_10_minutes():
    parser = train.build_parser()
    studied = ["--config", "fast", "--minutes", "10", "--x-ref-practice", "0.1"]
    studied += ["--control", "reward=guarded_tracking", "--control", "observation=integral"]
    named = train.new_run(parser, train.parse_args(parser, ["--config", "fast_tracking"]))
    assert named == train.new_run(parser, train.parse_args(parser, studied))
    assert named[2].obs_dim == 9 and recipes.NAMED["fast"]["train"]["minutes"] == 3.0


def test_the_validated_tracking_recipe_is_the_studied_fast_tracking_command_line():
    parser = train.build_parser()
    studied = ["--config", "fast_tracking", "--minutes", "20", "--eval-every", "0.5"]
    studied += ["--keep-actor", "validated", "--validation-box", "model"]
    studied += ["--validation-trial", "tracking"]
    named = train.new_run(parser, train.parse_args(parser, ["--config", "validated_tracking"]))
    assert named == train.new_run(parser, train.parse_args(parser, studied))
    assert recipes.NAMED["fast_tracking"]["train"]["minutes"] == 10.0
    assert named[1].keep_actor == "validated" and named[1].validation_trial == "tracking"

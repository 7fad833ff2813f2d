"""The shipped policies' cards name a twin.train command that reproduces the run's config;
what does not load is not shipped."""

import dataclasses
import json
import shlex
import shutil

import numpy as np
import pytest
from safetensors.numpy import load_file

from agents.checkpoint import CheckpointError
from agents.config import DDPGConfig
from eval import ship
from eval.policies import policy_and_control
from eval.ship import train_command
from twin import actors, train
from twin.config import ControlConfig


def config_json(train_config, agent_config, control=ControlConfig()):
    return {
        "train": dataclasses.asdict(train_config),
        "agent": json.loads(agent_config.to_json()),
        "control": dataclasses.asdict(control),
    }


def test_a_report_recipe_run_is_the_plain_command_with_that_recipe():
    config = config_json(train.TrainConfig(seed=4), DDPGConfig(seed=4))
    expected = "python -m twin.train --config report --model long_rod --seed 4"
    assert train_command(config) == expected


def test_a_run_of_a_named_recipe_is_named_by_it_and_parses_back():
    train_config = train.TrainConfig(seed=3, randomize="default")
    agent_config = DDPGConfig(seed=3, gamma=0.98, n_step=2)
    command = train_command(config_json(train_config, agent_config))
    assert command == (
        "python -m twin.train --config robust --model long_rod --seed 3 --agent n_step=2"
    )
    parser = train.build_parser()
    args = train.parse_args(parser, shlex.split(command)[3:])
    _, config, agent, _ = train.new_run(parser, args)
    assert config == dataclasses.replace(train_config, model="long_rod")
    assert (agent.gamma, agent.n_step) == (0.98, 2)
    # Not all of the robust recipe: the report's, and what differs from it.
    other = train_command(config_json(train_config, DDPGConfig(seed=3)))
    assert (
        other
        == "python -m twin.train --config report --model long_rod --seed 3 --randomize default"
    )


def test_command_parses_back_to_the_same_config():
    train_config = train.TrainConfig(model="short_rod", seed=2, minutes=12.5)
    train_config = dataclasses.replace(
        train_config,
        bring_down_after_upright_s=0.0,
        x_ref_practice_m=0.05,
        restart_anywhere_share=0.25,
    )
    agent_config = DDPGConfig(seed=2, actor_output_bound=None, huber_critic_loss=True)
    words = shlex.split(train_command(config_json(train_config, agent_config)))
    assert words[:3] == ["python", "-m", "twin.train"]
    parser = train.build_parser()
    args = train.parse_args(parser, words[3:])
    assert args.config == "report" and args.recipe_agent == {}
    assert (args.model, args.seed, args.minutes, args.bring_down_after) == ("short_rod", 2, 12.5, 0)
    assert args.x_ref_practice == 0.05 and args.restart_anywhere == 0.25
    assert dict(args.agent) == {"actor_output_bound": None, "huber_critic_loss": True}


def test_a_run_older_than_a_train_field_is_named_as_if_it_had_the_default():
    config = config_json(train.TrainConfig(seed=4), DDPGConfig(seed=4))
    del config["train"]["restart_anywhere_share"]
    assert train_command(config) == "python -m twin.train --config report --model long_rod --seed 4"


def test_the_control_frameworks_changes_are_in_the_command_and_parse_back():
    """E.g. the any_rod policy's: the rod observation (its agent's obs_dim follows) and the
    agent's γ, which the control framework takes."""
    train_config = train.TrainConfig(seed=1, randomize="any_rod")
    control = ControlConfig(observation="rod", safeguards=False, gamma=0.98)
    agent_config = DDPGConfig(seed=1, gamma=0.98, obs_dim=9)
    command = train_command(config_json(train_config, agent_config, control))
    assert command == (
        "python -m twin.train --config report --model long_rod --seed 1 --randomize any_rod "
        "--agent gamma=0.98 --control observation=rod --control safeguards=False"
    )
    parser = train.build_parser()
    args = train.parse_args(parser, shlex.split(command)[3:])
    parsed_control, parsed_train, parsed_agent, _ = train.new_run(parser, args)
    assert parsed_control == control and parsed_train == train_config
    assert parsed_agent.obs_dim == 9


def test_an_actor_that_does_not_load_is_not_shipped(tmp_path, monkeypatch):
    monkeypatch.setattr(ship, "POLICIES_DIR", tmp_path / "policies")
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps(config_json(train.TrainConfig(), DDPGConfig())))
    for name in ("actor", "agent"):
        (run / f"{name}.safetensors").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable safetensors file"):
        ship.ship(run, "broken")
    assert not (tmp_path / "policies").exists()


@pytest.fixture
def policies(tmp_path, monkeypatch):
    """models/policies/ in ``tmp_path``, for shipping and for finding what was shipped."""
    policies = tmp_path / "policies"
    monkeypatch.setattr(ship, "POLICIES_DIR", policies)
    monkeypatch.setattr(actors, "POLICIES_DIR", policies)
    monkeypatch.setattr(actors, "SHIPPED_AGENTS_DIR", policies / actors.AGENTS_SUBDIR)
    return policies


def tiny_run(run, *options):
    """A finished three-second short-rod run of the ``fast`` recipe (its last actor kept) in
    ``run``, with twin.train's ``options``."""
    short = ["--config", "fast", "--minutes", "0.05", "--eval-seconds", "1", "--no-progress"]
    train.main(["--model", "short_rod", "--seed", "1", "--out", str(run), *short, *options])
    return run


def test_a_shipped_policy_brings_its_critic_to_fine_tuning_and_its_card_other_rods(
    tmp_path, policies
):
    run = tiny_run(tmp_path / "run")
    card = ship.ship(run, "tiny", seconds=1.0, also_on=("long_rod",))
    assert card["agent"] == "models/policies/agents/tiny.safetensors"
    assert set(card["metrics_also_on"]) == {"long_rod"}
    assert card["metrics_also_on"]["long_rod"]["seconds"] == card["metrics"]["seconds"] == 1.0
    for shipped, made in (("tiny.safetensors", "actor"), ("agents/tiny.safetensors", "agent")):
        assert (policies / shipped).read_bytes() == (run / f"{made}.safetensors").read_bytes()
    assert actors.actor_or_run_file("tiny") == policies / "agents" / "tiny.safetensors"
    assert actors.actor_file("tiny") == policies / "tiny.safetensors"  # the controller's
    fine_tuning = ["--config", "fast", "--model", "short_rod", "--init-from", "tiny"]
    args = train.parse_args(train.build_parser(), fine_tuning)
    _, _, agent_config, _ = train.new_run(train.build_parser(), args)
    assert agent_config.critic_warmup_steps == 0  # the critic came with it
    assert agent_config.critic_lr_init == pytest.approx(DDPGConfig().critic_lr_init * 0.1)


def test_a_validated_runs_shipped_agent_is_its_kept_actor_with_the_last_critic(tmp_path, policies):
    validating = ("--keep-actor", "validated", "--validation-rigs", "1", "--eval-every", "0.02")
    run = tiny_run(tmp_path / "run", *validating)
    other = tiny_run(tmp_path / "other", "--seed", "2")
    # As if an earlier actor had been kept: one that is not agent.safetensors' actor.
    shutil.copyfile(other / "actor.safetensors", run / "actor.safetensors")
    card = ship.ship(run, "tiny", seconds=1.0)
    assert card["agent_actor"] == "the validated actor, with the run's last critic"
    shipped = load_file(policies / "agents" / "tiny.safetensors")
    actor, last = load_file(run / "actor.safetensors"), load_file(run / "agent.safetensors")
    assert set(shipped) == set(last)
    for name, tensor in shipped.items():
        np.testing.assert_array_equal(tensor, (actor if name in actor else last)[name], name)
    assert any(not np.array_equal(actor[name], last[name]) for name in actor)


def test_a_tracking_run_is_named_by_its_recipe_and_parses_back():
    parser = train.build_parser()
    args = train.parse_args(parser, ["--config", "tracking", "--seed", "5"])
    control, train_config, agent_config, _ = train.new_run(parser, args)
    command = train_command(config_json(train_config, agent_config, control))
    assert command == "python -m twin.train --config tracking --model long_rod --seed 5"


def test_a_shipped_integral_policy_is_given_its_observation_by_its_card(tmp_path, policies):
    run = tiny_run(tmp_path / "run", "--control", "observation=integral")
    card = ship.ship(run, "tiny", seconds=1.0)
    assert card["control"]["observation"] == "integral"
    assert card["metrics_without_safeguards"]["seconds"] <= 1.0
    assert card["x_ref_step"] is None or card["x_ref_step"]["to_m"] == 0.1
    assert policy_and_control("tiny", "short_rod")[1].observation == "integral"
    (policies / "tiny.json").unlink()  # without the card, the first of the nine-wide
    assert policy_and_control("tiny", "short_rod")[1].observation == "rod"

"""The shipped policies' cards name a twin.train command that reproduces the run's config;
what does not load is not shipped."""

import dataclasses
import json
import shlex

import pytest

from agents.checkpoint import CheckpointError
from agents.config import DDPGConfig
from eval import ship
from eval.ship import train_command
from twin import train
from twin.config import ControlConfig


def config_json(train_config, agent_config):
    return {
        "train": dataclasses.asdict(train_config),
        "agent": json.loads(agent_config.to_json()),
        "control": dataclasses.asdict(ControlConfig()),
    }


def test_a_report_recipe_run_is_the_plain_command_with_that_recipe():
    config = config_json(train.TrainConfig(seed=4), DDPGConfig(seed=4))
    expected = "python -m twin.train --config report --model long_rod --seed 4"
    assert train_command(config) == expected


def test_command_parses_back_to_the_same_config():
    train_config = train.TrainConfig(model="short_rod", seed=2, minutes=12.5)
    train_config = dataclasses.replace(train_config, bring_down_after_upright_s=0.0)
    agent_config = DDPGConfig(seed=2, actor_output_bound=None, huber_critic_loss=True)
    words = shlex.split(train_command(config_json(train_config, agent_config)))
    assert words[:3] == ["python", "-m", "twin.train"]
    parser = train.build_parser()
    args = train.parse_args(parser, words[3:])
    assert args.config == "report" and args.recipe_agent == {}
    assert (args.model, args.seed, args.minutes, args.bring_down_after) == ("short_rod", 2, 12.5, 0)
    assert dict(args.agent) == {"actor_output_bound": None, "huber_critic_loss": True}


def test_an_actor_that_does_not_load_is_not_shipped(tmp_path, monkeypatch):
    monkeypatch.setattr(ship, "POLICIES_DIR", tmp_path / "policies")
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps(config_json(train.TrainConfig(), DDPGConfig())))
    (run / "actor.safetensors").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable safetensors file"):
        ship.ship(run, "broken")
    assert not (tmp_path / "policies").exists()

"""The twin is symmetric under ControlConfig.mirror_signs, which mirrored replay relies on
(twin.train --mirror, agents.memory): the mirrored commands from hanging rest at the mirrored
x_ref give the mirrored observations, the same rewards and the same safeguards."""

import numpy as np
import pytest

import twin
from twin import train
from twin.config import OBSERVATIONS, ControlConfig
from twin.reward import REWARDS, Region
from twin.safeguard import Safeguard

STEPS = 1500  # 30 s of pumping near the long pole's 0.92 Hz, with noise


def commands(seed: int) -> np.ndarray:
    t_s = np.arange(STEPS) * 0.02
    noise = np.random.default_rng(seed).normal(0, 0.5, STEPS)
    return 1.2 * np.sign(np.sin(2 * np.pi * 0.92 * t_s)) + noise


@pytest.mark.parametrize(
    "observation, reward",
    [
        ("report", "report"),
        ("rod", "guard_gap"),
        ("integral", "tracking"),
        ("report", "guarded"),
        ("integral", "guarded_tracking"),
        ("integral", "guarded_tracking_energy"),
    ],
)
def test_mirrored_commands_give_mirrored_observations_and_equal_rewards(observation, reward):
    config = ControlConfig(observation=observation, reward=reward)
    envs = [
        twin.make_env("long_rod", config=config, x_ref_m=side * 0.05, time_limit_s=float("inf"))
        for side in (1, -1)
    ]
    for env in envs:
        env.reset()
    signs = np.array(config.mirror_signs)
    seen_regions, seen_guards, last_features = set(), set(), []
    for a in commands(seed=1):
        step, mirror = envs[0].step(np.array([a])), envs[1].step(np.array([-a]))
        np.testing.assert_allclose(
            mirror.observation["features"], signs * step.observation["features"], atol=1e-12
        )
        assert mirror.reward == pytest.approx(step.reward, abs=1e-12)
        assert mirror.observation["safeguard"] == step.observation["safeguard"]
        seen_regions.add(int(step.observation["region"]))
        seen_guards.add(int(step.observation["safeguard"]))
        last_features.append(step.observation["features"][-1])
    # The run went through every region and a safeguard, so all of them were compared.
    assert seen_regions == set(Region) and Safeguard.POSITION in seen_guards
    assert np.count_nonzero(last_features) > 0  # the ninth feature (rod, integral) took part


def test_the_rewards_compared_are_all_of_them_and_each_observation_has_its_signs():
    rewards = {"report", "guard_gap", "tracking", "guarded", "guarded_tracking"}
    rewards.add("guarded_tracking_energy")
    assert set(REWARDS) == rewards  # a new reward: add it to the comparison above
    for name, width in OBSERVATIONS.items():
        assert len(ControlConfig(observation=name).mirror_signs) == width


@pytest.mark.parametrize("observation", sorted(OBSERVATIONS))
def test_twin_train_mirror_gives_the_agent_the_observations_signs(observation):
    parser = train.build_parser()
    argv = ["--mirror", "--control", f"observation={observation}"]
    _, config, agent, _ = train.new_run(parser, train.parse_args(parser, argv))
    assert (
        config.mirror and agent.mirror_signs == ControlConfig(observation=observation).mirror_signs
    )
    for plain_argv in (["--config", "report"], ["--no-mirror"]):  # the default recipe mirrors
        _, plain_config, plain, _ = train.new_run(parser, train.parse_args(parser, plain_argv))
        assert not plain_config.mirror and plain.mirror_signs == ()


def test_a_recipe_turns_mirroring_on_and_the_command_line_off(tmp_path):
    recipe = tmp_path / "mirror.json"
    recipe.write_text('{"train": {"mirror": true}}')
    parser = train.build_parser()
    for argv, expected in (([], True), (["--no-mirror"], False)):
        args = train.parse_args(parser, ["--config", str(recipe), *argv])
        _, config, agent, _ = train.new_run(parser, args)
        assert config.mirror is expected and bool(agent.mirror_signs) is expected

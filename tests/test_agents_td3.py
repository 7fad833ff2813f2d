"""TD3's three parts as options of DDPG: each does what it says, and off changes nothing.

tests/test_agents_math.py compares whole updates with them against the autograd reference;
these check each part on its own terms, so that a part the reference also lacked would show.
"""

import dataclasses

import numpy as np
import pytest
import torch

from agents import DDPG, DDPGConfig
from agents.bench import VARIANTS, benchmark_updates
from agents.dense import glorot_uniform

SMALL = DDPGConfig(
    seed=6, actor_hidden=(16, 16), critic_hidden=(24, 24), batch_size=32, memory_size=200
)


def filled_agent(config: DDPGConfig) -> DDPG:
    agent = DDPG(config, torch.float64)
    rng = np.random.default_rng(7)
    for _ in range(200):
        obs, next_obs = rng.uniform(-1, 1, (2, config.obs_dim))
        agent.memory.add(obs, rng.uniform(-1.5, 1.5, 1), rng.normal(), next_obs)
    return agent


def values(net, x: np.ndarray) -> np.ndarray:
    """A network's outputs for the rows of x, on a pass of its own."""
    return net.batch_pass(torch.from_numpy(x)).forward().numpy().copy()


def params(agent: DDPG) -> dict[str, np.ndarray]:
    return {name: net.params.numpy().copy() for name, net in agent._networks().items()}


def test_with_the_options_off_the_init_and_the_seeds_are_as_before():
    """The actor and critic are the first two draws of the init seed, as before the options;
    a second critic is the third draw and leaves the rest (memory, OU noise) as it was."""
    twin = dataclasses.replace(SMALL, twin_critics=True)
    one, two = DDPG(SMALL, torch.float64), DDPG(twin, torch.float64)
    init_rng = np.random.default_rng(np.random.SeedSequence(SMALL.seed).spawn(3)[0])
    for net in (one.actor, one.critic):
        np.testing.assert_array_equal(net.params, glorot_uniform(net.sizes, init_rng))
    for name in ("actor", "critic", "target_actor", "target_critic"):
        np.testing.assert_array_equal(params(two)[name], params(one)[name], err_msg=name)
    np.testing.assert_array_equal(
        two.critics[1].params, glorot_uniform(SMALL.critic_sizes, init_rng)
    )
    np.testing.assert_array_equal(two.target_critics[1].params, two.critics[1].params)
    assert two.memory.get_state() == one.memory.get_state()
    assert two.noise.get_state() == one.noise.get_state()
    assert len(one.critics) == 1 and "critic2" not in one._networks()


def test_without_smoothing_the_target_noise_generator_is_not_drawn_from():
    agent = filled_agent(SMALL)
    before = agent.target_noise_rng.bit_generator.state
    agent.update(0)
    assert agent.target_noise_rng.bit_generator.state == before
    np.testing.assert_array_equal(agent._work.noise, 0.0)


def test_twin_critics_bootstrap_on_the_smaller_of_two_different_target_critics():
    config = dataclasses.replace(SMALL, twin_critics=True)
    agent = filled_agent(config)
    targets = [net.copy() for net in (agent.target_actor, *agent.target_critics)]
    agent.update(0)
    batch, memory = agent._work.batch_numpy, agent.memory
    next_obs = batch[:, memory.next_obs]
    next_input = np.hstack([next_obs, values(targets[0], next_obs)])
    q1, q2 = (values(net, next_input)[:, 0] for net in targets[1:])
    assert (q1 < q2).any() and (q2 < q1).any()  # the min takes rows of each
    bootstrap = config.gamma * batch[:, memory.discount]
    expected = batch[:, memory.reward] + bootstrap * np.minimum(q1, q2)
    np.testing.assert_allclose(agent._work.target, expected, rtol=0, atol=1e-14)
    # Both critics regress on that target: each moved, and differently.
    fresh = DDPG(config, torch.float64)
    for new, old in zip(agent.critics, fresh.critics, strict=True):
        assert not np.array_equal(new.params, old.params)
    assert agent.critic_adams[1].steps.item() == 1


@pytest.mark.parametrize("delay", [2, 3])
def test_a_delayed_actor_and_its_targets_step_every_delay_th_update_only(delay):
    agent = filled_agent(dataclasses.replace(SMALL, twin_critics=True, actor_delay=delay))
    moved_on = []
    for step in range(2 * delay):
        before = params(agent)
        info = agent.update(step)
        after = params(agent)
        moved = {name for name in after if not np.array_equal(after[name], before[name])}
        moved_on.append(moved)
        assert np.isfinite(info["actor_loss"])  # J_p is reported on every update
    everything = set(params(agent))
    critics_only = {"critic", "critic2"}
    expected = [critics_only] * (delay - 1) + [everything]
    assert moved_on == 2 * expected
    assert agent.actor_adam.steps.item() == 2 and agent.critic_adam.steps.item() == 2 * delay


def target_noise(config: DDPGConfig, updates: int) -> tuple[np.ndarray, np.ndarray]:
    """(ε̃ as added, ã' minus p̃(o')) of each row of `updates` updates."""
    agent = filled_agent(config)
    noise, offset = [], []
    for step in range(updates):
        target_actor = agent.target_actor.copy()
        agent.update(step)
        work = agent._work
        next_obs = work.batch_numpy[:, agent.memory.next_obs]
        noise.append(work.noise.numpy().copy())
        offset.append(work.next_input_action.numpy() - values(target_actor, next_obs))
    return np.concatenate(noise)[:, 0], np.concatenate(offset)[:, 0]


def test_the_target_noise_is_gaussian_of_sigma_in_action_units():
    config = dataclasses.replace(SMALL, target_noise_sigma=0.1, target_noise_clip=1.0)
    noise, offset = target_noise(dataclasses.replace(config, actor_output_bound=None), 60)
    assert noise.std() == pytest.approx(0.1, rel=0.05) and abs(noise.mean()) < 0.01
    assert np.abs(noise).max() < 1.0  # 10 σ̃: nothing clipped
    np.testing.assert_allclose(offset, noise, rtol=0, atol=1e-14)  # ã' = p̃(o') + ε̃


def test_the_target_noise_is_clipped_to_c_and_the_action_to_the_bound():
    config = dataclasses.replace(SMALL, target_noise_sigma=2.0, target_noise_clip=0.5)
    noise, offset = target_noise(dataclasses.replace(config, actor_output_bound=None), 10)
    assert np.abs(noise).max() == 0.5 and (np.abs(noise) == 0.5).mean() > 0.7
    np.testing.assert_allclose(offset, noise, rtol=0, atol=1e-14)

    config = dataclasses.replace(config, target_noise_clip=3.0, actor_output_bound=0.2)
    agent = filled_agent(config)
    agent.update(0)
    action = agent._work.next_input_action.numpy()
    assert np.abs(action).max() == 0.2 and (np.abs(action) == 0.2).mean() > 0.5
    assert np.abs(agent._work.noise.numpy()).max() > 0.5  # the action clip, not the noise's


def test_the_bench_times_each_part_beside_the_baseline(capsys):
    results = benchmark_updates(3, 1, dataclasses.replace(SMALL, batch_size=8))
    assert results["option_updates_per_s"].keys() == VARIANTS.keys()
    assert all(rate > 0 for rate in results["option_updates_per_s"].values())
    printed = capsys.readouterr().out
    assert all(f"    {name} " in printed for name in VARIANTS)

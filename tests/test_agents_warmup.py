"""The critic warm-up: in the first control steps only the critics learn, the actor (and so
its target) stays as it started; afterwards both learn as without it."""

import dataclasses

import numpy as np
import pytest
import torch

from agents import DDPG, DDPGConfig

SMALL = DDPGConfig(
    seed=3,
    actor_hidden=(16, 16),
    critic_hidden=(24, 24),
    batch_size=32,
    memory_size=300,
    critic_warmup_steps=10,
)


def agent_with_memory(config: DDPGConfig) -> DDPG:
    agent = DDPG(config, torch.float64)
    rng = np.random.default_rng(1)
    for _ in range(300):
        obs, next_obs = rng.uniform(-1, 1, (2, config.obs_dim))
        agent.memory.add(obs, rng.uniform(-1.5, 1.5, 1), rng.uniform(-0.05, 0.05), next_obs)
    return agent


def snapshot(agent: DDPG) -> dict[str, torch.Tensor]:
    return {"actor": agent.actor.params.clone(), "critic": agent.critic.params.clone()}


def test_only_the_critic_learns_during_the_warm_up_then_the_actor_too():
    agent = agent_with_memory(SMALL)
    start = snapshot(agent)
    for step in range(10):
        agent.train_step(step)
    warmed = snapshot(agent)
    assert torch.equal(warmed["actor"], start["actor"])
    assert torch.equal(agent.target_actor.params, start["actor"])
    assert not torch.equal(warmed["critic"], start["critic"])
    agent.train_step(10)
    assert not torch.equal(agent.actor.params, start["actor"])


def test_its_critic_learns_as_an_agent_whose_actor_does_not_learn():
    """During the warm-up the critic's updates are those of an agent with a fixed actor: here
    one whose actor's learning rate is (nearly) zero."""
    warming = agent_with_memory(SMALL)
    frozen = agent_with_memory(
        dataclasses.replace(
            SMALL, critic_warmup_steps=0, actor_lr_init=1e-300, actor_lr_final=1e-300
        )
    )
    for step in range(10):
        warming.train_step(step)
        frozen.train_step(step)
    torch.testing.assert_close(warming.critic.params, frozen.critic.params, rtol=0, atol=1e-12)


def test_off_by_default_and_validated():
    assert DDPGConfig().critic_warmup_steps == 0
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="critic_warmup_steps"):
            DDPGConfig(critic_warmup_steps=bad)

"""The actor's pre-activation penalty λ·mean(u²): it pulls a saturated actor off the bound,
and it is validated and off by default.

tests/test_agents_math.py compares updates with it against the autograd reference.
"""

import dataclasses

import numpy as np
import pytest
import torch

from agents import DDPG, DDPGConfig
from agents.mlp import MLP

SMALL = DDPGConfig(
    seed=6,
    actor_hidden=(16, 16),
    critic_hidden=(24, 24),
    batch_size=32,
    memory_size=200,
    actor_lr_init=1e-2,
    actor_lr_final=1e-2,
)


def saturated_agent(penalty: float) -> DDPG:
    """An agent with a zero-reward memory whose actor's output-layer bias is +10 (u ≈ 10)."""
    agent = DDPG(dataclasses.replace(SMALL, actor_preactivation_penalty=penalty), torch.float64)
    rng = np.random.default_rng(7)
    for _ in range(200):
        obs, next_obs = rng.uniform(-1, 1, (2, SMALL.obs_dim))
        agent.memory.add(obs, rng.uniform(-1.5, 1.5, 1), 0.0, next_obs)
    agent.actor.biases[-1].fill_(10.0)
    return agent


@pytest.mark.parametrize("penalty", [0.0, 1.0])
def test_the_penalty_pulls_a_saturated_actor_off_the_bound(penalty):
    agent = saturated_agent(penalty)
    obs = agent.memory.data[:, agent.memory.obs].copy()
    # The actor's layers with a linear output: u itself, on the actor's current weights.
    pre_tanh = MLP(agent.actor.sizes, SMALL.leaky_alpha, None, agent.actor.params)
    pre_tanh_pass = pre_tanh.batch_pass(torch.from_numpy(obs))
    start = pre_tanh_pass.forward().abs().mean().item()
    assert start > 9
    for step in range(25):
        agent.update(step)
    end = pre_tanh_pass.forward().abs().mean().item()
    if penalty > 0:
        assert end < start / 2
    else:  # tanh's gradient vanishes at u ≈ 10: the actor stays at the bound
        assert end > 0.95 * start
        assert agent.act_batch(obs).min() > 1.5 - 1e-6


def test_off_by_default_and_no_pre_activation_is_kept():
    assert DDPGConfig().actor_preactivation_penalty == 0.0
    assert DDPG(SMALL)._work.actor.u is None
    penalised = DDPG(dataclasses.replace(SMALL, actor_preactivation_penalty=0.1))
    assert penalised._work.actor.u is not None
    assert penalised._work.target_actor.u is None  # the target actor is not penalised


@pytest.mark.parametrize("value", [-0.1, float("nan"), True, "0.1"])
def test_a_bad_penalty_is_refused(value):
    with pytest.raises(ValueError, match=r"actor_preactivation_penalty must be >= 0"):
        DDPGConfig(actor_preactivation_penalty=value)


def test_a_penalty_needs_a_bounded_actor():
    with pytest.raises(ValueError, match=r"actor_preactivation_penalty.*actor_output_bound=None"):
        DDPGConfig(actor_preactivation_penalty=0.1, actor_output_bound=None)
    DDPGConfig(actor_preactivation_penalty=0.0, actor_output_bound=None)

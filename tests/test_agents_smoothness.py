"""The actor's smoothness penalty λ_T·mean ‖p̂(o) − p̂(o')‖² (CAPS's temporal term): it stops a
policy that flips its action between successive observations, and it is validated and off by
default.

tests/test_agents_math.py compares updates with it against the autograd reference.
"""

import dataclasses

import numpy as np
import pytest
import torch

from agents import DDPG, DDPGConfig
from tests.test_agents_penalty import SMALL  # a small agent whose actor learns fast


def flipping_agent(penalty: float) -> tuple[DDPG, np.ndarray, np.ndarray]:
    """An agent whose memory pairs each observation with its negative as the successor, and
    whose actor starts odd (no biases), so that it flips its action from o to o'; with a
    zero reward the critic gives the actor no reason to act either way."""
    agent = DDPG(dataclasses.replace(SMALL, actor_smoothness_penalty=penalty), torch.float64)
    rng = np.random.default_rng(7)
    obs = rng.uniform(-1, 1, (200, SMALL.obs_dim))
    for o in obs:
        agent.memory.add(o, rng.uniform(-1.5, 1.5, 1), 0.0, -o)
    for bias in agent.actor.biases:
        bias.zero_()
    agent.actor.weights[-1].mul_(20.0)  # a large, flipping action
    return agent, obs, -obs


def mean_change(agent: DDPG, obs: np.ndarray, next_obs: np.ndarray) -> float:
    return float(np.abs(agent.act_batch(obs) - agent.act_batch(next_obs)).mean())


@pytest.mark.parametrize("penalty", [0.0, 1.0])
def test_the_penalty_stops_an_actor_flipping_its_action_between_successive_steps(penalty):
    agent, obs, next_obs = flipping_agent(penalty)
    before = mean_change(agent, obs, next_obs)
    assert before > 1.0
    for step in range(300):
        agent.update(step)
    after = mean_change(agent, obs, next_obs)
    if penalty:
        assert after < 0.2 * before
    else:
        assert after > 0.5 * before


def test_the_penalty_is_off_by_default_and_refused_below_zero():
    assert DDPGConfig().actor_smoothness_penalty == 0.0
    with pytest.raises(ValueError, match="actor_smoothness_penalty must be >= 0"):
        DDPGConfig(actor_smoothness_penalty=-0.1)

"""The demonstrations' memory and their Q-filtered behaviour cloning (DDPGConfig's
demonstration_rows and demonstration_bc_weight): where a demonstrated transition is stored,
how a batch is drawn, what the cloning does to the actor, and a resume with them.

tests/test_agents_math.py compares updates with them against the autograd reference.
"""

import dataclasses

import numpy as np
import pytest
import torch
from safetensors.numpy import load_file

from agents import DDPG, DDPGConfig
from agents.memory import DEMONSTRATION_MEMORY_SIZE
from tests.test_agents_checkpoint import OBS, assert_same_state
from tests.test_agents_penalty import SMALL  # a small agent whose actor learns fast

SHOWN = dataclasses.replace(SMALL, demonstration_rows=8)


def agent_with(config: DDPGConfig, demonstrated_action: float, reward_of=lambda a: 0.0):
    """An agent whose memory holds 200 transitions of random actions, and whose demonstrations'
    memory 100 of ``demonstrated_action``, each rewarded ``reward_of(action)``."""
    agent = DDPG(config, torch.float64)
    rng = np.random.default_rng(2)
    for k, o in enumerate(rng.uniform(-1, 1, (300, config.obs_dim))):
        shown = k % 3 == 0
        action = np.array([demonstrated_action if shown else rng.uniform(-1.5, 1.5)])
        agent.remember(o, action, reward_of(action[0]), o, demonstrated=shown)
    return agent


def demonstrated_observations(agent: DDPG) -> np.ndarray:
    shown = agent.demonstrations
    return shown.data[: shown.size, shown.obs]


def test_a_demonstrated_transition_goes_to_the_demonstrations_memory_if_there_is_one():
    agent = agent_with(SHOWN, 1.0)
    assert len(agent.demonstrations) == 100 and len(agent.memory) == 200
    assert agent.demonstrations.capacity == DEMONSTRATION_MEMORY_SIZE
    assert (agent.demonstrations.data[:100, agent.demonstrations.action] == 1.0).all()
    plain = agent_with(SMALL, 1.0)  # the last 200 of the 300, demonstrated or not
    assert plain.demonstrations is None and len(plain.memory) == 200
    assert (plain.memory.data[:, plain.memory.action] == 1.0).sum() in (66, 67)


def test_a_batch_takes_its_last_rows_from_the_demonstrations_once_they_hold_any():
    agent = agent_with(SHOWN, 1.0, reward_of=lambda a: 5.0 if a == 1.0 else -1.0)
    agent.update(0)
    batch = agent._work.batch_numpy
    rewards = batch[:, agent.memory.reward]
    assert (rewards[-8:] == 5.0).all() and (rewards[:-8] == -1.0).all()
    fresh = DDPG(SHOWN, torch.float64)
    for o in OBS:
        fresh.remember(o, np.array([0.3]), -1.0, o)
    fresh.update(0)
    assert fresh._work.demonstrated == 0
    assert (fresh._work.batch_numpy[:, fresh.memory.reward] == -1.0).all()


@pytest.mark.parametrize("weight", [0.0, 5.0])
def test_cloning_draws_the_actor_to_the_demonstrated_action_where_the_critic_has_no_view(weight):
    """All rewards 0: the critic gives the actor no reason to act either way, the cloning does."""
    config = dataclasses.replace(SHOWN, demonstration_bc_weight=weight)
    agent = agent_with(config, 1.0)
    for step in range(300):
        agent.update(step)
    actions = agent.act_batch(demonstrated_observations(agent))
    if weight:
        assert np.abs(actions - 1.0).mean() < 0.1
    else:
        assert np.abs(actions - 1.0).mean() > 0.3


def test_the_q_filter_leaves_out_a_demonstrated_action_the_critic_rates_below_the_actors():
    """Rewards that rate a = -1 best, and demonstrations of a = +1: once the critic has learnt
    so, the filter stops the cloning, and the actor goes where the critic says."""
    config = dataclasses.replace(SHOWN, demonstration_bc_weight=5.0, gamma=0.5)
    agent = agent_with(config, 1.0, reward_of=lambda a: -((a + 1.0) ** 2))
    for step in range(600):
        agent.update(step)
    actions = agent.act_batch(demonstrated_observations(agent))
    assert np.mean(actions) < -0.5


def test_resume_with_demonstrations_continues_bit_identically(tmp_path):
    agent = agent_with(dataclasses.replace(SHOWN, demonstration_bc_weight=1.0), 1.0)
    for step in range(20):
        agent.update(step)
    path = tmp_path / "state.safetensors"
    agent.save_training_state(path)
    assert load_file(path)["demonstrations.data"].shape[0] == DEMONSTRATION_MEMORY_SIZE
    resumed = DDPG.load_training_state(path)
    for a in (agent, resumed):
        for step in range(20, 40):
            a.update(step)
    assert_same_state(agent, resumed)
    np.testing.assert_array_equal(resumed.demonstrations.data, agent.demonstrations.data)
    assert resumed.demonstrations.get_state() == agent.demonstrations.get_state()


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"demonstration_rows": 64}, r"demonstration_rows must be an int in \[0, batch_size"),
        ({"demonstration_rows": -1}, "demonstration_rows must be an int in"),
        ({"demonstration_rows": 8, "priority_exponent": 0.6}, "not combined"),
        ({"demonstration_bc_weight": 1.0}, "demonstration_bc_weight must be 0 without"),
        ({"demonstration_rows": 8, "demonstration_bc_weight": -1.0}, "must be >= 0"),
    ],
)
def test_bad_demonstration_options_are_refused(fields, message):
    assert DDPGConfig().demonstration_rows == 0 and DDPGConfig().demonstration_bc_weight == 0
    with pytest.raises(ValueError, match=message):
        DDPGConfig(**fields)

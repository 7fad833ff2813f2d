"""DDPG learns on problems whose answers are known: a constant return, a fixed critic's arg max."""

import numpy as np
import pytest
import torch

from agents import DDPG, DDPGConfig
from agents.adam import FlatAdam

SMALL = {"actor_hidden": (32, 32), "critic_hidden": (64, 64), "memory_size": 2000}


def critic_values(agent: DDPG, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
    x = torch.from_numpy(np.hstack([obs, actions]).astype(np.float32))
    critic_pass = agent.critic.batch_pass(x)
    return critic_pass.forward()[:, 0].numpy().copy()


@pytest.mark.parametrize(("discount", "expected"), [(1.0, -0.05 / (1 - 0.95)), (0.0, -0.05)])
def test_the_critic_learns_a_constant_return(discount, expected):
    """With r = -0.05 in every transition, q = r/(1-γ) = -1 everywhere; with d = 0, q = r.

    The actor is frozen: a learning actor would seek actions where the critic over-estimates
    (DDPG's maximisation bias) and shift the fixed point; this checks the critic's regression.
    """
    frozen_actor = {"actor_lr_init": 1e-12, "actor_lr_final": 1e-12}
    agent = DDPG(DDPGConfig(seed=1, total_steps=1500, **frozen_actor, **SMALL))
    rng = np.random.default_rng(0)
    for _ in range(2000):
        obs, next_obs = rng.uniform(-1, 1, (2, 8))
        agent.memory.add(obs, rng.uniform(-1, 1, 1), -0.05, next_obs, discount)
    for step in range(1500):
        agent.update(step)
    q = critic_values(agent, *np.split(rng.uniform(-1, 1, (500, 9)), [8], axis=1))
    assert q.mean() == pytest.approx(expected, rel=0.02, abs=0.002)
    assert q.std() < 0.025


def test_the_actor_moves_to_the_arg_max_of_a_fixed_quadratic_critic():
    """Fit the critic to q = -(a - c(o))² with c(o) = 0.8·o_0, freeze it, train the actor."""
    agent = DDPG(DDPGConfig(seed=2, critic_lr_init=1e-12, critic_lr_final=1e-12, **SMALL))
    rng = np.random.default_rng(0)
    obs = rng.uniform(-1, 1, (256, 8))
    actions = rng.uniform(-1.5, 1.5, (256, 1))
    best = 0.8 * obs[:, :1]
    x = torch.from_numpy(np.hstack([obs, actions]).astype(np.float32))
    critic_pass = agent.critic.batch_pass(x, len(x))
    adam = FlatAdam(agent.critic.params, agent.critic.grad)
    target = torch.from_numpy(-((actions - best) ** 2).astype(np.float32))
    for _ in range(1500):  # least squares with the hand-written backward pass
        critic_pass.grad_output.copy_((critic_pass.forward() - target) * (2 / len(x)))
        critic_pass.backward()
        adam.step(3e-3)
    assert np.abs(critic_pass.forward().numpy() - target.numpy()).mean() < 0.05
    agent.target_critic.params.copy_(agent.critic.params)

    for o in obs:
        agent.memory.add(o, np.zeros(1), 0.0, o)
    before = np.abs(agent.act_batch(obs) - best).mean()
    for step in range(600):
        agent.update(step)
    after = np.abs(agent.act_batch(obs) - best).mean()
    assert before > 0.3 and after < 0.1, (before, after)

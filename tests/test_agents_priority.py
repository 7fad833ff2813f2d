"""Prioritised replay (agents.memory, DDPGConfig.priority_exponent) against plain formulas.

Whole updates with it are compared with agents.reference in tests/test_agents_math.py; exact
resume in tests/test_agents_checkpoint.py.
"""

import copy

import numpy as np
import pytest
import torch

from agents import DDPG, DDPGConfig
from agents.memory import PRIORITY_EPS, ReplayMemory
from agents.reference import AutogradDDPG
from tests.test_agents_math import filled_agent

ALPHA = 0.6


def memory_with_errors(td_errors: np.ndarray, capacity: int = 100) -> ReplayMemory:
    """A prioritized memory of len(td_errors) rows whose TD errors were reported."""
    memory = ReplayMemory(capacity, obs_dim=3, action_dim=1, seed=5, priority_exponent=ALPHA)
    for k in range(len(td_errors)):
        memory.add(np.full(3, k), np.array([k]), float(k), np.full(3, k + 1.0))
    memory.update_priorities(np.arange(len(td_errors)), td_errors)
    return memory


def test_rows_are_drawn_with_probability_proportional_to_priority_to_the_alpha():
    td_errors = np.array([0.0, 0.5, -1.0, 2.0, -4.0, 0.1])
    memory = memory_with_errors(td_errors)
    rewards = np.concatenate(
        [memory.sample_prioritized(64, 0.4)[0][:, memory.reward] for _ in range(1000)]
    )
    counts = np.bincount(rewards.astype(int), minlength=len(td_errors))
    assert len(counts) == len(td_errors)  # nothing from the unfilled rows
    priorities = (np.abs(td_errors) + PRIORITY_EPS) ** ALPHA
    np.testing.assert_allclose(counts / len(rewards), priorities / priorities.sum(), atol=0.006)


def test_the_draw_and_the_weights_equal_a_plain_loop():
    """The same uniform numbers, the rows found by walking the running sum row by row, and
    w_i = (N·P(i))^-β / max_j (N·P(j))^-β."""
    td_errors = np.random.default_rng(1).normal(size=40)
    memory = memory_with_errors(td_errors)
    uniforms = copy.deepcopy(memory._rng).random(256)
    _, rows, weights = memory.sample_prioritized(256, importance_exponent=0.7)
    priorities = memory.priorities[:40]
    total = priorities.sum()
    expected_rows = []
    for u in uniforms * total:
        row, running = 0, priorities[0]
        while running <= u:
            row += 1
            running += priorities[row]
        expected_rows.append(row)
    np.testing.assert_array_equal(rows, expected_rows)
    n_p = 40 * priorities / total
    np.testing.assert_allclose(weights, n_p[rows] ** -0.7 / (n_p**-0.7).max(), rtol=1e-12)
    assert weights.max() <= 1 and weights.min() < 0.5


def test_a_new_row_gets_the_largest_priority_seen():
    memory = memory_with_errors(np.array([0.2, 3.0, 0.1]))
    memory.update_priorities(np.array([1]), np.array([0.5]))  # 3.0 stays the largest seen
    memory.add(np.zeros(3), np.zeros(1), 0.0, np.zeros(3))
    assert memory.max_priority == pytest.approx(3.0 + PRIORITY_EPS)
    assert memory.priorities[3] == pytest.approx((3.0 + PRIORITY_EPS) ** ALPHA)
    assert memory.priorities[1] == pytest.approx((0.5 + PRIORITY_EPS) ** ALPHA)


def test_an_overwritten_row_forgets_its_priority():
    memory = memory_with_errors(np.array([5.0, 0.1, 0.1]), capacity=3)
    memory.update_priorities(np.array([0]), np.array([0.2]))
    memory.add(np.zeros(3), np.zeros(1), 0.0, np.zeros(3))  # overwrites row 0
    assert memory.priorities[0] == pytest.approx(memory.max_priority**ALPHA)


def test_a_uniform_memory_refuses_the_prioritized_calls():
    memory = ReplayMemory(10, obs_dim=3, action_dim=1, seed=0)
    memory.add(np.zeros(3), np.zeros(1), 0.0, np.zeros(3))
    with pytest.raises(ValueError, match="priority_exponent is 0"):
        memory.sample_prioritized(4, 0.4)
    with pytest.raises(ValueError, match="priority_exponent is 0"):
        memory.update_priorities(np.array([0]), np.array([1.0]))
    with pytest.raises(ValueError, match="priorities are given if and only if"):
        memory.set_state(memory.data, memory.get_state(), np.zeros(10))


def test_the_agent_gives_critic_1s_errors_before_its_step_as_priorities():
    agent = filled_agent(DDPGConfig(seed=2, priority_exponent=ALPHA, twin_critics=True))
    before = agent.memory.priorities.copy()
    agent.update(0)
    work = agent._work
    changed = np.flatnonzero(agent.memory.priorities != before)
    assert set(changed) <= set(work.rows) and len(changed) > 0.9 * len(set(work.rows))
    last = {row: k for k, row in enumerate(work.rows)}  # a row drawn twice keeps its last δ
    errors = work.td_errors[0].numpy()[[last[row] for row in changed]]
    np.testing.assert_allclose(
        agent.memory.priorities[changed], (np.abs(errors) + PRIORITY_EPS) ** ALPHA, rtol=1e-6
    )


def test_updates_with_priorities_follow_the_reference_and_differ_from_uniform_ones():
    """Beside the whole-update comparison: the priorities evolve as the reference's, and the
    weighted updates are not the uniform ones."""
    config = DDPGConfig(seed=4, priority_exponent=ALPHA)
    agent = filled_agent(config, torch.float64)
    reference = AutogradDDPG(agent)
    uniform = filled_agent(DDPGConfig(seed=4), torch.float64)
    for step in range(10):
        agent.update(step)
        reference.update(step)
        uniform.update(step)
    np.testing.assert_allclose(agent.memory.priorities, reference.memory.priorities, rtol=1e-9)
    assert len(np.unique(agent.memory.priorities[:300])) > 100
    assert not torch.allclose(agent.critic.params, uniform.critic.params)
    assert agent._work.weights.min() < 1


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("priority_exponent", -0.1, ">= 0"),
        ("importance_exponent_init", 1.5, r"in \[0, 1\]"),
        ("importance_exponent_init", float("nan"), r"in \[0, 1\]"),
    ],
)
def test_bad_priority_settings_are_named(field, value, message):
    with pytest.raises(ValueError, match=rf"DDPGConfig\.{field} must be {message}"):
        DDPGConfig(**{field: value})


def test_the_importance_exponent_rises_to_one_over_the_run():
    agent = DDPG(DDPGConfig(priority_exponent=ALPHA, importance_exponent_init=0.4, total_steps=100))
    assert [agent.importance_exponent(k) for k in (0, 50, 100, 200)] == pytest.approx(
        [0.4, 0.7, 1.0, 1.0]
    )

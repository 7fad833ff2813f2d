"""The n-step replay memory (agents.memory, DDPGConfig.n_step) against a plain loop."""

import numpy as np
import pytest

from agents import DDPG, DDPGConfig
from agents.memory import ReplayMemory

GAMMA = 0.9


def chain(length: int, start: int = 0) -> list[tuple]:
    """Consecutive steps (o_k, a_k, r_{k+1}, o_{k+1}, d_{k+1}): each o_k the last o_{k+1}."""
    rng = np.random.default_rng(start)
    states = rng.uniform(-1, 1, (length + 1, 3)).astype(np.float32)
    return [
        (states[k], rng.uniform(-1, 1, 1), float(rng.uniform(-1, 0)), states[k + 1], 1.0)
        for k in range(length)
    ]


def expected_row(steps: list[tuple]) -> tuple:
    """(o, a, return, stored discount, o') of the transition over ``steps``, by a plain loop."""
    total, discount = 0.0, 1.0
    for i, (_, _, reward, _, d) in enumerate(steps):
        total += GAMMA**i * reward
        discount *= d
    return steps[0][0], steps[0][1], total, GAMMA ** (len(steps) - 1) * discount, steps[-1][3]


def stored(memory: ReplayMemory) -> list[tuple]:
    rows = memory.data[: len(memory)]
    return [
        (r[memory.obs], r[memory.action], r[memory.reward], r[memory.discount], r[memory.next_obs])
        for r in rows
    ]


def assert_rows(memory: ReplayMemory, expected: list[tuple]) -> None:
    found = stored(memory)
    assert len(found) == len(expected)
    for row, want in zip(found, expected, strict=True):
        for part, value in zip(row, want, strict=True):
            np.testing.assert_allclose(part, value, rtol=1e-6)


def memory(n_step: int) -> ReplayMemory:
    return ReplayMemory(100, 3, 1, seed=0, n_step=n_step, gamma=GAMMA)


def test_a_row_holds_the_discounted_return_of_n_steps_and_bootstraps_gamma_to_the_n():
    steps, m = chain(7), memory(3)
    for step in steps:
        m.add(*step)
    assert_rows(m, [expected_row(steps[k : k + 3]) for k in range(5)])  # two still wait
    # the Alg.'s target r + γ·d·q̃ then discounts q̃(o_{k+3}) by γ³
    assert m.data[0, m.discount] * GAMMA == pytest.approx(GAMMA**3)


def test_a_broken_chain_stores_what_waits_with_the_steps_it_has():
    first, second = chain(4, start=0), chain(2, start=1)  # a restart between them
    m = memory(3)
    for step in first + second:
        m.add(*step)
    tail = [expected_row(first[k:]) for k in (2, 3)]
    assert_rows(m, [expected_row(first[0:3]), expected_row(first[1:4]), *tail])


def test_a_step_with_discount_zero_ends_the_chain():
    steps = chain(4)
    steps[1] = (*steps[1][:4], 0.0)
    m = memory(3)
    for step in steps:
        m.add(*step)
    ended = [expected_row(steps[0:2]), expected_row(steps[1:2])]
    assert [row[3] for row in stored(m)] == [0.0, 0.0]
    assert_rows(m, ended)  # steps 2 and 3 wait for a third


def test_one_step_stores_each_transition_as_given():
    steps, m = chain(5), memory(1)
    for step in steps:
        m.add(*step)
    assert_rows(m, [expected_row([step]) for step in steps])


def test_what_waits_is_part_of_the_state_so_a_resumed_memory_stores_the_same_rows():
    steps = chain(9)
    whole, first = memory(4), memory(4)
    for step in steps:
        whole.add(*step)
    for step in steps[:5]:
        first.add(*step)
    resumed = memory(4)
    resumed.set_state(first.data.copy(), first.get_state())
    for step in steps[5:]:
        resumed.add(*step)
    np.testing.assert_array_equal(resumed.data, whole.data)
    assert resumed.get_state() == whole.get_state()


def test_the_agent_builds_its_memory_with_its_n_step_and_gamma():
    agent = DDPG(DDPGConfig(n_step=3, memory_size=100, batch_size=2))
    assert (agent.memory.n_step, agent.memory.gamma) == (3, agent.config.gamma)
    with pytest.raises(ValueError, match="n_step must be a positive int"):
        DDPGConfig(n_step=0)

"""Mirrored replay (agents.memory, DDPGConfig.mirror_signs): each drawn row is the stored row or
its mirror image, half of the time the mirror; what is stored is untouched.

Whole updates with it are compared with agents.reference in tests/test_agents_math.py; the
twin's symmetry under the signs in tests/test_mirror.py.
"""

import copy

import numpy as np
import pytest

from agents import DDPG, DDPGConfig
from agents.memory import ReplayMemory

SIGNS = np.array([-1, 1, -1])


def memories(**options) -> tuple[ReplayMemory, ReplayMemory]:
    """The same 50 transitions in a mirroring memory and a plain one, both seeded alike."""
    pair = (
        ReplayMemory(100, obs_dim=3, action_dim=1, seed=7, mirror_signs=SIGNS, **options),
        ReplayMemory(100, obs_dim=3, action_dim=1, seed=7, **options),
    )
    rng = np.random.default_rng(2)
    for _ in range(50):
        obs, next_obs = rng.uniform(-1, 1, (2, 3))
        action, reward = rng.uniform(-1, 1, 1), rng.normal()
        for memory in pair:
            memory.add(obs, action, reward, next_obs, 0.5)
    return pair


def mirrored(rows: np.ndarray, memory: ReplayMemory) -> np.ndarray:
    """The rows' mirror images, column by column."""
    out = rows.copy()
    out[:, memory.obs] *= SIGNS
    out[:, memory.next_obs] *= SIGNS
    out[:, memory.action] *= -1
    return out


def test_each_drawn_row_is_the_stored_row_or_its_mirror_image_as_the_generator_says():
    mirroring, plain = memories()
    rng = copy.deepcopy(mirroring._rng)
    rng.integers(0, len(mirroring), 256)
    flipped = rng.random(256) < 0.5
    drawn, stored = mirroring.sample(256), plain.sample(256)
    np.testing.assert_array_equal(drawn[~flipped], stored[~flipped])
    np.testing.assert_array_equal(drawn[flipped], mirrored(stored, plain)[flipped])
    assert 0.4 < flipped.mean() < 0.6
    np.testing.assert_array_equal(mirroring.data, plain.data)


def test_a_mirrored_row_keeps_its_reward_and_discount_and_negates_the_action():
    mirroring, _ = memories()
    rows = np.concatenate([mirroring.sample(64) for _ in range(20)])
    stored = {tuple(row[mirroring.reward : mirroring.discount + 1]): row for row in mirroring.data}
    flips = 0
    for row in rows:
        original = stored[tuple(row[mirroring.reward : mirroring.discount + 1])]
        if not np.array_equal(row, original):
            np.testing.assert_array_equal(row, mirrored(original[None], mirroring)[0])
            assert row[mirroring.action] == -original[mirroring.action]
            flips += 1
    assert 0.45 < flips / len(rows) < 0.55


def test_prioritized_draws_mirror_the_same_rows_and_keep_their_weights():
    mirroring, plain = memories(priority_exponent=0.6)
    errors = np.random.default_rng(4).normal(size=50)
    for memory in (mirroring, plain):
        memory.update_priorities(np.arange(50), errors)
    drawn, rows, weights = mirroring.sample_prioritized(128, 0.5)
    stored, plain_rows, plain_weights = plain.sample_prioritized(128, 0.5)
    np.testing.assert_array_equal(rows, plain_rows)
    np.testing.assert_array_equal(weights, plain_weights)
    same = (drawn == stored).all(axis=1)
    np.testing.assert_array_equal(drawn[~same], mirrored(stored, plain)[~same])
    assert 0 < same.sum() < 128


def test_n_step_rows_are_stored_as_without_mirroring():
    mirroring, plain = memories(n_step=3, gamma=0.9)
    np.testing.assert_array_equal(mirroring.data, plain.data)


@pytest.mark.parametrize("signs", [[-1, 1], [-1, 0.5, 1], [-1, 0, 1]])
def test_the_memory_refuses_signs_that_are_not_one_sign_per_feature(signs):
    with pytest.raises(ValueError, match="mirror_signs must be 3 signs, each -1 or 1"):
        ReplayMemory(10, obs_dim=3, action_dim=1, seed=0, mirror_signs=np.array(signs))


@pytest.mark.parametrize("signs", [(1,) * 7, (1, -1, 1, -1, 1, -1, 1, 2), (True,) * 8])
def test_the_config_refuses_signs_that_are_not_obs_dim_signs(signs):
    with pytest.raises(ValueError, match=r"mirror_signs must be \(\) or obs_dim = 8 signs"):
        DDPGConfig(mirror_signs=signs)


def test_the_config_round_trips_its_signs_through_json():
    config = DDPGConfig(mirror_signs=(-1, -1, 1, -1, -1, -1, -1, -1))
    assert DDPGConfig.from_json(config.to_json()) == config


def test_an_agent_hands_its_signs_to_its_memory_as_a_row_and_none_without_them():
    agent = DDPG(DDPGConfig(seed=3))
    assert agent.memory.mirror_row is None
    signs = (-1, 1, 1, 1, 1, 1, 1, 1)
    mirroring = DDPG(DDPGConfig(seed=3, mirror_signs=signs))
    expected = np.ones(agent.memory.data.shape[1])
    expected[[0, 8 + 1 + 2]], expected[8] = -1, -1
    np.testing.assert_array_equal(mirroring.memory.mirror_row, expected)

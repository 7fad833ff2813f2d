"""The gymnasium adapter passes gymnasium's own environment checker."""

import numpy as np
from gymnasium.utils.env_checker import check_env

from twin.gym_adapter import TwinGymEnv


def test_gymnasium_env_checker_passes():
    check_env(TwinGymEnv("short_rod", time_limit_s=1.0), skip_render_check=True)


def test_episode_truncates_at_the_time_limit_and_seeds_repeat():
    env = TwinGymEnv("long_rod", time_limit_s=0.1, randomize_initial_state=True)
    first, _ = env.reset(seed=5)
    again, _ = env.reset(seed=5)
    np.testing.assert_array_equal(first, again)
    for k in range(5):
        _, reward, terminated, truncated, _ = env.step(np.array([0.2], np.float32))
        assert not terminated and truncated == (k == 4)
        assert -0.05 <= reward <= 0.05

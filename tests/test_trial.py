"""Trials from hanging rest, the swing-up time, and exact environment snapshots."""

import numpy as np
import pytest

import twin
from twin import training_log
from twin.snapshot import get_env_state, set_env_state
from twin.trial import HOLD_S, BringDown, run_trial, swing_up_time_s

T_S = np.arange(0, 20.0 + 1e-9, 0.02)


def test_swing_up_time_is_the_start_of_the_stretch_that_holds():
    theta = np.full_like(T_S, 2.0)
    theta[(T_S >= 3) & (T_S < 3.5)] = 0.1  # passes the top, falls again
    theta[T_S >= 5] = 0.05
    assert swing_up_time_s(T_S, theta) == (5.0, True)


def test_a_late_swing_up_counts_but_is_not_held():
    theta = np.full_like(T_S, 2.0)
    theta[T_S >= 12] = -0.1
    assert swing_up_time_s(T_S, theta) == (12.0, False)


def test_exactly_ten_seconds_is_held_and_no_swing_up_is_none():
    theta = np.full_like(T_S, 2.0)
    theta[(T_S >= 4) & (T_S <= 4 + HOLD_S + 1e-9)] = 0.0
    assert swing_up_time_s(T_S, theta) == (4.0, True)
    assert swing_up_time_s(T_S, np.full_like(T_S, 3.0)) == (None, False)


def test_run_trial_records_every_step_from_hanging_rest():
    env = twin.make_env("short_rod", time_limit_s=float("inf"))
    trial = run_trial(env, lambda o: np.array([0.3 * np.sign(o[3] + 1e-9)]), seconds=2.0)
    assert len(trial.t_s) == 101 and trial.t_s[-1] == pytest.approx(2.0)
    assert trial.theta_rad[0] == pytest.approx(np.pi) and trial.x_m[0] == 0.0
    assert np.isnan(trial.a[0]) and not np.isnan(trial.a[1:]).any()
    assert not trial.hard_limit_hit


def test_snapshot_restores_the_environment_bit_for_bit():
    def drive(env, n):
        return np.array(
            [env.step(np.array([np.sin(0.3 * k)])).observation["features"] for k in range(n)]
        )

    env = twin.make_env("long_rod", seed=1, time_limit_s=float("inf"))
    env.reset()
    drive(env, 77)
    snapshot = get_env_state(env)
    expected = drive(env, 50)
    other = twin.make_env("long_rod", seed=99, time_limit_s=float("inf"))
    other.reset()
    set_env_state(other, snapshot)
    np.testing.assert_array_equal(drive(other, 50), expected)
    with pytest.raises(ValueError, match="another model"):
        set_env_state(other, {**snapshot, "physics": snapshot["physics"][:-1]})


def test_bring_down_fires_after_an_unbroken_upright_stretch():
    def observation(theta_rad):
        return {"true_state": np.array([0.0, 0.0, theta_rad, 0.0])}

    bring_down = BringDown(after_s=0.1, dt_s=0.02)  # 5 steps
    assert [bring_down(observation(0.0)) for _ in range(4)] == [False] * 4
    assert not bring_down(observation(1.0))  # falls: the count starts afresh
    assert [bring_down(observation(0.1)) for _ in range(5)] == [False] * 4 + [True]
    assert bring_down.upright_steps == 0
    never = BringDown(after_s=0.0, dt_s=0.02)
    assert not any(never(observation(0.0)) for _ in range(10_000))


def test_a_checkpoints_trial_without_x_ref_reads_back_at_x_ref_0():
    env = twin.make_env("short_rod", time_limit_s=float("inf"))
    trial = run_trial(env, lambda o: np.zeros(1), 0.2)
    entry = {"series": trial, "hard_limit_hit": False}
    old = training_log.trial_array(entry)[:-1]  # as written before trials recorded x_ref
    restored = training_log.trial_from_array(old, entry)
    np.testing.assert_array_equal(restored.x_m, trial.x_m)
    np.testing.assert_array_equal(restored.x_ref_m, np.zeros_like(trial.t_s))

"""The dm_control environment: the dm_env contract, observations, decisions, errors."""

import math
import unittest

import numpy as np
import pytest
from dm_env import StepType, test_utils

import twin
from twin.reward import Region
from twin.safeguard import Safeguard


class ContractTest(test_utils.EnvironmentTestMixin, unittest.TestCase):
    def make_object_under_test(self):
        return twin.make_env("short_rod", seed=3, time_limit_s=0.5, randomize_initial_state=True)

    def make_action_sequence(self):
        rng = np.random.default_rng(0)
        for _ in range(60):  # 0.5 s is 25 steps: every episode reaches LAST
            yield rng.normal(0.0, 1.5, size=(1,))


def run(env, actions):
    steps = [env.reset()]
    for a in actions:
        steps.append(env.step(np.array([a])))
    return steps


def test_reset_is_hanging_rest_and_features_are_the_reports_vector():
    env = twin.make_env("long_rod", x_ref_m=0.05)
    first = env.reset()
    assert first.step_type is StepType.FIRST
    features = first.observation["features"]
    assert features.shape == (8,)
    # [x/x_max, v̂/v_max, cos θ, sin θ, ω̂/ω_max, v*_{k-1}/v_max, x_ref/x_max, (x_ref-x)/(2x_max)]
    np.testing.assert_allclose(features, [0, 0, -1, 0, 0, 0, 0.25, 0.125], atol=1e-12)
    step = env.step(np.array([0.4]))
    x, v, theta, omega = step.observation["true_state"]
    f = step.observation["features"]
    assert f[0] == pytest.approx(x / 0.2, abs=1e-3)
    assert f[2] == pytest.approx(math.cos(theta), abs=1e-3)
    assert f[3] == pytest.approx(math.sin(theta), abs=1e-3)
    assert f[5] == pytest.approx(0.4)
    assert f[7] == pytest.approx((0.05 - x) / 0.4, abs=1e-3)


def test_the_models_theta_encoder_offset_is_what_the_task_measures():
    offset_rad = 0.05
    env = twin.make_env("long_rod", model_params={"theta_offset_rad": offset_rad})
    first = env.reset()
    theta_true = env.physics.pole_angle_rad()
    assert env.task.theta_measured_rad == pytest.approx(
        math.remainder(theta_true + offset_rad, 2 * math.pi), abs=2e-3
    )
    cos_theta, sin_theta = first.observation["features"][2:4]
    assert math.atan2(sin_theta, cos_theta) == pytest.approx(
        math.remainder(math.pi + offset_rad, 2 * math.pi), abs=2e-3
    )
    plain = twin.make_env("long_rod")
    plain.reset()
    assert plain.task.theta_measured_rad == pytest.approx(math.pi, abs=2e-3)


def test_set_state_starts_the_servo_in_steady_state():
    physics = twin.make_physics("long_rod", servo_delay_s=0.01)
    physics.set_state(0.0, math.pi, v_m_s=0.3)
    physics.forward()
    for _ in range(20):
        physics.step()
    # No start-up transient: the cart keeps moving at v* = v (the pole's pull aside).
    assert physics.cart_velocity_m_s() == pytest.approx(0.3, abs=0.01)
    assert physics.cart_position_m() == pytest.approx(0.3 * 20 * physics.timestep(), abs=5e-4)


def test_previous_command_is_the_applied_one_and_region_c_uses_the_agents():
    env = twin.make_env("long_rod")
    env.reset()
    step = env.step(np.array([3.0]))  # beyond ±1: clipped at the servo, region C
    assert step.observation["features"][5] == pytest.approx(1.0)
    np.testing.assert_allclose(step.observation["command"], [3.0, 0.5])
    assert int(step.observation["region"]) == Region.C
    assert step.reward == pytest.approx(-0.05 * ((1.5 - 0.5) / 0.5 + 1))


def test_safeguard_overrides_the_applied_command_not_the_agents():
    env = twin.make_env("long_rod")
    steps = run(env, [1.0] * 40)
    flags = [int(s.observation["safeguard"]) for s in steps[1:]]
    assert Safeguard.POSITION in flags
    k = flags.index(Safeguard.POSITION) + 1
    np.testing.assert_allclose(steps[k].observation["command"], [1.0, -0.5])
    assert all(abs(s.observation["true_state"][0]) <= 0.2 for s in steps)


def test_without_safeguards_the_cart_runs_into_the_hard_limit():
    env = twin.make_env("long_rod", config=twin.ControlConfig(safeguards=False))
    steps = run(env, [1.0] * 40)
    end = next(k for k, s in enumerate(steps) if s.last())  # at x > x_max, ~0.45 s
    assert all(int(s.observation["safeguard"]) == Safeguard.NONE for s in steps[: end + 1])
    assert all(s.observation["command"][1] == 0.5 for s in steps[1 : end + 1])  # only clipped
    assert steps[end].observation["true_state"][0] > 0.2


def test_a_guarded_reward_costs_the_steps_a_safeguard_sets():
    def rewards(reward):
        steps = run(twin.make_env("long_rod", config=twin.ControlConfig(reward=reward)), [1.0] * 30)
        return np.array([s.reward for s in steps[1:]]), [
            int(s.observation["safeguard"]) for s in steps[1:]
        ]

    report, flags = rewards("report")
    guarded, same_flags = rewards("guarded")
    assert flags == same_flags and Safeguard.POSITION in flags
    penalty = np.where(np.array(flags) != Safeguard.NONE, 0.5 * 0.05, 0.0)
    np.testing.assert_allclose(guarded, report - penalty)


def test_angular_speed_safeguard_fires_on_a_fast_pole():
    env = twin.make_env("long_rod")
    env.reset()
    env.physics.set_state(0.0, 0.0, omega_rad_s=25.0)
    env.task.omega_pll.speed = 25.0
    step = env.step(np.array([0.3]))
    assert int(step.observation["safeguard"]) == Safeguard.ANGULAR_SPEED
    assert step.observation["command"][1] == 0.0


def test_hard_limit_ends_the_episode_as_a_truncation():
    env = twin.make_env("long_rod", time_limit_s=float("inf"))
    env.reset()
    env.physics.set_state(0.199, math.pi, v_m_s=0.5)
    env.physics.data.act[0] = 0.25
    step = env.step(np.array([1.0]))
    assert step.step_type is StepType.LAST and step.discount == 1.0


def test_continuing_mode_runs_as_long_as_asked():
    env = twin.make_env("short_rod", time_limit_s=float("inf"))
    steps = run(env, np.zeros(3000))  # a minute
    assert all(s.mid() for s in steps[1:])


def test_same_seed_same_run():
    def trajectory(seed):
        env = twin.make_env("long_rod", seed=seed, randomize_initial_state=True)
        return np.array([s.observation["features"] for s in run(env, np.sin(np.arange(50)))])

    np.testing.assert_array_equal(trajectory(7), trajectory(7))
    assert not np.array_equal(trajectory(7), trajectory(8))


def test_restarts_anywhere_draw_seeded_states_of_every_angle_and_energy_to_upright():
    def starts(seed, share):
        env = twin.make_env("short_rod", seed=seed, anywhere_share=share)
        return np.array([env.reset().observation["true_state"] for _ in range(200)])

    everywhere = starts(4, 1.0)
    np.testing.assert_array_equal(everywhere, starts(4, 1.0))
    x, v, theta, omega = everywhere.T
    omega_max = 2 * math.sqrt(9.81 / 0.135)  # 2 ω0: the bottom speed of the energy upright
    assert np.abs(x).max() <= 0.1 and x.std() > 0.04 and (v == 0).all()
    assert np.histogram(theta, bins=4, range=(-math.pi, math.pi))[0].min() >= 30
    assert np.abs(omega).max() <= omega_max and np.abs(omega).max() > 0.9 * omega_max
    half = starts(4, 0.5)
    hanging = (half[:, 0] == 0) & np.isclose(np.abs(half[:, 2]), math.pi) & (half[:, 3] == 0)
    assert 70 <= hanging.sum() <= 130
    never = starts(4, 0.0)
    np.testing.assert_array_equal(never, starts(5, 0.0))  # no draws: hanging rest always
    assert (never[:, 0] == 0).all() and (never[:, 3] == 0).all()


def test_a_restart_anywhere_starts_the_estimators_at_rest_and_they_catch_up():
    env = twin.make_env("long_rod", seed=1, anywhere_share=1.0)
    first = env.reset()
    omega = first.observation["true_state"][3]
    assert first.observation["estimates"][1] == 0.0 and abs(omega) > 1.0
    steps = run(env, np.zeros(10))
    omega_true = steps[-1].observation["true_state"][3]
    assert steps[-1].observation["estimates"][1] == pytest.approx(omega_true, abs=0.1 * abs(omega))


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_non_finite_action_is_a_clear_error(bad):
    env = twin.make_env()
    env.reset()
    with pytest.raises(ValueError, match="finite normalised speed command"):
        env.step(np.array([bad]))


def test_bad_arguments_are_clear_errors():
    with pytest.raises(ValueError, match="unknown model 'pendulum'"):
        twin.make_env("pendulum")
    with pytest.raises(ValueError, match="x_ref_m must lie within"):
        twin.make_env(x_ref_m=0.3)
    with pytest.raises(ValueError, match=r"anywhere_share must lie in \[0, 1\], got 1.5"):
        twin.make_env(anywhere_share=1.5)
    with pytest.raises(ValueError, match="x_safe_m must be below x_max_m"):
        twin.ControlConfig(x_safe_m=0.25)

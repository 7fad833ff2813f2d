"""The ``rod`` observation: the report's eight features and the rod length a user states for
the weight's position, so that one policy can serve both positions (twin.task); and the
``integral`` observation: the eight and the integral of the position error while upright."""

import dataclasses

import numpy as np
import pytest

import twin
from agents.config import DDPGConfig
from agents.ddpg import DDPG
from eval import robustness
from eval.policies import make_policy, policy_and_control
from eval.rollout import rollout
from twin import boxes, train
from twin.config import ControlConfig
from twin.randomization import RandomizedTwin
from twin.snapshot import get_env_state, set_env_state

ROD = ControlConfig(observation="rod")


def stated_feature(length_m: float) -> float:
    """The ninth feature for a stated length: −1 at the short rod's position, +1 at the long's."""
    short_m, long_m = twin.models.ROD_POSITIONS_M
    return (2 * length_m - short_m - long_m) / (long_m - short_m)


def features(env) -> np.ndarray:
    return env.reset().observation["features"]


@pytest.mark.parametrize("model, expected", [("short_rod", -1.0), ("long_rod", 1.0)])
def test_the_ninth_feature_states_the_models_rod_after_the_reports_eight(model, expected):
    with_rod, report = features(twin.make_env(model, config=ROD)), features(twin.make_env(model))
    assert report.shape == (8,) and with_rod.shape == (9,)
    np.testing.assert_array_equal(with_rod[:8], report)
    assert with_rod[8] == pytest.approx(expected, abs=1e-12)


def test_a_rig_off_its_model_is_stated_as_the_model_unless_told_otherwise():
    """A user states the weight's position, not the rig's true length; evaluations on drawn
    rigs (eval.robustness) rely on this."""
    off = {"rod_length_m": 0.14}
    env = twin.make_env("short_rod", config=ROD, model_params=off)
    assert twin.models.rod_length_m(env.physics.model.ptr) == pytest.approx(0.14)
    assert features(env)[8] == pytest.approx(-1.0)
    told = twin.make_env("short_rod", config=ROD, model_params=off, stated_rod_length_m=0.14)
    assert features(told)[8] == pytest.approx(stated_feature(0.14))


def test_randomised_training_states_each_drawn_rigs_rod_length():
    env = RandomizedTwin("long_rod", boxes.box("any_rod"), seed=3, control=ROD)
    stated = []
    for _ in range(4):
        step = env.reset()
        drawn_m = env.draws[-1]["rod_length_m"]
        assert twin.models.rod_length_m(env.physics.model.ptr) == pytest.approx(drawn_m)
        assert step.observation["features"][8] == pytest.approx(stated_feature(drawn_m))
        stated.append(step.observation["features"][8])
    assert len(set(stated)) == 4


def test_the_agent_takes_the_observations_width():
    parser = train.build_parser()
    args = train.parse_args(parser, ["--control", "observation=rod", "--minutes", "0.01"])
    control, _, agent, _ = train.new_run(parser, args)
    assert control.obs_dim == agent.obs_dim == 9
    for observation, width in (("report", 8), ("integral", 9)):
        args = train.parse_args(parser, ["--control", f"observation={observation}"])
        assert train.new_run(parser, args)[2].obs_dim == width


@pytest.fixture(scope="module")
def rod_actor(tmp_path_factory):
    path = tmp_path_factory.mktemp("rod") / "actor.safetensors"
    DDPG(DDPGConfig(obs_dim=9, seed=1)).save_actor(path)
    return path


def test_evaluations_give_an_actor_the_observation_its_width_takes(rod_actor):
    assert policy_and_control(rod_actor, "short_rod")[1].observation == "rod"
    assert policy_and_control("long_rod", "long_rod")[1].observation == "report"
    assert policy_and_control("energy_lqr", "long_rod", ROD)[1].observation == "report"
    actor = make_policy(rod_actor, "short_rod")
    assert actor(features(twin.make_env("short_rod", config=ROD))).shape == (1,)
    trial, metrics = rollout(rod_actor, "short_rod", seconds=0.5)
    assert metrics["seconds"] == pytest.approx(0.5)
    rig = boxes.draw(boxes.box("default"), "short_rod", np.random.default_rng(0))
    assert "held" in robustness.rig_trial(str(rod_actor), "short_rod", rig, 0.5)


INTEGRAL = ControlConfig(observation="integral")


def integral_feature_while_held(env, x_m: float, theta_rad: float, steps: int) -> list[float]:
    """The ninth feature over ``steps`` steps from rest at (x, θ), the cart held (action 0)."""
    env.reset()
    env.physics.set_state(x_m, theta_rad)
    task = env.task
    task.x_measured_m, task.theta_measured_rad = task.encoders.measure(x_m, theta_rad)
    task.v_pll.reset(task.x_measured_m)
    task.omega_pll.reset(task.theta_measured_rad)
    return [env.step(np.zeros(1)).observation["features"][8] for _ in range(steps)]


def test_the_integral_feature_sums_the_position_error_while_upright_and_is_bounded():
    env = twin.make_env("long_rod", config=INTEGRAL, time_limit_s=float("inf"))
    assert features(env).shape == (9,) and features(env)[8] == 0.0  # hanging: no integral
    first = integral_feature_while_held(env, 0.04, 0.0, 5)
    per_step = 0.02 * (0.0 - 0.04) / INTEGRAL.integral_limit_m_s  # T_s (x_ref − x) / I_max
    np.testing.assert_allclose(first, per_step * np.arange(1, 6), rtol=0.02)
    saturated = integral_feature_while_held(env, -0.15, 0.0, 80)  # +0.003 m·s a step
    assert max(saturated) == 1.0 and saturated[-1] == 1.0
    assert integral_feature_while_held(env, 0.04, 1.0, 5) == [0.0] * 5  # beyond θ_thresh
    integral_feature_while_held(env, 0.04, 0.0, 5)
    snapshot = get_env_state(env)
    expected = [env.step(np.zeros(1)).observation["features"][8] for _ in range(3)]
    restored = twin.make_env("long_rod", config=INTEGRAL, time_limit_s=float("inf"))
    restored.reset()
    set_env_state(restored, snapshot)  # a checkpoint keeps the integral
    assert [restored.step(np.zeros(1)).observation["features"][8] for _ in range(3)] == expected


def test_an_integral_actor_is_told_from_a_rod_actor_by_its_run(tmp_path):
    """Both take nine inputs: the run's config.json beside the actor, or the caller's
    configuration, says which."""
    run = tmp_path / "run"
    train.main(
        ["--model", "short_rod", "--minutes", "0.02", "--eval-seconds", "0.5", "--no-progress"]
        + ["--control", "observation=integral", "--out", str(run)]
    )
    actor = run / "actor.safetensors"
    assert policy_and_control(actor, "short_rod")[1].observation == "integral"
    loose = tmp_path / "actor.safetensors"
    loose.write_bytes(actor.read_bytes())  # no run beside it: the first nine-wide, rod
    assert policy_and_control(loose, "short_rod")[1].observation == "rod"
    assert policy_and_control(loose, "short_rod", INTEGRAL)[1].observation == "integral"
    resumed = ["--init-from", str(loose), "--control", "observation=integral"]
    assert new_obs_dim(resumed) == 9  # a prior of the integral observation fits it


def new_obs_dim(argv: list[str]) -> int:
    parser = train.build_parser()
    args = train.parse_args(parser, [*argv, "--minutes", "0.01"])
    return train.new_run(parser, args)[2].obs_dim


def test_with_a_band_the_integral_holds_while_the_error_exceeds_it():
    banded = dataclasses.replace(INTEGRAL, integral_band_m=0.03)
    env = twin.make_env("long_rod", config=banded, time_limit_s=float("inf"))
    assert integral_feature_while_held(env, 0.04, 0.0, 5) == [0.0] * 5  # 4 cm: beyond it
    near = integral_feature_while_held(env, 0.02, 0.0, 5)
    per_step = 0.02 * (0.0 - 0.02) / banded.integral_limit_m_s
    np.testing.assert_allclose(near, per_step * np.arange(1, 6), rtol=0.02)
    env.physics.set_state(0.05, 0.0)
    held = [env.step(np.zeros(1)).observation["features"][8] for _ in range(5)]
    assert held[-1] == held[1]
    assert min(abs(held[1] - near[-1]), abs(held[1] - near[-1] - per_step)) < 1e-9

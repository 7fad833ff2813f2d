"""The classical reference controller: swing-up and hold on both rods, its LQR, its registry."""

import numpy as np
import pytest

import twin
from eval.reference import ReferenceController, named
from twin.safeguard import Safeguard
from twin.trial import run_trial, swing_up_time_s

#: Upper bounds of the swing-up time from hanging rest [s]: the measured time + 0.14 s.
SWING_UP_BOUND_S = {
    "long_rod": 3.0,  # measured 2.86 s
    "short_rod": 1.8,  # measured 1.66 s
}
MODELS = tuple(SWING_UP_BOUND_S)


def trial_from_hanging_rest(model: str, x_ref_m: float = 0.0, controller=None):
    env = twin.make_env(model, time_limit_s=float("inf"), x_ref_m=x_ref_m)
    return run_trial(env, controller or ReferenceController.for_model(model), seconds=20.0)


@pytest.mark.parametrize("model", MODELS)
def test_swings_up_and_holds_without_the_safeguards(model):
    trial = trial_from_hanging_rest(model)
    swing_up_s, held = swing_up_time_s(trial.t_s, trial.theta_rad)
    assert held and not trial.hard_limit_hit
    assert swing_up_s <= SWING_UP_BOUND_S[model]
    assert np.all(trial.safeguard == Safeguard.NONE)
    assert np.all(np.abs(trial.a[1:]) <= 1.0)


@pytest.mark.parametrize("model", MODELS)
def test_lqr_stabilises_the_unstable_design_model(model):
    controller = ReferenceController.for_model(model)
    a_d, b_d = controller.design_model
    assert controller.gain.shape == (1, 4)
    assert np.abs(np.linalg.eigvals(a_d)).max() > 1.0
    assert np.abs(np.linalg.eigvals(a_d - b_d @ controller.gain)).max() < 1.0


@pytest.mark.parametrize("model", MODELS)
def test_holds_the_cart_at_x_ref(model):
    x_ref_m = 0.1
    trial = trial_from_hanging_rest(model, x_ref_m=x_ref_m)
    swing_up_s, held = swing_up_time_s(trial.t_s, trial.theta_rad)
    assert held
    settled = trial.t_s >= swing_up_s + 5.0
    np.testing.assert_allclose(trial.x_m[settled], x_ref_m, atol=0.02)


def test_one_instance_serves_trial_after_trial():
    controller = ReferenceController.for_model("short_rod")
    first = trial_from_hanging_rest("short_rod", controller=controller)
    assert controller.balancing  # run_trial does not reset the policy
    second = trial_from_hanging_rest("short_rod", controller=controller)
    np.testing.assert_array_equal(second.theta_rad, first.theta_rad)


def test_named_designs_from_the_model_and_rejects_unknown_names():
    assert named("energy_lqr", "short_rod").plant.length_m == pytest.approx(0.135)
    assert named("energy_lqr", "long_rod").plant.length_m == pytest.approx(0.29)
    with pytest.raises(ValueError, match="unknown reference controller 'bang_bang'.*energy_lqr"):
        named("bang_bang", "long_rod")


def test_rejects_an_observation_of_the_wrong_shape():
    with pytest.raises(ValueError, match="8 features"):
        ReferenceController.for_model("long_rod")(np.zeros(4))

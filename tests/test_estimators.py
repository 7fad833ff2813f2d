"""The PLL speed estimators: discrete poles, steady-state tracking, tracking a swinging pendulum."""

import math

import numpy as np
import pytest
from dm_control.mujoco import wrapper

from twin import models
from twin.config import ControlConfig
from twin.estimators import PLL, PhaseDetectorPLL, closed_loop_poles, pll_gains
from twin.physics import RigPhysics
from twin.sensors import Encoders

CONFIG = ControlConfig()
DT_S = CONFIG.dt_s
OMEGA0 = 2 * math.pi * CONFIG.pll_f0_hz


def test_discrete_poles_match_the_continuous_design():
    k_p, k_i = pll_gains(CONFIG.pll_f0_hz, CONFIG.pll_d, DT_S)
    poles = closed_loop_poles(k_p, k_i, DT_S)
    assert np.allclose(poles, math.exp(-OMEGA0 * DT_S), atol=1e-6)  # ≈ 0.415, double
    assert np.all(np.abs(poles) < 1)


def test_forward_euler_with_continuous_gains_can_be_unstable():
    """Why the loop is discretised deliberately (recipe-findings §4): the Euler form whose u_k
    uses the already-updated integral, with K_P = 2 d ω0 and K_I = ω0², has a pole at -1.18."""
    k_p, k_i = 2 * CONFIG.pll_d * OMEGA0, OMEGA0**2
    poles = closed_loop_poles(k_p + DT_S * k_i, k_i, DT_S)
    assert poles.real.min() == pytest.approx(-1.18, abs=0.01)


@pytest.mark.parametrize("d", [0.5, 1.0, 2.0])
def test_other_damping_factors_are_stable_and_match(d):
    k_p, k_i = pll_gains(CONFIG.pll_f0_hz, d, DT_S)
    poles = closed_loop_poles(k_p, k_i, DT_S)
    continuous = np.roots([1, 2 * d * OMEGA0, OMEGA0**2])
    assert np.allclose(np.sort_complex(poles), np.sort_complex(np.exp(continuous * DT_S)))


def test_linear_pll_tracks_a_ramp_without_steady_state_error():
    pll = PLL(CONFIG.pll_f0_hz, CONFIG.pll_d, DT_S)
    pll.reset(0.1)
    for k in range(100):
        estimate = pll.update(0.1 + 0.3 * k * DT_S)
    assert estimate == pytest.approx(0.3, rel=1e-6)


def test_phase_detector_pll_tracks_a_rotation_across_the_wrap():
    pll = PhaseDetectorPLL(CONFIG.pll_f0_hz, CONFIG.pll_d, DT_S)
    pll.reset(3.0)
    estimates = [pll.update(math.remainder(3.0 + 10.0 * k * DT_S, 2 * math.pi)) for k in range(200)]
    assert estimates[-1] == pytest.approx(10.0, rel=1e-6)
    assert abs(pll.y) <= math.pi


def swing(theta0_rad, omega0_rad_s, cart_amplitude_m_s, seconds=6.0, **params):
    """A driven swing of the twin, sampled at 50 Hz: true (v, ω) and the PLL estimates."""
    physics = RigPhysics.from_model(wrapper.MjModel(models.variant("long_rod", **params)))
    physics.set_state(0.0, theta0_rad, omega_rad_s=omega0_rad_s)
    encoders = Encoders(CONFIG.x_resolution_m, CONFIG.theta_resolution_rad)
    v_pll = PLL(CONFIG.pll_f0_hz, CONFIG.pll_d, DT_S)
    omega_pll = PhaseDetectorPLL(CONFIG.pll_f0_hz, CONFIG.pll_d, DT_S)
    x_m, theta_rad = encoders.measure(physics.cart_position_m(), physics.pole_angle_rad())
    v_pll.reset(x_m)
    omega_pll.reset(theta_rad)
    rows = []
    for k in range(int(seconds / DT_S)):
        physics.set_speed_command(cart_amplitude_m_s * math.sin(2 * math.pi * 0.7 * k * DT_S))
        physics.step(20)
        x_m, theta_rad = encoders.measure(physics.cart_position_m(), physics.pole_angle_rad())
        rows.append(
            (
                physics.cart_velocity_m_s(),
                physics.pole_angular_velocity_rad_s(),
                v_pll.update(x_m),
                omega_pll.update(theta_rad),
                theta_rad,
            )
        )
    return np.array(rows).T


# Measured RMS tracking errors after the first 0.3 s (the PLLs lock onto the start): v 0.014
# m/s and ω 0.23 rad/s on the driven swing; ω 0.28 rad/s on the pole rotating over the top.
V_RMS_TOL_M_S = 0.03
OMEGA_RMS_TOL_RAD_S = 0.35
OMEGA_RMS_TOL_ROTATING_RAD_S = 0.5
LOCK_SAMPLES = 15


def test_plls_track_true_speeds_on_a_swinging_pendulum():
    v, omega, v_hat, omega_hat, _ = swing(math.pi / 2, 0.0, 0.4)
    skip = LOCK_SAMPLES
    assert np.ptp(omega) > 8 and np.ptp(v) > 0.6
    assert np.sqrt(np.mean((v_hat - v)[skip:] ** 2)) < V_RMS_TOL_M_S
    assert np.sqrt(np.mean((omega_hat - omega)[skip:] ** 2)) < OMEGA_RMS_TOL_RAD_S


def test_omega_estimate_stays_smooth_across_the_wrap():
    """A frictionless pole rotating over the top: θ jumps by 2π, ω̂ must not."""
    _, omega, _, omega_hat, theta = swing(
        math.pi, 15.0, 0.0, seconds=3.0, hinge_damping_nms=0.0, hinge_friction_nm=0.0
    )
    assert np.abs(np.diff(theta)).max() > 5  # the measurement did wrap
    locked = slice(LOCK_SAMPLES, None)
    assert np.abs(np.diff(omega_hat[locked])).max() < 2.0  # a difference quotient: 2π/T_s
    error = (omega_hat - omega)[locked]
    assert np.sqrt(np.mean(error**2)) < OMEGA_RMS_TOL_ROTATING_RAD_S

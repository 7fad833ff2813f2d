"""The twin's MuJoCo dynamics against the report's own plant equations, integrated with scipy."""

import math

import numpy as np
import pytest
from dm_control.mujoco import wrapper
from scipy.integrate import solve_ivp

from twin import models
from twin.physics import RigPhysics

G_M_S2 = 9.81
M_CART_KG, M_ROD_KG = 0.865, 0.3
# A very stiff speed loop (time constant ~5 ms) with no force limit, and no bearing friction.
STIFF = dict(
    hinge_damping_nms=0.0,
    hinge_friction_nm=0.0,
    servo_kp=2e5,
    servo_kv=2000.0,
    servo_force_limit_n=1e4,
)
DURATION_S = 4.0
THETA0_RAD = math.pi - 0.3
# Tolerances on θ(t) over 4 s of driven swinging (measured: model1 0.0056 / 0.0030 rad, model2
# 0.062 / 0.062 rad for the long / short rod, MuJoCo 4.0.1, 1 ms implicitfast). The test's twin
# has a point-like weight and a massless rod, as eq. (model1) assumes; eq. (model2) also
# idealises the ~5 ms speed loop away.
MODEL1_TOL_RAD = 0.01
MODEL2_TOL_RAD = 0.1


def v_star_profile(t_s):
    """A smooth command that pumps the pendulum (its natural frequency is near 1 Hz)."""
    return 0.4 * np.sin(2 * np.pi * 0.9 * t_s) * np.minimum(t_s, 1.0)


def dv_star_profile(t_s):
    w = 2 * np.pi * 0.9
    ramp = np.minimum(t_s, 1.0)
    dramp = np.where(t_s < 1.0, 1.0, 0.0)
    return 0.4 * (w * np.cos(w * t_s) * ramp + np.sin(w * t_s) * dramp)


def twin_trajectory(length_m):
    spec = models.spec("long_rod", rod_length_m=length_m, **STIFF)
    spec.geom("bob").size[0] = 1e-4
    spec.geom("rod").mass = 1e-9
    physics = RigPhysics.from_model(wrapper.MjModel(spec.compile()))
    physics.set_state(0.0, THETA0_RAD)
    steps = int(round(DURATION_S / physics.timestep()))
    theta = np.empty(steps)
    for k in range(steps):
        physics.set_speed_command(v_star_profile(physics.data.time))
        physics.step()
        theta[k] = physics.data.qpos[1]
    return np.arange(1, steps + 1) * physics.timestep(), theta


def model1_rhs(length_m):
    kp, kv, f_max = STIFF["servo_kp"], STIFF["servo_kv"], STIFF["servo_force_limit_n"]

    def rhs(t_s, s):
        x, v, theta, omega, reference = s
        force = np.clip(kp * (reference - x) - kv * v, -f_max, f_max)
        sin, cos = math.sin(theta), math.cos(theta)
        # eq. (model1) solved for x'' and θ''
        a = (force + M_ROD_KG * sin * (G_M_S2 * cos - length_m * omega**2)) / (
            M_CART_KG + M_ROD_KG * sin**2
        )
        alpha = (cos * a + G_M_S2 * sin) / length_m
        return [v, a, omega, alpha, v_star_profile(t_s)]

    return rhs


def model2_rhs(length_m):
    def rhs(t_s, s):
        theta, omega = s
        alpha = (math.cos(theta) * dv_star_profile(t_s) + G_M_S2 * math.sin(theta)) / length_m
        return [omega, alpha]

    return rhs


def integrate(rhs, initial_state, t_s):
    return solve_ivp(
        rhs, (0, DURATION_S), initial_state, t_eval=t_s, rtol=1e-9, atol=1e-10, max_step=1e-3
    )


@pytest.mark.parametrize("length_m", [0.29, 0.135])
def test_twin_matches_eq_model1(length_m):
    t_s, theta_twin = twin_trajectory(length_m)
    solution = integrate(model1_rhs(length_m), [0, 0, THETA0_RAD, 0, 0], t_s)
    error = np.abs(solution.y[2] - theta_twin)
    assert np.ptp(theta_twin) > 1.0, "the profile must actually swing the pendulum"
    assert error.max() < MODEL1_TOL_RAD, f"max |θ_twin - θ_model1| = {error.max():.4f} rad"


@pytest.mark.parametrize("length_m", [0.29, 0.135])
def test_twin_matches_eq_model2_for_a_stiff_speed_loop(length_m):
    t_s, theta_twin = twin_trajectory(length_m)
    solution = integrate(model2_rhs(length_m), [THETA0_RAD, 0], t_s)
    error = np.abs(solution.y[0] - theta_twin)
    assert error.max() < MODEL2_TOL_RAD, f"max |θ_twin - θ_model2| = {error.max():.4f} rad"


def test_sign_convention_of_theta():
    """θ > 0 when the weight leans toward -x; a cart push toward +x raises θ (eq. model1)."""
    physics = RigPhysics.from_model(wrapper.MjModel(models.load("long_rod")))
    physics.set_state(0.0, 0.0)
    physics.set_speed_command(0.5)
    for _ in range(50):
        physics.step()
    assert physics.pole_angular_velocity_rad_s() > 0.1
    assert physics.pole_angle_rad() > 0
    bob_x = physics.named.data.geom_xpos["bob", "x"]
    assert bob_x < physics.cart_position_m()

"""The reward regions C, B, A: values, ranges, boundaries."""

import math

import numpy as np
import pytest

from twin.config import ControlConfig
from twin.reward import Region, reward

CONFIG = ControlConfig()
SCALE = 1 - CONFIG.gamma  # 0.05
V_MAX, X_MAX, W_SAFE = CONFIG.v_max_m_s, CONFIG.x_max_m, CONFIG.omega_safe_plus_rad_s
THRESH = CONFIG.theta_thresh_rad


def r(v=0.0, theta=0.0, omega=0.0, x=0.0, x_ref=0.0):
    return reward(v, theta, omega, x, x_ref, CONFIG)


def test_region_c_rises_toward_the_allowed_range():
    value, region = r(v=0.75)
    assert region is Region.C
    assert value == pytest.approx(-SCALE * 1.5)
    assert r(v=-1.0)[0] < r(v=0.75)[0] < r(v=0.5 + 1e-9)[0] <= -SCALE
    assert r(v=0.5 + 1e-9)[0] == pytest.approx(-SCALE)  # the range's upper end, -(1-γ)
    assert r(v=50.0)[0] == pytest.approx(-SCALE * 100)  # unbounded below


def test_region_b_cosine_and_range():
    assert r(theta=math.pi) == (pytest.approx(-SCALE), Region.B)
    assert r(theta=-math.pi / 2)[0] == pytest.approx(-0.75 * SCALE)
    values = [r(theta=t)[0] for t in np.linspace(THRESH + 1e-9, math.pi, 200)]
    assert min(values) >= -SCALE - 1e-12 and max(values) <= -SCALE / 2


def test_region_a_best_and_worst():
    assert r() == (pytest.approx(SCALE), Region.A)  # upright, still, at x_ref
    worst, region = r(theta=0.1, omega=W_SAFE, x=-X_MAX, x_ref=X_MAX)
    assert region is Region.A and worst == pytest.approx(-SCALE / 2)
    # Capped: an overshooting ω̂ or a cart against the end stop stay within the range.
    assert r(omega=3 * W_SAFE, x=0.22, x_ref=-0.2)[0] == pytest.approx(-SCALE / 2)
    assert r(omega=W_SAFE / 2)[0] == pytest.approx(0.25 * (1.5 + 3 - 2) * SCALE)
    assert r(x=0.1, x_ref=-0.1)[0] == pytest.approx(0.25 * (3 + 1.5 - 2) * SCALE)


def test_boundaries():
    assert r(v=V_MAX)[1] is Region.A  # |v*| = v_max is feasible
    assert r(v=-V_MAX, theta=2.0)[1] is Region.B
    assert r(theta=THRESH)[1] is Region.A
    assert r(theta=-THRESH - 1e-9)[1] is Region.B
    # Region C takes precedence over the angle.
    assert r(v=0.6, theta=0.0)[1] is Region.C


def test_ranges_hold_over_random_states():
    rng = np.random.default_rng(0)
    for _ in range(2000):
        v, theta = rng.uniform(-0.5, 0.5), rng.uniform(-math.pi, math.pi)
        omega, x, x_ref = rng.uniform(-30, 30), rng.uniform(-0.22, 0.22), rng.uniform(-0.2, 0.2)
        value, region = r(v, theta, omega, x, x_ref)
        low, high = {Region.B: (-SCALE, -SCALE / 2), Region.A: (-SCALE / 2, SCALE)}[region]
        assert low - 1e-12 <= value <= high + 1e-12

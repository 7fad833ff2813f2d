"""The reward regions C, B, A: values, ranges, boundaries; the options and κ's ramp."""

import math

import numpy as np
import pytest

import twin
from twin.config import ControlConfig
from twin.reward import REWARDS, Region, StepInputs, reward, step_reward
from twin.safeguard import Safeguard
from twin.snapshot import get_env_state, set_env_state

CONFIG = ControlConfig()
SCALE = 1 - CONFIG.gamma  # 0.05
V_MAX, X_MAX, W_SAFE = CONFIG.v_max_m_s, CONFIG.x_max_m, CONFIG.omega_safe_plus_rad_s
THRESH = CONFIG.theta_thresh_rad
OMEGA0 = math.sqrt(9.81 / 0.29)  # the long rod's √(g/l)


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


def option(name, **fields):
    return ControlConfig(reward=name, **fields)


def step(v=0.0, theta=0.0, omega=0.0, x=0.0, x_ref=0.0, applied=None, guarded=False):
    applied = min(max(v, -V_MAX), V_MAX) if applied is None else applied
    return StepInputs(v, theta, omega, x, x_ref, applied, guarded, OMEGA0)


def test_the_report_option_is_the_reports_reward():
    rng = np.random.default_rng(1)
    for _ in range(200):
        args = (rng.uniform(-1, 1), rng.uniform(-4, 4), rng.uniform(-30, 30))
        args += (rng.uniform(-0.2, 0.2), rng.uniform(-0.17, 0.17))
        guarded = step(*args, applied=-V_MAX, guarded=True)
        assert step_reward(guarded, CONFIG) == reward(*args, CONFIG)


def test_tracking_steepens_the_position_term_near_x_ref():
    config = option("tracking")
    # 1 cm beside x_ref: p = ½ (1 - 0.01/0.4) + ½ exp(-0.01/0.02) = 0.4875 + 0.30327.
    p = 0.4875 + 0.5 * math.exp(-0.5)
    value, region = step_reward(step(x=0.01), config)
    assert region is Region.A
    assert value == pytest.approx(0.25 * (3 + 3 * p - 2) * SCALE)
    assert SCALE - value == pytest.approx(0.1569 * SCALE, abs=1e-4)  # the report's: 0.019
    assert step_reward(step(), config) == (pytest.approx(SCALE), Region.A)
    # Far away both shapes reach 0: A's range [-(1-γ)/2, (1-γ)] holds.
    assert step_reward(step(x=-0.2, x_ref=0.2, omega=W_SAFE), config)[0] == pytest.approx(
        -SCALE / 2
    )
    # B and C are the report's.
    for state in (step(theta=2.0), step(v=0.9)):
        assert step_reward(state, config) == step_reward(state, CONFIG)


def test_tracking_keeps_a_slope_near_x_ref_that_the_report_lacks():
    def slope(config, x):
        dx = 1e-6
        return (step_reward(step(x=x + dx), config)[0] - step_reward(step(x=x), config)[0]) / dx

    for x in (0.002, 0.01, 0.02):  # within σ_x
        assert slope(option("tracking"), x) < 3 * slope(CONFIG, x) < 0  # > 3× as steep
    assert slope(CONFIG, 0.002) == pytest.approx(-0.75 / (2 * X_MAX) * SCALE)


def test_guarded_penalises_safeguard_activity():
    config = option("guarded")
    free = step(theta=2.0)
    assert step_reward(free, config) == step_reward(free, CONFIG)
    value, region = step_reward(step(theta=2.0, applied=-V_MAX, guarded=True), config)
    assert region is Region.B
    assert value == pytest.approx(0.25 * SCALE * (math.cos(2.0) - 3) - 0.5 * SCALE)
    heavier = option("guarded", guard_penalty=2.0)
    assert step_reward(step(applied=0.0, guarded=True), heavier)[0] == pytest.approx(-SCALE)


def test_guard_gap_penalises_the_override_by_its_size():
    config = option("guard_gap")
    # The agent asks +v_max, the position safeguard drives -v_max: the gap is 2 v_max, all of κ.
    value, _ = step_reward(step(v=V_MAX, applied=-V_MAX, guarded=True), config)
    assert value == pytest.approx(SCALE - 0.5 * SCALE)
    # The ω safeguard nulls a quarter-speed command: gap v_max/4, an eighth of κ (1-γ).
    value, _ = step_reward(step(v=V_MAX / 4, applied=0.0, guarded=True), config)
    assert value == pytest.approx(SCALE - 0.5 * SCALE / 8)
    # Clipping alone is region C's business, not the gap's; agreeing with the safeguard is free.
    assert step_reward(step(v=0.9), config) == step_reward(step(v=0.9), CONFIG)
    assert step_reward(step(v=-V_MAX, applied=-V_MAX, guarded=True), config)[0] == SCALE


def test_guarded_tracking_is_tracking_less_the_activity_penalty():
    config = option("guarded_tracking")
    state = step(x=0.01, applied=0.0, guarded=True)
    tracking = step_reward(state, option("tracking"))[0]
    assert step_reward(state, config)[0] == pytest.approx(tracking - 0.5 * SCALE)


def energy(theta, omega):
    """e = ω̂²/(2 ω0²) + cos θ, the pole's energy in units of m g l."""
    return 0.5 * (omega / OMEGA0) ** 2 + math.cos(theta)


def test_the_energy_term_is_the_height_at_rest_and_the_energy_in_a_swing():
    config = option("guarded_tracking_energy")
    tracking = option("guarded_tracking")
    for theta in np.linspace(THRESH + 1e-6, math.pi, 50):  # at rest: the report's cos θ
        at_rest = step(theta=theta)
        assert step_reward(at_rest, config)[0] == pytest.approx(step_reward(at_rest, tracking)[0])
    # Through the bottom with the energy of resting upright: B's best, -(1-γ)/2.
    swing = math.sqrt(4) * OMEGA0  # e = 2 - 1 = 1
    assert step_reward(step(theta=math.pi, omega=swing), config) == (
        pytest.approx(-SCALE / 2),
        Region.B,
    )
    assert step_reward(step(theta=math.pi, omega=swing), tracking)[0] == pytest.approx(-SCALE)
    # Half that speed at the bottom, e = -0.5; 1.5 times the upright energy, e = 1.5 -> ε = 0.5.
    assert step_reward(step(theta=math.pi, omega=swing / 2), config)[0] == pytest.approx(
        0.25 * SCALE * (-0.5 - 3)
    )
    over = step(theta=math.pi / 2, omega=OMEGA0 * math.sqrt(3))
    assert energy(math.pi / 2, over.omega_hat_rad_s) == pytest.approx(1.5)
    assert step_reward(over, config)[0] == pytest.approx(0.25 * SCALE * (0.5 - 3))
    # Far beyond: ε bottoms out at -1, B's range holds.
    assert step_reward(step(theta=2.0, omega=10 * OMEGA0), config)[0] == pytest.approx(-SCALE)
    # A and C are guarded_tracking's, and the guard penalty stays.
    for state in (step(theta=0.3, omega=2.0, x=0.01), step(v=0.9, theta=2.0, omega=5.0)):
        assert step_reward(state, config) == step_reward(state, tracking)
    guarded = step(theta=2.0, omega=3.0, applied=0.0, guarded=True)
    free = step(theta=2.0, omega=3.0)
    assert step_reward(guarded, config)[0] == pytest.approx(
        step_reward(free, config)[0] - 0.5 * SCALE
    )


def test_the_energy_term_pays_a_swings_gain_of_energy_where_the_height_does_not():
    """A swing that gains energy gets the energy term's reward at once, at every angle: a swing
    from hanging to the top's energy, passing the bottom, is worth more at the bottom."""
    config = option("guarded_tracking_energy")
    low, high = (step(theta=math.pi, omega=w * OMEGA0) for w in (1.0, 1.8))
    assert step_reward(high, config)[0] > step_reward(low, config)[0]
    assert step_reward(high, CONFIG)[0] == step_reward(low, CONFIG)[0]  # the height: the same


def test_the_energy_term_needs_the_pendulums_frequency():
    config = option("guarded_tracking_energy")
    with pytest.raises(ValueError, match="needs the pendulum's ω0"):
        step_reward(StepInputs(0.0, 2.0, 1.0, 0.0, 0.0), config)
    assert step_reward(StepInputs(0.0, 0.1, 1.0, 0.0, 0.0), config)[1] is Region.A  # unused


def test_an_unknown_reward_names_the_known_ones():
    with pytest.raises(ValueError, match="unknown reward 'best'; known: report, tracking"):
        ControlConfig(reward="best")
    assert set(REWARDS) == {
        "report",
        "tracking",
        "guarded",
        "guard_gap",
        "guarded_tracking",
        "guarded_tracking_energy",
    }


@pytest.mark.parametrize("name", sorted(REWARDS))
def test_every_option_keeps_the_regions_and_their_ranges_less_its_penalty(name):
    config, penalty = option(name), REWARDS[name].penalty is not None
    rng = np.random.default_rng(2)
    for _ in range(500):
        v, theta = rng.uniform(-0.5, 0.5), rng.uniform(-math.pi, math.pi)
        omega, x, x_ref = rng.uniform(-30, 30), rng.uniform(-0.22, 0.22), rng.uniform(-0.2, 0.2)
        guarded = bool(rng.integers(2))
        state = step(v, theta, omega, x, x_ref, rng.uniform(-V_MAX, V_MAX), guarded)
        value, region = step_reward(state, config)
        assert region is reward(v, theta, omega, x, x_ref, CONFIG)[1]
        low, high = {Region.B: (-SCALE, -SCALE / 2), Region.A: (-SCALE / 2, SCALE)}[region]
        low -= 0.5 * SCALE * penalty
        assert low - 1e-12 <= value <= high + 1e-12


def test_a_share_of_the_penalty_takes_that_share_of_kappa():
    guarded = step(theta=2.0, applied=-V_MAX, guarded=True)
    config = option("guarded")
    full, region = step_reward(guarded, config)
    assert step_reward(guarded, config, 0.0) == (step_reward(guarded, CONFIG)[0], region)
    assert step_reward(guarded, config, 0.25)[0] == pytest.approx(full + 0.75 * 0.5 * SCALE)


def test_kappas_ramp_grows_over_the_tasks_steps_across_episodes_and_checkpoints():
    ramp = option("guarded", guard_penalty_ramp_s=1.0)  # κ reached after 50 steps
    envs = [twin.make_env("long_rod", config=c, time_limit_s=float("inf")) for c in (ramp, CONFIG)]

    def penalties(steps):
        """κ (1−γ) share taken in each step: the report's reward less the ramped one's."""
        found = []
        for n in range(steps):
            ramped, report = (env.step(np.ones(1)) for env in envs)  # into the position guard
            if ramped.observation["safeguard"] != Safeguard.NONE:
                found.append((n, (report.reward - ramped.reward) / (0.5 * SCALE)))
            else:
                assert ramped.reward == report.reward
        return found

    for env in envs:
        env.reset()
    first = penalties(30)
    for env in envs:  # a new episode goes on counting
        env.reset()
    second = penalties(60)
    assert len(first) >= 5 and len(second) >= 20
    for n, share in first:
        assert share == pytest.approx(n / 50)
    for n, share in second:
        assert share == pytest.approx(min(1.0, (30 + n) / 50))
    restored = twin.make_env("long_rod", config=ramp, time_limit_s=float("inf"))
    restored.reset()
    set_env_state(restored, get_env_state(envs[0]))
    assert restored.task.steps_run == 90 and restored.task.penalty_share == 1.0

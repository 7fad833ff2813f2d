"""Trial metrics as defined in eval.metrics, on trials with known answers."""

import numpy as np
import pytest

from eval.metrics import trial_metrics
from twin.reward import Region
from twin.safeguard import Safeguard
from twin.trial import Trial

DT_S = 0.02


def make_trial(theta, x, safeguard=None, region=None, hard_limit_hit=False, x_ref=0.0):
    n = len(theta)
    zeros = np.zeros(n)
    return Trial(
        t_s=np.arange(n) * DT_S,
        x_m=np.asarray(x, dtype=float),
        theta_rad=np.asarray(theta, dtype=float),
        v_hat_m_s=zeros,
        omega_hat_rad_s=zeros,
        a=zeros,
        v_star_applied_m_s=zeros,
        reward=zeros,
        region=np.full(n, Region.B) if region is None else region,
        safeguard=np.zeros(n) if safeguard is None else safeguard,
        x_ref_m=np.broadcast_to(np.asarray(x_ref, dtype=float), (n,)),
        hard_limit_hit=hard_limit_hit,
    )


def test_swing_up_settling_and_rms_while_held():
    n = 1001  # 20 s
    t = np.arange(n) * DT_S
    theta = np.where(t < 4.0, 3.0, 0.05)
    x = np.where(t < 9.0, 0.05, 0.005)  # 5 cm off until 9 s, then within the 1 cm band
    m = trial_metrics(make_trial(theta, x))
    assert m["swing_up_time_s"] == pytest.approx(4.0) and m["held"]
    assert m["time_to_x_ref_s"] == pytest.approx(9.0)
    assert trial_metrics(make_trial(theta, x + 0.01))["time_to_x_ref_s"] is None  # 1.5 cm off
    assert m["rms_theta_rad"] == pytest.approx(0.05)
    held = t >= 4.0
    assert m["rms_x_error_m"] == pytest.approx(np.sqrt(np.mean(x[held] ** 2)))
    assert m["peak_abs_x_m"] == pytest.approx(0.05)
    assert m["hard_limit_hits"] == 0


def test_no_swing_up_leaves_the_held_metrics_empty():
    m = trial_metrics(make_trial(np.full(200, 2.0), np.zeros(200), hard_limit_hit=True))
    assert m["swing_up_time_s"] is None and not m["held"]
    assert m["time_to_x_ref_s"] is m["rms_x_error_m"] is m["rms_theta_rad"] is None
    assert m["hard_limit_hits"] == 1


def test_safeguard_counts_times_and_region_shares():
    safeguard = np.zeros(101)
    safeguard[10:20] = Safeguard.POSITION
    safeguard[40:45] = Safeguard.POSITION
    safeguard[60:90] = Safeguard.ANGULAR_SPEED
    region = np.full(101, Region.B)
    region[51:] = Region.A  # steps 1..100: 50 in B, 50 in A
    m = trial_metrics(make_trial(np.full(101, 2.0), np.zeros(101), safeguard, region))
    assert m["safeguards"]["position"] == {"activations": 2, "active_s": pytest.approx(0.3)}
    assert m["safeguards"]["angular_speed"] == {"activations": 1, "active_s": pytest.approx(0.6)}
    assert m["region_share"] == {"C": 0.0, "B": 0.5, "A": 0.5}


def test_a_cart_that_never_settles_has_no_time_to_x_ref():
    t = np.arange(501) * DT_S
    m = trial_metrics(make_trial(np.full(501, 0.0), 0.05 * np.sin(t)))
    assert m["swing_up_time_s"] == 0.0
    assert m["time_to_x_ref_s"] is None


def test_x_ref_steps_settling_overshoot_and_pole():
    t = np.arange(1001) * DT_S  # 20 s, upright throughout but for a dip at 15 s
    x_ref = np.select([t < 8.0, t < 14.0], [0.0, 0.1], -0.1)
    # After 8 s: x rises to 0.12 (2 cm past 0.1) at 9 s, back within 1 cm from 10 s on.
    x = np.interp(t, [0, 8, 9, 10, 14, 16, 20], [0, 0, 0.12, 0.105, 0.1, -0.13, -0.13])
    theta = np.where((t > 15) & (t < 15.2), 0.3, 0.05)
    m = trial_metrics(make_trial(theta, x, x_ref=x_ref))
    first, second = m["x_ref_steps"]
    assert first["t_s"] == pytest.approx(8.0) and (first["from_m"], first["to_m"]) == (0.0, 0.1)
    # 0.12 -> 0.105 over 9..10 s: within 1 cm (≤ 0.11) from 9 + 2/3 s on.
    assert first["settling_time_s"] == pytest.approx(1 + 2 / 3, abs=DT_S)
    assert first["overshoot_m"] == pytest.approx(0.02)
    assert first["overshoot_percent"] == pytest.approx(20.0)
    assert first["pole_up"]
    # Down by 0.2 m to -0.1: x ends 3 cm below, past it, never within 1 cm: not settled.
    assert second["settling_time_s"] is None
    assert second["overshoot_m"] == pytest.approx(0.03)
    assert second["overshoot_percent"] == pytest.approx(15.0)
    assert not second["pole_up"]
    # The RMS follows the steps of x_ref, over the upright stretch (to the dip at 15 s).
    upright = t <= 15.0
    assert m["rms_x_error_m"] == pytest.approx(np.sqrt(np.mean((x - x_ref)[upright] ** 2)))
    assert trial_metrics(make_trial(theta, x))["x_ref_steps"] == []


def test_the_pumping_ends_at_region_a_after_counted_half_swings():
    """From rest, four half-swings of growing amplitude about hanging (through θ = ±π, where
    the wrapped angle jumps) until the fourth reaches within π/4 of upright."""
    t = np.arange(251) * DT_S  # 5 s
    knots_s = [0.0, 0.2, 0.7, 1.2, 1.7, 2.2, 2.7, 3.2, 3.7, 5.0]
    from_hanging = [0.0, 0.0, 0.5, 0.0, -1.0, 0.0, 1.5, 0.0, -np.pi, -np.pi]
    theta = np.remainder(np.pi + np.interp(t, knots_s, from_hanging) + np.pi, 2 * np.pi) - np.pi
    m = trial_metrics(make_trial(theta, np.zeros(len(t))))
    entered_s = 3.2 + 0.5 * (3 * np.pi / 4) / np.pi  # 3.575 s, on the 20 ms grid: 3.58 s
    assert m["region_a_time_s"] == pytest.approx(np.ceil(entered_s / DT_S) * DT_S)
    assert m["half_swings_to_region_a"] == 4
    assert m["half_swings_to_swing_up"] == 4  # the fourth stays up
    still = trial_metrics(make_trial(np.full(100, np.pi), np.zeros(100)))
    assert still["region_a_time_s"] is still["half_swings_to_region_a"] is None


def from_hanging_trial(knots_s, from_hanging_rad, seconds):
    """A trial whose pole's angle from hanging runs through the knots, then stays."""
    t = np.arange(round(seconds / DT_S) + 1) * DT_S
    theta = np.remainder(np.interp(t, knots_s, from_hanging_rad), 2 * np.pi) - np.pi
    return trial_metrics(make_trial(theta, np.zeros(len(t))))


def test_a_swing_into_region_a_that_is_caught_ends_the_half_swings_to_the_swing_up():
    """Three half-swings, the third up to upright (π from hanging), held there."""
    m = from_hanging_trial([0.0, 0.3, 0.6, 1.0, 20.0], [0.0, 1.0, -2.0, np.pi, np.pi], 15.0)
    assert m["held"] and m["half_swings_to_region_a"] == m["half_swings_to_swing_up"] == 3


def test_a_swing_into_region_a_that_falls_back_costs_half_swings_to_the_swing_up():
    """The third half-swing turns back 0.6 rad short of upright (inside region A), the pole
    falls back through hanging and on round to upright from the other side: one half-swing
    more (no reversal where it passes through hanging)."""
    knots_s = [0.0, 0.3, 0.6, 1.0, 1.6, 20.0]
    from_hanging = [0.0, 1.0, -2.0, np.pi - 0.6, -np.pi, -np.pi]
    m = from_hanging_trial(knots_s, from_hanging, 15.0)
    assert m["held"] and m["half_swings_to_region_a"] == 3
    assert m["half_swings_to_swing_up"] == 4

"""Trial metrics as defined in eval.metrics, on trials with known answers."""

import numpy as np
import pytest

from eval.metrics import trial_metrics
from twin.reward import Region
from twin.safeguard import Safeguard
from twin.trial import Trial

DT_S = 0.02


def make_trial(theta, x, safeguard=None, region=None, hard_limit_hit=False):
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
        hard_limit_hit=hard_limit_hit,
    )


def test_swing_up_settling_and_rms_while_held():
    n = 1001  # 20 s
    t = np.arange(n) * DT_S
    theta = np.where(t < 4.0, 3.0, 0.05)
    x = np.where(t < 9.0, 0.05, 0.01)  # 5 cm off until 9 s, then within the 2 cm band
    m = trial_metrics(make_trial(theta, x), x_ref_m=0.0)
    assert m["swing_up_time_s"] == pytest.approx(4.0) and m["held"]
    assert m["time_to_x_ref_s"] == pytest.approx(9.0)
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
    m = trial_metrics(make_trial(np.full(501, 0.0), 0.05 * np.sin(t)), x_ref_m=0.0)
    assert m["swing_up_time_s"] == 0.0
    assert m["time_to_x_ref_s"] is None

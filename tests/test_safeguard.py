"""Safeguard entry, hold and release, and their precedence."""

import math

import pytest

from twin.config import ControlConfig
from twin.safeguard import AngularSpeedSafeguard, PositionSafeguard, Safeguard, Safeguards

CONFIG = ControlConfig()
V_MAX = CONFIG.v_max_m_s


def test_position_safeguard_enters_on_the_predicted_position():
    guard = PositionSafeguard(CONFIG)
    # 3 T_s v* = 0.03 m at v_max: x = 0.139 predicts 0.169 (< x_safe), x = 0.141 predicts 0.171.
    assert guard(0.139, V_MAX) is None
    assert guard(0.141, V_MAX) == -V_MAX
    # The prediction uses the command clipped to ±v_max: a huge command does not trigger early.
    assert PositionSafeguard(CONFIG)(0.0, 100.0) is None
    # Moving away from the limit does not trigger.
    assert PositionSafeguard(CONFIG)(0.16, -V_MAX) is None
    assert PositionSafeguard(CONFIG)(-0.141, -V_MAX) == V_MAX


def test_position_safeguard_drives_back_until_x_is_about_zero():
    guard = PositionSafeguard(CONFIG)
    assert guard(-0.18, 0.0) == V_MAX
    for x in (-0.1, -0.05, -0.011):
        assert guard(x, -V_MAX) == V_MAX, "it holds whatever the agent commands"
    assert guard(-0.009, -V_MAX) is None  # released within x_release = 0.01 m of zero
    assert not guard.active


def test_angular_speed_safeguard_has_hysteresis():
    guard = AngularSpeedSafeguard(CONFIG)
    assert guard(6 * math.pi - 0.01) is None
    assert guard(-6 * math.pi) == 0.0  # |ω̂| >= ω_safe+ enters
    assert guard(1.0) == 0.0  # holds between the limits
    assert guard(math.pi / 10 + 0.01) == 0.0
    assert guard(-math.pi / 10) is None  # |ω̂| <= ω_safe- releases
    assert guard(1.0) is None


def test_combined_safeguards_clip_and_report_which_one_acts():
    guards = Safeguards(CONFIG)
    assert guards.apply(0.3, 0.0, 0.0) == (0.3, Safeguard.NONE)
    assert guards.apply(2.0, 0.0, 0.0) == (V_MAX, Safeguard.NONE)  # clipped at the servo
    assert guards.apply(0.3, 0.0, 20.0) == (0.0, Safeguard.ANGULAR_SPEED)
    # Both active: the position safeguard wins, it protects the hardware.
    assert guards.apply(0.3, 0.169, 20.0) == (-V_MAX, Safeguard.POSITION)
    guards.reset()
    assert guards.apply(0.3, 0.0, 0.0) == (0.3, Safeguard.NONE)


@pytest.mark.parametrize("x_safe", [0.1, 0.15])
def test_threshold_follows_the_config(x_safe):
    config = ControlConfig(x_safe_m=x_safe)
    assert PositionSafeguard(config)(x_safe - 0.031, V_MAX) is None
    assert PositionSafeguard(config)(x_safe - 0.029, V_MAX) == -V_MAX

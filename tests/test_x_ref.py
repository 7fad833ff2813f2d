"""x_ref as a command over time: the schedule, its parser, the task and trial following it."""

import numpy as np
import pytest

import twin
from twin.trial import run_trial
from twin.x_ref import XRefSchedule


def test_a_schedule_holds_each_step_until_the_next():
    schedule = XRefSchedule.parse("0:0,8:0.1,14:-0.1")
    assert schedule == XRefSchedule((0.0, 8.0, 14.0), (0.0, 0.1, -0.1))
    assert [schedule(t) for t in (0.0, 7.99, 8.0, 13.9, 14.0, 99.0)] == [0, 0, 0.1, 0.1, -0.1, -0.1]
    np.testing.assert_array_equal(schedule(np.array([0.0, 8.0, 20.0])), [0.0, 0.1, -0.1])
    assert XRefSchedule.constant(0.05)(3.0) == 0.05


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("0:0,8", "expected steps TIME_S:X_M separated by commas (e.g. 0:0,8:0.1), got '8'"),
        ("0:0,a:0.1", "got 'a:0.1' in '0:0,a:0.1'"),
        ("2:0.1", "an x_ref schedule starts at t = 0, not 2 s"),
        ("0:0,8:0.1,8:0", "an x_ref schedule's times must ascend, got (0.0, 8.0, 8.0)"),
        ("0:0,inf:0.1", "must be finite"),
    ],
)
def test_a_malformed_schedule_says_what_is_wrong(text, message):
    with pytest.raises(ValueError) as error:
        XRefSchedule.parse(text)
    assert message in str(error.value)


def test_the_observation_and_the_trial_follow_the_schedule():
    schedule = XRefSchedule.parse("0:0.02,0.1:0.05,0.3:-0.1")
    env = twin.make_env("long_rod", x_ref_m=schedule, time_limit_s=float("inf"))
    trial = run_trial(env, lambda o: np.zeros(1), 0.4)
    expected = schedule(np.round(trial.t_s / 0.02) * 0.02 + 1e-9)
    np.testing.assert_array_equal(trial.x_ref_m, expected)
    assert trial.x_ref_m[5] == 0.05 and trial.x_ref_m[4] == 0.02  # 5 T_s = 0.1 s exactly
    features = env.task.features()
    assert features[6] == pytest.approx(-0.1 / 0.2)  # x_ref_k / x_max (eq. obs_design)
    env.reset()
    assert env.task.x_ref_m == 0.02  # each episode starts at the schedule's start


def test_a_schedule_beyond_x_safe_is_refused():
    with pytest.raises(ValueError, match=r"x_ref_m must lie within ±x_safe = ±0.17 m, got 0.18"):
        twin.make_env("long_rod", x_ref_m=XRefSchedule.parse("0:0,1:0.18"))

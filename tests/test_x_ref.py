"""x_ref as a command over time: the schedule, its parser, the task and trial following it;
random practice steps to train on."""

import numpy as np
import pytest

import twin
from twin.snapshot import get_env_state, set_env_state
from twin.trial import run_trial
from twin.x_ref import PracticeSteps, XRefSchedule, settles_at, settling_time_s

PRACTICE = PracticeSteps(range_m=0.1, hold_s=0.2)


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


def practised_x_ref(env, seconds: float) -> np.ndarray:
    """x_ref_k of each step of ``seconds`` with the cart held (action 0)."""
    steps = [env.step(np.zeros(1)) for _ in range(round(seconds / 0.02))]
    return np.array([float(t.observation["x_ref"]) for t in steps])


def test_practice_holds_0_through_the_first_hold_then_draws_a_new_x_ref_each_hold():
    env = twin.make_env("long_rod", seed=3, x_ref_m=PRACTICE, time_limit_s=float("inf"))
    env.reset()
    x_ref = practised_x_ref(env, 1.2)
    holds = x_ref.reshape(6, 10)  # ten steps a hold; x_ref_k is the value after step k
    assert (x_ref[:9] == 0).all()
    assert all(len(set(hold[:-1])) == 1 for hold in holds[1:])  # constant within a hold
    values = holds[1:, 0]
    assert len(set(values)) == 5 and (np.abs(values) <= 0.1).all()
    again = twin.make_env("long_rod", seed=3, x_ref_m=PRACTICE, time_limit_s=float("inf"))
    again.reset()
    np.testing.assert_array_equal(practised_x_ref(again, 1.2), x_ref)  # the seed's draws
    other = twin.make_env("long_rod", seed=4, x_ref_m=PRACTICE, time_limit_s=float("inf"))
    other.reset()
    assert not np.array_equal(practised_x_ref(other, 1.2), x_ref)
    env.reset()  # a restart swings up from rest at 0 again
    assert (practised_x_ref(env, 0.18) == 0).all()


def test_practice_goes_on_from_a_snapshot_as_it_would_have():
    env = twin.make_env("long_rod", seed=1, x_ref_m=PRACTICE, time_limit_s=float("inf"))
    env.reset()
    practised_x_ref(env, 0.5)  # mid-hold
    snapshot = get_env_state(env)
    expected = practised_x_ref(env, 0.6)
    restored = twin.make_env("long_rod", seed=9, x_ref_m=PRACTICE, time_limit_s=float("inf"))
    restored.reset()
    set_env_state(restored, snapshot)
    np.testing.assert_array_equal(practised_x_ref(restored, 0.6), expected)
    plain = twin.make_env("long_rod", time_limit_s=float("inf"))
    plain.reset()
    with pytest.raises(ValueError, match="saved with x_ref practice, the integral observation"):
        set_env_state(plain, snapshot)


@pytest.mark.parametrize(
    ("practice", "message"),
    [
        (dict(range_m=0.0), "x_ref practice needs a range > 0 m, got 0.0"),
        (dict(range_m=0.1, hold_s=0.0), "x_ref practice needs a hold > 0 s, got 0.0"),
        (dict(range_m=float("nan")), "x_ref practice needs a range > 0 m"),
    ],
)
def test_a_practice_without_a_range_or_a_hold_is_refused(practice, message):
    with pytest.raises(ValueError, match=message):
        PracticeSteps(**practice)


def test_a_practice_beyond_x_safe_is_refused():
    with pytest.raises(ValueError, match=r"x_ref_m must lie within ±x_safe = ±0.17 m, got 0.2"):
        twin.make_env("long_rod", x_ref_m=PracticeSteps(0.2))


@pytest.mark.parametrize(
    ("error_m", "index"),
    [
        ([0.0, 0.005, -0.01], 0),  # within the band throughout (its edge included)
        ([0.05, -0.02, 0.01, 0.0], 2),  # settles after its last excursion
        ([0.0, 0.02, 0.0, -0.011], None),  # outside at the end
        ([], None),
    ],
)
def test_settling_is_from_the_last_excursion_out_of_the_band_on(error_m, index):
    assert settles_at(np.array(error_m)) == index


def test_a_settling_time_counts_from_the_given_instant_to_the_settled_sample():
    t_s = np.array([12.0, 12.02, 12.04, 12.06])
    assert settling_time_s(t_s, np.array([0.05, -0.02, 0.01, 0.0]), 11.5) == pytest.approx(0.54)
    assert settling_time_s(t_s, np.array([0.0, 0.02, 0.0, -0.011]), 11.5) is None

"""The time-optimal swing-up (eval.optimal): its sensitivities, its limits as the twin's
safeguards see them, its solver on a short problem, and the replay's hand-over to the LQR."""

import json
import math

import numpy as np
import pytest

import twin
from eval import optimal
from eval.metrics import trial_metrics
from eval.optimal import Optimum, Shooting, optimum_metrics, reference_trial, replay, time_optimal
from twin.cli import InputError
from twin.config import ControlConfig
from twin.environment import make_physics
from twin.safeguard import Safeguard
from twin.trial import run_trial

CONFIG = ControlConfig()


def shooting(limits: str = "safeguards", model: str = "long_rod") -> Shooting:
    return Shooting(make_physics(model), CONFIG, limits)


def test_sensitivities_are_the_simulations_differences():
    problem = shooting()
    u = 0.9 * np.sin(np.linspace(0.0, 8.0, 60))
    z, sensitivity = problem.trajectory(u), problem.sensitivities(u)
    for j in (0, 17, 59):
        nudged = u.copy()
        nudged[j] += 1e-5
        z_nudged = problem.trajectory(nudged)
        np.testing.assert_allclose(sensitivity[:, j], (z_nudged - z) / 1e-5, atol=1e-3)
        assert not sensitivity[: j + 1, j].any()  # a command moves only what comes after it


def test_the_position_margin_turns_negative_where_the_safeguard_engages():
    """Full speed outward: the margin's first negative row is the step at which the twin's
    position safeguard takes over the same commands."""
    u = np.ones(40)
    margin = shooting().margins(u)[: len(u) + 1]  # the upper side of |x + 3 T_s v*|
    first_negative = int(np.flatnonzero(margin < 0)[0])
    env = twin.make_env("long_rod", config=CONFIG, time_limit_s=float("inf"))
    trial = run_trial(env, lambda features: np.ones(1), seconds=len(u) * CONFIG.dt_s)
    engaged = int(np.flatnonzero(trial.safeguard == Safeguard.POSITION)[0])
    assert engaged - 1 == first_negative  # trial row k + 1 holds command k's safeguard


def test_rail_limits_bound_x_only():
    u = np.ones(40)
    problem = shooting("rail")
    margin = problem.margins(u)
    x = problem.trajectory(u)[:, 0]
    assert len(margin) == 2 * len(x)
    np.testing.assert_allclose(margin[: len(x)], CONFIG.x_safe_m - x)


def test_refuses_a_servo_with_a_delay():
    with pytest.raises(InputError, match="servo_delay_s"):
        Shooting(make_physics("long_rod", servo_delay_s=0.01), CONFIG, "rail")


def test_solves_a_short_swing_to_rest():
    """From hanging rest to a turning point 0.5 rad out in 1 s: found, and the commands meet
    goal and limits when simulated again."""
    problem = shooting()
    target_rad = math.pi - 0.5
    u, found = problem.solve(np.zeros(50), target_rad)
    assert found and np.all(np.abs(u) <= 1.0)
    z = problem.trajectory(u)
    assert abs(z[-1, 1] - target_rad) < 1e-3 and abs(z[-1, 3]) < 1e-3
    assert problem.margins(u).min() > -1e-3


def test_an_unreachable_goal_is_not_found():
    """Upright in 0.4 s is beyond any command sequence."""
    u, found = shooting().solve(np.zeros(20), 0.0)
    assert not found


def reference_as_optimum(model: str = "long_rod") -> Optimum:
    """The reference's own commands to a few steps past its swing-up, as an ``Optimum``."""
    reference = reference_trial(model, CONFIG)
    steps = round(trial_metrics(reference)["swing_up_time_s"] / CONFIG.dt_s) + 5
    u = np.clip(reference.a[1 : steps + 1], -1.0, 1.0)
    return Optimum(model, "safeguards", u, shooting().trajectory(u), CONFIG.dt_s)


def test_replay_hands_over_to_the_lqr():
    """The reference's own commands replayed swing up as the reference does, and the LQR
    holds the pole after them."""
    optimum = reference_as_optimum()
    swing_up_s = trial_metrics(reference_trial("long_rod", CONFIG))["swing_up_time_s"]
    metrics = optimum_metrics(optimum, replay(optimum))
    assert metrics["replay"]["held"]
    assert metrics["replay"]["swing_up_time_s"] == pytest.approx(swing_up_s, abs=0.021)
    assert metrics["optimal_time_s"] == pytest.approx(len(optimum.u) * CONFIG.dt_s)
    assert metrics["region_a_time_s"] < metrics["upright_band_time_s"] < metrics["optimal_time_s"]


def test_writes_what_it_found(tmp_path, monkeypatch, capsys):
    """The command line's outputs, the search replaced by the reference's commands."""
    optimum = reference_as_optimum()
    monkeypatch.setattr(optimal, "time_optimal", lambda *args, **kwargs: optimum)
    optimal.main(["--out", str(tmp_path), "--no-progress"])
    document = json.loads((tmp_path / "optimal.json").read_text())
    assert document["optimal_time_s"] == pytest.approx(optimum.time_s)
    np.testing.assert_allclose(document["commands_m_s"], optimum.u * CONFIG.v_max_m_s)
    assert document["replay"]["held"]
    for name in ("metrics.json", "timeseries.png", "rollout.rrd"):
        assert (tmp_path / name).stat().st_size > 0
    assert f"T* = {optimum.time_s:.2f} s" in capsys.readouterr().out


@pytest.mark.slow
@pytest.mark.parametrize("model", ["long_rod", "short_rod"])
def test_the_optimum_beats_the_reference_without_a_safeguard(model):
    optimum = time_optimal(model, "safeguards", CONFIG, progress=False)
    metrics = optimum_metrics(optimum, replay(optimum))
    reference_s = trial_metrics(reference_trial(model, CONFIG))["swing_up_time_s"]
    replayed = metrics["replay"]
    assert replayed["held"] and replayed["swing_up_time_s"] < reference_s
    assert all(entry["activations"] == 0 for entry in replayed["safeguards"].values())

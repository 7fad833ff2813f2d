"""eval.reward_map: the map and the options figure for every reward option; the map's grid is
the option's reward; the options figure draws each option's position term and penalty."""

import matplotlib.pyplot as plt
import numpy as np
import pytest

from eval import reward_map
from twin.config import ControlConfig
from twin.reward import REWARDS, Region, StepInputs, step_reward

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("name", REWARDS)
def test_both_figures_are_written_for_each_option(name, tmp_path):
    map_path, options_path = reward_map.main(["--reward", name, "--out", str(tmp_path / "m.png")])
    assert map_path == tmp_path / "m.png" and options_path == tmp_path / "m_options.png"
    assert map_path.read_bytes()[:8] == options_path.read_bytes()[:8] == PNG


def test_the_tracking_map_differs_from_the_reports_in_region_a_only():
    tracking = ControlConfig(reward="tracking")
    theta, omega, r, region = reward_map.reward_grid(tracking, x_error_m=0.01, n_theta=61)
    _, _, r_report, region_report = reward_map.reward_grid(
        ControlConfig(), x_error_m=0.01, n_theta=61
    )
    assert (region == region_report).all()
    in_a = region == Region.A
    assert in_a.any() and (~in_a).any()
    assert (r[in_a] < r_report[in_a]).all()  # 1 cm beside x_ref costs more
    assert (r[~in_a] == r_report[~in_a]).all()
    for i, j in [(0, 0), (100, 30), (150, 25), (200, 60)]:
        step = StepInputs(0.0, theta[j], omega[i], -0.01, 0.0)
        assert (r[i, j], region[i, j]) == step_reward(step, tracking)
    at_x_ref = reward_map.reward_grid(tracking, n_theta=61)[2]
    assert (at_x_ref == reward_map.reward_grid(ControlConfig(), n_theta=61)[2]).all()


@pytest.fixture
def drawn(monkeypatch, tmp_path):
    """The options figure's lines, panel by panel, as {first option named: (x, y)}, and the
    option names of each panel's legend."""
    figures = []
    monkeypatch.setattr(reward_map, "save_figure", lambda fig, path: figures.append(fig))
    reward_map.plot_options(tmp_path / "options.png", ControlConfig())
    (fig,) = figures
    panels = [{line.get_label(): line.get_xydata().T for line in ax.get_lines()} for ax in fig.axes]
    plt.close(fig)
    names = [sorted(n for label in lines for n in label.split(", ")) for lines in panels]
    return [{label.split(", ")[0]: xy for label, xy in lines.items()} for lines in panels], names


def test_each_panel_labels_every_option_once(drawn):
    _, names = drawn
    assert names == [sorted(REWARDS)] * 2


def test_tracking_is_steeper_than_the_report_within_1_cm_of_x_ref(drawn):
    (position, _), _ = drawn
    (e_m, report), (_, tracking) = position["report"], position["tracking"]
    near = np.abs(e_m) <= 0.01
    assert near.sum() > 10
    assert report.max() == tracking.max() == report[e_m == 0]  # equal at x_ref
    slope_report = np.abs(np.diff(report[near]) / np.diff(e_m[near]))
    slope_tracking = np.abs(np.diff(tracking[near]) / np.diff(e_m[near]))
    assert (slope_tracking > slope_report).all()


def test_the_penalties_against_the_gap(drawn):
    (_, penalty), _ = drawn
    config = ControlConfig()
    full = config.guard_penalty * (1 - config.gamma)
    gap_m_s, none = penalty["report"]
    assert gap_m_s[-1] == pytest.approx(2 * config.v_max_m_s)
    assert (none == 0).all()
    assert penalty["guarded"][1] == pytest.approx(np.full_like(gap_m_s, full))
    assert penalty["guard_gap"][1] == pytest.approx(full * gap_m_s / (2 * config.v_max_m_s))


def test_the_energy_map_differs_from_guarded_trackings_in_a_swing_through_region_b_only():
    energy, tracking = (
        ControlConfig(reward=name) for name in ("guarded_tracking_energy", "guarded_tracking")
    )
    omega0_rad_s = 5.8
    theta, omega, r, region = reward_map.reward_grid(energy, 0.0, omega0_rad_s, n_theta=61)
    _, _, r_tracking, _ = reward_map.reward_grid(tracking, 0.0, omega0_rad_s, n_theta=61)
    in_b, still = region == Region.B, np.abs(omega)[:, None] < 1e-9
    assert (r[~in_b] == r_tracking[~in_b]).all()
    assert np.allclose(r[in_b & still], r_tracking[in_b & still])
    assert (r[in_b & ~still] != r_tracking[in_b & ~still]).mean() > 0.9
    i, j = 150, 5
    step = StepInputs(0.0, theta[j], omega[i], 0.0, 0.0, omega0_rad_s=omega0_rad_s)
    assert (r[i, j], region[i, j]) == step_reward(step, energy)

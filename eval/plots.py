"""Figures of trials, for people who would rather look than read (PNG, ``twin.figures``)."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt

from twin.figures import save_figure
from twin.safeguard import Safeguard
from twin.trial import UPRIGHT_RAD, Trial
from twin.wrap import break_at_wrap


def plot_trial(trial: Trial, path: Path, title: str, swing_up_time_s: float | None) -> None:
    """x (and x_ref), θ, v* and safeguard activity over time, like the report's Fig.
    timeseries."""
    fig, axes = plt.subplots(4, 1, figsize=(9, 8), sharex=True)
    t = trial.t_s
    axes[0].plot(t, trial.x_m, label="x")
    axes[0].step(t, trial.x_ref_m, where="post", color="tab:cyan", label="x_ref")
    axes[0].axhline(0.17, color="orange", linestyle=":", label="±x_safe")
    axes[0].axhline(-0.17, color="orange", linestyle=":")
    axes[0].set_ylabel("x [m]")
    axes[1].plot(*break_at_wrap(t, trial.theta_rad), label="θ")
    axes[1].axhspan(-UPRIGHT_RAD, UPRIGHT_RAD, color="green", alpha=0.15, label="upright band")
    axes[1].set_ylabel("θ [rad]")
    axes[2].step(t, trial.v_star_applied_m_s, where="pre", label="v* applied")
    axes[2].step(t, 0.5 * trial.a, where="pre", alpha=0.5, label="a·v_max (policy)")
    axes[2].set_ylabel("v* [m/s]")
    for kind, color in ((Safeguard.POSITION, "tab:red"), (Safeguard.ANGULAR_SPEED, "tab:purple")):
        axes[3].fill_between(
            t, 0, trial.safeguard == kind, step="pre", color=color, alpha=0.6, label=kind.name
        )
    axes[3].set_ylabel("safeguard")
    axes[3].set_yticks([0, 1])
    axes[3].set_xlabel("t [s]")
    for ax in axes:
        if swing_up_time_s is not None:
            ax.axvline(swing_up_time_s, color="gray", linestyle="--")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    subtitle = "no swing-up" if swing_up_time_s is None else f"swing-up {swing_up_time_s:.2f} s"
    axes[0].set_title(f"{title}: {subtitle}")
    fig.tight_layout()
    save_figure(fig, path)

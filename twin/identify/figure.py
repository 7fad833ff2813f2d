"""The identification report's figure: the first recording against its replay before and
after the fit, and every fitted parameter relative to the model's value."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from twin.config import ControlConfig
from twin.figures import save_figure
from twin.identify.comparison import before_after
from twin.identify.fitting import Fit
from twin.identify.parameters import PARAMETERS, plant_for
from twin.recorded_run import Recording
from twin.replay import load_plant, replay_open_loop, wrapped_difference
from twin.wrap import break_at_wrap


def plot_report(
    recordings: Sequence[Recording],
    model: str | Path,
    result: Fit,
    summary: dict,
    path: Path,
    control: ControlConfig = ControlConfig(),
) -> None:
    """θ and x of the first recording against its replay before and after the fit; every
    parameter relative to the model's value, ±σ, with the true value where known."""
    recording = recordings[0]
    before = replay_open_loop(recording, load_plant(model), control)
    after = replay_open_loop(recording, plant_for(model, result.values), control)
    fig, axes = plt.subplots(4, 1, figsize=(10, 11), gridspec_kw={"height_ratios": [2, 1, 2, 2]})
    t = recording.t_s
    phi = {
        name: wrapped_difference(series.theta_rad, np.pi)
        for name, series in (("recorded", recording), ("before", before), ("after", after))
    }
    axes[0].plot(*break_at_wrap(t, phi["recorded"]), "k", lw=1.2, label="recorded")
    axes[0].plot(
        *break_at_wrap(t, phi["before"]),
        "tab:red",
        lw=0.8,
        alpha=0.8,
        label=f"{Path(str(model)).stem} (before)",
    )
    axes[0].plot(
        *break_at_wrap(t, phi["after"]), "tab:green", lw=0.8, alpha=0.9, label="fitted (after)"
    )
    axes[0].set_ylabel("θ − π [rad]")
    for name, color in (("before", "tab:red"), ("after", "tab:green")):
        error = wrapped_difference(phi[name], phi["recorded"])
        axes[1].plot(*break_at_wrap(t, error), color, lw=0.8, label=f"θ error {name}")
    axes[1].set_ylabel("θ error [rad]")
    axes[2].plot(t, 1e3 * recording.x_m, "k", lw=1.2, label="recorded")
    axes[2].plot(t, 1e3 * before.x_m, "tab:red", lw=0.8, label="before")
    axes[2].plot(t, 1e3 * after.x_m, "tab:green", lw=0.8, label="after")
    axes[2].set_ylabel("x [mm]")
    axes[2].set_xlabel("t [s]")
    names = list(result.values)
    ratio = [result.values[n] / result.nominal[n] if result.nominal[n] else np.nan for n in names]
    offsets = [n for n in names if not result.nominal[n]]
    positions = np.arange(len(names))
    shown = [
        r if math.isfinite(r) else result.values[n] / PARAMETERS[n].scale
        for r, n in zip(ratio, names, strict=True)
    ]
    errors = [
        result.sigmas[n] / (result.nominal[n] if result.nominal[n] else PARAMETERS[n].scale)
        for n in names
    ]
    axes[3].errorbar(
        positions, shown, yerr=errors, fmt="o", color="tab:green", capsize=4, label="fitted ±σ"
    )
    truth = summary.get("true_parameters")
    if truth:
        true_shown = [
            truth[n] / (result.nominal[n] if result.nominal[n] else PARAMETERS[n].scale)
            for n in names
            if n in truth
        ]
        axes[3].plot(
            [i for i, n in enumerate(names) if n in truth], true_shown, "kx", ms=9, label="true"
        )
    axes[3].axhline(1.0, color="gray", lw=0.8, ls=":")
    axes[3].set_xticks(positions)
    axes[3].set_xticklabels(
        [f"{n}\n(÷{PARAMETERS[n].scale:g})" if n in offsets else n for n in names], fontsize=7
    )
    axes[3].set_ylabel("value / model's value")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[0].set_title(before_after(summary["recordings"][0]))
    fig.tight_layout()
    save_figure(fig, path)

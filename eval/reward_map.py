"""The reward and its gradient over θ and ω̂ (the report's Fig. reward_gradient).

    python -m eval.reward_map [--out logs/reward_map.png]

Drawn for a feasible command (regions B and A) with the cart at x_ref. The shaded band
|ω̂| ≥ ω_safe+ is where the angular-speed safeguard takes over; the hatched area is region A,
where the reward asks for small |ω̂| near the top.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from twin.cli import user_errors_reported
from twin.config import ControlConfig
from twin.figures import save_figure
from twin.files import LOGS_DIR
from twin.reward import reward


def reward_grid(config: ControlConfig, n_theta: int = 241, n_omega: int = 201):
    """θ, ω̂ axes, the reward and its region on their grid (v* = 0, x = x_ref = 0)."""
    theta = np.linspace(-np.pi, np.pi, n_theta)
    omega = np.linspace(-1.25, 1.25, n_omega) * config.omega_safe_plus_rad_s
    values = [[reward(0.0, t, w, 0.0, 0.0, config) for t in theta] for w in omega]
    r = np.array([[value for value, _ in row] for row in values])
    region = np.array([[int(region) for _, region in row] for row in values])
    return theta, omega, r, region


def plot_reward_map(path: Path, config: ControlConfig = ControlConfig()) -> None:
    theta, omega, r, region = reward_grid(config)
    d_omega, d_theta = np.gradient(r, omega, theta)
    # Arrows in axes normalised to θ/π and ω̂/ω_safe+, so both directions show; none across
    # the jump between regions B and A, where the gradient does not exist.
    w_safe = config.omega_safe_plus_rad_s
    u, v = d_theta * np.pi**2, d_omega * w_safe**2
    edge = (np.gradient(region, axis=0) != 0) | (np.gradient(region, axis=1) != 0)
    u[edge] = v[edge] = np.nan
    fig, ax = plt.subplots(figsize=(9, 6))
    mesh = ax.pcolormesh(theta, omega, r, shading="auto", cmap="viridis")
    fig.colorbar(mesh, ax=ax, label="reward r")
    step = (slice(6, None, 12), slice(6, None, 12))
    ax.quiver(theta[step[1]], omega[step[0]], u[step], v[step], color="white", angles="xy")
    for sign in (1, -1):
        ax.axhspan(sign * w_safe, sign * omega.max(), color="green", alpha=0.35)
    ax.fill_betweenx(
        [-w_safe, w_safe],
        -config.theta_thresh_rad,
        config.theta_thresh_rad,
        facecolor="none",
        edgecolor="yellow",
        hatch="//",
        label="region A",
    )
    ax.plot([], [], color="green", alpha=0.35, linewidth=8, label="ω safeguard (|ω̂| ≥ ω_safe+)")
    ax.set(xlabel="θ [rad]", ylabel="ω̂ [rad/s]", title="Reward and its gradient ∇(θ, ω̂) r")
    ax.legend(loc="lower right")
    fig.tight_layout()
    save_figure(fig, path)


def main(argv: list[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(prog="python -m eval.reward_map", description=__doc__)
    parser.add_argument("--out", type=Path, default=LOGS_DIR / "reward_map.png")
    args = parser.parse_args(argv)
    with user_errors_reported(parser):
        args.out.parent.mkdir(parents=True, exist_ok=True)
        plot_reward_map(args.out)
    print(args.out)
    return args.out


if __name__ == "__main__":
    main()

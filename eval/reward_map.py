"""A reward option over θ and ω̂ (the report's Fig. reward_gradient), and what the options
change (twin.reward.REWARDS, each written with its equation in twin.reward's docstring).

    python -m eval.reward_map [--reward report] [--x-error-m 0] [--model long_rod]
                              [--out logs/reward_map.png]

Two figures. The map (``--out``): the reward ``--reward`` and its gradient over θ and ω̂ for a
feasible command (regions B and A), the cart at x_ref − x = ``--x-error-m`` (0: at x_ref) and
no safeguard acting. At x_ref the map is the report's but for the energy term: ``tracking``
differs in region A only beside x_ref, the penalties only in a step a safeguard set;
``guarded_tracking_energy`` differs in region B wherever ω̂ ≠ 0, its ω0 = √(g/l) that of
``--model``. The shaded band |ω̂| ≥ ω_safe+ is where the angular-speed safeguard takes over;
the hatched area is region A, where the reward asks for small |ω̂| near the top.

Beside it, ``<out>_options.png``: (a) region A's reward against x_ref − x at θ = 0, ω̂ = 0,
v* = 0, one line per position term (report's, tracking's); (b) what the safeguard penalties
take off r in a step in which a safeguard set the command, against the gap |clip(v*) − v*_S|.
Options drawing the same curve share a line, labelled with all their names.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterable
from dataclasses import replace
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from twin.cli import number, user_errors_reported
from twin.config import ControlConfig
from twin.environment import make_physics
from twin.figures import save_figure
from twin.files import LOGS_DIR
from twin.reward import REWARDS, StepInputs, step_reward


def reward_grid(
    config: ControlConfig,
    x_error_m: float = 0.0,
    omega0_rad_s: float = 0.0,
    n_theta: int = 241,
    n_omega: int = 201,
):
    """θ, ω̂ axes, the reward ``config.reward`` and its region on their grid (v* = v*_S = 0,
    x_ref = 0, x = -x_error_m, no safeguard acting, the pendulum's ω0 as given)."""
    theta = np.linspace(-np.pi, np.pi, n_theta)
    omega = np.linspace(-1.25, 1.25, n_omega) * config.omega_safe_plus_rad_s
    values = [
        [
            step_reward(StepInputs(0.0, t, w, -x_error_m, 0.0, omega0_rad_s=omega0_rad_s), config)
            for t in theta
        ]
        for w in omega
    ]
    r = np.array([[value for value, _ in row] for row in values])
    region = np.array([[int(region) for _, region in row] for row in values])
    return theta, omega, r, region


def option_rewards(config: ControlConfig, steps: Iterable[StepInputs]) -> dict[str, np.ndarray]:
    """Each option's r over ``steps``, by name (the rest of ``config`` as given)."""
    steps = list(steps)
    return {
        name: np.array([step_reward(step, replace(config, reward=name))[0] for step in steps])
        for name in REWARDS
    }


def position_curves(config: ControlConfig, errors_m: np.ndarray) -> dict[str, np.ndarray]:
    """Region A's r against x_ref − x for each option (θ = 0, ω̂ = 0, v* = v*_S = 0, no
    safeguard acting)."""
    return option_rewards(config, (StepInputs(0.0, 0.0, 0.0, -e, 0.0) for e in errors_m))


def penalty_curves(config: ControlConfig, gaps_m_s: np.ndarray) -> dict[str, np.ndarray]:
    """What each option's safeguard penalty takes off r in a step in which a safeguard set the
    command, against the gap |clip(v*) − v*_S|: the agent commands v* = v_max, the safeguard
    applies v_max − gap (θ = 0, ω̂ = 0, x = x_ref)."""
    v = config.v_max_m_s
    free = option_rewards(config, [StepInputs(v, 0.0, 0.0, 0.0, 0.0, v)] * len(gaps_m_s))
    set_by_safeguard = option_rewards(
        config, (StepInputs(v, 0.0, 0.0, 0.0, 0.0, v - gap, True) for gap in gaps_m_s)
    )
    return {name: free[name] - set_by_safeguard[name] for name in REWARDS}


def shared_lines(curves: dict[str, np.ndarray]) -> list[tuple[str, np.ndarray]]:
    """The distinct curves, each labelled with the names of all options that draw it."""
    lines: list[tuple[list[str], np.ndarray]] = []
    for name, values in curves.items():
        same = next((names for names, line in lines if np.allclose(line, values)), None)
        if same is None:
            lines.append(([name], values))
        else:
            same.append(name)
    return [(", ".join(names), values) for names, values in lines]


def plot_reward_map(
    path: Path, config: ControlConfig, x_error_m: float = 0.0, omega0_rad_s: float = 0.0
) -> None:
    theta, omega, r, region = reward_grid(config, x_error_m, omega0_rad_s)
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
    cart = "at x_ref" if x_error_m == 0 else f"x_ref − x = {x_error_m:g} m"
    ax.set(
        xlabel="θ [rad]",
        ylabel="ω̂ [rad/s]",
        title=f"Reward '{config.reward}' and its gradient ∇(θ, ω̂) r\n"
        f"(v* = 0, cart {cart}, no safeguard acting)",
    )
    ax.legend(loc="lower right")
    fig.tight_layout()
    save_figure(fig, path)


def draw_lines(ax, xs: np.ndarray, curves, **labels: str) -> None:
    """One line per group of options with equal curves over ``xs`` (``shared_lines``)."""
    for label, values in shared_lines(curves):
        ax.plot(xs, values, label=label)
    ax.set(**labels)
    ax.grid(alpha=0.3)
    ax.legend(title="--reward")


def plot_options(path: Path, config: ControlConfig) -> None:
    errors_m = np.linspace(-0.2, 0.2, 801)
    gaps_m_s = np.linspace(0.0, 2 * config.v_max_m_s, 101)
    fig, (position, penalty) = plt.subplots(1, 2, figsize=(12, 4.5))
    draw_lines(
        position,
        errors_m,
        position_curves(config, errors_m),
        xlabel="x_ref − x [m]",
        ylabel="reward r",
        title="(a) region A's position term (θ = 0, ω̂ = 0, v* = 0)",
    )
    draw_lines(
        penalty,
        gaps_m_s,
        penalty_curves(config, gaps_m_s),
        xlabel="gap |clip(v*) − v*_S| [m/s]",
        ylabel="taken off r",
        title="(b) penalty in a step a safeguard set the command",
    )
    fig.tight_layout()
    save_figure(fig, path)


def options_path(map_path: Path) -> Path:
    """Where the options figure goes beside the map at ``map_path``."""
    return map_path.with_name(f"{map_path.stem}_options{map_path.suffix}")


def main(argv: list[str] | None = None) -> tuple[Path, Path]:
    parser = argparse.ArgumentParser(prog="python -m eval.reward_map", description=__doc__)
    parser.add_argument(
        "--reward", choices=list(REWARDS), default="report", help="twin.reward.REWARDS"
    )
    parser.add_argument(
        "--x-error-m", type=number(float), default=0.0, help="x_ref − x of the map [m]"
    )
    parser.add_argument(
        "--model", default="long_rod", help="model name or MJCF path: the energy term's ω0"
    )
    parser.add_argument("--out", type=Path, default=LOGS_DIR / "reward_map.png")
    args = parser.parse_args(argv)
    config = ControlConfig(reward=args.reward)
    paths = args.out, options_path(args.out)
    with user_errors_reported(parser):
        omega0_rad_s = make_physics(args.model).swing_frequency_rad_s()
        args.out.parent.mkdir(parents=True, exist_ok=True)
        plot_reward_map(paths[0], config, args.x_error_m, omega0_rad_s)
        plot_options(paths[1], config)
    print(*paths, sep="\n")
    return paths


if __name__ == "__main__":
    main()

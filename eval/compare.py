"""Compare a recorded rig run with the twin: replay it, measure the error, show both.

    python -m eval.compare RECORDING --model long_rod [--mode open|closed] [--out DIR] [--strict]

Reads the CAN log (``twin.can.bus_log``), replays it in the model (``twin.replay``: open loop
with the recorded command, or closed loop with the recorded actor versions, whose weights
must be in the log) and writes into the output directory (default
``logs/compare-<recording>-<model>-<time>/``):

- ``metrics.json``: the replay error (RMS and max of θ and x, overall and per window, phase
  lag, energy decay rates), the plant (latency, θ offset) and what reading the log found;
- ``compare.rrd``: a rerun recording whose blueprint shows recorded and simulated series
  overlaid (θ, x, commands, estimates) beside their errors and a 3D view of both rigs, the
  recorded one as a translucent ghost, and in a second tab side by side, all on one ``time``
  timeline, replaying (``rerun compare.rrd``);
- ``compare.png``: the overlaid series and the errors.

Closed loop reads the weight transfers out of the log (a ``--link can`` training run's
``bus.blf`` has them); ``--agent-config`` takes that run's ``config.json`` when its actor is
not of the default sizes.

The model's own θ offset and servo delay (a model fitted by ``twin.identify`` has both) are
used unless ``--theta-offset-rad`` or ``--latency-s`` say otherwise.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from agents.config import DDPGConfig
from agents.policy import NumpyActor
from twin import layout
from twin.can.bus_log import RecordingError, read_recording, read_weight_sets
from twin.can.protocol import Mode
from twin.cli import InputError, user_errors_reported
from twin.figures import save_figure
from twin.files import timestamped_output, write_text_atomically
from twin.layout import Quantity
from twin.recorded_run import Recording
from twin.recording import (
    log_rig_geometry,
    recording,
    send_angle,
    send_rig_motion,
    send_series,
)
from twin.replay import (
    Plant,
    ReplayError,
    load_plant,
    replay_closed_loop,
    replay_error,
    replay_open_loop,
    wrapped_difference,
)
from twin.wrap import break_at_wrap

#: Series drawn for both runs (those a replay leaves unknown are skipped for it).
SERIES = ("theta_rad", "x_m", "v_star_applied_m_s", "v_hat_m_s", "omega_hat_rad_s", "a")
#: The parts ``twin.recording.log_rig_geometry`` draws, recoloured translucent for the ghost.
_GHOST_PARTS = {
    "rail": rr.Boxes3D,
    "end_stops": rr.Boxes3D,
    "cart/box": rr.Boxes3D,
    "cart/pole/rod": rr.LineStrips3D,
    "cart/pole/weight": rr.Points3D,
}
_GHOST_RGBA = [120, 120, 120, 70]
#: Each run's colour in the recording's views (light: the viewer's background is dark).
_COLORS = {"recorded": (220, 220, 220), "twin": (230, 120, 20)}
_THETA_ERROR = Quantity("θ error", "rad", layout.THETA.color)
_X_ERROR = Quantity("x error", "m", layout.X.color)


def angle_frame(recorded: Recording) -> tuple[float, str]:
    """Where to draw θ from so that the run's swing does not cross the ±π wrap: from hanging
    (θ − π) for a run that mostly hangs, else from upright."""
    hanging = np.nanmedian(np.abs(recorded.theta_rad)) > np.pi / 2
    return (np.pi, "theta_from_hanging_rad") if hanging else (0.0, "theta_rad")


def compare(
    path: Path,
    model: str | Path,
    *,
    mode: str = "open",
    latency_s: float | None = None,
    theta_offset_rad: float | None = None,
    window_s: float = 5.0,
    agent: DDPGConfig = DDPGConfig(),
    strict: bool = False,
) -> tuple[Recording, Recording, Plant, ReplayError]:
    """(recording, replay, plant, error) of one log replayed in ``model``; closed loop, the
    actors have ``agent``'s architecture (the DSP's). ``strict`` refuses a log cut short."""
    recorded = read_recording(path, strict=strict)
    overrides = {"servo_delay_s": latency_s, "theta_offset_rad": theta_offset_rad}
    params = {name: value for name, value in overrides.items() if value is not None}
    plant = load_plant(model, **params)
    if mode == "open":
        replayed = replay_open_loop(recorded, plant)
    elif mode == "closed":
        actors = recorded_actors(path, recorded, agent)
        replayed = replay_closed_loop(recorded, model, actors, **params)
    else:
        raise ValueError(f"mode must be 'open' or 'closed', not {mode!r}")
    return recorded, replayed, plant, replay_error(recorded, replayed, window_s=window_s)


def recorded_actors(
    path: Path, recorded: Recording, config: DDPGConfig = DDPGConfig()
) -> dict[int, NumpyActor]:
    """The actors of the versions the recording runs, from the weight transfers in its log
    (the DSP's actor architecture: ``config``'s sizes)."""
    versions = {int(v) for v in np.unique(recorded.actor_version) if v > 0}
    running = np.isin(recorded.mode, [Mode.RUN, Mode.TRAIN])
    if not versions or not running.any():
        raise RecordingError(f"{path}: no actor runs in this recording (versions {versions})")
    sets = read_weight_sets(path, versions)
    if not sets:
        raise RecordingError(
            f"{path}: the log holds no complete weight set of the versions it runs "
            f"({sorted(versions)}): closed-loop replay needs the transfers in the log"
        )
    actors = {}
    for version, params in sets.items():
        try:
            actors[version] = NumpyActor.from_flat(
                params, config.actor_sizes, config.leaky_alpha, config.actor_output_bound
            )
        except ValueError as error:
            raise RecordingError(
                f"{path}: weight set v{version} has {len(params)} parameters, not an actor of "
                f"sizes {config.actor_sizes}: {error}"
            ) from error
    return actors


def write_comparison(
    out: Path, recorded: Recording, replayed: Recording, plant: Plant, error: ReplayError, mode: str
) -> dict:
    """metrics.json, compare.rrd and compare.png into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    metrics = {
        "recording": recorded.info.source,
        "synthetic": recorded.info.synthetic,
        "model": plant.name,
        "mode": mode,
        "plant": {
            "latency_s": float(plant.model.actuator_delay[plant.model.actuator("cart_servo").id]),
            "theta_offset_rad": plant.theta_offset_rad,
        },
        "error": error.to_dict(),
        "read": recorded.info.to_dict(),
    }
    write_text_atomically(out / "metrics.json", json.dumps(metrics, indent=1))
    _write_rerun(out / "compare.rrd", recorded, replayed, plant)
    _plot(out / "compare.png", recorded, replayed, plant, error, mode)
    return metrics


def _quantities(angle: str) -> dict[str, Quantity]:
    """The series drawn for both runs, θ as ``angle`` (``angle_frame``)."""
    theta = layout.THETA_FROM_HANGING if angle == "theta_from_hanging_rad" else layout.THETA
    v_star_applied = Quantity("v* applied", "m/s", layout.V_STAR.color)
    named = dict(
        zip(
            SERIES,
            (theta, layout.X, v_star_applied, layout.V_HAT, layout.OMEGA_HAT, layout.A),
            strict=True,
        )
    )
    return {angle if name == "theta_rad" else name: q for name, q in named.items()}


def _blueprint(angle: str) -> rrb.Blueprint:
    """Tab "overlaid" (the viewer opens on it): the 3D rigs and the errors beside every series
    of both runs overlaid; tab "side by side": each run's series in a column of its own. The
    whole recording shown, replaying."""
    whole = layout.whole("time")
    quantities = _quantities(angle)

    def run_line(root: str, name: str) -> layout.Line:
        return layout.line(
            f"/{root}/{name}",
            quantities[name],
            label=f"{root} {quantities[name].label}",
            color=_COLORS[root],
        )

    overlaid = rrb.Horizontal(
        rrb.Vertical(
            layout.rig_view("/rig", "rig: recorded (ghost) and twin"),
            layout.series_view(
                "θ error (twin − recorded)",
                [layout.line("/error/theta_rad", _THETA_ERROR)],
                whole,
            ),
            layout.series_view(
                "x error (twin − recorded)", [layout.line("/error/x_m", _X_ERROR)], whole
            ),
            row_shares=[3, 1, 1],
        ),
        rrb.Vertical(
            *(
                layout.series_view(
                    f"{q.label}: recorded and twin",
                    [run_line(root, name) for root in _COLORS],
                    whole,
                )
                for name, q in quantities.items()
            ),
        ),
        column_shares=[1, 1],
        name="overlaid",
    )
    side_by_side = rrb.Grid(
        *(
            layout.series_view(f"{q.label} {root}", [run_line(root, name)], whole)
            for name, q in quantities.items()
            for root in _COLORS
        ),
        grid_columns=2,
        name="side by side",
    )
    return layout.blueprint(rrb.Tabs(overlaid, side_by_side, active_tab=0), "time", replay=True)


def _write_rerun(path: Path, recorded: Recording, replayed: Recording, plant: Plant) -> None:
    origin_rad, angle = angle_frame(recorded)
    with recording(path, _blueprint(angle)) as stream:
        for root, series in (("recorded", recorded), ("twin", replayed)):
            columns = {name: getattr(series, name) for name in SERIES if name != "theta_rad"}
            columns[angle] = wrapped_difference(series.theta_rad, origin_rad)
            for name, values in columns.items():
                known = np.isfinite(values)
                if not known.any():
                    continue
                send = send_angle if name == angle else send_series
                send(stream, f"{root}/{name}", "time", series.t_s[known], values[known])
            log_rig_geometry(stream, f"rig/{root}", plant.model)
            shown = np.isfinite(series.x_m) & np.isfinite(series.theta_rad)
            send_rig_motion(
                stream,
                f"rig/{root}",
                "time",
                series.t_s[shown],
                series.x_m[shown],
                series.theta_rad[shown] - plant.theta_offset_rad,
            )
        for part, archetype in _GHOST_PARTS.items():
            stream.log(
                f"rig/recorded/{part}", archetype.from_fields(colors=_GHOST_RGBA), static=True
            )
        both = ~recorded.missing & np.isfinite(replayed.x_m)
        t_s = recorded.t_s[both]
        theta_error = wrapped_difference(replayed.theta_rad, recorded.theta_rad)
        send_angle(stream, "error/theta_rad", "time", t_s, theta_error[both])
        send_series(stream, "error/x_m", "time", t_s, (replayed.x_m - recorded.x_m)[both])


def _plot(
    path: Path,
    recorded: Recording,
    replayed: Recording,
    plant: Plant,
    error: ReplayError,
    mode: str,
) -> None:
    fig, axes = plt.subplots(4, 1, figsize=(10, 10), sharex=True)
    t = recorded.t_s
    twin_label = f"twin ({plant.name}, {mode} loop)"
    origin_rad, angle = angle_frame(recorded)
    recorded_angle = wrapped_difference(recorded.theta_rad, origin_rad)
    replayed_angle = wrapped_difference(replayed.theta_rad, origin_rad)
    axes[0].plot(*break_at_wrap(t, recorded_angle), color="k", lw=1.2, label="recorded")
    axes[0].plot(*break_at_wrap(t, replayed_angle), color="tab:orange", lw=0.9, label=twin_label)
    axes[0].set_ylabel("θ − π [rad]" if origin_rad else "θ [rad]")
    axes[1].plot(t, 1e3 * recorded.x_m, color="k", lw=1.2, label="recorded")
    axes[1].plot(t, 1e3 * replayed.x_m, color="tab:orange", lw=0.9, label=twin_label)
    axes[1].set_ylabel("x [mm]")
    theta_error = wrapped_difference(replayed.theta_rad, recorded.theta_rad)
    axes[2].plot(*break_at_wrap(t, theta_error), color="tab:red", lw=0.8, label="θ error [rad]")
    axes[2].set_ylabel("θ error [rad]")
    x_axis = axes[2].twinx()
    x_axis.plot(t, 1e3 * (replayed.x_m - recorded.x_m), color="tab:blue", lw=0.8, label="x error")
    x_axis.set_ylabel("x error [mm]", color="tab:blue")
    axes[3].step(t, recorded.v_star_applied_m_s, where="post", color="k", lw=1.0, label="recorded")
    if mode == "closed":
        axes[3].step(
            t, replayed.v_star_applied_m_s, where="post", color="tab:orange", lw=0.8, label="twin"
        )
    axes[3].set_ylabel("v* applied [m/s]")
    axes[3].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[0].set_title(
        f"{Path(recorded.info.source).name} vs {plant.name}\n{error.summary()}", fontsize=9
    )
    fig.tight_layout()
    save_figure(fig, path)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(
        prog="python -m eval.compare",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("recording", type=Path, help="CAN log (BLF, ASC, candump .log, TRC, CSV)")
    parser.add_argument("--model", default="long_rod", help="model name or MJCF path")
    parser.add_argument("--mode", choices=("open", "closed"), default="open")
    parser.add_argument("--latency-s", type=float, help="command latency (default: the model's)")
    parser.add_argument("--theta-offset-rad", type=float, help="θ offset (default: the model's)")
    parser.add_argument("--window-s", type=float, default=5.0, help="window of the windowed RMS")
    parser.add_argument(
        "--agent-config",
        type=Path,
        help="closed loop: a training run's config.json, for its actor's architecture "
        "(default: DDPGConfig's, the DSP's)",
    )
    parser.add_argument("--out", type=Path, help="output directory (default logs/compare-...)")
    parser.add_argument(
        "--strict", action="store_true", help="refuse a log cut short instead of salvaging it"
    )
    args = parser.parse_args(argv)
    with user_errors_reported(parser):
        agent = DDPGConfig()
        if args.agent_config is not None:
            agent = _agent_config(args.agent_config)
        recorded, replayed, plant, error = compare(
            args.recording,
            args.model,
            mode=args.mode,
            latency_s=args.latency_s,
            theta_offset_rad=args.theta_offset_rad,
            window_s=args.window_s,
            agent=agent,
            strict=args.strict,
        )
        out = args.out or timestamped_output("compare", args.recording.stem, Path(args.model).stem)
        metrics = write_comparison(out, recorded, replayed, plant, error, args.mode)
    print(f"{out}: {error.summary()}")
    return metrics


def _agent_config(path: Path) -> DDPGConfig:
    """The agent's configuration in a training run's config.json."""
    try:
        return DDPGConfig.from_json(json.dumps(json.loads(path.read_text())["agent"]))
    except (ValueError, KeyError, TypeError) as error:
        raise InputError(
            f"{path}: not a training run's config.json with an agent section ({error})"
        ) from None


if __name__ == "__main__":
    main()

"""Compare a recorded rig run with the twin: replay it, measure the error, show both.

    python -m eval.compare RECORDING --model long_rod [--mode open|closed] [--out DIR] [--strict]

Reads the CAN log (``twin.can.bus_log``), replays it in the model (``twin.replay``: open loop
with the recorded command, or closed loop with the recorded actor versions, whose weights
must be in the log) and writes into the output directory (default
``logs/compare-<recording>-<model>-<time>/``):

- ``metrics.json``: the replay error (RMS and max of θ and x, overall and per window, phase
  lag, energy decay rates), the plant (latency, θ offset) and what reading the log found;
- ``compare.rrd``: a rerun recording whose blueprint shows recorded and simulated series
  overlaid (θ, x, command) and side by side, their errors, and a 3D view of both rigs, the
  recorded one as a translucent ghost, all on one ``time`` timeline (``rerun compare.rrd``);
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
from twin.can.bus_log import RecordingError, read_recording, read_weight_sets
from twin.can.protocol import Mode
from twin.cli import InputError, user_errors_reported
from twin.figures import save_figure
from twin.files import timestamped_output, write_text_atomically
from twin.recorded_run import Recording
from twin.recording import log_rig_geometry, recording, send_rig_motion, send_series
from twin.replay import (
    Plant,
    ReplayError,
    load_plant,
    replay_closed_loop,
    replay_error,
    replay_open_loop,
    wrapped_difference,
)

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
_RECORDED_COLOR, _TWIN_COLOR = [40, 40, 40], [230, 120, 20]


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


def _blueprint(angle: str) -> rrb.Blueprint:
    """3D view and errors; the series overlaid; the same series side by side."""
    label = "θ − π" if angle == "theta_from_hanging_rad" else "θ"
    quantities = ((angle, label), ("x_m", "x"), ("v_star_applied_m_s", "v* applied"))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(origin="/rig", name="rig: recorded (ghost) and twin"),
                rrb.TimeSeriesView(origin="/error", name="error (twin − recorded)"),
            ),
            rrb.Vertical(
                *(
                    rrb.TimeSeriesView(
                        name=f"{label}: recorded and twin",
                        contents=[f"/recorded/{name}", f"/twin/{name}"],
                    )
                    for name, label in quantities
                ),
                name="overlaid",
            ),
            rrb.Grid(
                *(
                    rrb.TimeSeriesView(origin=f"/{root}/{name}", name=f"{label} {root}")
                    for name, label in quantities
                    for root in ("recorded", "twin")
                ),
                grid_columns=2,
                name="side by side",
            ),
            column_shares=[2, 3, 3],
        )
    )


def _write_rerun(path: Path, recorded: Recording, replayed: Recording, plant: Plant) -> None:
    origin_rad, angle = angle_frame(recorded)
    with recording(path, _blueprint(angle)) as stream:
        for root, series, color in (
            ("recorded", recorded, _RECORDED_COLOR),
            ("twin", replayed, _TWIN_COLOR),
        ):
            columns = {name: getattr(series, name) for name in SERIES}
            columns[angle] = wrapped_difference(series.theta_rad, origin_rad)
            for name, values in columns.items():
                known = np.isfinite(values)
                if not known.any():
                    continue
                stream.log(f"{root}/{name}", rr.SeriesLines(colors=color, names=root), static=True)
                send_series(stream, f"{root}/{name}", "time", series.t_s[known], values[known])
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
        send_series(stream, "error/theta_rad", "time", t_s, theta_error[both])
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
    axes[0].plot(
        t, wrapped_difference(recorded.theta_rad, origin_rad), color="k", lw=1.2, label="recorded"
    )
    axes[0].plot(
        t,
        wrapped_difference(replayed.theta_rad, origin_rad),
        color="tab:orange",
        lw=0.9,
        label=twin_label,
    )
    axes[0].set_ylabel("θ − π [rad]" if origin_rad else "θ [rad]")
    axes[1].plot(t, 1e3 * recorded.x_m, color="k", lw=1.2, label="recorded")
    axes[1].plot(t, 1e3 * replayed.x_m, color="tab:orange", lw=0.9, label=twin_label)
    axes[1].set_ylabel("x [mm]")
    theta_error = wrapped_difference(replayed.theta_rad, recorded.theta_rad)
    axes[2].plot(t, theta_error, color="tab:red", lw=0.8, label="θ error [rad]")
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

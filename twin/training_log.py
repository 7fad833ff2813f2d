"""What a training run records: per-step rows, per-minute metrics, and the files they go to.

Per step: the series of ``STEP_SERIES`` on a simulated-time timeline. Per simulated minute: a
line of ``metrics.jsonl``. Both go into the rerun recording ``train.rrd`` (timeline
``sim_time``; tabs "per minute", the whole run, and "training steps", a trailing window), and
the noise-free trials into ``trials.rrd`` (timeline ``trial_time``; a tab per trial, its rig
replaying it): the viewer has one active timeline per recording, so trials, which have their
own time, get a recording of their own. Both are rewritten whole (atomically) at every
checkpoint from the run's arrays, one bulk ``send_columns`` call per series. A trainer adds
series of its own to train.rrd, and the blueprint tabs that show them, through
``extra_series`` and ``extra_views`` (the CAN trainer's bus figures under /can; a
randomised run's draws under /rig, tab "rig draws").
"""

from __future__ import annotations

import json
from pathlib import Path

import mujoco
import numpy as np
import rerun.blueprint as rrb

import twin.models
from twin import boxes, layout
from twin.files import write_text_atomically
from twin.layout import Quantity
from twin.recording import recording, send_angle, send_series, send_trial
from twin.reward import Region
from twin.safeguard import Safeguard, count_activations
from twin.trial import UPRIGHT_RAD, Trial

#: Per-step series: entity path under /train -> column of the history.
STEP_SERIES = (
    "plant/x_m",
    "plant/theta_rad",
    "estimates/v_hat_m_s",
    "estimates/omega_hat_rad_s",
    "command/a",
    "command/v_star_applied_m_s",
    "reward/r",
    "reward/region",
    "safeguard/position",
    "safeguard/angular_speed",
)
_COLUMN = {name: i for i, name in enumerate(STEP_SERIES)}
#: What each per-step series measures.
STEP_QUANTITIES = dict(
    zip(
        STEP_SERIES,
        (
            layout.X,
            layout.THETA,
            layout.V_HAT,
            layout.OMEGA_HAT,
            layout.A,
            layout.V_STAR,
            layout.REWARD,
            layout.REGION,
            layout.SAFEGUARD_POSITION,
            layout.SAFEGUARD_ANGULAR_SPEED,
        ),
        strict=True,
    )
)
#: The trailing window of the "training steps" tab [s]: a bring-down cycle, a trial's length.
STEP_WINDOW_S = 20.0
#: Per-minute figures logged as series under /minute, and what they measure.
MINUTE_QUANTITIES = {
    "mean_reward": Quantity("mean reward r̄", "1", (23, 190, 207)),
    "upright_share": Quantity("upright share", "1", (44, 160, 44)),
    "critic_loss": Quantity("critic loss", "1", (214, 39, 40)),
    "actor_loss": Quantity("actor loss", "1", (148, 103, 189)),
    "critic_lr": Quantity("critic learning rate", "1", (140, 86, 75)),
    "actor_lr": Quantity("actor learning rate", "1", (227, 119, 194)),
    "sigma": Quantity("exploration σ", "1", (255, 127, 14)),
    "steps_per_s": Quantity("steps per wall-clock second", "1/s", (127, 127, 127)),
}
MINUTE_SERIES = tuple(MINUTE_QUANTITIES)
#: The noise-free trials' swing-up times, beside the per-minute figures (NaN: none).
SWING_UP = Quantity("noise-free trial's swing-up time", "s", (31, 119, 180))


def step_row(observation, a: float, reward: float) -> list[float]:
    """The history row of one step (the state after it)."""
    x_m, _, theta_rad, _ = observation["true_state"]
    safeguard = int(observation["safeguard"])
    return [
        x_m,
        theta_rad,
        *observation["estimates"],
        a,
        observation["command"][1],
        reward,
        observation["region"],
        safeguard == Safeguard.POSITION,
        safeguard == Safeguard.ANGULAR_SPEED,
    ]


def minute_metrics(*, minute: float, rows: np.ndarray, counters: dict, **figures) -> dict:
    """One line of metrics.jsonl for the steps ``rows`` of one simulated minute."""
    column = rows.T
    region = column[_COLUMN["reward/region"]]
    return {
        "minute": round(minute, 4),
        "steps": len(rows),
        "mean_reward": float(np.mean(column[_COLUMN["reward/r"]])),
        "upright_share": float(np.mean(np.abs(column[_COLUMN["plant/theta_rad"]]) < UPRIGHT_RAD)),
        "region_share": {r.name: float(np.mean(region == r)) for r in Region},
        "safeguard_activations": {
            name: count_activations(column[_COLUMN[f"safeguard/{name}"]] > 0.5)
            for name in ("position", "angular_speed")
        },
        "safeguard_share": {
            name: float(np.mean(column[_COLUMN[f"safeguard/{name}"]]))
            for name in ("position", "angular_speed")
        },
        **{name: float(value) for name, value in figures.items()},
        **counters,
    }


def progress_text(line: dict) -> str:
    activations = line["safeguard_activations"]
    return (
        f"min {line['minute']:.0f} r̄ {line['mean_reward']:+.4f} "
        f"up {100 * line['upright_share']:.0f}% "
        f"guard x/ω {activations['position']}/{activations['angular_speed']}"
    )


def trial_array(entry: dict) -> np.ndarray:
    """A trial's series stacked, for a checkpoint."""
    trial: Trial = entry["series"]
    return np.stack([getattr(trial, name) for name in Trial.SERIES])


def trial_from_array(array: np.ndarray, entry: dict) -> Trial:
    """A trial as ``trial_array`` stacked it; one of a checkpoint written before trials
    recorded x_ref (the last series) gets the trainer's x_ref, 0."""
    if len(array) == len(Trial.SERIES) - 1:
        array = np.concatenate([array, np.zeros((1, array.shape[1]))])
    return Trial(*array, hard_limit_hit=entry["hard_limit_hit"])


def write_outputs(out: Path, trainer) -> None:
    """metrics.jsonl, train.rrd and trials.rrd from everything the run has so far, the
    trainer's extras too."""
    lines = "".join(json.dumps(line) + "\n" for line in trainer.minutes)
    write_text_atomically(out / "metrics.jsonl", lines)
    with recording(out / "train.rrd", _blueprint(trainer.extra_views())) as stream:
        steps = trainer.step
        t_s = (np.arange(steps) + 1) * trainer.control.dt_s
        for name, column in _COLUMN.items():
            send = send_angle if name == "plant/theta_rad" else send_series
            send(stream, f"train/{name}", "sim_time", t_s, trainer.history[:steps, column])
        minute_t_s = np.array([line["minute"] * 60 for line in trainer.minutes])
        for name in MINUTE_SERIES:
            values = [line[name] for line in trainer.minutes]
            send_series(stream, f"minute/{name}", "sim_time", minute_t_s, values)
        swing_up_s = [
            np.nan if t["swing_up_time_s"] is None else t["swing_up_time_s"] for t in trainer.trials
        ]
        trial_t_s = [entry["minute"] * 60 for entry in trainer.trials]
        send_series(stream, "minute/trial_swing_up_s", "sim_time", trial_t_s, swing_up_s)
        for entity, times_s, values in trainer.extra_series():
            send_series(stream, entity, "sim_time", times_s, values)
    if trainer.trials:
        write_trials(out / "trials.rrd", trainer.trials, twin.models.load(trainer.config.model))


def write_trials(path: Path, trials: list[dict], model: mujoco.MjModel) -> None:
    """trials.rrd: one tab per noise-free trial, the viewer opening on the last (the final
    actor's) with its rig replaying it."""
    roots = [f"/eval/at_{round(entry['minute'] * 60):04d}s" for entry in trials]
    views = [
        layout.trial_view(root, f"{root}/rig", "trial_time", f"trial at {entry['minute']:g} min")
        for root, entry in zip(roots, trials, strict=True)
    ]
    root = rrb.Tabs(*views, active_tab=len(views) - 1)
    with recording(path, layout.blueprint(root, "trial_time", replay=True)) as stream:
        for series_root, entry in zip(roots, trials, strict=True):
            trial: Trial = entry["series"]
            send_trial(stream, series_root, f"{series_root}/rig", "trial_time", trial, model)


#: Colours of the drawn rig's parameters (tab "rig draws"), one per parameter.
_RIG_COLORS = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189))
_RIG_COLORS += ((140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34))


def rig_draws_tab(parameters: tuple[str, ...]) -> rrb.Grid:
    """Tab "rig draws" of a domain-randomised run: each drawn parameter (twin.boxes) at
    /rig/NAME over the whole run, in a view of its own."""
    quantities = {
        name: Quantity(name, boxes.UNITS[name], _RIG_COLORS[i % len(_RIG_COLORS)])
        for i, name in enumerate(parameters)
    }
    views = layout.quantity_views("/rig", quantities, layout.whole("sim_time"))
    return rrb.Grid(*views, grid_columns=3, name="rig draws")


def _blueprint(extra_views: tuple[rrb.Container | rrb.View, ...]) -> rrb.Blueprint:
    """Tab "per minute" (the whole run; the viewer opens on it), "training steps" (the last
    STEP_WINDOW_S up to the cursor, which stands at the end) and the trainer's tabs."""
    whole = layout.whole("sim_time")
    steps = {name: q for name, q in STEP_QUANTITIES.items() if not name.startswith("safeguard/")}
    safeguards = [
        layout.line(f"/train/{name}", q)
        for name, q in STEP_QUANTITIES.items()
        if name.startswith("safeguard/")
    ]
    window = layout.trailing("sim_time", STEP_WINDOW_S)
    return layout.blueprint(
        rrb.Tabs(
            rrb.Grid(
                *layout.quantity_views("/minute", MINUTE_QUANTITIES, whole),
                layout.quantity_view("/minute/trial_swing_up_s", SWING_UP, whole),
                grid_columns=3,
                name="per minute",
            ),
            rrb.Grid(
                *layout.quantity_views("/train", steps, window),
                layout.series_view("safeguards", safeguards, window),
                grid_columns=3,
                name="training steps",
            ),
            *extra_views,
            active_tab=0,
        ),
        "sim_time",
    )

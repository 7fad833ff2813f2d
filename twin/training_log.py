"""What a training run records: per-step rows, per-minute metrics, and the files they go to.

Per step: the series of ``STEP_SERIES`` on a simulated-time timeline. Per simulated minute: a
line of ``metrics.jsonl``. Both, and the noise-free trials, go into the rerun recording
``train.rrd``, which is rewritten whole (atomically) at every checkpoint from the run's arrays:
one bulk ``send_columns`` call per series. A trainer adds series of its own to the recording,
and the blueprint tabs that show them, through ``extra_series`` and ``extra_views`` (the CAN
trainer's bus figures under /can; the direct trainer has none).
"""

from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path

import numpy as np
import rerun.blueprint as rrb

from twin.files import write_text_atomically
from twin.recording import recording, send_series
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
    "command/v_star_m_s",
    "reward/r",
    "reward/region",
    "safeguard/position",
    "safeguard/angular_speed",
)
_COLUMN = {name: i for i, name in enumerate(STEP_SERIES)}
#: Per-minute figures logged as series under /minute.
MINUTE_SERIES = (
    "mean_reward",
    "upright_share",
    "critic_loss",
    "actor_loss",
    "critic_lr",
    "actor_lr",
    "sigma",
    "steps_per_s",
)
#: Series of a trial logged under /eval/minute_NN.
TRIAL_SERIES = ("x_m", "theta_rad", "v_star_m_s", "safeguard")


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
    return Trial(*array, hard_limit_hit=entry["hard_limit_hit"])


def command_line(module: str, argv: list[str] | None) -> str:
    """``python -m module ARGS`` as a shell reads it: what made a run or a log, for its
    metadata (``argv`` as given to a ``main``, else the process's own arguments)."""
    return shlex.join(["python", "-m", module, *(sys.argv[1:] if argv is None else argv)])


def write_outputs(out: Path, trainer) -> None:
    """metrics.jsonl and train.rrd from everything the run has so far, the trainer's extras too."""
    lines = "".join(json.dumps(line) + "\n" for line in trainer.minutes)
    write_text_atomically(out / "metrics.jsonl", lines)
    with recording(out / "train.rrd", _blueprint(trainer.extra_views())) as stream:
        steps = trainer.step
        t_s = (np.arange(steps) + 1) * trainer.control.dt_s
        for name, column in _COLUMN.items():
            send_series(stream, f"train/{name}", "sim_time", t_s, trainer.history[:steps, column])
        minute_t_s = np.array([line["minute"] * 60 for line in trainer.minutes])
        for name in MINUTE_SERIES:
            values = [line[name] for line in trainer.minutes]
            send_series(stream, f"minute/{name}", "sim_time", minute_t_s, values)
        for entry in trainer.trials:
            trial: Trial = entry["series"]
            for name in TRIAL_SERIES:
                entity = f"eval/at_{round(entry['minute'] * 60):04d}s/{name}"
                send_series(stream, entity, "trial_time", trial.t_s, getattr(trial, name))
        for entity, times_s, values in trainer.extra_series():
            send_series(stream, entity, "sim_time", times_s, values)


def _blueprint(extra_views: tuple[rrb.Container | rrb.View, ...]) -> rrb.Blueprint:
    return rrb.Blueprint(
        rrb.Tabs(
            rrb.Vertical(
                *(
                    rrb.TimeSeriesView(origin=f"/train/{group}", name=group)
                    for group in ("plant", "estimates", "command", "reward", "safeguard")
                ),
                name="training steps",
            ),
            rrb.Grid(
                *(rrb.TimeSeriesView(origin=f"/minute/{n}", name=n) for n in MINUTE_SERIES),
                name="per minute",
            ),
            rrb.TimeSeriesView(origin="/eval", name="noise-free trials"),
            *extra_views,
        )
    )

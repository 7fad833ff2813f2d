"""The report's convergence study: N independently seeded agents per rod, each trained whole.

    python -m eval.study --models long_rod short_rod --seeds 5

Each agent is one ``python -m twin.train`` run in ``<out>/<model>-seed<k>/`` with the default
recipe (twin.recipes; ``--train-arg=--config=report`` for the report's), run in parallel worker
processes, or with ``--backend ray`` as Ray tasks of one core each, on this machine or a cluster
(``--address``, eval.cluster; the runs' folders are then on the machines that ran them: an
``--out`` they share lets a study resume anywhere). A stopped study resumes: finished runs are
kept, interrupted ones continue from their last checkpoint. Writes ``study.json`` (per agent:
the swing-up time of its final actor, ``actor.safetensors``, in a noise-free trial and whether
it held, and the mean reward per simulated minute), the figure ``convergence.png`` (mean reward
per minute with a ±1 std band, one panel per rod, like the report's Fig. convergence), and
prints a table of successes.

The study reruns each finished agent's final actor (``actor.safetensors``; of a run's last
actor, the same trial as the trainer's own final one) from hanging rest twice, with the run's
ControlConfig and ``--eval-seconds``: once with the safeguards and once without them (the hard
limit stays; ``eval.rollout``), and keeps both trials' metrics (``eval.metrics``). The table
adds, per model, the median time to region A (|θ| ≤ π/4) and the half-swings the pole took to
get there (where the swing-up's pumping ends and its catch begins, if that swing had the energy
to stay up) and to its swing-up ("to up": more, if the swing into A turned back short of
upright), the median safeguard activations (position / ω) in the final trial and the share of
agents that used none, the median RMS x error over the upright stretch, how many agents' carts
stayed within ±1 cm of x_ref from at most 4 s after their swing-up on and the median of that
time, and how many agents held the pole without the safeguards: does a controller need them? To
train without them, pass ``--train-arg=--control=safeguards=false``. A third rerun steps x_ref
by 0.1 m (twin.x_ref's ``X_REF_STEP``, 12 s into a 20 s trial, with the safeguards): the table
counts the agents whose step settled to ±1 cm within 3 s with the pole kept up, and gives the
median settling time of those whose step settled at all.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from tqdm import tqdm

from eval import cluster
from eval.rollout import rollout
from twin import models, train
from twin.cli import number, positive, user_errors_reported
from twin.figures import save_figure
from twin.files import LOGS_DIR, write_text_atomically
from twin.x_ref import (
    X_REF_REACHED_S,
    X_REF_STEP,
    X_REF_STEP_SETTLED_S,
    X_REF_STEP_TRIAL_S,
    followed_step,
    reached_x_ref,
)

DEFAULT_OUT = LOGS_DIR / "study"


def run_folder(out: Path, model: str, seed: int) -> Path:
    return out / f"{Path(model).stem}-seed{seed}"


def new_run_args(
    out: Path, model: str, seed: int, minutes: float | None, extra: list[str]
) -> list[str]:
    """The twin.train arguments that start one agent's run (``minutes`` None: the recipe's)."""
    args = ["--model", model, "--seed", str(seed)]
    args += [] if minutes is None else ["--minutes", str(minutes)]
    return [*args, "--out", str(run_folder(out, model, seed)), "--no-progress", *extra]


def run_agent(out: Path, model: str, seed: int, minutes: float | None, extra: list[str]) -> Path:
    """Train one agent to completion: skip if done, resume if interrupted, else start."""
    run = run_folder(out, model, seed)
    if (run / "agent.safetensors").is_file():
        return run
    if list((run / "checkpoints").glob("step-*")):
        train.main(["--resume", str(run), "--no-progress"])
    else:
        train.main(new_run_args(out, model, seed, minutes, extra))
    return run


def trained_agent(
    out: Path, model: str, seed: int, minutes: float | None, extra: list[str]
) -> dict:
    """One agent trained to completion (``run_agent``), summarised: what a worker returns."""
    return summarise(run_agent(out, model, seed, minutes, extra))


def trained_agents(args: argparse.Namespace, jobs: list[tuple]) -> list[dict]:
    """``trained_agent(*job)`` of every job, on the study's backend, in the jobs' order."""
    if args.backend == "ray":
        with cluster.connected(args.address) as ray:
            return cluster.run_all(ray, trained_agent, jobs, unit="agent")
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        futures = [pool.submit(trained_agent, *job) for job in jobs]
        for future in tqdm(as_completed(futures), total=len(futures), unit="agent"):
            future.result()
    return [future.result() for future in futures]


def check_new_runs(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """The models, and twin.train's own verdict on the options of a new run, as this tool's
    error before any worker starts (a worker would meet it once per run, in its own words)."""
    for model in args.models:
        models.load(model)
    train_parser = train.build_parser(lambda message: parser.error(f"--train-arg: {message}"))
    for model in args.models:
        options = train.parse_args(
            train_parser, new_run_args(args.out, model, 0, args.minutes, args.train_arg)
        )
        train.new_run(train_parser, options)


def final_trials(run: Path, seconds: float | None = None) -> dict:
    """The metrics of the run's final actor in noise-free trials from hanging rest with the
    run's ControlConfig: of ``seconds`` (default the run's trial length) with and without the
    safeguards, and the metrics of the step of the x_ref step trial (``X_REF_STEP``, with the
    safeguards; None if the trial ended at the hard limit before the step)."""
    saved = train.read_config(run)
    control, config = saved["control"], saved["train"]
    actor = run / "actor.safetensors"
    trials = {
        name: rollout(
            actor,
            config.model,
            seconds=config.eval_seconds if seconds is None else seconds,
            control=dataclasses.replace(control, safeguards=on),
        )[1]
        for name, on in (("final_trial", True), ("final_trial_without_safeguards", False))
    }
    guarded = dataclasses.replace(control, safeguards=True)
    stepped = rollout(
        actor, config.model, seconds=X_REF_STEP_TRIAL_S, x_ref_m=X_REF_STEP, control=guarded
    )[1]
    trials["x_ref_step"] = next(iter(stepped["x_ref_steps"]), None)
    return trials


def summarise(run: Path) -> dict:
    """What the study keeps of a finished run: the swing-up and hold of its final actor
    (``actor.safetensors``: the last, or the validated one of ``--keep-actor validated``) in
    the final trial, the per-minute figures and trials of its training, and ``final_trials``."""
    lines = [json.loads(text) for text in (run / "metrics.jsonl").read_text().splitlines()]
    config = json.loads((run / "config.json").read_text())
    trials = final_trials(run)
    return {
        "run": run.name,
        "model": config["train"]["model"],
        "seed": config["train"]["seed"],
        "swing_up_time_s": trials["final_trial"]["swing_up_time_s"],
        "held": trials["final_trial"]["held"],
        "hard_limit_hits": lines[-1]["hard_limit_hits"],
        "minutes": [line["minute"] for line in lines],
        "mean_reward": [line["mean_reward"] for line in lines],
        "trials": [line["eval"] for line in lines if "eval" in line],
        **trials,
    }


def _median(values: list) -> float | None:
    """The median of the values that are not None; None if there are none."""
    present = [v for v in values if v is not None]
    return float(np.median(present)) if present else None


def success_table(agents: list[dict]) -> list[dict]:
    """Per model: successes and the median swing-up of the final actors' final trials; from the
    study's reruns of the final actors (``final_trials``) the median time to region A and
    half-swings until then (the pumping, eval.metrics) and until the swing-up, the median
    safeguard activations, the share of agents that used none, the median RMS x error, the
    agents at x_ref within ``X_REF_REACHED_S`` of their swing-up and the median time from
    swing-up to x_ref, and the agents that held without the safeguards; from the x_ref step
    trials, the agents that followed the step and the median settling time of those whose step
    settled."""
    table = []
    for model in dict.fromkeys(a["model"] for a in agents):
        runs = [a for a in agents if a["model"] == model]
        held_times = [a["swing_up_time_s"] for a in runs if a["held"]]
        finals = [a["final_trial"] for a in runs]
        steps = [a["x_ref_step"] for a in runs]
        activations = {
            kind: [f["safeguards"][kind]["activations"] for f in finals]
            for kind in ("position", "angular_speed")
        }
        unguarded = sum(not any(counts) for counts in zip(*activations.values(), strict=True))
        to_x_ref = [to_x_ref_after_swing_up_s(f) for f in finals]
        table.append(
            {
                "model": model,
                "agents": len(runs),
                "swung_up": sum(a["swing_up_time_s"] is not None for a in runs),
                "held": len(held_times),
                "median_swing_up_time_s": _median(held_times),
                "median_region_a_time_s": _median([f["region_a_time_s"] for f in finals]),
                "median_half_swings_to_region_a": _median(
                    [f["half_swings_to_region_a"] for f in finals]
                ),
                "median_half_swings_to_swing_up": _median(
                    [f["half_swings_to_swing_up"] for f in finals]
                ),
                "median_safeguard_activations": {k: _median(v) for k, v in activations.items()},
                "share_without_safeguard_use": unguarded / len(runs),
                "median_rms_x_error_m": _median([f["rms_x_error_m"] for f in finals]),
                "at_x_ref": sum(map(reached_x_ref, to_x_ref)),
                "median_time_to_x_ref_after_swing_up_s": _median(to_x_ref),
                "held_without_safeguards": sum(
                    a["final_trial_without_safeguards"]["held"] for a in runs
                ),
                "x_ref_steps_followed": sum(map(_followed, steps)),
                "median_x_ref_step_settling_time_s": _median(
                    [s["settling_time_s"] for s in steps if s is not None]
                ),
            }
        )
    return table


def to_x_ref_after_swing_up_s(trial: dict) -> float | None:
    """How long after its swing-up a trial's cart came to stay within ±1 cm of x_ref."""
    if trial["time_to_x_ref_s"] is None:
        return None
    return trial["time_to_x_ref_s"] - trial["swing_up_time_s"]


def _followed(step: dict | None) -> bool:
    """Whether an x_ref step (None: the trial ended before it) counts as followed."""
    return step is not None and followed_step(step["settling_time_s"], step["pole_up"])


def _or_dash(value: float | None, scale: float = 1.0, digits: int = 2) -> str:
    return "-" if value is None else f"{scale * value:.{digits}f}"


#: The printed table's columns: header, and the text of a row's cell.
_COLUMNS = (
    ("model", lambda row: row["model"]),
    ("agents", lambda row: str(row["agents"])),
    ("swung up", lambda row: str(row["swung_up"])),
    ("held", lambda row: str(row["held"])),
    ("swing-up [s]", lambda row: _or_dash(row["median_swing_up_time_s"])),
    ("to A [s]", lambda row: _or_dash(row["median_region_a_time_s"])),
    ("half-swings", lambda row: _or_dash(row["median_half_swings_to_region_a"], digits=1)),
    ("to up", lambda row: _or_dash(row["median_half_swings_to_swing_up"], digits=1)),
    (
        "guard x/ω",
        lambda row: "/".join(
            _or_dash(v, digits=1) for v in row["median_safeguard_activations"].values()
        ),
    ),
    ("guard-free", lambda row: f"{100 * row['share_without_safeguard_use']:.0f}%"),
    ("RMS x [cm]", lambda row: _or_dash(row["median_rms_x_error_m"], 100, 1)),
    (f"x_ref ≤{X_REF_REACHED_S:g} s", lambda row: str(row["at_x_ref"])),
    ("to x_ref [s]", lambda row: _or_dash(row["median_time_to_x_ref_after_swing_up_s"])),
    ("held w/o guards", lambda row: str(row["held_without_safeguards"])),
    ("step ≤3 s", lambda row: str(row["x_ref_steps_followed"])),
    ("step [s]", lambda row: _or_dash(row["median_x_ref_step_settling_time_s"])),
)


def table_text(table: list[dict]) -> str:
    """The success table as printed: medians over each model's agents (see ``success_table``)."""
    cells = [[header for header, _ in _COLUMNS]]
    cells += [[cell(row) for _, cell in _COLUMNS] for row in table]
    widths = [max(len(row[i]) for row in cells) for i in range(len(_COLUMNS))]
    lines = [
        "  ".join(
            text.ljust(width) if i == 0 else text.rjust(width)
            for i, (text, width) in enumerate(zip(row, widths, strict=True))
        )
        for row in cells
    ]
    return "\n".join(lines)


def plot_convergence(agents: list[dict], path: Path) -> None:
    models = list(dict.fromkeys(a["model"] for a in agents))
    fig, axes = plt.subplots(1, len(models), figsize=(6 * len(models), 4), squeeze=False)
    for ax, model in zip(axes[0], models, strict=True):
        runs = [a for a in agents if a["model"] == model]
        length = min(len(a["mean_reward"]) for a in runs)
        rewards = np.array([a["mean_reward"][:length] for a in runs])
        minutes = np.array(runs[0]["minutes"][:length])
        mean, std = rewards.mean(axis=0), rewards.std(axis=0)
        ax.fill_between(minutes, mean - std, mean + std, alpha=0.3, label="±1 std")
        ax.plot(minutes, mean, label=f"mean of {len(runs)} agents")
        ax.axhline(0.05, color="gray", linestyle=":", label="r_max = 1 - γ")
        ax.set(title=model, xlabel="simulated training time [min]", ylabel="mean reward per step")
        ax.legend(loc="lower right")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(
        prog="python -m eval.study",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--models", nargs="+", default=["long_rod", "short_rod"])
    parser.add_argument(
        "--seeds", type=positive(int), default=5, help="agents per model (seeds S..S+N-1)"
    )
    parser.add_argument(
        "--first-seed",
        type=number(int, at_least=0),
        default=0,
        metavar="S",
        help="the first agent's seed (default 0): tune on seeds a study you report does not use",
    )
    parser.add_argument(
        "--minutes",
        type=positive(float),
        help="simulated minutes of each run (default: its recipe's, twin.train --config)",
    )
    parser.add_argument(
        "--workers",
        type=positive(int),
        default=os.cpu_count(),
        help="parallel runs of the local backend",
    )
    parser.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="local: worker processes on this machine; ray: Ray tasks of one core each, on "
        'this machine or the cluster at --address (needs pip install -e ".[tune]")',
    )
    parser.add_argument(
        "--address",
        help="with --backend ray: the Ray cluster's address (auto: the one this machine "
        "joined with ray start; HOST:PORT: its head); default: Ray on this machine",
    )
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="study directory")
    parser.add_argument(
        "--train-arg",
        action="append",
        default=[],
        metavar="ARG",
        help="passed on to twin.train for new runs, e.g. --train-arg=--bring-down-after=0",
    )
    args = parser.parse_args(argv)
    if args.address is not None and args.backend != "ray":
        parser.error("--address needs --backend ray")
    with user_errors_reported(parser):
        check_new_runs(parser, args)
        args.out.mkdir(parents=True, exist_ok=True)
        jobs = [
            (args.out, m, s, args.minutes, args.train_arg)
            for m in args.models
            for s in range(args.first_seed, args.first_seed + args.seeds)
        ]
        agents = trained_agents(args, jobs)
        study = {"agents": agents, "table": success_table(agents)}
        write_text_atomically(args.out / "study.json", json.dumps(study, indent=1))
        plot_convergence(agents, args.out / "convergence.png")
    print(table_text(study["table"]))
    print("medians over each model's agents; to A, half-swings, to up, guard x/ω, RMS x, to")
    print("x_ref: the final actor's trial (to A: its first instant within π/4 of upright, where")
    print("the catch begins; half-swings: the pole's swings until then; to up: until the")
    print("swing-up, more if the swing into A fell back);")
    reached, settled = f"{X_REF_REACHED_S:g} s", f"{X_REF_STEP_SETTLED_S:g} s"
    print(f"x_ref ≤{reached}: agents within ±1 cm of x_ref from at most {reached} after the")
    print(f"swing-up on; to x_ref: from the swing-up; step ≤{settled}: agents whose 0.1 m x_ref")
    print(f"step settled to ±1 cm within {settled}, pole up")
    return study


if __name__ == "__main__":
    main()

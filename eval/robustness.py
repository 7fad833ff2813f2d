"""How a policy fares on rigs that are not the nominal model: N rigs drawn from an uncertainty box.

    python -m eval.robustness --policy long_rod --model long_rod [--box default] [--rigs 40]

Each rig is a variant of ``--model`` drawn from ``--box`` (``twin.boxes``: ``default``,
``wide``, ``any_rod``, or ``fitted:REPORT`` around a model fitted by ``twin.identify``), seeded by
``--seed``: the same seed gives the same rigs and the same table. On each, one noise-free trial
from hanging rest (``twin.trial``, in parallel worker processes), judged by ``eval.metrics``.
The policy is resolved as ``eval.rollout`` does; a reference controller (``energy_lqr``) is
designed from the nominal ``--model``, as it would be for a rig nobody has identified, and
runs on the drawn rig. Writes into ``logs/robustness-…/`` (or ``--out``) ``robustness.json``
(the box, per rig its parameters and metrics, the table), ``robustness.png`` (held or not
over pairs of parameters: where it fails) and each rig not held as an MJCF model,
``not_held/rig-NN.xml`` (NN its index in the JSON), to open in the viewer or to train and
fine-tune on (``python -m twin.train --model PATH``), and prints the table: the share held,
the swing-up time of the held rigs (median, 90th percentile, worst), how many rigs used a
safeguard, and the RMS of x − x_ref over the upright stretch.
"""

from __future__ import annotations

import argparse
import json
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from tqdm import tqdm

import twin
from eval.metrics import trial_metrics
from eval.policies import make_policy, policy_and_control
from twin import boxes, models
from twin.cli import positive, user_errors_reported
from twin.figures import save_figure
from twin.files import timestamped_output, write_text_atomically
from twin.trial import run_trial

#: Pairs of parameters the figure shows held / not held over (those the box ranges over).
FIGURE_PAIRS = (
    ("servo_delay_s", "servo_time_constant_s"),
    ("rod_length_m", "hinge_friction_nm"),
    ("servo_force_limit_n", "hinge_damping_nms"),
    ("theta_offset_rad", "bob_mass_kg"),
)


def draw_rigs(box: boxes.Box, model: str | Path, rigs: int, seed: int) -> list[dict[str, float]]:
    """``rigs`` rigs from ``box`` around ``model``, seeded: each a value per box parameter."""
    rng = np.random.default_rng(seed)
    return [boxes.draw(box, model, rng) for _ in range(rigs)]


def rig_trial(policy: str, model: str, values: dict[str, float], seconds: float) -> dict:
    """The metrics of one noise-free trial of ``policy`` (made for the nominal ``model``) on
    the rig ``values`` (box values); a policy that takes the stated rod length is told the
    nominal ``model``'s, as a user would state the weight's position."""
    actor, control = policy_and_control(policy, model)
    env = twin.make_env(
        model,
        config=control,
        time_limit_s=float("inf"),
        model_params=boxes.variant_params(model, values),
    )
    return trial_metrics(run_trial(env, actor, seconds))


def evaluate(
    policy: str,
    model: str,
    rigs: list[dict[str, float]],
    *,
    seconds: float = 20.0,
    workers: int | None = None,
    progress: bool = False,
) -> list[dict]:
    """Per rig, in order, the metrics of its trial, run in ``workers`` processes."""
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {
            pool.submit(rig_trial, policy, model, values, seconds): i
            for i, values in enumerate(rigs)
        }
        results: list[dict] = [{} for _ in rigs]
        done = tqdm(as_completed(futures), total=len(futures), unit="rig", disable=not progress)
        for future in done:
            results[futures[future]] = future.result()
    return results


def summary_table(metrics: list[dict]) -> dict:
    """Held share, the held rigs' swing-up times (median, p90, worst) and x RMS (median,
    worst), and how many rigs used each safeguard or hit the hard limit."""
    held = [m for m in metrics if m["held"]]
    times = np.array([m["swing_up_time_s"] for m in held])
    rms = np.array([m["rms_x_error_m"] for m in held])

    def stat(values: np.ndarray, reduce) -> float | None:
        return float(reduce(values)) if len(values) else None

    return {
        "rigs": len(metrics),
        "held": len(held),
        "held_share": len(held) / len(metrics),
        "swing_up_time_s": {
            "median": stat(times, np.median),
            "p90": stat(times, lambda v: np.percentile(v, 90)),
            "worst": stat(times, np.max),
        },
        "rms_x_error_m": {"median": stat(rms, np.median), "worst": stat(rms, np.max)},
        "rigs_using_safeguard": {
            kind: sum(m["safeguards"][kind]["activations"] > 0 for m in metrics)
            for kind in ("position", "angular_speed")
        },
        "hard_limit_hits": sum(m["hard_limit_hits"] for m in metrics),
    }


def table_text(table: dict) -> str:
    def seconds(value: float | None) -> str:
        return "-" if value is None else f"{value:.2f}"

    times, rms, guards = (
        table["swing_up_time_s"],
        table["rms_x_error_m"],
        table["rigs_using_safeguard"],
    )
    rms_cm = (
        "-" if rms["median"] is None else f"{100 * rms['median']:.1f} / {100 * rms['worst']:.1f}"
    )
    rows = (
        ("held", f"{table['held']}/{table['rigs']} ({100 * table['held_share']:.0f} %)"),
        (
            "swing-up [s] median/p90/worst",
            " / ".join(seconds(times[k]) for k in ("median", "p90", "worst")),
        ),
        ("x RMS [cm] median/worst", rms_cm),
        ("rigs using safeguard x/ω", f"{guards['position']} / {guards['angular_speed']}"),
        ("hard-limit hits", str(table["hard_limit_hits"])),
    )
    return "\n".join(f"{label:<31}{value}" for label, value in rows)


def plot_failures(box: boxes.Box, rigs: list[dict], metrics: list[dict], path: Path, title: str):
    """Held (green) and not held (red) over the pairs of ``FIGURE_PAIRS`` the box ranges over."""
    ranges = {r.parameter: r for r in box.ranges}
    pairs = [pair for pair in FIGURE_PAIRS if set(pair) <= set(ranges)]
    fig, axes = plt.subplots(1, len(pairs), figsize=(4.2 * len(pairs), 4), squeeze=False)
    held = np.array([m["held"] for m in metrics])
    for ax, (x_name, y_name) in zip(axes[0], pairs, strict=True):
        x = np.array([rig[x_name] for rig in rigs])
        y = np.array([rig[y_name] for rig in rigs])
        ax.scatter(x[held], y[held], c="tab:green", marker="o", label="held")
        ax.scatter(x[~held], y[~held], c="tab:red", marker="x", label="not held")
        ax.set(xlabel=x_name, ylabel=y_name)
        ax.set_xscale("log" if ranges[x_name].log else "linear")
        ax.set_yscale("log" if ranges[y_name].log else "linear")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path)


def write_rigs_not_held(result: dict, folder: Path) -> list[Path]:
    """Each rig of ``result`` (``main``'s) that was not held as an MJCF model in ``folder``."""
    note = f"drawn by eval.robustness from box {result['box']['name']} (seed {result['seed']})"
    return [
        models.write_variant(result["model"], rig["variant"], folder / f"rig-{i:02d}.xml", note)
        for i, rig in enumerate(result["rigs"])
        if not rig["metrics"]["held"]
    ]


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(
        prog="python -m eval.robustness",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--policy", required=True, help="actor path, shipped actor or reference")
    parser.add_argument("--model", default="long_rod", help="nominal model name or MJCF path")
    parser.add_argument("--box", default="default", help="default, wide, any_rod or fitted:REPORT")
    parser.add_argument("--rigs", type=positive(int), default=40, help="rigs to draw")
    parser.add_argument("--seed", type=int, default=0, help="seed of the draws")
    parser.add_argument("--seconds", type=positive(float), default=20.0, help="trial length")
    parser.add_argument(
        "--workers", type=positive(int), default=os.cpu_count(), help="parallel trials"
    )
    parser.add_argument("--out", type=Path, help="output directory (default logs/robustness-...)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    with user_errors_reported(parser):
        box = boxes.box(args.box)
        make_policy(args.policy, args.model)  # a bad policy or model: one error, not one per rig
        rigs = draw_rigs(box, args.model, args.rigs, args.seed)
        metrics = evaluate(
            str(args.policy),
            str(args.model),
            rigs,
            seconds=args.seconds,
            workers=args.workers,
            progress=not args.no_progress,
        )
        table = summary_table(metrics)
        result = {
            "policy": str(args.policy),
            "model": str(args.model),
            "seed": args.seed,
            "seconds": args.seconds,
            "box": box.to_dict(),
            "rigs": [
                {"values": v, "variant": boxes.variant_params(args.model, v), "metrics": m}
                for v, m in zip(rigs, metrics, strict=True)
            ],
            "table": table,
        }
        out = args.out or timestamped_output(
            "robustness", Path(args.policy).stem, Path(args.model).stem
        )
        out.mkdir(parents=True, exist_ok=True)
        write_text_atomically(out / "robustness.json", json.dumps(result, indent=1))
        title = (
            f"{args.policy} on {args.model}, box {box.name}: {table['held']}/{table['rigs']} held"
        )
        plot_failures(box, rigs, metrics, out / "robustness.png", title)
        write_rigs_not_held(result, out / "not_held")
    print(f"{out}: {title}")
    print(table_text(table))
    return result


if __name__ == "__main__":
    main()

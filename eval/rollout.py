"""Run a policy in the twin from hanging rest, viewer-free, and write what it did.

    python -m eval.rollout --policy long_rod --model long_rod [--seconds 20] [--x-ref 0.0]

The policy is a trained actor (a ``.safetensors`` path, or the name of one shipped in
``models/policies/``) or a reference controller by name (``energy_lqr``). Writes into the
output directory ``metrics.json`` (see ``eval.metrics``), ``timeseries.png`` (x, θ, v* and
safeguard activity, like the report's Fig. timeseries) and ``rollout.rrd``, a rerun recording of
every series of the trial and a 3D view of cart and pole replaying it (``rerun rollout.rrd``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import twin
from eval.metrics import trial_metrics
from eval.plots import plot_trial
from eval.policies import make_policy
from twin import layout
from twin.cli import positive, user_errors_reported
from twin.files import timestamped_output, write_text_atomically
from twin.recording import recording, send_trial
from twin.trial import Trial, run_trial


def rollout(
    policy: str | Path, model: str | Path, *, seconds: float = 20.0, x_ref_m: float = 0.0
) -> tuple[Trial, dict]:
    """One noise-free trial of ``policy`` on ``model`` and its metrics."""
    env = twin.make_env(model, time_limit_s=float("inf"), x_ref_m=x_ref_m)
    trial = run_trial(env, make_policy(policy, model), seconds)
    return trial, trial_metrics(trial, x_ref_m)


def write_rollout(trial: Trial, metrics: dict, model: str | Path, out: Path, title: str) -> None:
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomically(out / "metrics.json", json.dumps(metrics, indent=1))
    plot_trial(trial, out / "timeseries.png", title, metrics["swing_up_time_s"])
    view = layout.trial_view("/series", "/rig", "time", title)
    blueprint = layout.blueprint(view, "time", replay=True)
    with recording(out / "rollout.rrd", blueprint) as stream:
        send_trial(stream, "series", "rig", "time", trial, twin.models.load(model))


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(
        prog="python -m eval.rollout",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--policy", required=True, help="actor path, shipped actor or reference")
    parser.add_argument("--model", default="long_rod", help="model name or MJCF path")
    parser.add_argument("--seconds", type=positive(float), default=20.0, help="trial length")
    parser.add_argument("--x-ref", type=float, default=0.0, help="cart reference x_ref [m]")
    parser.add_argument("--out", type=Path, help="output directory (default logs/rollout-...)")
    args = parser.parse_args(argv)
    with user_errors_reported(parser):
        trial, metrics = rollout(args.policy, args.model, seconds=args.seconds, x_ref_m=args.x_ref)
        run = {"policy": str(args.policy), "model": str(args.model), "x_ref_m": args.x_ref}
        metrics = run | metrics
        out = args.out or timestamped_output(
            "rollout", Path(args.policy).stem, Path(args.model).stem
        )
        write_rollout(trial, metrics, args.model, out, f"{args.policy} on {args.model}")
    held = "held" if metrics["held"] else "not held"
    print(f"{out}: swing-up {metrics['swing_up_time_s']} s ({held})")
    return metrics


if __name__ == "__main__":
    main()

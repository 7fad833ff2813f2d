"""Run a policy in the twin from hanging rest, viewer-free, and write what it did.

    python -m eval.rollout --policy long_rod --model long_rod [--seconds 20] [--x-ref 0.0]
    python -m eval.rollout --policy long_rod --x-ref-steps 0:0,8:0.1,14:-0.1 [--no-safeguards]

The policy is a trained actor (a ``.safetensors`` path, or the name of one shipped in
``models/policies/``) or a reference controller by name (``energy_lqr``). x_ref is a constant
(``--x-ref``) or a command over time (``--x-ref-steps TIME_S:X_M,…``, twin.x_ref: from 0 s,
times ascending, |x| ≤ x_safe), whose steps get metrics of their own (settling to ±1 cm,
overshoot, whether the pole stayed up; ``eval.metrics``). ``--no-safeguards`` runs without
the report's two safeguards (the hard limit |x| > x_max still ends the trial): does the
controller need them? Writes into the output directory ``metrics.json`` (see
``eval.metrics``), ``timeseries.png`` (x and x_ref, θ, v* and safeguard activity, like the
report's Fig. timeseries) and ``rollout.rrd``, a rerun recording of every series of the trial
and a 3D view of cart and pole replaying it (``rerun rollout.rrd``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import twin
from eval.metrics import trial_metrics
from eval.plots import plot_trial
from eval.policies import policy_and_control
from twin import layout
from twin.cli import positive, user_errors_reported
from twin.config import ControlConfig
from twin.files import timestamped_output, write_text_atomically
from twin.recording import recording, send_trial
from twin.trial import Trial, run_trial
from twin.x_ref import XRefSchedule, schedule_argument


def rollout(
    policy: str | Path,
    model: str | Path,
    *,
    seconds: float = 20.0,
    x_ref_m: float | XRefSchedule = 0.0,
    control: ControlConfig = ControlConfig(),
) -> tuple[Trial, dict]:
    """One noise-free trial of ``policy`` on ``model`` (x_ref a constant or a schedule; the
    control framework ``control``, e.g. without safeguards, with the observation ``policy``
    takes) and its metrics."""
    actor, control = policy_and_control(policy, model, control)
    env = twin.make_env(model, config=control, time_limit_s=float("inf"), x_ref_m=x_ref_m)
    trial = run_trial(env, actor, seconds)
    return trial, trial_metrics(trial)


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
    x_ref = parser.add_mutually_exclusive_group()
    x_ref.add_argument("--x-ref", type=float, default=0.0, help="cart reference x_ref [m]")
    x_ref.add_argument(
        "--x-ref-steps",
        type=schedule_argument,
        metavar="T:X,...",
        help="x_ref as steps: from T seconds on X metres, e.g. 0:0,8:0.1,14:-0.1",
    )
    parser.add_argument(
        "--no-safeguards",
        action="store_true",
        help="without the position and ω safeguards (the hard limit still ends the trial)",
    )
    parser.add_argument("--out", type=Path, help="output directory (default logs/rollout-...)")
    args = parser.parse_args(argv)
    with user_errors_reported(parser):
        schedule = args.x_ref_steps
        trial, metrics = rollout(
            args.policy,
            args.model,
            seconds=args.seconds,
            x_ref_m=args.x_ref if schedule is None else schedule,
            control=ControlConfig(safeguards=not args.no_safeguards),
        )
        run = {"policy": str(args.policy), "model": str(args.model)}
        if schedule is None:
            run["x_ref_m"] = args.x_ref
        else:
            run["x_ref_schedule"] = [
                list(step) for step in zip(schedule.times_s, schedule.x_m, strict=True)
            ]
        metrics = run | {"safeguards_on": not args.no_safeguards} | metrics
        out = args.out or timestamped_output(
            "rollout", Path(args.policy).stem, Path(args.model).stem
        )
        write_rollout(trial, metrics, args.model, out, f"{args.policy} on {args.model}")
    held = "held" if metrics["held"] else "not held"
    print(f"{out}: swing-up {metrics['swing_up_time_s']} s ({held})")
    for step in metrics["x_ref_steps"]:
        settled = step["settling_time_s"]
        settled_text = "not settled" if settled is None else f"settled in {settled:.2f} s"
        print(
            f"  x_ref {step['from_m']:+.3f} -> {step['to_m']:+.3f} m at {step['t_s']:g} s: "
            f"{settled_text} (±1 cm), overshoot {100 * step['overshoot_m']:.1f} cm "
            f"({step['overshoot_percent']:.0f} %), pole {'up' if step['pole_up'] else 'fell'}"
        )
    return metrics


if __name__ == "__main__":
    main()

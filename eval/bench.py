"""Benchmarks that print their figures beside a baseline measured in the same run.

``python -m eval.bench env``: control steps per second of the twin (physics, encoders, PLLs,
safeguards, reward, observation) and of dm_control's ``cartpole/swingup``, and their ratio.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import twin


def steps_per_second(env, steps: int, repeats: int, seed: int = 0) -> float:
    """Best of ``repeats`` timings of ``steps`` steps with random actions in [-1.2, 1.2]."""
    spec = env.action_spec()
    actions = np.random.default_rng(seed).uniform(-1.2, 1.2, size=(steps, *spec.shape))
    if hasattr(spec, "minimum"):
        actions = np.clip(actions, spec.minimum, spec.maximum)
    best = 0.0
    for _ in range(repeats):
        env.reset()
        start = time.perf_counter()
        for action in actions:
            if env.step(action).last():
                env.reset()
        best = max(best, steps / (time.perf_counter() - start))
    return best


def bench_env(steps: int, repeats: int) -> dict[str, float]:
    from dm_control import suite

    ours = {
        name: steps_per_second(twin.make_env(name, time_limit_s=float("inf")), steps, repeats)
        for name in ("long_rod", "short_rod")
    }
    cartpole = steps_per_second(suite.load("cartpole", "swingup"), steps, repeats)
    rows = [(f"twin {name}", rate, 0.02) for name, rate in ours.items()]
    rows.append(("dm_control cartpole/swingup", cartpole, 0.01))
    print(f"{'environment':<28}{'control steps/s':>16}{'x real time':>14}{'vs cartpole':>13}")
    for name, rate, control_step_s in rows:
        print(f"{name:<28}{rate:>16,.0f}{rate * control_step_s:>14,.0f}{rate / cartpole:>13.2f}")
    return {**ours, "cartpole": cartpole}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m eval.bench",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="what", required=True)
    env = sub.add_parser("env", help="control steps/s of the twin vs dm_control cartpole")
    env.add_argument("--steps", type=int, default=20_000, help="steps per timing (default 20000)")
    env.add_argument("--repeats", type=int, default=3, help="timings, best is kept (default 3)")
    args = parser.parse_args(argv)
    if args.what == "env":
        bench_env(args.steps, args.repeats)


if __name__ == "__main__":
    main()

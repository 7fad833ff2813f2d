"""Benchmarks that print their figures beside a baseline measured in the same run.

``python -m eval.bench env``: control steps per second of the twin (physics, encoders, PLLs,
safeguards, reward, observation) and of dm_control's ``cartpole/swingup``, and their ratio.

``python -m eval.bench train``: training steps per second (one environment step and one DDPG
update each) of ``python -m twin.train`` run whole (logging, trials and checkpoints included)
and of Stable-Baselines3's DDPG with the same network sizes and batch on the same twin
(through ``twin.gym_adapter``), and their ratio. Needs the ``bench`` extra.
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


def bench_train(minutes: float, sb3_steps: int, model: str) -> dict[str, float]:
    import tempfile

    from twin import train

    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        train.main(["--model", model, "--minutes", str(minutes), "--out", out, "--no-progress"])
        ours = minutes * train.STEPS_PER_MINUTE / (time.perf_counter() - start)
    sb3 = sb3_steps_per_second(sb3_steps, model)
    print(f"{'trainer':<34}{'steps/s':>10}{'vs SB3':>9}")
    print(f"{f'twin.train ({minutes:g} sim min, whole)':<34}{ours:>10,.0f}{ours / sb3:>9.2f}")
    print(f"{'stable-baselines3 DDPG':<34}{sb3:>10,.0f}{1:>9.2f}")
    return {"ours": ours, "sb3": sb3}


def sb3_steps_per_second(steps: int, model: str) -> float:
    """SB3 DDPG with the report's sizes, batch, memory and one update per step."""
    import torch
    from stable_baselines3 import DDPG
    from stable_baselines3.common.logger import Logger

    from twin.gym_adapter import TwinGymEnv

    torch.set_num_threads(1)
    policy_kwargs = dict(
        net_arch=dict(pi=[128, 128], qf=[200, 200, 200, 200]), activation_fn=torch.nn.LeakyReLU
    )
    agent = DDPG(
        "MlpPolicy",
        TwinGymEnv(model),
        buffer_size=60_000,
        batch_size=64,
        learning_starts=64,
        train_freq=1,
        gradient_steps=1,
        tau=0.15,
        gamma=0.95,
        policy_kwargs=policy_kwargs,
        device="cpu",
        seed=0,
    )
    agent.set_logger(Logger(folder=None, output_formats=[]))  # writes no log folder
    agent.learn(200)  # warm-up: the memory holds a batch, updates have started
    start = time.perf_counter()
    agent.learn(steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - start)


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
    train = sub.add_parser("train", help="training steps/s of twin.train vs SB3 DDPG")
    train.add_argument("--minutes", type=float, default=2.0, help="simulated minutes (default 2)")
    train.add_argument("--sb3-steps", type=int, default=2000, help="SB3 steps timed (default 2000)")
    train.add_argument("--model", default="long_rod", help="model (default long_rod)")
    args = parser.parse_args(argv)
    if args.what == "env":
        bench_env(args.steps, args.repeats)
    else:
        bench_train(args.minutes, args.sb3_steps, args.model)


if __name__ == "__main__":
    main()

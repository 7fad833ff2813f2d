"""Benchmarks that print their figures beside a baseline measured in the same run.

``python -m eval.bench env``: control steps per second of the twin (physics, encoders, PLLs,
safeguards, reward, observation) and of dm_control's ``cartpole/swingup``, and their ratio.

``python -m eval.bench train``: training steps per second (one environment step and one DDPG
update each) of ``python -m twin.train`` run whole (logging, trials and checkpoints included)
and of Stable-Baselines3's DDPG with the same network sizes and batch on the same twin
(through ``twin.gym_adapter``), and their ratio. Needs the ``bench`` extra.

``python -m eval.bench validation``: the wall time of a run of a recipe (``--config``, the
default recipe by default) with a trial every ``--eval-every`` simulated minutes that keeps its
validated actor (``--keep-actor validated``: eight more trials at each, on the recipe's
validation box and trial) against the same run keeping its last one, and the share the
validation adds.

``python -m eval.bench recording``: reading a BLF log of an hour of the rig's traffic (50 Hz,
five step frames a step, a heartbeat every 100 ms) into a ``Recording`` with
``twin.can.bus_log.read_recording``, against python-can's reader with cantools decoding each
frame (what a reader without the vectorised decoding does), and the reader's peak memory.
"""

from __future__ import annotations

import argparse
import importlib.util
import tempfile
import time
import tracemalloc
from pathlib import Path

import can
import numpy as np

import twin
from twin import recipes
from twin.can import protocol
from twin.cli import InputError, positive, user_errors_reported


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
    dt_s = twin.ControlConfig().dt_s
    rows = [(f"twin {name}", rate, dt_s) for name, rate in ours.items()]
    rows.append(("dm_control cartpole/swingup", cartpole, 0.01))
    print(f"{'environment':<28}{'control steps/s':>16}{'x real time':>14}{'vs cartpole':>13}")
    for name, rate, control_step_s in rows:
        print(f"{name:<28}{rate:>16,.0f}{rate * control_step_s:>14,.0f}{rate / cartpole:>13.2f}")
    return {**ours, "cartpole": cartpole}


def bench_train(minutes: float, sb3_steps: int, model: str) -> dict[str, float]:
    from twin import train
    from twin.trainer import TrainConfig

    twin.models.load(model)  # a model or a missing extra fails here, not after the training
    if importlib.util.find_spec("stable_baselines3") is None:
        raise InputError("the baseline needs Stable-Baselines3: pip install -e '.[bench]'")
    steps = TrainConfig(minutes=minutes).steps(twin.ControlConfig().dt_s)
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        # The report's recipe, one update per step, as the baseline is configured.
        options = ["--config", "report", "--model", model, "--minutes", str(minutes)]
        train.main([*options, "--out", out, "--no-progress"])
        ours = steps / (time.perf_counter() - start)
    sb3 = sb3_steps_per_second(sb3_steps, model)
    print(f"{'trainer':<34}{'steps/s':>10}{'vs SB3':>9}")
    print(f"{f'twin.train ({minutes:g} sim min, whole)':<34}{ours:>10,.0f}{ours / sb3:>9.2f}")
    print(f"{'stable-baselines3 DDPG':<34}{sb3:>10,.0f}{1:>9.2f}")
    return {"ours": ours, "sb3": sb3}


def bench_validation(
    minutes: float, eval_every: float, model: str, config: str = recipes.DEFAULT
) -> dict[str, float]:
    from twin import train

    twin.models.load(model)
    recipes.named_or_read(config)  # its error before the timings
    options = ["--config", config, "--model", model, "--minutes", str(minutes)]
    options += ["--eval-every", str(eval_every), "--no-progress"]
    seconds = {}
    for keep in ("last", "validated"):
        with tempfile.TemporaryDirectory() as out:
            start = time.perf_counter()
            train.main([*options, "--keep-actor", keep, "--out", out])
            seconds[keep] = time.perf_counter() - start
    last, validated = seconds["last"], seconds["validated"]
    print(f"{minutes:g} simulated min of {model} ({config}), a trial every {eval_every:g} min")
    print(f"{'--keep-actor':<14}{'seconds':>9}{'vs last':>9}")
    for keep, wall_s in seconds.items():
        print(f"{keep:<14}{wall_s:>9.1f}{wall_s / last:>9.2f}")
    print(f"the validation adds {validated - last:.1f} s, {100 * (validated / last - 1):.0f} %")
    return seconds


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


def write_traffic(path: Path, steps: int) -> int:
    """A log of ``steps`` control steps of well-formed DSP traffic (a swing-like x, θ; the
    report observation's step frames, a heartbeat every fifth step); returns the number of
    frames."""
    frames_written = 0
    with can.Logger(path) as logger:
        for k in range(steps):
            measured = {"X": 0.1 * np.sin(k / 100), "Theta": np.pi * np.cos(k / 37)}
            frames = [
                protocol.encode(
                    name, {"Step": k % protocol.STEP_MODULO} | (measured if i == 0 else {})
                )
                for i, name in enumerate(protocol.step_frames("report"))
            ]
            if k % 5 == 0:
                frames.append(protocol.encode("DspHeartbeat", {"Counter": (k // 5) % 256}))
            for i, frame in enumerate(frames):
                frame.timestamp = 1.7e9 + 0.02 * k + 1.35e-4 * i
                logger.on_message_received(frame)
            frames_written += len(frames)
    return frames_written


def read_peak_bytes(path: Path):
    """(recording, peak bytes Python allocated while reading it)."""
    from twin.can.bus_log import read_recording

    tracemalloc.start()
    try:
        recording = read_recording(path)
        return recording, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def bench_recording(minutes: float) -> dict[str, float]:
    from twin.can.bus_log import read_recording
    from twin.trainer import steps_in

    dt_s = twin.ControlConfig().dt_s
    steps = steps_in(minutes, dt_s)
    if steps < 1:
        raise InputError(f"{minutes:g} min of traffic hold no control step ({dt_s * 1000:g} ms)")
    with tempfile.TemporaryDirectory() as out:
        path = Path(out) / "traffic.blf"
        frames = write_traffic(path, steps)
        start = time.perf_counter()
        recording = read_recording(path)
        ours_s = time.perf_counter() - start
        assert len(recording) == steps
        _, peak_bytes = read_peak_bytes(path)
        start = time.perf_counter()
        decoded = sum(1 for frame in can.LogReader(path) if protocol.decode(frame))
        baseline_s = time.perf_counter() - start
    print(f"{minutes:g} min of traffic: {steps:,} steps, {frames:,} frames in BLF")
    print(f"{'reader':<40}{'seconds':>9}{'frames/s':>12}{'vs baseline':>13}")
    for name, seconds in (
        ("twin.can.bus_log.read_recording", ours_s),
        ("python-can + cantools, frame by frame", baseline_s),
    ):
        print(f"{name:<40}{seconds:>9.2f}{frames / seconds:>12,.0f}{baseline_s / seconds:>13.2f}")
    print(
        f"peak memory of read_recording: {peak_bytes / 2**20:.1f} MiB, "
        f"{peak_bytes / frames:.0f} bytes a frame ({decoded:,} frames decoded by the baseline)"
    )
    return {"ours_s": ours_s, "baseline_s": baseline_s, "peak_bytes": peak_bytes}


def _add_minutes(parser: argparse.ArgumentParser, default: float, what="simulated minutes") -> None:
    """A benchmark's --minutes option: how much it simulates or reads."""
    help_text = f"{what} (default {default:g})"
    parser.add_argument("--minutes", type=positive(float), default=default, help=help_text)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m eval.bench",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="what", required=True)
    env = sub.add_parser("env", help="control steps/s of the twin vs dm_control cartpole")
    env.add_argument(
        "--steps", type=positive(int), default=20_000, help="steps per timing (default 20000)"
    )
    env.add_argument(
        "--repeats", type=positive(int), default=3, help="timings, best is kept (default 3)"
    )
    train = sub.add_parser("train", help="training steps/s of twin.train vs SB3 DDPG")
    _add_minutes(train, 2.0)
    train.add_argument(
        "--sb3-steps", type=positive(int), default=2000, help="SB3 steps timed (default 2000)"
    )
    train.add_argument("--model", default="long_rod", help="model (default long_rod)")
    validation = sub.add_parser("validation", help="a run keeping its validated actor vs last")
    _add_minutes(validation, 5.0)
    validation.add_argument(
        "--eval-every", type=positive(float), default=1.0, help="minutes (default 1)"
    )
    validation.add_argument("--model", default="short_rod", help="model (default short_rod)")
    validation.add_argument(
        "--config",
        default=recipes.DEFAULT,
        metavar="RECIPE",
        help=f"the runs' recipe, named or a file (default {recipes.DEFAULT})",
    )
    recording = sub.add_parser("recording", help="reading an hour's CAN log vs frame by frame")
    _add_minutes(recording, 60.0, "minutes of traffic")
    args = parser.parse_args(argv)
    with user_errors_reported(sub.choices[args.what]):  # as its parser's errors: "… train: error"
        if args.what == "env":
            bench_env(args.steps, args.repeats)
        elif args.what == "train":
            bench_train(args.minutes, args.sb3_steps, args.model)
        elif args.what == "validation":
            bench_validation(args.minutes, args.eval_every, args.model, args.config)
        else:
            bench_recording(args.minutes)


if __name__ == "__main__":
    main()

"""Train DDPG in the twin like on the rig: one continuous run, one update per control step.

    python -m twin.train --model long_rod

One run of T_t = 30 simulated minutes (90,000 steps at 50 Hz) without resets: the safeguards
keep the cart on the rail. If the hard limit |x| > x_max is hit anyway, the twin resets and the
run counts it. Writes into ``logs/<run>/``: ``config.json``, ``metrics.jsonl`` (one line per
simulated minute), periodic checkpoints (``checkpoints/step-NNNNNNN/``, the replay memory
included, for ``--resume``), the final ``actor.safetensors`` and ``agent.safetensors``, and a
rerun recording ``train.rrd`` (per-step series, per-minute figures, noise-free trials).

Departure from the rig, on by default (``--bring-down-after 0`` turns it off): once the pole
has been upright for 20 s, the twin is reset to hanging rest, as a teacher would bring the
pendulum down by hand. Without it the memory comes to hold only balancing data and the agent
forgets the swing-up (recipe-findings §3).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import time
import typing
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from safetensors import safe_open
from safetensors.numpy import save_file
from tqdm import tqdm

import twin
from agents.config import DDPGConfig
from agents.ddpg import DDPG
from twin import overrides, training_log
from twin.can.dsp import DSPConfig
from twin.can.ecd import ECDConfig
from twin.can.faults import Faults
from twin.config import ControlConfig
from twin.files import timestamped_output, write_text_atomically, written_atomically
from twin.snapshot import get_env_state, set_env_state
from twin.trial import BringDown, run_trial, swing_up_time_s

if typing.TYPE_CHECKING:
    import rerun.blueprint as rrb

STEPS_PER_MINUTE = 3000  # at f_s = 50 Hz
#: Fields that the trainer sets itself, per configuration, and what sets them: an override
#: of one would be silently replaced.
AGENT_SET_BY = {
    "total_steps": "--minutes",
    "seed": "--seed",
    "dt_s": "the control period (ControlConfig.dt_s)",
}
DSP_SET_BY = {"bring_down_after_upright_s": "--bring-down-after", "noise_seed": "--seed"}


@dataclass(frozen=True)
class TrainConfig:
    """What a training run does besides the agent's hyperparameters."""

    model: str = "long_rod"
    minutes: float = 30.0  # T_t, simulated
    seed: int = 0
    eval_every_minutes: float = 5.0  # noise-free trials from hanging rest, and one at the end
    eval_seconds: float = 20.0
    checkpoint_every_minutes: float = 5.0
    bring_down_after_upright_s: float = 20.0  # 0: never (the rig's recipe)

    @property
    def steps(self) -> int:
        return int(round(self.minutes * STEPS_PER_MINUTE))

    def __post_init__(self) -> None:
        if not self.minutes > 0:
            raise ValueError(f"minutes must be > 0, got {self.minutes}")
        for name in ("eval_every_minutes", "checkpoint_every_minutes", "eval_seconds"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not self.bring_down_after_upright_s >= 0:
            raise ValueError("bring_down_after_upright_s must be >= 0 (0 = never)")


class Trainer:
    """The training loop's state: environment, agent, counters and the per-step history."""

    def __init__(self, config: TrainConfig, agent: DDPG, control: ControlConfig):
        if agent.config.gamma != control.gamma:
            raise ValueError("the agent's γ and the reward's γ must be the same number")
        self.config, self.agent, self.control = config, agent, control
        self.env = twin.make_env(
            config.model, seed=config.seed, config=control, time_limit_s=float("inf")
        )
        self.eval_env = twin.make_env(config.model, config=control, time_limit_s=float("inf"))
        self.observation = self.env.reset().observation
        self.step = 0
        self.bring_down = BringDown(config.bring_down_after_upright_s, control.dt_s)
        self.counters = {"hard_limit_hits": 0, "bring_downs": 0}
        self.history = np.full((config.steps, len(training_log.STEP_SERIES)), np.nan, np.float32)
        self.minutes: list[dict] = []
        self.trials: list[dict] = []
        self._losses = np.zeros(2)
        self._updates = 0

    def run(self, out: Path, progress: bool = True) -> None:
        c = self.config
        every_eval = int(round(c.eval_every_minutes * STEPS_PER_MINUTE))
        every_checkpoint = int(round(c.checkpoint_every_minutes * STEPS_PER_MINUTE))
        bar = tqdm(
            total=c.steps, initial=self.step, unit="step", disable=not progress, smoothing=0.1
        )
        minute_started = time.perf_counter()
        while self.step < c.steps:
            self.advance()
            bar.update()
            if self.step % STEPS_PER_MINUTE == 0 or self.step == c.steps:
                now = time.perf_counter()
                self.close_minute(now - minute_started)
                minute_started = now
                bar.set_postfix_str(training_log.progress_text(self.minutes[-1]), refresh=False)
            if self.step % every_eval == 0 or self.step == c.steps:
                self.evaluate()
            if self.step % every_checkpoint == 0 or self.step == c.steps:
                self.save_checkpoint(out)
                training_log.write_outputs(out, self)
        bar.close()
        self.agent.save_actor(out / "actor.safetensors")
        self.agent.save_agent(out / "agent.safetensors")

    def extra_series(self) -> Iterable[tuple[str, np.ndarray, np.ndarray]]:
        """Series (entity, sim_time [s], values) a trainer adds to train.rrd; here none."""
        return ()

    def extra_views(self) -> tuple[rrb.Container | rrb.View, ...]:
        """Blueprint tabs of train.rrd that show ``extra_series``."""
        return ()

    def advance(self) -> None:
        """One control step: act with noise, store the transition, one update."""
        agent, k = self.agent, self.step
        features = self.observation["features"]
        action = agent.explore(features, k)
        time_step = self.env.step(action)
        observation = time_step.observation
        agent.memory.add(features, action, time_step.reward, observation["features"])
        if len(agent.memory) >= agent.config.batch_size:
            info = agent.update(k)
            self._losses += (info["critic_loss"], info["actor_loss"])
            self._updates += 1
        self.history[k] = training_log.step_row(observation, float(action[0]), time_step.reward)
        if time_step.last():
            self.counters["hard_limit_hits"] += 1
            observation = self.env.reset().observation
        elif self.bring_down(observation):
            self.counters["bring_downs"] += 1
            observation = self.env.reset().observation
        self.observation = observation
        self.step += 1

    def close_minute(self, wall_s: float) -> None:
        start = (len(self.minutes)) * STEPS_PER_MINUTE
        rows = self.history[start : self.step]
        losses = self._losses / max(self._updates, 1)
        self.minutes.append(
            training_log.minute_metrics(
                minute=self.step / STEPS_PER_MINUTE,
                rows=rows,
                critic_loss=float(losses[0]),
                actor_loss=float(losses[1]),
                critic_lr=self.agent.critic_lr(self.step),
                actor_lr=self.agent.actor_lr(self.step),
                sigma=self.agent.sigma(self.step),
                steps_per_s=len(rows) / max(wall_s, 1e-9),
                counters=self.counters,
            )
        )
        self._losses[:] = 0
        self._updates = 0

    def evaluate(self) -> None:
        """A noise-free trial from hanging rest with the current actor."""
        trial = run_trial(self.eval_env, self.agent.act, self.config.eval_seconds)
        swing_up_s, held = swing_up_time_s(trial.t_s, trial.theta_rad)
        self.trials.append(
            {
                "minute": self.step / STEPS_PER_MINUTE,
                "swing_up_time_s": swing_up_s,
                "held": held,
                "hard_limit_hit": trial.hard_limit_hit,
                "series": trial,
            }
        )
        if self.minutes:
            self.minutes[-1]["eval"] = {k: v for k, v in self.trials[-1].items() if k != "series"}

    def save_checkpoint(self, out: Path) -> None:
        """checkpoints/step-NNNNNNN/: agent state + trainer state, written as a whole or not."""
        checkpoints = out / "checkpoints"
        checkpoints.mkdir(parents=True, exist_ok=True)
        arrays = {f"env.{k}": v for k, v in get_env_state(self.env).items()}
        arrays["history"] = self.history
        arrays |= {f"trial.{i}": training_log.trial_array(t) for i, t in enumerate(self.trials)}
        state = {
            "step": self.step,
            "upright_steps": self.bring_down.upright_steps,
            "counters": self.counters,
            "minutes": self.minutes,
            "trials": [{k: v for k, v in t.items() if k != "series"} for t in self.trials],
            "losses": self._losses.tolist(),
            "updates": self._updates,
        }
        with written_atomically(checkpoints / f"step-{self.step:07d}") as partial:
            partial.mkdir()
            self.agent.save_training_state(partial / "agent.safetensors")
            metadata = {"state": json.dumps(state)}
            save_file(arrays, partial / "trainer.safetensors", metadata=metadata)
        for old in sorted(checkpoints.glob("step-*"))[:-2]:  # keep the last two
            shutil.rmtree(old)

    @classmethod
    def resume(cls, out: Path) -> Trainer:
        """The trainer as it stood at the last complete checkpoint of the run in ``out``."""
        checkpoints = sorted((out / "checkpoints").glob("step-*"))
        if not checkpoints:
            raise FileNotFoundError(f"no checkpoint to resume from in {out / 'checkpoints'}")
        saved = json.loads((out / "config.json").read_text())
        config = TrainConfig(**saved["train"])
        control = ControlConfig(**saved["control"])
        agent = DDPG.load_training_state(checkpoints[-1] / "agent.safetensors")
        trainer = cls(config, agent, control)
        path = checkpoints[-1] / "trainer.safetensors"
        with safe_open(path, "np") as f:
            arrays = {name: f.get_tensor(name) for name in f.keys()}
            state = json.loads(f.metadata()["state"])
        set_env_state(trainer.env, {k[4:]: v for k, v in arrays.items() if k.startswith("env.")})
        trainer.observation = trainer.env.task.get_observation(trainer.env.physics)
        trainer.history[:] = arrays["history"]
        trainer.step = state["step"]
        trainer.bring_down.upright_steps = state["upright_steps"]
        trainer.counters = state["counters"]
        trainer.minutes = state["minutes"]
        trainer.trials = [
            {**entry, "series": training_log.trial_from_array(arrays[f"trial.{i}"], entry)}
            for i, entry in enumerate(state["trials"])
        ]
        trainer._losses = np.array(state["losses"])
        trainer._updates = state["updates"]
        return trainer


def write_config(out: Path, config: TrainConfig, agent: DDPGConfig, control: ControlConfig):
    text = json.dumps(
        {
            "train": dataclasses.asdict(config),
            "agent": json.loads(agent.to_json()),
            "control": dataclasses.asdict(control),
        },
        indent=2,
    )
    write_text_atomically(out / "config.json", text)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m twin.train",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    defaults = TrainConfig()
    parser.add_argument(
        "--model",
        default=defaults.model,
        help="model name (long_rod, short_rod, or one in models/) or MJCF path",
    )
    parser.add_argument(
        "--minutes", type=float, default=defaults.minutes, help="simulated training time T_t"
    )
    parser.add_argument("--seed", type=int, default=defaults.seed, help="seed of the whole run")
    parser.add_argument(
        "--out", type=Path, help="run directory (default logs/<model>-seed<seed>-<time>)"
    )
    parser.add_argument(
        "--resume",
        type=Path,
        metavar="RUN_DIR",
        help="continue the run in RUN_DIR exactly from its last checkpoint "
        "(its saved configuration is used; other options are ignored)",
    )
    parser.add_argument(
        "--eval-every",
        type=float,
        default=defaults.eval_every_minutes,
        help="simulated minutes between noise-free trials",
    )
    parser.add_argument(
        "--eval-seconds", type=float, default=defaults.eval_seconds, help="length of a trial"
    )
    parser.add_argument(
        "--checkpoint-every",
        type=float,
        default=defaults.checkpoint_every_minutes,
        help="simulated minutes between checkpoints",
    )
    parser.add_argument(
        "--bring-down-after",
        type=float,
        default=defaults.bring_down_after_upright_s,
        help="reset to hanging rest after the pole was upright this long [s]; 0: never",
    )
    overrides.add_option(parser, "--agent", DDPGConfig, AGENT_SET_BY, "actor_output_bound=none")
    parser.add_argument(
        "--link",
        choices=("direct", "can"),
        default="direct",
        help="direct: agent and twin in one loop; can: through the CAN protocol, a DSP "
        "emulator and the learner on a simulated 1 Mbit/s bus (twin/can/README.md)",
    )
    parser.add_argument(
        "--realtime", action="store_true", help="with --link can: pace to the wall clock (50 Hz)"
    )
    with_can = "; with --link can"
    overrides.add_option(parser, "--ecd", ECDConfig, {}, "float16=true", with_can)
    overrides.add_option(parser, "--dsp", DSPConfig, DSP_SET_BY, "on_heartbeat_loss=stop", with_can)
    overrides.add_option(parser, "--faults", Faults, {}, "drop=0.01 (both nodes)", with_can)
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def _configs(args: argparse.Namespace, control: ControlConfig):
    """(TrainConfig, DDPGConfig, LinkConfig or None for --link direct) from the options; a
    ValueError or FileNotFoundError names what is wrong."""
    config = TrainConfig(
        model=str(args.model),
        minutes=args.minutes,
        seed=args.seed,
        eval_every_minutes=args.eval_every,
        eval_seconds=args.eval_seconds,
        checkpoint_every_minutes=args.checkpoint_every,
        bring_down_after_upright_s=args.bring_down_after,
    )
    twin.models.find(config.model)
    agent = DDPGConfig(
        **dict(args.agent), total_steps=config.steps, seed=config.seed, dt_s=control.dt_s
    )
    if args.link != "can":
        return config, agent, None
    from twin.can.link import LinkConfig  # here: it imports this module

    link = LinkConfig(
        dsp=DSPConfig(**dict(args.dsp)),
        ecd=ECDConfig(**dict(args.ecd)),
        faults=Faults(**dict(args.faults)),
    )
    return config, agent, link


def main(argv: list[str] | None = None) -> Path:
    parser = build_parser()
    args = parser.parse_args(argv)
    for name in ("realtime", "ecd", "dsp", "faults"):
        if getattr(args, name) and args.link != "can":
            parser.error(f"--{name} needs --link can")
    if args.resume is not None:
        if args.link != "direct":
            parser.error("--resume continues direct runs only")
        out = args.resume
        trainer = Trainer.resume(out)
    else:
        control = ControlConfig()
        try:  # every configuration error before anything is written
            config, agent_config, link = _configs(args, control)
        except (ValueError, FileNotFoundError) as error:
            parser.error(str(error))
        out = args.out or timestamped_output(Path(config.model).stem, f"seed{config.seed}")
        out.mkdir(parents=True, exist_ok=True)
        write_config(out, config, agent_config, control)
        if link is not None:
            from twin.can.link import CanTrainer  # here: it imports this module

            trainer = CanTrainer(
                config,
                DDPG(agent_config),
                control,
                link,
                realtime=args.realtime,
                made_by=training_log.command_line("twin.train", argv),
            )
        else:
            trainer = Trainer(config, DDPG(agent_config), control)
    trainer.run(out, progress=not args.no_progress)
    final = trainer.trials[-1]
    print(
        f"{out}: swing-up {final['swing_up_time_s']} s, held {final['held']}, "
        f"hard-limit hits {trainer.counters['hard_limit_hits']}"
    )
    return out


if __name__ == "__main__":
    main()

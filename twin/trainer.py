"""The training loop, as on the rig: one continuous run, DDPG updates at every control step.

A ``Trainer`` takes the run's steps from a ``StepSource``: the twin and the agent in one loop
(``DirectSource``), or the rig's protocol over a simulated bus (twin.can.link.CanSource). It
keeps what a run records (training_log): every step's row, one line of metrics per simulated
minute, noise-free trials of the actor from hanging rest, and the final actor and agent, and
writes checkpoints from which ``restore`` continues bit for bit.

A checkpoint, ``checkpoints/step-NNNNNNN/`` (the last two are kept), holds
``agent.safetensors``, the agent's whole training state (networks, Adam, replay memory, RNGs),
and ``trainer.safetensors``, the loop's state and the source's (twin.snapshot.save_state);
the final one is taken after the source's ``finish``.
"""

from __future__ import annotations

import abc
import contextlib
import dataclasses
import json
import shutil
import time
import typing
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

import twin
from agents.config import DDPGConfig
from agents.ddpg import DDPG
from twin import boxes, training_log
from twin.cli import InputError, RunStopped
from twin.config import ControlConfig
from twin.demonstration import Demonstrations, demonstration_file, read_commands
from twin.files import write_text_atomically, written_atomically
from twin.randomization import RandomizedTwin
from twin.snapshot import get_env_state, load_state, save_state, set_env_state
from twin.task import check_share
from twin.trial import PlantRestarts, run_trial, swing_up_time_s
from twin.validation import (
    DEFAULT_BOX,
    KEEP_ACTORS,
    VALIDATION_TRIALS,
    KeptActor,
    Validation,
    check_choice,
)
from twin.x_ref import PracticeSteps

if typing.TYPE_CHECKING:
    import rerun.blueprint as rrb


#: The demonstrations' draws: a stream of the run's seed of their own (numpy's spawn key).
DEMONSTRATION_STREAM = 1
#: The validation rigs' draws (twin.validation), likewise.
VALIDATION_STREAM = 2


def steps_in(minutes: float, dt_s: float) -> int:
    """Control steps in ``minutes`` of simulated time at the control period ``dt_s``."""
    return round(minutes * 60 / dt_s)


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
    #: A twin.boxes box: the rig redrawn from it at every restart (domain randomisation);
    #: None trains on the model itself.
    randomize: str | None = None
    #: x_ref practice (twin.x_ref.PracticeSteps): the twin's x_ref stepped at random within
    #: ±x_ref_practice_m every x_ref_practice_hold_s while training; 0: x_ref = 0 throughout,
    #: as the report trains. The noise-free trials stay at x_ref = 0.
    x_ref_practice_m: float = 0.0
    x_ref_practice_hold_s: float = 5.0
    #: The share of the twin's restarts (the start, bring-downs, hard-limit resets) that put
    #: the pole anywhere, at a random angle and speed (twin.task), rather than hanging at
    #: rest; 0: all from hanging rest, as the rig restarts. The trials stay at hanging rest.
    restart_anywhere_share: float = 0.0
    #: The checkpoint the agent starts from (twin.actors.actor_or_run_file): a prior, as on
    #: the rig from what the twin learned; None starts afresh.
    init_from: str | None = None
    #: Mirrored replay: the agent learns from each drawn experience or its mirror image
    #: (DDPGConfig.mirror_signs, set to the observation's, ControlConfig.mirror_signs); False:
    #: as stored (the report).
    mirror: bool = False
    #: A demonstration (twin.demonstration): eval.optimal's optimal.json of the model (or
    #: "optimal", the one shipped for it), its swing-up played in place of the agent's actions
    #: at the share ``demonstration_share`` of the restarts from hanging rest; None: the agent
    #: acts throughout, as the report.
    demonstrations: str | None = None
    #: Half: after the other half the agent swings up from rest itself (README, "Learning
    #: from the time-optimal swing-up": with every one the long rod never learnt to).
    demonstration_share: float = 0.5
    #: Demonstrations the run begins with, one after another (twin.demonstration).
    demonstrations_first: int = 0
    #: The actor.safetensors a run ends with (twin.validation.KEEP_ACTORS): the last actor,
    #: or, of the actors at the evaluations, the one that did best on ``validation_rigs``
    #: rigs drawn from the run's box (the last one is then actor-last.safetensors).
    keep_actor: str = "last"
    validation_rigs: int = 8
    #: The box the validation rigs are drawn from (twin.boxes, or twin.validation.MODEL: the
    #: model itself from starts near hanging rest); None: ``randomize``'s, else the default.
    validation_box: str | None = None
    #: What a validation trial judges (twin.validation.VALIDATION_TRIALS): the swing-up, or
    #: the swing-up and issue 13's tracking in the x_ref step trial.
    validation_trial: str = "swing_up"

    def steps(self, dt_s: float) -> int:
        """The run's training steps at the control period ``dt_s`` (ControlConfig.dt_s)."""
        return steps_in(self.minutes, dt_s)

    def __post_init__(self) -> None:
        if not self.minutes > 0:
            raise ValueError(f"minutes must be > 0, got {self.minutes}")
        for name in ("eval_every_minutes", "checkpoint_every_minutes", "eval_seconds"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not self.bring_down_after_upright_s >= 0:
            raise ValueError("bring_down_after_upright_s must be >= 0 (0 = never)")
        if not self.x_ref_practice_m >= 0:
            raise ValueError(
                f"x_ref_practice_m must be >= 0 (0 = off), got {self.x_ref_practice_m}"
            )
        check_share("restart_anywhere_share", self.restart_anywhere_share)
        check_share("demonstration_share", self.demonstration_share)
        if not self.demonstrations_first >= 0:
            raise ValueError(f"demonstrations_first must be >= 0, got {self.demonstrations_first}")
        check_choice("keep_actor", self.keep_actor, KEEP_ACTORS)
        check_choice("validation_trial", self.validation_trial, VALIDATION_TRIALS)
        if not self.validation_rigs >= 1:
            raise ValueError(f"validation_rigs must be >= 1, got {self.validation_rigs}")
        self.x_ref()  # PracticeSteps refuses a hold <= 0 (x_safe: twin.train, the task)

    def x_ref(self) -> float | PracticeSteps:
        """The training twin's x_ref: 0, or random steps (``x_ref_practice_m``)."""
        if not self.x_ref_practice_m:
            return 0.0
        return PracticeSteps(self.x_ref_practice_m, self.x_ref_practice_hold_s)


@dataclass(frozen=True)
class Step:
    """One training step: its history row (training_log.step_row), and the sum of the
    (critic, actor) losses of the updates it made, with their number."""

    row: list[float]
    losses: np.ndarray
    updates: int


def training_env(config: TrainConfig, control: ControlConfig):
    """The twin a run trains on: continuing (no time limit), seeded with the run's seed, its
    x_ref and its restarts anywhere the run's (``TrainConfig``); with ``config.randomize`` a
    ``RandomizedTwin``, its rig drawn from that box at every reset."""
    anywhere = config.restart_anywhere_share
    if config.randomize:
        box = boxes.box(config.randomize)
        return RandomizedTwin(config.model, box, config.seed, control, config.x_ref(), anywhere)
    return twin.make_env(
        config.model,
        seed=config.seed,
        config=control,
        time_limit_s=float("inf"),
        x_ref_m=config.x_ref(),
        anywhere_share=anywhere,
    )


def rig_draws(env) -> dict:
    """What a minute's metrics line gets from a randomised twin: its new draws (else nothing)."""
    return {"rig_draws": env.new_draws()} if isinstance(env, RandomizedTwin) else {}


class StepSource(abc.ABC):
    """Where a trainer's steps come from: the agent acting in the twin, stored and updated.

    It holds the run's configuration and the agent; besides ``step`` and its state for
    checkpoints, a source may add series to train.rrd, sections to config.json and figures to
    each minute's metrics line, and work around a run (``running``, ``finish``).
    """

    def __init__(self, config: TrainConfig, agent: DDPG, control: ControlConfig):
        if agent.config.gamma != control.gamma:
            raise ValueError("the agent's γ and the reward's γ must be the same number")
        self.config, self.agent, self.control = config, agent, control
        #: Where a source that waits (for a link) says for what; "" when it waits no more.
        #: The trainer shows it on its progress bar.
        self.show_wait: typing.Callable[[str], None] = lambda text: None

    @abc.abstractmethod
    def step(self, k: int) -> Step:
        """Training step k: the agent acts with noise, the transition is stored, the agent's
        updates (DDPG.train_step);
        RunStopped (twin.cli) if the source cannot go on (the trainer then saves the run)."""

    @abc.abstractmethod
    def minute_figures(self) -> dict:
        """What a minute's line of metrics.jsonl gets from the source (called once a minute):
        at least its ``hard_limit_hits`` and ``bring_downs`` so far."""

    @abc.abstractmethod
    def get_state(self) -> dict:
        """The source's state (JSON values and numpy arrays), for a checkpoint."""

    @abc.abstractmethod
    def set_state(self, state: dict) -> None:
        """The source as ``get_state`` found it."""

    def config_sections(self) -> dict:
        """Sections of config.json besides train, agent and control; here none."""
        return {}

    @contextlib.contextmanager
    def running(self, out: Path) -> Iterator[None]:
        """Around the steps a trainer takes in one go (a run, or what a resume continues)."""
        yield

    def before_checkpoint(self) -> None:  # noqa: B027 (a hook, optional)
        """Complete what a checkpoint must find complete; here nothing."""

    def finish(self) -> None:  # noqa: B027 (a hook, optional)
        """After the last step, before the final checkpoint; here nothing."""

    def extra_series(self) -> Iterable[tuple[str, np.ndarray, np.ndarray]]:
        """Series (entity, sim_time [s], values) the source adds to train.rrd; here none."""
        return ()

    def extra_views(self) -> tuple[rrb.Container | rrb.View, ...]:
        """Blueprint tabs of train.rrd that show ``extra_series``."""
        return ()


def demonstrations(config: TrainConfig, control: ControlConfig) -> Demonstrations | None:
    """The run's demonstrations (``TrainConfig.demonstrations``), their draws seeded by the
    run's seed apart from its other streams; None without. InputError for a bad file."""
    if config.demonstrations is None:
        return None
    path = demonstration_file(config.demonstrations, config.model)
    actions = read_commands(path, config.model, control.v_max_m_s)
    seed = np.random.SeedSequence(config.seed, spawn_key=(DEMONSTRATION_STREAM,))
    return Demonstrations(actions, config.demonstration_share, seed, config.demonstrations_first)


class DirectSource(StepSource):
    """The agent and the twin in one loop: the twin restarts from hanging rest at the hard
    limit and at the bring-down (on a rig drawn anew, with ``TrainConfig.randomize``); after a
    share of those restarts a demonstration acts first (``TrainConfig.demonstrations``)."""

    def __init__(self, config: TrainConfig, agent: DDPG, control: ControlConfig):
        super().__init__(config, agent, control)
        self.env = training_env(config, control)
        self.demonstrations = demonstrations(config, control)
        self.observation = self._restart()
        self.counters: dict[str, int] = {}
        self.restarts = PlantRestarts(
            config.bring_down_after_upright_s, control.dt_s, self.counters
        )

    def _restart(self) -> dict:
        """The twin's first observation after a reset, a demonstration maybe beginning."""
        observation = self.env.reset().observation
        if self.demonstrations is not None:
            self.demonstrations.restarted(self.env.physics)
        return observation

    def _demonstrated(self) -> np.ndarray | None:
        """A playing demonstration's action, or None: the agent's own."""
        return None if self.demonstrations is None else self.demonstrations.next_action()

    def _demonstration_ended(self) -> bool:
        """Whether one of the run's first demonstrations has just ended (the next one comes)."""
        return self.demonstrations is not None and self.demonstrations.restart_wanted()

    def step(self, k: int) -> Step:
        agent = self.agent
        features = self.observation["features"]
        action = self._demonstrated()
        demonstrated = action is not None
        if not demonstrated:
            action = agent.explore(features, k)
        time_step = self.env.step(action)
        observation = time_step.observation
        reward, next_features = time_step.reward, observation["features"]
        agent.remember(features, action, reward, next_features, demonstrated)
        losses, updates = agent.train_step(k)
        row = training_log.step_row(observation, float(action[0]), time_step.reward)
        if self.restarts(time_step) or self._demonstration_ended():
            observation = self._restart()
        self.observation = observation
        return Step(row, losses, updates)

    def minute_figures(self) -> dict:
        shown = {}
        if self.demonstrations is not None:
            shown = {"demonstrations": self.demonstrations.played}
        return dict(self.counters) | shown | rig_draws(self.env)

    def get_state(self) -> dict:
        state = {
            "env": get_env_state(self.env),
            "upright_steps": self.restarts.bring_down.upright_steps,
            "counters": dict(self.counters),
        }
        if isinstance(self.env, RandomizedTwin):
            state["rig"] = self.env.get_state()
        if self.demonstrations is not None:
            state["demonstrations"] = self.demonstrations.get_state()
        return state

    def set_state(self, state: dict) -> None:
        if isinstance(self.env, RandomizedTwin):
            self.env.set_state(state["rig"])
        if self.demonstrations is not None:
            self.demonstrations.set_state(state["demonstrations"])
        set_env_state(self.env, state["env"])
        self.observation = self.env.task.get_observation(self.env.physics)
        self.restarts.bring_down.upright_steps = state["upright_steps"]
        self.counters.update(state["counters"])

    def extra_series(self) -> Iterable[tuple[str, np.ndarray, np.ndarray]]:
        """A randomised twin's draws under /rig, from the step each applies."""
        if isinstance(self.env, RandomizedTwin):
            yield from self.env.series(np.arange(self.env.steps + 1) * self.control.dt_s)

    def extra_views(self) -> tuple[rrb.Container | rrb.View, ...]:
        """Tab "rig draws" of a randomised twin."""
        if isinstance(self.env, RandomizedTwin):
            return (training_log.rig_draws_tab(self.env.box.parameters),)
        return ()


class Trainer:
    """The loop over a ``StepSource``: steps, per-minute metrics, trials, checkpoints, outputs."""

    def __init__(self, source: StepSource):
        self.source = source
        self.config, self.agent, self.control = source.config, source.agent, source.control
        dt_s = self.control.dt_s
        self.steps = self.config.steps(dt_s)
        self.steps_per_minute = steps_in(1.0, dt_s)
        self.eval_env = twin.make_env(
            self.config.model, config=self.control, time_limit_s=float("inf")
        )
        self.validation = validation(self.config, self.control)
        #: The actor kept so far (keep_actor "validated").
        self.kept: KeptActor | None = None
        self.step = 0
        self.finished = False  # the source's ``finish`` done
        self.history = np.full((self.steps, len(training_log.STEP_SERIES)), np.nan, np.float32)
        self.minutes: list[dict] = []
        self.trials: list[dict] = []
        self._losses = np.zeros(2)
        self._updates = 0

    def run(self, out: Path, progress: bool = True) -> None:
        """Train to the end (from where a restored trainer stands), writing into ``out``; a
        source that stops (RunStopped) leaves a checkpoint at the step it stopped in."""
        for _ in self.run_by_trials(out, progress):
            pass

    def run_by_trials(self, out: Path, progress: bool = True) -> Iterator[dict]:
        """``run``, pausing after each noise-free trial to yield its entry in ``trials`` (for
        a search that prunes on them, eval.tune); a caller that stops iterating ends the run
        there, without its final outputs."""
        out.mkdir(parents=True, exist_ok=True)
        self._write_config(out)
        bar = tqdm(
            total=self.steps, initial=self.step, unit="step", disable=not progress, smoothing=0.1
        )
        self.source.show_wait = bar.set_description_str
        with self.source.running(out):
            try:
                yield from self._train(out, bar)
            except RunStopped as stop:
                raise self._saved_on(stop, out) from None
            finally:
                bar.close()
            if not self.finished:  # else resumed after its end: only the outputs again
                self.source.finish()
                self.finished = True
                self.save_checkpoint(out)
        training_log.write_outputs(out, self)
        if self.kept is None:
            self.agent.save_actor(out / "actor.safetensors")
        else:
            self.agent.save_actor(out / "actor.safetensors", self.kept.snapshot)
            self.agent.save_actor(out / "actor-last.safetensors")
        self.agent.save_agent(out / "agent.safetensors")

    def _train(self, out: Path, bar: tqdm) -> Iterator[dict]:
        """The steps to the end, with the minutes' metrics, the trials (each yielded) and the
        checkpoints."""
        c, dt_s, steps = self.config, self.control.dt_s, self.steps
        every_eval = steps_in(c.eval_every_minutes, dt_s)
        every_checkpoint = steps_in(c.checkpoint_every_minutes, dt_s)
        minute_started = time.perf_counter()
        while self.step < steps:
            self.advance()
            bar.update()
            if self.step % self.steps_per_minute == 0 or self.step == steps:
                now = time.perf_counter()
                self.close_minute(now - minute_started)
                minute_started = now
                bar.set_postfix_str(training_log.progress_text(self.minutes[-1]), refresh=False)
            if self.step % every_eval == 0 or self.step == steps:
                self.evaluate()
                yield self.trials[-1]
            if self.step % every_checkpoint == 0 and self.step < steps:
                self.save_checkpoint(out)
                training_log.write_outputs(out, self)

    def _saved_on(self, stop: RunStopped, out: Path) -> RunStopped:
        """The run's state and outputs so far saved, at the step the source stopped in: the
        stop's diagnosis, and where the run is saved and how it goes on."""
        self.save_checkpoint(out)
        training_log.write_outputs(out, self)
        return RunStopped(
            f"{stop}. Stopped at step {self.step} of {self.steps}, its state saved in "
            f"{out / 'checkpoints' / _checkpoint_name(self.step)}: --resume {out} continues"
        )

    def extra_series(self) -> Iterable[tuple[str, np.ndarray, np.ndarray]]:
        """The source's series for train.rrd (training_log.write_outputs)."""
        return self.source.extra_series()

    def extra_views(self) -> tuple[rrb.Container | rrb.View, ...]:
        return self.source.extra_views()

    def advance(self) -> None:
        """One training step from the source, into the history and the minute's losses."""
        step = self.source.step(self.step)
        self.history[self.step] = step.row
        self._losses += step.losses
        self._updates += step.updates
        self.step += 1

    def close_minute(self, wall_s: float) -> None:
        start = len(self.minutes) * self.steps_per_minute
        rows = self.history[start : self.step]
        losses = self._losses / max(self._updates, 1)
        self.minutes.append(
            training_log.minute_metrics(
                minute=self.step / self.steps_per_minute,
                rows=rows,
                critic_loss=float(losses[0]),
                actor_loss=float(losses[1]),
                critic_lr=self.agent.critic_lr(self.step),
                actor_lr=self.agent.actor_lr(self.step),
                sigma=self.agent.sigma(self.step),
                steps_per_s=len(rows) / max(wall_s, 1e-9),
                counters=self.source.minute_figures(),
            )
        )
        self._losses[:] = 0
        self._updates = 0

    def evaluate(self) -> None:
        """A noise-free trial from hanging rest with the current actor; with validation, its
        trials on the validation rigs too, and the actor kept if it does best so far."""
        trial = run_trial(self.eval_env, self.agent.act, self.config.eval_seconds)
        swing_up_s, held = swing_up_time_s(trial.t_s, trial.theta_rad)
        minute = self.step / self.steps_per_minute
        entry = {
            "minute": minute,
            "swing_up_time_s": swing_up_s,
            "held": held,
            "hard_limit_hit": trial.hard_limit_hit,
        }
        if self.validation is not None:
            score = self.validation.score(self.agent.act)
            entry["validation"] = score.to_dict()
            if self.kept is None or score.at_least_as_good_as(self.kept.score):
                self.kept = KeptActor(minute, score, self.agent.actor_snapshot())
            entry["kept_minute"] = self.kept.minute
        self.trials.append(entry | {"series": trial})
        if self.minutes:
            self.minutes[-1]["eval"] = {k: v for k, v in self.trials[-1].items() if k != "series"}

    def save_checkpoint(self, out: Path) -> None:
        """checkpoints/step-NNNNNNN/: the agent's and the loop's state, written whole or not."""
        self.source.before_checkpoint()
        state = {
            "trainer": {
                "step": self.step,
                "finished": self.finished,
                "minutes": self.minutes,
                "trials": [{k: v for k, v in t.items() if k != "series"} for t in self.trials],
                "trial_series": [training_log.trial_array(t) for t in self.trials],
                "losses": self._losses.tolist(),
                "updates": self._updates,
                "history": self.history,
                "kept": None if self.kept is None else self.kept.to_state(),
            },
            "source": self.source.get_state(),
        }
        checkpoints = out / "checkpoints"
        checkpoints.mkdir(parents=True, exist_ok=True)
        with written_atomically(checkpoints / _checkpoint_name(self.step)) as partial:
            partial.mkdir()
            self.agent.save_training_state(partial / "agent.safetensors")
            save_state(partial / "trainer.safetensors", state)
        for old in sorted(checkpoints.glob("step-*"))[:-2]:  # keep the last two
            shutil.rmtree(old)

    def restore(self, checkpoint: Path) -> None:
        """The loop and the source as ``save_checkpoint`` left them in ``checkpoint`` (the
        agent is the source's: load it with DDPG.load_training_state before building it);
        InputError if it is not a checkpoint of a run configured as this one."""
        saved = load_state(checkpoint / "trainer.safetensors")
        try:
            state = saved["trainer"]
            if state["history"].shape != self.history.shape:
                raise ValueError(
                    f"it holds {state['history'].shape[0]} steps of history, the run's "
                    f"configuration makes {self.steps}"
                )
            self.history[:] = state["history"]
            self.step, self.finished = state["step"], state["finished"]
            self.minutes = state["minutes"]
            self.trials = [
                {**entry, "series": training_log.trial_from_array(series, entry)}
                for entry, series in zip(state["trials"], state["trial_series"], strict=True)
            ]
            self._losses = np.array(state["losses"])
            self._updates = state["updates"]
            kept = state.get("kept")  # older runs kept their last actor
            self.kept = None if kept is None else KeptActor.from_state(kept)
            self.source.set_state(saved["source"])
        except (KeyError, TypeError, ValueError) as error:
            raise InputError(
                f"{checkpoint} is not a checkpoint of this run ({type(error).__name__}: {error})"
            ) from None

    def _write_config(self, out: Path) -> None:
        sections = {
            "train": dataclasses.asdict(self.config),
            "agent": json.loads(self.agent.config.to_json()),
            "control": dataclasses.asdict(self.control),
            **self.source.config_sections(),
        }
        write_text_atomically(out / "config.json", json.dumps(sections, indent=2))


def validation(config: TrainConfig, control: ControlConfig) -> Validation | None:
    """The run's validation rigs (``TrainConfig.keep_actor`` "validated"), drawn by a stream
    of the run's seed of their own from its box; None if it keeps its last actor."""
    if config.keep_actor != "validated":
        return None
    seed = np.random.SeedSequence(config.seed, spawn_key=(VALIDATION_STREAM,))
    box = config.validation_box or config.randomize or DEFAULT_BOX
    rigs, seconds = config.validation_rigs, config.eval_seconds
    return Validation(config.model, control, box, rigs, seconds, seed, config.validation_trial)


def _checkpoint_name(step: int) -> str:
    return f"step-{step:07d}"


def last_checkpoint(out: Path) -> Path:
    """The newest complete checkpoint of the run in ``out``; InputError if there is none."""
    checkpoints = sorted((out / "checkpoints").glob("step-*"))
    if not checkpoints:
        raise InputError(f"no checkpoint to resume from in {out / 'checkpoints'}")
    return checkpoints[-1]


def read_config(out: Path) -> dict:
    """The sections of the run's config.json, the train, agent and control ones as their
    configurations; InputError if ``out`` is not a run's folder."""
    path = out / "config.json"
    if not path.is_file():
        raise InputError(f"{out} is not a training run's folder: it has no config.json")
    try:
        saved = json.loads(path.read_text())
        return saved | {
            "train": TrainConfig(**saved["train"]),
            "agent": DDPGConfig.from_json(json.dumps(saved["agent"])),
            "control": ControlConfig(**saved["control"]),
        }
    except (ValueError, TypeError, KeyError) as error:
        raise InputError(f"{path} is not a training run's configuration: {error!r}") from None

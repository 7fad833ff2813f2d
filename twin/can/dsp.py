"""The DSP emulator: the rig's real-time side at 50 Hz, speaking the CAN protocol.

Each control step k (``tick``): handle what arrived (EcdMode, ECD heartbeats, weight frames);
choose a_k with the actor in use, numpy only (agents.NumpyActor in float32, what a DSP
computes); step the twin, whose task does the encoders, PLLs, safeguards, clipping and the
reward; send the step frames of k (each twice by default, ``step_frame_copies``): the state's
(DspMeasured, DspEstimated, DspSetpoints, and with the ``integral`` observation DspIntegral,
which carries I_k: protocol.state_frames), then the command's; every 100 ms a DspHeartbeat.

Exploration noise is added here, in train mode: the action has to be ready within the step,
and asking the ECD for it would put the bus inside the control loop. The OU process (μ, T_s)
runs on the DSP; σ is the ECD's schedule, sent in EcdMode. The frames carry the action as
applied, noise included, which is what the ECD stores.

The mode in effect: the commanded mode while ECD heartbeats arrive, but STOP (command 0)
while there is no actor unless the mode is EXCITE (an identification experiment: the ECD
streams the speed command in EcdCommand, and the DSP applies the latest one while it is at
most ``command_timeout_s`` old, else 0); without a heartbeat for ``heartbeat_timeout_s``,
RUN with the last good actor ("hold") or STOP ("stop"), as configured. The safeguards and
the clipping act in every mode; state frames go out every step in every mode.

Plant restarts, at the hard limit |x| > x_max and at the bring-down once the pole has been
upright for ``bring_down_after_upright_s`` (as the direct trainer does): the terminal state
is sent under its own step number without action or reward, and the restart state takes the
next number, so that no transition pairs the two.

The compute time of a step is the tick's wall time without the twin's ``step``/``reset``
(the plant): receiving, the actor, the noise and sending, against the budget T_s = 20 ms.
On a shared machine it includes the time other processes ran, so its maximum is an upper
bound. (Wall time, because reading the thread's CPU clock took milliseconds per call on
these machines under load, and getrusage counts in scheduler ticks.)
"""

from __future__ import annotations

import copy
import dataclasses
import logging
import math
import time
from dataclasses import dataclass
from typing import Literal

import can
import numpy as np

from agents.config import DDPGConfig
from agents.dense import param_count
from agents.noise import OUNoise
from agents.policy import NumpyActor
from twin.can import protocol
from twin.can.events import EventLog
from twin.can.protocol import STEP_MODULO, FrameError, Mode
from twin.can.weights import WeightReceiver, WeightSet, WeightSetError
from twin.config import ControlConfig
from twin.snapshot import get_env_state, set_env_state
from twin.trial import PlantRestarts

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DSPConfig:
    """How the emulated DSP behaves besides the control framework (ControlConfig)."""

    heartbeat_timeout_s: float = 0.5
    on_heartbeat_loss: Literal["hold", "stop"] = "hold"  # RUN with the last actor, or STOP
    nack_period_s: float = 0.1
    nacks_per_period: int = 32
    bring_down_after_upright_s: float = 20.0  # 0: never
    # Excite mode: an EcdCommand older than this is stale (command 0). The ECD answers each
    # step's DspMeasured, so a fresh one is < 20 ms old; 50 ms bridges one lost frame.
    command_timeout_s: float = 0.05
    # Each step frame goes out this many times, the ECD keeps the first that arrives. A
    # transition needs eight frames, so with a share p lost it is lost with 1 - (1 - p^n)^8:
    # a third at p = 5 % with one copy, 2 % with two, for 3.4 % more of the bus per copy.
    step_frame_copies: int = 2
    boot: int = 0  # boot counter, mod 16: a restarted DSP counts on
    noise_seed: int = 0

    def __post_init__(self) -> None:
        if self.on_heartbeat_loss not in ("hold", "stop"):
            raise ValueError(
                f"on_heartbeat_loss must be 'hold' or 'stop', not {self.on_heartbeat_loss!r}"
            )
        for name in ("heartbeat_timeout_s", "nack_period_s", "command_timeout_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"DSPConfig.{name} must be > 0")
        if not (isinstance(self.step_frame_copies, int) and self.step_frame_copies >= 1):
            raise ValueError("DSPConfig.step_frame_copies must be an integer >= 1")
        if not self.bring_down_after_upright_s >= 0:
            raise ValueError("DSPConfig.bring_down_after_upright_s must be >= 0 (0 = never)")
        if not 0 <= self.boot < protocol.BOOT_MODULO:
            raise ValueError(f"DSPConfig.boot must lie in 0..{protocol.BOOT_MODULO - 1}")


@dataclass(frozen=True)
class Tick:
    """What one control step did: the mode in effect, a_k, the twin's time step, compute time."""

    mode: Mode
    a: float
    time_step: object  # dm_env.TimeStep after the plant step (before any restart)
    compute_s: float


class DSP:
    """The emulated DSP on ``bus``, controlling the twin ``env`` (continuing: no time limit)."""

    def __init__(
        self,
        bus: can.BusABC,
        env,
        actor: DDPGConfig,
        control: ControlConfig = ControlConfig(),
        config: DSPConfig = DSPConfig(),
    ):
        self.bus, self.env, self.config, self.actor_config = bus, env, config, actor
        self.state_frames = protocol.state_frames(control.observation)  # ValueError: not carried
        self.dt_s = control.dt_s  # also the compute budget of a step
        self.v_max_m_s = control.v_max_m_s
        self.receiver = WeightReceiver(
            param_count(actor.actor_sizes), config.nack_period_s, config.nacks_per_period
        )
        self.noise = OUNoise(actor.ou_mu, control.dt_s, config.noise_seed)
        self.actor: NumpyActor | None = None
        self._actor_params: np.ndarray | None = None  # the flat float32 vector it is built on
        self.commanded, self.sigma = Mode.STOP, 0.0
        self.mode = Mode.STOP
        self.heartbeat_lost = True
        self.step = 0  # k, not wrapped
        self.counters = dict.fromkeys(
            (
                "rejected_frames",
                "rejected_sets",
                "non_finite_actions",
                "overruns",
                "stale_commands",
            ),
            0,
        )
        self.accepted: list[tuple[int, float, float]] = []  # (version, begin arrived, switched)
        self._last_heartbeat_s: float | None = None
        self._command: tuple[float, float] | None = None  # EcdCommand: (v* [m/s], arrived)
        self._observation = env.reset().observation
        self._restart_pending = False
        self._restarts = PlantRestarts(config.bring_down_after_upright_s, self.dt_s, self.counters)
        self._heartbeat = protocol.Cycle("DspHeartbeat")
        self._heartbeat_counter = 0
        self._max_compute_s = 0.0  # since the last heartbeat
        self.events = EventLog(log, "DSP")  # rejected frames and sets, once a minute
        self._plant_s = 0.0  # time in the twin during the current tick

    @property
    def active_version(self) -> int:
        return self.receiver.active_version

    @property
    def observation(self) -> dict:
        """The twin's observation the coming step starts from (before any plant restart)."""
        return self._observation

    def tick(self, now_s: float) -> Tick:
        """Control step k at time ``now_s``."""
        started = time.perf_counter()
        self._plant_s = 0.0
        self._receive(now_s)
        if self._restart_pending:
            self._send_state(self._observation)  # the terminal state: no action follows
            self._observation = self._plant(self.env.reset).observation
            self.step += 1
            self._restart_pending = False
        self.mode = self._mode_in_effect(now_s)
        a = self._action(self._observation["features"], now_s)
        self._send_state(self._observation)
        time_step = self._plant(lambda: self.env.step([a]))
        self._send_command(a, time_step)
        self._restart_pending = self._restarts(time_step)
        self._observation = time_step.observation
        self.step += 1
        for signals in self.receiver.nacks(now_s):
            self.bus.send(protocol.encode("WeightsNack", signals))
        self._send_heartbeat(now_s)
        compute_s = time.perf_counter() - started - self._plant_s
        self._max_compute_s = max(self._max_compute_s, compute_s)
        self.counters["overruns"] += compute_s > self.dt_s
        return Tick(self.mode, a, time_step, compute_s)

    def get_state(self) -> dict:
        """Everything the DSP carries from one tick to the next, the twin's snapshot and the
        actor's weights included, for checkpoints (the boot counter too: a restart moves it)."""
        return {
            "boot": self.config.boot,
            "env": get_env_state(self.env),
            "receiver": self.receiver.get_state(),
            "noise": self.noise.get_state(),
            "actor_params": self._actor_params,
            "commanded": int(self.commanded),
            "sigma": self.sigma,
            "mode": int(self.mode),
            "heartbeat_lost": self.heartbeat_lost,
            "step": self.step,
            "counters": dict(self.counters),
            "accepted": self.accepted,
            "last_heartbeat_s": self._last_heartbeat_s,
            "command": self._command,
            "restart_pending": self._restart_pending,
            "upright_steps": self._restarts.bring_down.upright_steps,
            "heartbeat": self._heartbeat.get_state(),
            "heartbeat_counter": self._heartbeat_counter,
            "max_compute_s": self._max_compute_s,
            "events": self.events.get_state(),
        }

    def set_state(self, state: dict) -> None:
        """The DSP as ``get_state`` found it (its twin restored in place)."""
        self.config = dataclasses.replace(self.config, boot=state["boot"])
        set_env_state(self.env, state["env"])
        self._observation = self.env.task.get_observation(self.env.physics)
        self.receiver.set_state(state["receiver"])
        self.noise.set_state(state["noise"])
        self.actor, self._actor_params = None, None
        if state["actor_params"] is not None:
            self._use_actor(state["actor_params"])
        self.commanded, self.sigma = Mode(state["commanded"]), state["sigma"]
        self.mode, self.heartbeat_lost = Mode(state["mode"]), state["heartbeat_lost"]
        self.step = state["step"]
        self.counters.clear()
        self.counters.update(state["counters"])
        self.accepted = [tuple(entry) for entry in state["accepted"]]
        self._last_heartbeat_s = state["last_heartbeat_s"]
        self._command = None if state["command"] is None else tuple(state["command"])
        self._restart_pending = state["restart_pending"]
        self._restarts.bring_down.upright_steps = state["upright_steps"]
        self._heartbeat.set_state(state["heartbeat"])
        self._heartbeat_counter = state["heartbeat_counter"]
        self._max_compute_s = state["max_compute_s"]
        self.events.set_state(state["events"])

    def _plant(self, run):
        """``run()`` (the twin), its time kept out of the step's compute time."""
        started = time.perf_counter()
        result = run()
        self._plant_s += time.perf_counter() - started
        return result

    def _receive(self, now_s: float) -> None:
        while (frame := self.bus.recv(0.0)) is not None:
            try:
                self._handle(*protocol.decode(frame), now_s)
            except FrameError as error:
                self.counters["rejected_frames"] += 1
                self.events.note("rejected_frame", f"frame dropped: {error}", now_s)
            except WeightSetError as error:
                self.counters["rejected_sets"] += 1
                message = f"keeps actor v{self.active_version}: {error}"
                self.events.note("rejected_set", message, now_s)

    def _handle(self, name: str, signals: dict, now_s: float) -> None:
        accepted: WeightSet | None = None
        if name == "EcdMode":
            if signals["Mode"] not in tuple(Mode):
                raise FrameError(f"EcdMode with undefined mode {signals['Mode']}")
            self.commanded, self.sigma = Mode(signals["Mode"]), signals["Sigma"]
        elif name == "EcdHeartbeat":
            self._last_heartbeat_s = now_s
        elif name == "EcdCommand":
            self._command = (signals["VStar"], now_s)
        elif name == "WeightsBegin":
            self.receiver.begin(signals["Version"], signals["Params"], signals["Format"], now_s)
        elif name == "WeightsChunk":
            accepted = self.receiver.chunk(signals["Index"], signals["Data"])
        elif name == "WeightsBlock":
            accepted = self.receiver.block(signals["Version"], signals["Block"], signals["Crc32"])
        elif name == "WeightsCommit":
            accepted = self.receiver.commit(signals["Version"], signals["Crc32"])
        if accepted is not None:
            self._use_actor(accepted.params)
            self.accepted.append((accepted.version, accepted.begun_s, now_s))

    def _use_actor(self, params: np.ndarray) -> None:
        c = self.actor_config
        self._actor_params = params
        self.actor = NumpyActor.from_flat(
            params, c.actor_sizes, c.leaky_alpha, c.actor_output_bound
        )

    def _mode_in_effect(self, now_s: float) -> Mode:
        last = self._last_heartbeat_s
        self.heartbeat_lost = last is None or now_s - last > self.config.heartbeat_timeout_s
        if self.heartbeat_lost:
            hold = self.actor is not None and self.config.on_heartbeat_loss == "hold"
            return Mode.RUN if hold else Mode.STOP
        if self.actor is None and self.commanded is not Mode.EXCITE:
            return Mode.STOP
        return self.commanded

    def _action(self, features: np.ndarray, now_s: float) -> float:
        if self.mode is Mode.STOP:
            return 0.0
        if self.mode is Mode.EXCITE:
            return self._excitation(now_s)
        a = float(self.actor(features)[0])
        if self.mode is Mode.TRAIN:
            a += self.noise.sample(self.sigma)
        if not math.isfinite(a):  # float32 overflow of a diverged actor: hold the cart
            self.counters["non_finite_actions"] += 1
            return 0.0
        return a

    def _excitation(self, now_s: float) -> float:
        """a = v*/v_max of the latest EcdCommand; 0 (the cart held) if it is stale."""
        if self._command is None or now_s - self._command[1] > self.config.command_timeout_s:
            self.counters["stale_commands"] += 1
            return 0.0
        return self._command[0] / self.v_max_m_s

    def _header(self) -> dict[str, int]:
        return {"Step": self.step % STEP_MODULO, "Boot": self.config.boot}

    def _send_step_frames(self, frames: tuple[tuple[str, dict], ...]) -> None:
        """The frames of step k, each ``step_frame_copies`` times, all of them once before
        any again: copies apart are less likely to be lost together. Each is encoded once;
        every copy is its own message, as the bus stamps each with its time."""
        header = self._header()
        encoded = [protocol.encode(name, header | signals) for name, signals in frames]
        for frame in encoded * self.config.step_frame_copies:
            self.bus.send(copy.copy(frame))

    def _send_state(self, observation) -> None:
        """The state frames of ``observation``'s step (``state_frames``); x_ref and I_k are
        the task's, which is in that step still (a terminal state is sent before the reset)."""
        x_m, theta_rad = observation["measured"]
        v_hat_m_s, omega_hat_rad_s = observation["estimates"]
        v_applied_m_s = observation["command"][1]
        task = self.env.task
        signals = {
            "DspMeasured": {"X": x_m, "Theta": theta_rad},
            "DspEstimated": {"VHat": v_hat_m_s, "OmegaHat": omega_hat_rad_s},
            "DspSetpoints": {"VApplied": v_applied_m_s, "XRef": task.x_ref_m},
            "DspIntegral": {"I": task.x_error_integral_m_s},
        }
        self._send_step_frames(tuple((name, signals[name]) for name in self.state_frames))

    def _send_command(self, a: float, time_step) -> None:
        observation = time_step.observation
        action = {"A": a, "Mode": self.mode, "Safeguard": int(observation["safeguard"])}
        reward = {"R": time_step.reward, "Region": int(observation["region"])}
        self._send_step_frames((("DspAction", action), ("DspReward", reward)))

    def _send_heartbeat(self, now_s: float) -> None:
        if not self._heartbeat.due(now_s):
            return
        signals = {
            "Counter": self._heartbeat_counter,
            "ActiveVersion": self.active_version,
            "Mode": self.mode,
            "HeartbeatLost": self.heartbeat_lost,
            "Boot": self.config.boot,
            "StepTimeMax": min(round(self._max_compute_s * 1e6), 65535),
            "RejectedSets": self.counters["rejected_sets"] % 256,
            "Overruns": self.counters["overruns"] % 256,
        }
        self.bus.send(protocol.encode("DspHeartbeat", signals))
        self._heartbeat_counter = (self._heartbeat_counter + 1) % 256
        self._max_compute_s = 0.0

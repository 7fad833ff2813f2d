"""The learner on the edge-computing device (ECD): DDPG from CAN frames, actor weights back.

``poll(now_s)`` is one round; call it at least once per control period (on the rig with
``time.monotonic()``):

- every frame that arrived: step frames become transitions (transitions.py); a DspHeartbeat
  says which actor the DSP runs and, by a new Boot, that it restarted; a NACK re-queues chunks;
- each new transition of train mode goes into the replay memory and is followed by the DDPG
  updates (from batch_size on) of the DSP steps it completes: its own and those of the
  transitions lost before it (at most ``window_steps``), so that learning per simulated
  second is the direct trainer's however many frames the bus loses; the schedules (σ,
  learning rates) run on those steps;
- its heartbeat every 100 ms, and EcdMode with σ every 200 ms and on a change of mode;
- the actor streams back: a new transfer ``weight_period_s`` after the last began (at once
  while the DSP has none), int8 (or float16, float32) while training and float32 after it,
  paced to ``weight_bus_share`` of the bitrate, so that the DSP's frames keep their slots and
  the node's transmit queue stays short (a socketcan queue is FIFO: a flood of chunks would
  hold the heartbeat up behind it).

``check_link(now_s)`` (after a poll) raises ``LinkStalled`` when no transition has been
learnt from for ``stall_timeout_s`` while training — the DSP silent (switched off, a cable
loose, bus-off), no actor accepted, the frames unusable — with what the learner saw in one
line; ``status`` is that line at any time. The clock starts afresh at the first poll after
``set_state``: a resumed run gives the link the whole timeout again.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Literal

import can
import numpy as np

from agents.ddpg import DDPG
from twin.can import protocol
from twin.can.bus import BITRATE_BPS, frame_bits
from twin.can.events import EventLog
from twin.can.protocol import STEP_FRAMES, Format, FrameError, Mode
from twin.can.transitions import Transition, TransitionAssembler
from twin.can.weights import WeightSender
from twin.cli import RunStopped
from twin.config import ControlConfig

log = logging.getLogger(__name__)
#: No DspHeartbeat (every 100 ms) for this long: the DSP is not heard.
_DSP_SILENT_S = 0.5
#: What ``status`` compares since the last training step.
_TALLIES = ("sets_sent", "restarts", "blocks_resent", "rejected_frames", "dsp_rejected_sets")


class LinkStalled(RunStopped):
    """No training step for ``ECDConfig.stall_timeout_s``: the message says what the ECD saw."""


@dataclass(frozen=True)
class ECDConfig:
    """The learner's side of the protocol: weight streaming, status periods, assembly window."""

    # From one transfer's start to the next, and the format of the sets sent while training.
    # The shorter the image, the less the actor the DSP runs lags the learner's: float16
    # sets fit the bus every second and int8 ones (0.53 of float16's bytes) every half
    # second. With half of float16's lag the direct trainer still held the long rod 5 of 5,
    # with all of it 3 of 5; over the int8 link at corrupt=0.001 it held 5 of 5 (README,
    # Measured). The final set, after training, is float32 whatever this says: the DSP then
    # runs bit for bit the actor that is saved and evaluated.
    weight_period_s: float = 0.5
    training_format: Literal["float32", "float16", "int8"] = "int8"
    weight_bus_share: float = 0.9  # of the bitrate, for weight frames
    bitrate_bps: int = BITRATE_BPS
    ack_timeout_s: float = 0.3  # commit sent again without an answer for this long
    window_steps: int = 16  # steps of frames kept for pairing
    # No transition learnt from for this long while training: the link is unusable and the
    # run stops (LinkStalled), its state saved, to resume once the link is back.
    stall_timeout_s: float = 60.0

    def __post_init__(self) -> None:
        for name in ("weight_period_s", "ack_timeout_s", "stall_timeout_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"ECDConfig.{name} must be > 0")
        if not 0 < self.weight_bus_share <= 1:
            raise ValueError(
                f"ECDConfig.weight_bus_share must lie in (0, 1], got {self.weight_bus_share}"
            )
        if not self.bitrate_bps > 0:
            raise ValueError("ECDConfig.bitrate_bps must be > 0")


class ECD:
    """The DDPG learner on ``bus``: transitions in, updates, actor weights out."""

    def __init__(
        self,
        bus: can.BusABC,
        agent: DDPG,
        control: ControlConfig = ControlConfig(),
        config: ECDConfig = ECDConfig(),
    ):
        self.bus, self.agent, self.config = bus, agent, config
        self.assembler = TransitionAssembler(control, config.window_steps)
        self.sender = WeightSender(config.ack_timeout_s)
        self.mode = Mode.TRAIN
        self.learning = True
        self.step = 0  # DSP train steps learnt for: the schedules' step index k
        self.newest: tuple[int, int] | None = None  # (boot, step) of the newest transition
        self.version = 0  # the newest weight set sent
        self.final_version: int | None = None  # the set sent after `finish`
        self.dsp_boot: int | None = None
        self.dsp_version: int | None = None  # ActiveVersion of the last DspHeartbeat
        self.dsp_mode: Mode | None = None  # and its Mode, HeartbeatLost, RejectedSets
        self.dsp_heartbeat_lost = False
        self.dsp_rejected_sets = 0
        self.dsp_heartbeat_s: float | None = None  # when it arrived
        self.transfers: list[tuple[int, float, float]] = []  # (version, began, reported active)
        self.counters = dict.fromkeys(
            ("rejected_frames", "error_frames", "dsp_restarts", "not_train", "sets_sent"), 0
        )
        self.events = EventLog(log, "ECD")
        self._progress: tuple[float, dict] | None = None  # last step learnt: (time, tallies)
        self._losses, self._loss_count = np.zeros(2), 0
        self._frames_per_s = config.weight_bus_share * config.bitrate_bps / frame_bits(8)
        self._max_credit = self._frames_per_s * control.dt_s  # one control period's worth
        self._credit = 0.0
        self._last_poll_s: float | None = None
        self._next_transfer_s = 0.0
        self._status = protocol.EcdStatus()

    @property
    def deployed(self) -> bool:
        """After ``finish``: the DSP runs the final actor."""
        return self.final_version is not None and self.dsp_version == self.final_version

    def poll(self, now_s: float) -> None:
        step = self.step
        while (frame := self.bus.recv(0.0)) is not None:
            if frame.is_error_frame:
                self.counters["error_frames"] += 1
                continue
            try:
                self._handle(*protocol.decode(frame), now_s)
            except FrameError as error:
                self.counters["rejected_frames"] += 1
                self.events.note("rejected_frame", f"frame dropped: {error}", now_s)
        if self._progress is None or self.step != step:
            self._progress = (now_s, self._tallies())
        self._send_status(now_s)
        self._send_weights(now_s)

    def check_link(self, now_s: float) -> None:
        """LinkStalled if, while training, no transition was learnt from for the timeout."""
        if not self.learning or self._progress is None:
            return
        waited_s = now_s - self._progress[0]
        if waited_s >= self.config.stall_timeout_s:
            raise LinkStalled(
                f"the CAN link stalled: no training step for {waited_s:.1f} s; {self.status(now_s)}"
            )

    def status(self, now_s: float) -> str:
        """What the ECD sees of the link, in one line: the DSP's heartbeat and mode, its
        actor, the weight sets since the last training step and what became of them, and
        the frames that failed their checks."""
        heard_s = self.dsp_heartbeat_s
        silent = heard_s is None or now_s - heard_s > _DSP_SILENT_S
        if heard_s is None:
            parts = ["no DSP heartbeat yet"]
        elif silent:
            parts = [f"no DSP heartbeat for {now_s - heard_s:.1f} s (since t = {heard_s:.1f} s)"]
        else:
            lost = ", no ECD heartbeat reaching it" if self.dsp_heartbeat_lost else ""
            parts = [f"the DSP is in mode {self.dsp_mode.name}{lost}"]
        then = self._progress[1] if self._progress is not None else dict.fromkeys(_TALLIES, 0)
        now = self._tallies()
        new = {name: now[name] - then[name] for name in _TALLIES}
        if self.dsp_version:
            parts.append(f"it {'last ran' if silent else 'runs'} actor v{self.dsp_version}")
        else:
            parts.append(
                f"no actor accepted ({new['sets_sent']} weight sets sent, "
                f"{new['dsp_rejected_sets'] % 256} rejected by the DSP, {new['restarts']} "
                f"sent again whole, {new['blocks_resent']} blocks sent again)"
            )
        parts.append(f"{new['rejected_frames']} frames failed their checks")
        if self.counters["error_frames"]:
            parts.append(f"{self.counters['error_frames']} error frames in all")
        state = getattr(self.bus, "state", can.BusState.ACTIVE)
        if state is not can.BusState.ACTIVE:
            parts.append(f"bus state {state.name}")
        return "; ".join(parts)

    def finish(self) -> None:
        """End training: no more updates, run mode, and the final actor sent next."""
        self.learning = False
        self.mode = Mode.RUN
        self._next_transfer_s = -np.inf

    def take_losses(self) -> tuple[np.ndarray, int]:
        """Sums of (critic, actor) loss and the number of updates since the last call."""
        taken = self._losses, self._loss_count
        self._losses, self._loss_count = np.zeros(2), 0
        return taken

    def get_state(self) -> dict:
        """Everything the ECD carries between polls but its agent (which the trainer saves):
        transitions in assembly, the transfer in progress, counters, credit, cycles."""
        return {
            "assembler": self.assembler.get_state(),
            "sender": self.sender.get_state(),
            "status": self._status.get_state(),
            "mode": int(self.mode),
            "learning": self.learning,
            "step": self.step,
            "newest": self.newest,
            "version": self.version,
            "final_version": self.final_version,
            "dsp_boot": self.dsp_boot,
            "dsp_version": self.dsp_version,
            "transfers": self.transfers,
            "counters": dict(self.counters),
            "losses": self._losses.tolist(),
            "loss_count": self._loss_count,
            "dsp_mode": None if self.dsp_mode is None else int(self.dsp_mode),
            "dsp_heartbeat_lost": self.dsp_heartbeat_lost,
            "dsp_rejected_sets": self.dsp_rejected_sets,
            "dsp_heartbeat_s": self.dsp_heartbeat_s,
            "events": self.events.get_state(),
            "credit": self._credit,
            "last_poll_s": self._last_poll_s,
            "next_transfer_s": self._next_transfer_s,
        }

    def set_state(self, state: dict) -> None:
        self.assembler.set_state(state["assembler"])
        self.sender.set_state(state["sender"])
        self._status.set_state(state["status"])
        self.mode, self.learning, self.step = Mode(state["mode"]), state["learning"], state["step"]
        self.newest = None if state["newest"] is None else tuple(state["newest"])
        self.version, self.final_version = state["version"], state["final_version"]
        self.dsp_boot, self.dsp_version = state["dsp_boot"], state["dsp_version"]
        self.transfers = [tuple(entry) for entry in state["transfers"]]
        self.counters = dict(state["counters"])
        self.dsp_mode = None if state["dsp_mode"] is None else Mode(state["dsp_mode"])
        self.dsp_heartbeat_lost = state["dsp_heartbeat_lost"]
        self.dsp_rejected_sets = state["dsp_rejected_sets"]
        self.dsp_heartbeat_s = state["dsp_heartbeat_s"]
        self.events.set_state(state["events"])
        self._progress = None  # the stall clock starts afresh
        self._losses, self._loss_count = np.array(state["losses"]), state["loss_count"]
        self._credit, self._last_poll_s = state["credit"], state["last_poll_s"]
        self._next_transfer_s = state["next_transfer_s"]

    def _handle(self, name: str, signals: dict, now_s: float) -> None:
        if name in STEP_FRAMES:
            for transition in self.assembler.add(name, signals):
                self._learn(transition)
        elif name == "DspHeartbeat":
            if self.dsp_boot is not None and signals["Boot"] != self.dsp_boot:
                self.counters["dsp_restarts"] += 1
                self.sender.restart()  # the DSP lost the transfer in progress
            self.dsp_boot, self.dsp_version = signals["Boot"], signals["ActiveVersion"]
            self.dsp_mode, self.dsp_heartbeat_lost = Mode(signals["Mode"]), signals["HeartbeatLost"]
            self.dsp_rejected_sets, self.dsp_heartbeat_s = signals["RejectedSets"], now_s
            done = self.sender.done(self.dsp_version)
            if done is not None:
                self.transfers.append((done.version, done.started_s, now_s))
        elif name == "WeightsNack":
            self.sender.nack(signals)

    def _learn(self, transition: Transition) -> None:
        steps = self._steps_completed(transition)
        if not self.learning or transition.mode is not Mode.TRAIN:
            self.counters["not_train"] += 1
            return
        agent = self.agent
        agent.memory.add(
            transition.observation,
            np.array([transition.action]),
            transition.reward,
            transition.next_observation,
        )
        for _ in range(steps):
            losses, updates = agent.train_step(self.step)
            self._losses += losses
            self._loss_count += updates
            self.step += 1

    def _steps_completed(self, transition: Transition) -> int:
        """The DSP steps since the newest transition before this one: 1 with nothing lost
        between, more for those lost (at most ``window_steps``: a longer gap is an outage
        or another mode, not frames lost), 0 for a transition older than that one (late:
        its step was counted)."""
        key = (transition.boot, transition.step)
        if self.newest is None or transition.boot != self.newest[0]:
            self.newest = key
            return 1
        steps = min(max(transition.step - self.newest[1], 0), self.config.window_steps)
        self.newest = max(self.newest, key)
        return steps

    def _send_status(self, now_s: float) -> None:
        sigma = self.agent.sigma(self.step) if self.mode is Mode.TRAIN else 0.0
        for frame in self._status.frames(now_s, self.mode, sigma, self.agent.update_count):
            self.bus.send(frame)

    def _send_weights(self, now_s: float) -> None:
        elapsed_s = 0.0 if self._last_poll_s is None else now_s - self._last_poll_s
        self._last_poll_s = now_s
        self._credit = min(self._credit + elapsed_s * self._frames_per_s, self._max_credit)
        if self.sender.transfer is None and (
            now_s >= self._next_transfer_s or self.dsp_version == 0
        ):
            self.version = protocol.next_version(self.version)
            fmt = Format[self.config.training_format.upper()] if self.learning else Format.FLOAT32
            self.sender.start(self.version, self.agent.actor.params.numpy(), fmt, now_s)
            self.counters["sets_sent"] += 1
            self._next_transfer_s = now_s + self.config.weight_period_s
            if not self.learning:  # the final set: sent once (again only to a DSP without one)
                self.final_version = self.version
                self._next_transfer_s = np.inf
        frames = self.sender.frames(int(self._credit), now_s)
        self._credit -= len(frames)
        for frame in frames:
            self.bus.send(frame)

    def _tallies(self) -> dict[str, int]:
        counts = self.counters | self.sender.counts
        return {
            name: self.dsp_rejected_sets if name == "dsp_rejected_sets" else counts[name]
            for name in _TALLIES
        }

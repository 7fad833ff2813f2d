"""Training through the CAN protocol: the DSP emulator and the ECD on one simulated bus.

    python -m twin.train --model long_rod --link can [--realtime]

One loop in simulated time drives both nodes and the bus model, so that a run is
deterministic and faster than real time: each control period k the bus runs to t_k and the
DSP ticks, then the bus runs to t_k + T_s/2 and the ECD polls; it has the DSP's frames of
step k by then, a weight transfer notwithstanding, since they win arbitration. The frames
are python-can messages on python-can buses throughout; ``--realtime`` paces the loop to the
wall clock. Against the rig, the ECD (ecd.py) runs on ``can.Bus(interface="socketcan")``.

``CanSource`` is the trainer's step source (twin.trainer.StepSource) for this: a training
step is a control period in train mode, the learner's actor is what the trainer evaluates and
saves. Besides the trainer's outputs, a run writes into ``logs/<run>/``:

- ``bus.blf``, ``bus-2.blf``, ...: every frame on the bus (python-can's BLF writer), in parts
  split at the checkpoints (log_parts.py), timestamped with the run's wall-clock start plus
  simulated time;
- ``bus.json`` (``bus-2.json``, ...) beside each part, written first: ``"synthetic": true``
  and how the log was made (the command, model, seed, link configuration), the convention of
  the project's synthetic recordings (twin.can.bus_log.metadata_path), so that no reader
  takes it for the rig's;
- in ``train.rrd``, under /can and in a tab "CAN bus": bus load per second, the actor version
  the DSP runs, its compute time per step, weight-transfer durations, frames dropped by
  faults and transitions lost, on its ``sim_time`` timeline (training time; the start-up
  before the first actor arrives is negative, the final actor's deployment after the end);
- a ``bus`` entry in each line of ``metrics.jsonl`` with the minute's figures.

Its checkpoints hold, besides the agent, the whole link (``Link.get_state``: the bus with every
frame queued, on the wire or delivered and not yet read, the fault injectors, the DSP with its
twin and actor, the ECD's transitions in assembly and transfer in progress) and the bus log's
parts so far: ``--resume`` continues bit for bit, as for a direct run.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import can
import numpy as np
import rerun.blueprint as rrb

from agents.ddpg import DDPG
from twin import layout, training_log
from twin.can.bus import NodeBus, SimulatedBus
from twin.can.dsp import DSP, DSPConfig, Tick
from twin.can.ecd import ECD, ECDConfig
from twin.can.faults import Faults, FaultyBus
from twin.can.log_parts import LogParts
from twin.can.protocol import BOOT_MODULO, Mode
from twin.config import ControlConfig
from twin.randomization import RandomizedTwin
from twin.trainer import Step, StepSource, TrainConfig, rig_draws, training_env

#: Per-tick series of train.rrd under /can.
TICK_SERIES = (
    "dsp/actor_version",
    "dsp/compute_us",
    "dsp/mode",
    "faults/dropped",
    "ecd/lost",
    "dsp/rejected_frames",
    "ecd/rejected_frames",
    "weights/bad_blocks",
    "weights/out_of_range",
    "weights/blocks_resent",
)
#: What each series of train.rrd under /can measures (the tab "CAN bus" shows them).
CAN_QUANTITIES = {
    "bus/load": layout.Quantity("bus load", "share of bus time", (31, 119, 180)),
    "weights/transfer_s": layout.Quantity("weight transfer", "s", (255, 127, 14)),
    "dsp/actor_version": layout.Quantity("DSP's actor version", "version", (44, 160, 44)),
    "dsp/compute_us": layout.Quantity("DSP step compute time", "µs", (214, 39, 40)),
    "dsp/mode": layout.Quantity("DSP mode", "0 stop, 1 train, 2 run, 3 excite", (148, 103, 189)),
    "faults/dropped": layout.Quantity("frames dropped by faults", "frames", (140, 86, 75)),
    "ecd/lost": layout.Quantity("transitions lost", "transitions", (127, 127, 127)),
    "dsp/rejected_frames": layout.Quantity("frames the DSP rejected", "frames", (227, 119, 194)),
    "ecd/rejected_frames": layout.Quantity("frames the ECD rejected", "frames", (188, 189, 34)),
    "weights/bad_blocks": layout.Quantity("blocks failing their check", "blocks", (23, 190, 207)),
    "weights/out_of_range": layout.Quantity("chunks beyond their set", "chunks", (174, 199, 232)),
    "weights/blocks_resent": layout.Quantity("blocks sent again", "blocks", (255, 187, 120)),
}
_RESTARTS = ("hard_limit_hits", "bring_downs")  # the DSP's counters of the twin's restarts


@dataclass(frozen=True)
class LinkConfig:
    """The protocol's nodes, the faults injected into what each sends, the ECD's poll phase."""

    dsp: DSPConfig = DSPConfig()
    ecd: ECDConfig = ECDConfig()
    faults: Faults = Faults()
    ecd_phase: float = 0.5  # the ECD polls this share of a control period after the DSP
    deploy_timeout_s: float = 10.0  # for the final actor to reach the DSP

    def __post_init__(self) -> None:
        if not 0 < self.ecd_phase < 1:
            raise ValueError(f"LinkConfig.ecd_phase must lie in (0, 1), got {self.ecd_phase}")

    @classmethod
    def from_dict(cls, saved: dict) -> LinkConfig:
        """The configuration ``dataclasses.asdict`` made ``saved`` of (config.json's link)."""
        nodes = {"dsp": DSPConfig, "ecd": ECDConfig, "faults": Faults}
        return cls(**{k: nodes[k](**v) if k in nodes else v for k, v in saved.items()})


class Link:
    """The DSP emulator on ``env`` and the ECD training ``agent``, on one ``SimulatedBus``.

    ``step`` runs one control period; ``bus.listeners`` get every frame delivered.
    """

    def __init__(
        self,
        env,
        agent: DDPG,
        control: ControlConfig = ControlConfig(),
        config: LinkConfig = LinkConfig(),
        *,
        epoch_s: float = 0.0,
        realtime: bool = False,
    ):
        self.config, self.control = config, control
        self.bus = SimulatedBus(config.ecd.bitrate_bps, epoch_s=epoch_s)
        self.nodes = [self.bus.attach() for _ in range(2)]  # the DSP's and the ECD's
        self.node_buses = [self._node_bus(node, offset) for offset, node in enumerate(self.nodes)]
        self.dsp = DSP(self.node_buses[0], env, agent.config, control, config.dsp)
        self.ecd = ECD(self.node_buses[1], agent, control, config.ecd)
        self.period = 0
        self._wall_start_s = time.monotonic() if realtime else None

    @property
    def now_s(self) -> float:
        """Start of the next control period."""
        return self.period * self.control.dt_s

    def step(self, poll_ecd: bool = True) -> Tick:
        """One control period: the DSP's tick, then (unless told not to) the ECD's poll."""
        t_s = self.now_s
        self._run_to(t_s)
        tick = self.dsp.tick(t_s)
        t_s += self.config.ecd_phase * self.control.dt_s
        self._run_to(t_s)
        if poll_ecd:
            self.ecd.poll(t_s)
        self.period += 1
        return tick

    def restart_dsp(self) -> None:
        """The DSP reboots: what it had received is lost; its boot counter moves on."""
        bus = self.node_buses[0]
        while bus.recv(0.0) is not None:
            pass
        old = self.dsp
        config = dataclasses.replace(old.config, boot=(old.config.boot + 1) % BOOT_MODULO)
        self.dsp = DSP(bus, old.env, old.actor_config, self.control, config)

    def connect_dsp(self, connected: bool) -> None:
        """Take the DSP off the bus (False: its cable pulled; it runs on, unheard and deaf)
        or put it back."""
        self.nodes[0].connected = connected

    def dropped_frames(self) -> int:
        return sum(bus.counts["drop"] for bus in self.node_buses if isinstance(bus, FaultyBus))

    def close(self) -> None:
        for bus in self.node_buses:
            bus.shutdown()

    def get_state(self) -> dict:
        """Both nodes, the bus and the faults, for checkpoints (the ECD's agent aside)."""
        faulty = [bus.get_state() for bus in self.node_buses if isinstance(bus, FaultyBus)]
        return {
            "period": self.period,
            "bus": self.bus.get_state(),
            "faults": faulty,
            "dsp": self.dsp.get_state(),
            "ecd": self.ecd.get_state(),
        }

    def set_state(self, state: dict) -> None:
        """The link as ``get_state`` found it, on a link of the same configuration."""
        self.period = state["period"]
        self.bus.set_state(state["bus"])
        faulty = [bus for bus in self.node_buses if isinstance(bus, FaultyBus)]
        for bus, saved in zip(faulty, state["faults"], strict=True):
            bus.set_state(saved)
        self.dsp.set_state(state["dsp"])
        self.ecd.set_state(state["ecd"])
        if self._wall_start_s is not None:  # paced from here on
            self._wall_start_s = time.monotonic() - self.now_s

    def _node_bus(self, bus: NodeBus, offset: int) -> can.BusABC:
        faults = self.config.faults
        if not faults.any:
            return bus
        faults = dataclasses.replace(faults, seed=faults.seed + offset)
        return FaultyBus(bus, faults, clock=lambda: self.bus.now_s)

    def _run_to(self, t_s: float) -> None:
        if self._wall_start_s is not None:
            time.sleep(max(0.0, self._wall_start_s + t_s - time.monotonic()))
        self.bus.advance(t_s)


class CanSource(StepSource):
    """The trainer's steps through the DSP emulator, the bus and the ECD.

    The DSP's bring-down and exploration-noise seed are the run's (``config``). ``made_by``:
    what made the run, for the bus log's sidecars (``twin.train`` passes its command).
    """

    def __init__(
        self,
        config: TrainConfig,
        agent: DDPG,
        control: ControlConfig,
        link: LinkConfig = LinkConfig(),
        *,
        realtime: bool = False,
        made_by: str = "twin.can.link.CanSource",
    ):
        super().__init__(config, agent, control)
        dsp = dataclasses.replace(
            link.dsp,
            bring_down_after_upright_s=config.bring_down_after_upright_s,
            noise_seed=config.seed,
        )
        self.link_config = dataclasses.replace(link, dsp=dsp)
        self.link = Link(
            training_env(config, control),
            agent,
            control,
            self.link_config,
            epoch_s=time.time(),
            realtime=realtime,
        )
        self.log = LogParts(self._log_metadata(made_by))
        self.ticks: dict[str, list[float]] = {name: [] for name in ("t_s", *TICK_SERIES)}
        self.train_start_s: float | None = None  # link time of the first training step
        self._minute_start = {"tick": 0, "busy_s": 0.0, "t_s": 0.0, "transfers": 0}

    def config_sections(self) -> dict:
        return {"link": dataclasses.asdict(self.link_config)}

    @contextlib.contextmanager
    def running(self, out: Path) -> Iterator[None]:
        """The bus logged into ``out`` meanwhile; the link is closed at the end."""
        self.log.start(out)
        self.link.bus.listeners.append(self.log)
        try:
            yield
        except BaseException as error:
            self.log.abandon(error)
            raise
        else:
            self.log.end_part()
        finally:
            self.link.bus.listeners.remove(self.log)
            self.link.close()

    def before_checkpoint(self) -> None:
        """The bus log's part up to here, complete."""
        self.log.end_part()

    def extra_series(self) -> Iterator[tuple[str, np.ndarray, np.ndarray]]:
        """The bus's series under /can, on train.rrd's sim_time (step k at (k + 1)·T_s)."""
        link = self.link
        offset_s = (self.train_start_s or 0.0) - self.control.dt_s  # the first step's tick: T_s
        ticks = {name: np.array(values) for name, values in self.ticks.items()}
        for name in TICK_SERIES:
            yield f"can/{name}", ticks["t_s"] - offset_s, ticks[name]
        stats = link.bus.stats
        window_t_s = (np.arange(len(stats.busy_per_window_s)) + 0.5) * stats.window_s
        yield "can/bus/load", window_t_s - offset_s, stats.window_loads()
        switched_s = np.array([switched for _, _, switched in link.dsp.accepted])
        yield (
            "can/weights/transfer_s",
            switched_s - offset_s,
            np.array(_transfer_durations(link.dsp.accepted)),
        )
        if isinstance(link.dsp.env, RandomizedTwin):  # the DSP's twin steps once a tick
            yield from link.dsp.env.series(ticks["t_s"] - offset_s)

    def extra_views(self) -> tuple[rrb.Container, ...]:
        """A tab "CAN bus" with one time-series view per series of /can, the whole run; with a
        randomised twin, its tab "rig draws"."""
        views = layout.quantity_views("/can", CAN_QUANTITIES, layout.whole("sim_time"))
        bus = rrb.Grid(*views, grid_columns=2, name="CAN bus")
        env = self.link.dsp.env
        if isinstance(env, RandomizedTwin):
            return bus, training_log.rig_draws_tab(env.box.parameters)
        return (bus,)

    def step(self, k: int) -> Step:
        """Control periods until one in train mode; that one is the training step. While it
        waits, once a simulated second, ``show_wait`` says for what; a link on which the ECD
        learns nothing for its stall timeout raises ``LinkStalled`` (twin.can.ecd)."""
        link = self.link
        per_s = round(1 / self.control.dt_s)
        waited = 0
        while (tick := self._tick()).mode is not Mode.TRAIN:
            waited += 1
            if waited % per_s == 0:
                self.show_wait(f"waiting for the DSP: {link.ecd.status(link.now_s)}")
        if waited >= per_s:
            self.show_wait("")
        if self.train_start_s is None:
            self.train_start_s = self.ticks["t_s"][-1]
        time_step = tick.time_step
        row = training_log.step_row(time_step.observation, tick.a, time_step.reward)
        losses, count = link.ecd.take_losses()
        return Step(row, losses, count)

    def minute_figures(self) -> dict:
        """The DSP's restarts so far, and the bus figures of the minute under "bus"."""
        counters = self.link.dsp.counters
        restarts = {name: counters[name] for name in _RESTARTS}
        return restarts | {"bus": self._minute_bus_figures()} | rig_draws(self.link.dsp.env)

    def finish(self) -> None:
        """After training: the final actor to the DSP, which then runs it (run mode)."""
        link = self.link
        link.ecd.finish()
        give_up_s = link.now_s + self.link_config.deploy_timeout_s
        while not link.ecd.deployed and link.now_s < give_up_s:
            self._tick()

    def get_state(self) -> dict:
        return {
            "link": self.link.get_state(),
            "ticks": {name: np.array(values) for name, values in self.ticks.items()},
            "train_start_s": self.train_start_s,
            "minute_start": self._minute_start,
            "log_parts": self.log.done,
            "made_by": self.log.metadata["made_by"],
        } | self._rig_state()

    def set_state(self, state: dict) -> None:
        """As ``get_state`` found it; the bus log goes on with the part after the saved ones,
        made by the run's first command."""
        if isinstance(self.link.dsp.env, RandomizedTwin):
            self.link.dsp.env.set_state(state["rig"])  # before the DSP restores its twin
        self.link.set_state(state["link"])
        self.ticks = {name: values.tolist() for name, values in state["ticks"].items()}
        self.train_start_s = state["train_start_s"]
        self._minute_start = state["minute_start"]
        self.log = LogParts(self._log_metadata(state["made_by"]), done=state["log_parts"])

    def _rig_state(self) -> dict:
        env = self.link.dsp.env
        return {"rig": env.get_state()} if isinstance(env, RandomizedTwin) else {}

    def _tick(self) -> Tick:
        link = self.link
        t_s = link.now_s
        tick = link.step()
        dsp, ecd = link.dsp, link.ecd
        row = (
            t_s,
            dsp.active_version,
            tick.compute_s * 1e6,
            int(tick.mode),
            link.dropped_frames(),
            ecd.assembler.counts["incomplete"],
            dsp.counters["rejected_frames"],
            ecd.counters["rejected_frames"],
            dsp.receiver.counts["bad_blocks"],
            dsp.receiver.counts["out_of_range"],
            ecd.sender.counts["blocks_resent"],
        )
        for name, value in zip(self.ticks, row, strict=True):
            self.ticks[name].append(value)
        ecd.check_link(link.now_s)
        return tick

    def _minute_bus_figures(self) -> dict:
        link, start = self.link, self._minute_start
        compute_us = np.array(self.ticks["dsp/compute_us"][start["tick"] :])
        elapsed_s = link.bus.now_s - start["t_s"]
        durations = _transfer_durations(link.dsp.accepted)
        delivered = link.ecd.transfers[start["transfers"] :]
        figures = {
            "load": (link.bus.stats.busy_s - start["busy_s"]) / max(elapsed_s, 1e-9),
            "dsp_compute_mean_us": float(compute_us.mean()) if compute_us.size else None,
            "dsp_compute_max_us": float(compute_us.max()) if compute_us.size else None,
            "actor_version": link.dsp.active_version,
            "actor_switches": len(link.dsp.accepted),
            "last_transfer_s": durations[-1] if durations else None,
            "delivery_mean_s": (
                float(np.mean([active - began for _, began, active in delivered]))
                if delivered
                else None
            ),
            "dropped_frames": link.dropped_frames(),
            "transitions": link.ecd.assembler.counts["transitions"],
            "lost_transitions": link.ecd.assembler.counts["incomplete"],
            "dsp": {k: v for k, v in link.dsp.counters.items() if k not in _RESTARTS},
            "ecd": dict(link.ecd.counters),
            "weights": link.dsp.receiver.counts | link.ecd.sender.counts,
        }
        self._minute_start = {
            "tick": len(self.ticks["t_s"]),
            "busy_s": link.bus.stats.busy_s,
            "t_s": link.bus.now_s,
            "transfers": len(link.ecd.transfers),
        }
        return figures

    def _log_metadata(self, made_by: str) -> dict:
        """What each part's sidecar says: bus.blf is made by the twin, not recorded on the
        rig, and how."""
        return {
            "synthetic": True,
            "made_by": made_by,
            "model": self.config.model,
            "seed": self.config.seed,
            "link": dataclasses.asdict(self.link_config),
        }


def _transfer_durations(accepted: list[tuple[int, float, float]]) -> list[float]:
    """Seconds from a set's WeightsBegin reaching the DSP to the DSP switching to it."""
    return [switched - begun for _, begun, switched in accepted]

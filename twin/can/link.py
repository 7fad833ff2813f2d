"""Training through the CAN protocol: the DSP emulator and the ECD on one simulated bus.

    python -m twin.train --model long_rod --link can [--realtime]

One loop in simulated time drives both nodes and the bus model, so that a run is
deterministic and faster than real time: each control period k the bus runs to t_k and the
DSP ticks, then the bus runs to t_k + T_s/2 and the ECD polls; it has the DSP's frames of
step k by then, a weight transfer notwithstanding, since they win arbitration. The frames
are python-can messages on python-can buses throughout; ``--realtime`` paces the loop to the
wall clock. Against the rig, the ECD (ecd.py) runs on ``can.Bus(interface="socketcan")``.

``CanTrainer`` is the direct trainer (twin.train.Trainer: loop, per-minute metrics,
noise-free trials of the learner's actor, outputs) with its step taken through the link.
Besides the trainer's outputs, a run writes into ``logs/<run>/``:

- ``bus.blf``: every frame on the bus (python-can's BLF writer), timestamped with the run's
  wall-clock start plus simulated time;
- ``bus.json`` beside it, written first: ``"synthetic": true`` and how the log was made (the
  command, model, seed, link configuration), the convention of the project's synthetic
  recordings (twin.can.bus_log.metadata_path), so that no reader takes it for the rig's;
- in ``train.rrd``, under /can and in a tab "CAN bus": bus load per second, the actor version
  the DSP runs, its compute time per step, weight-transfer durations, frames dropped by
  faults and transitions lost, on its ``sim_time`` timeline (training time; the start-up
  before the first actor arrives is negative, the final actor's deployment after the end);
- a ``bus`` entry in each line of ``metrics.jsonl`` with the minute's figures.

A CAN run writes no resumable checkpoints: the bus, DSP and ECD states are not saved.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import can
import numpy as np
import rerun.blueprint as rrb

from agents.ddpg import DDPG
from twin import training_log
from twin.can.bus import SimulatedBus
from twin.can.bus_log import metadata_path
from twin.can.dsp import DSP, DSPConfig, Tick
from twin.can.ecd import ECD, ECDConfig
from twin.can.faults import Faults, FaultyBus
from twin.can.protocol import BOOT_MODULO, Mode
from twin.config import ControlConfig
from twin.files import write_text_atomically, written_atomically
from twin.train import TrainConfig, Trainer, write_config

#: Per-tick series of train.rrd under /can.
TICK_SERIES = ("dsp/actor_version", "dsp/compute_us", "dsp/mode", "faults/dropped", "ecd/lost")
_STALL_S = 60.0  # simulated time without a training step that counts as a broken link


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
        self.node_buses = [self._node_bus(offset) for offset in (0, 1)]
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

    def dropped_frames(self) -> int:
        return sum(bus.counts["drop"] for bus in self.node_buses if isinstance(bus, FaultyBus))

    def close(self) -> None:
        for bus in self.node_buses:
            bus.shutdown()

    def _node_bus(self, offset: int) -> can.BusABC:
        bus = self.bus.attach()
        faults = self.config.faults
        if not faults.any:
            return bus
        faults = dataclasses.replace(faults, seed=faults.seed + offset)
        return FaultyBus(bus, faults, clock=lambda: self.bus.now_s)

    def _run_to(self, t_s: float) -> None:
        if self._wall_start_s is not None:
            time.sleep(max(0.0, self._wall_start_s + t_s - time.monotonic()))
        self.bus.advance(t_s)


class CanTrainer(Trainer):
    """The direct trainer with each step taken through the DSP emulator, the bus and the ECD."""

    def __init__(
        self,
        config: TrainConfig,
        agent: DDPG,
        control: ControlConfig,
        link: LinkConfig = LinkConfig(),
        realtime: bool = False,
        made_by: str = "twin.can.link.CanTrainer",
    ):
        """``made_by``: what made the run, for bus.json (``twin.train`` passes its command)."""
        super().__init__(config, agent, control)
        dsp = dataclasses.replace(
            link.dsp,
            bring_down_after_upright_s=config.bring_down_after_upright_s,
            noise_seed=config.seed,
        )
        self.link_config = dataclasses.replace(link, dsp=dsp)
        self.realtime, self.made_by = realtime, made_by
        self.link: Link | None = None
        self.ticks: dict[str, list[float]] = {name: [] for name in ("t_s", *TICK_SERIES)}
        self.train_start_s: float | None = None  # link time of the first training step
        self._minute_start = {"tick": 0, "busy_s": 0.0, "t_s": 0.0}

    def run(self, out: Path, progress: bool = True) -> None:
        self._write_config(out)
        self._write_bus_metadata(out)
        self.link = Link(
            self.env,
            self.agent,
            self.control,
            self.link_config,
            epoch_s=time.time(),
            realtime=self.realtime,
        )
        with written_atomically(out / "bus.blf") as partial:
            logger = can.Logger(partial)
            self.link.bus.listeners.append(logger)
            try:
                super().run(out, progress)
                self._deploy()
            finally:
                logger.stop()
                self.link.close()
        training_log.write_outputs(out, self)  # with the final actor's deployment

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

    def extra_views(self) -> tuple[rrb.Container]:
        """A tab "CAN bus" with one time-series view per group of /can."""
        views = (
            rrb.TimeSeriesView(origin=f"/can/{group}", name=group)
            for group in ("bus", "weights", "dsp", "ecd", "faults")
        )
        return (rrb.Vertical(*views, name="CAN bus"),)

    def advance(self) -> None:
        """Control periods until one in train mode; that one is the training step."""
        link = self.link
        give_up_s = link.now_s + _STALL_S
        while (tick := self._tick()).mode is not Mode.TRAIN:
            if link.now_s > give_up_s:
                raise RuntimeError(
                    f"no training step for {_STALL_S} s of simulated time: the DSP runs actor "
                    f"v{link.dsp.active_version} in mode {tick.mode.name}, "
                    f"ECD heartbeat lost: {link.dsp.heartbeat_lost}"
                )
        if self.train_start_s is None:
            self.train_start_s = self.ticks["t_s"][-1]
        time_step = tick.time_step
        self.history[self.step] = training_log.step_row(
            time_step.observation, tick.a, time_step.reward
        )
        losses, count = link.ecd.take_losses()
        self._losses += losses
        self._updates += count
        for name in ("hard_limit_hits", "bring_downs"):
            self.counters[name] = link.dsp.counters[name]
        self.step += 1

    def close_minute(self, wall_s: float) -> None:
        """The trainer's minute line, plus the bus figures of the minute under "bus"."""
        self.counters["bus"] = self._minute_bus_figures()
        super().close_minute(wall_s)

    def save_checkpoint(self, out: Path) -> None:
        """None for a CAN run: the bus, DSP and ECD states are not saved, so it cannot resume."""

    def _tick(self) -> Tick:
        link = self.link
        t_s = link.now_s
        tick = link.step()
        row = (
            t_s,
            link.dsp.active_version,
            tick.compute_s * 1e6,
            int(tick.mode),
            link.dropped_frames(),
            link.ecd.assembler.counts["incomplete"],
        )
        for name, value in zip(self.ticks, row, strict=True):
            self.ticks[name].append(value)
        return tick

    def _deploy(self) -> None:
        """After training: the final actor to the DSP, which then runs it (run mode)."""
        link = self.link
        link.ecd.finish()
        give_up_s = link.now_s + self.link_config.deploy_timeout_s
        while not link.ecd.deployed and link.now_s < give_up_s:
            self._tick()

    def _minute_bus_figures(self) -> dict:
        link, start = self.link, self._minute_start
        compute_us = np.array(self.ticks["dsp/compute_us"][start["tick"] :])
        elapsed_s = link.bus.now_s - start["t_s"]
        durations = _transfer_durations(link.dsp.accepted)
        figures = {
            "load": (link.bus.stats.busy_s - start["busy_s"]) / max(elapsed_s, 1e-9),
            "dsp_compute_mean_us": float(compute_us.mean()) if compute_us.size else None,
            "dsp_compute_max_us": float(compute_us.max()) if compute_us.size else None,
            "actor_version": link.dsp.active_version,
            "actor_switches": len(link.dsp.accepted),
            "last_transfer_s": durations[-1] if durations else None,
            "dropped_frames": link.dropped_frames(),
            "transitions": link.ecd.assembler.counts["transitions"],
            "lost_transitions": link.ecd.assembler.counts["incomplete"],
            "dsp": {k: v for k, v in link.dsp.counters.items() if k not in self.counters},
            "ecd": dict(link.ecd.counters),
        }
        self._minute_start = {
            "tick": len(self.ticks["t_s"]),
            "busy_s": link.bus.stats.busy_s,
            "t_s": link.bus.now_s,
        }
        return figures

    def _write_config(self, out: Path) -> None:
        path = out / "config.json"
        if not path.exists():
            write_config(out, self.config, self.agent.config, self.control)
        saved = json.loads(path.read_text())
        saved["link"] = dataclasses.asdict(self.link_config)
        write_text_atomically(path, json.dumps(saved, indent=2))

    def _write_bus_metadata(self, out: Path) -> None:
        """bus.json: bus.blf is made by the twin, not recorded on the rig, and how."""
        metadata = {
            "synthetic": True,
            "made_by": self.made_by,
            "model": self.config.model,
            "seed": self.config.seed,
            "link": dataclasses.asdict(self.link_config),
            "files": ["bus.blf"],
        }
        path = metadata_path(out / "bus.blf")
        write_text_atomically(path, json.dumps(metadata, indent=1))


def _transfer_durations(accepted: list[tuple[int, float, float]]) -> list[float]:
    """Seconds from a set's WeightsBegin reaching the DSP to the DSP switching to it."""
    return [switched - begun for _, begun, switched in accepted]

"""Synthetic recordings: a twin with known, deliberately different parameters plays the rig,
and its CAN traffic is logged as the rig's would be.

    python -m eval.make_recording [--model long_rod] [--experiment identification|policy]
        [--seconds S] [--formats blf asc log] [--out DIR] [--seed 0] [--nominal] [--drop P]

The synthetic rig is ``twin.make_env`` on the model with ``true_parameters`` (bearing
friction ×2 and ×1.5, servo time constant ×4/3, force limit ×0.8, rod 5 % longer, a 15 mrad θ
encoder offset, an 8 ms command latency as the servo's delay), encoders with Gaussian noise
(σ 0.05 mm, 0.5 mrad) before their quantisation, and the DBC's own resolution on top. The DSP
emulator (``twin.can.dsp``) runs it at 50 Hz and sends the protocol's frames on the simulated
1 Mbit/s bus (``twin.can.bus``), which hands every delivered frame to python-can
``Logger`` writers, one per format (BLF, ASC, candump ``.log``, TRC, CSV), each written under
a temporary name and renamed when complete. ``--drop`` loses that share of the DSP's frames
(``twin.can.faults``). ``--nominal`` makes the unmodified twin the rig, without noise.

Experiments: ``identification`` plays ``twin.excitation.Excitation`` (pulses and a chirp of the
speed command with the pole hanging, then a free decay; repeated for longer runs) through
the protocol's excite mode, as ``python -m twin.can.excite`` does on the rig: the ECD's
``twin.can.excite.Exciter`` streams it in EcdCommand frames. ``policy`` sends an actor
(``--policy``, a shipped name or a ``.safetensors`` file) to the DSP as a weight transfer —
so the log holds its weights, for closed-loop replay — and the DSP runs it from hanging rest
once it has arrived.

Files: ``synthetic-<model>[-nominal]-<experiment>-seed<N>.<suffix>`` and the metadata
``….json`` beside them (``"synthetic": true``, the true parameters, noise, latency, what the
DSP and the bus counted), which ``twin.can.bus_log.read_recording`` reads with the log; and
the true rig as an MJCF model, ``…-rig.xml`` (its physics and θ offset, not its encoder noise),
to evaluate on it what was identified and trained from the recording (``--model PATH``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np

import twin
from agents import checkpoint
from agents.config import DDPGConfig
from agents.dense import join_named
from twin import models
from twin.actors import actor_file, check_fits_the_twin
from twin.can import protocol
from twin.can.bus import SimulatedBus
from twin.can.bus_log import metadata_path
from twin.can.dsp import DSP, DSPConfig
from twin.can.excite import Exciter
from twin.can.faults import Faults, FaultyBus
from twin.can.protocol import Format
from twin.can.weights import WeightSender
from twin.cli import command_line, number, positive, user_errors_reported
from twin.config import ControlConfig
from twin.excitation import Excitation
from twin.files import RECORDINGS_DIR, write_text_atomically, written_atomically
from twin.identify.parameters import model_params, nominal_values
from twin.sensors import Encoders

FORMATS = ("blf", "asc", "log", "trc", "csv")
#: How the synthetic rig differs from the model: factors on the model's values, and the θ
#: encoder offset and command latency it adds.
FACTORS = {
    "hinge_damping_nms": 2.0,
    "hinge_friction_nm": 1.5,
    "servo_time_constant_s": 4 / 3,
    "servo_force_limit_n": 0.8,
    "rod_length_m": 1.05,
}
ADDED = {"theta_offset_rad": 0.015, "servo_delay_s": 0.008}
EXCITATION = Excitation()


def true_parameters(model: str | Path, nominal: bool = False) -> dict[str, float]:
    """The synthetic rig's values of the identified parameters (the model's if ``nominal``)."""
    values = nominal_values(model)
    if nominal:
        return values
    return {
        name: value * FACTORS.get(name, 1.0) + ADDED.get(name, 0.0)
        for name, value in values.items()
    }


@dataclass(frozen=True)
class SyntheticRig:
    """The twin that plays the rig: its parameters and its encoders' imperfections."""

    model: str = "long_rod"
    parameters: dict[str, float] = field(default_factory=dict)  # twin.identify.PARAMETERS names
    x_noise_m: float = 5e-5  # σ of the cart encoder's noise, before quantisation
    theta_noise_rad: float = 5e-4  # σ of the angle encoder's noise, before quantisation
    seed: int = 0


class NoisyEncoders(Encoders):
    """The rig's encoders: Gaussian noise, then the offset of θ, then quantisation (the task
    sets the offset, the rig model's, at each reset)."""

    def __init__(self, control: ControlConfig, rig: SyntheticRig):
        super().__init__(control.x_resolution_m, control.theta_resolution_rad)
        self.x_noise_m, self.theta_noise_rad = rig.x_noise_m, rig.theta_noise_rad
        self.random = np.random.default_rng(rig.seed)

    def measure(self, x_m: float, theta_rad: float) -> tuple[float, float]:
        x_noise, theta_noise = self.random.normal(size=2)
        return super().measure(
            x_m + self.x_noise_m * x_noise, theta_rad + self.theta_noise_rad * theta_noise
        )


class ActorDeployment:
    """The ECD's part in a policy recording: one weight set sent (NACKs answered) until the
    DSP's heartbeat reports it active; no learning, no ECD heartbeat (the DSP runs it in run
    mode, as after a heartbeat loss with the "hold" setting)."""

    VERSION = 1

    def __init__(self, bus: can.BusABC, params: np.ndarray, frames_per_period: int = 100):
        self.bus = bus
        self.frames_per_period = frames_per_period
        self.sender = WeightSender()
        self.sender.start(self.VERSION, params, Format.FLOAT32, 0.0)
        self.active_at_s: float | None = None

    def poll(self, now_s: float) -> None:
        while (frame := self.bus.recv(0.0)) is not None:
            try:
                name, signals = protocol.decode(frame)
            except protocol.FrameError:
                continue
            if name == "DspHeartbeat" and self.sender.done(signals["ActiveVersion"]) is not None:
                self.active_at_s = now_s
            elif name == "WeightsNack":
                self.sender.nack(signals)
        for frame in self.sender.frames(self.frames_per_period, now_s):
            self.bus.send(frame)


def read_actor(policy: str | Path) -> tuple[np.ndarray, DDPGConfig]:
    """An actor's flat parameters (the weight image's order: P0, b0, P1, b1, …) and the
    configuration it was trained with, from a shipped name or a ``.safetensors`` file."""
    path = actor_file(policy)
    kinds = (checkpoint.ACTOR, checkpoint.AGENT, checkpoint.TRAINING_STATE)
    actor = checkpoint.read(path, kinds)
    check_fits_the_twin(path, actor.config.obs_dim)
    params = join_named("actor", actor.config.actor_sizes, actor.tensors)
    return params.astype(np.float32), actor.config


def make_recording(
    rig: SyntheticRig,
    paths: Sequence[Path],
    *,
    seconds: float,
    experiment: str = "identification",
    excitation: Excitation = EXCITATION,
    policy: str | Path = "long_rod",
    drop: float = 0.0,
    control: ControlConfig = ControlConfig(),
    epoch_s: float | None = None,
    command: str | None = None,
) -> dict:
    """Run the synthetic rig for ``seconds``, log its bus traffic into each of ``paths`` (the
    format by suffix) and write the metadata beside them; return the metadata."""
    paths = [Path(path) for path in paths]
    if experiment == "identification":
        agent, params = DDPGConfig(), None
    elif experiment == "policy":
        params, agent = read_actor(policy)
    else:
        raise ValueError(f"unknown experiment {experiment!r}: identification or policy")
    env = twin.make_env(
        rig.model,
        config=control,
        time_limit_s=math.inf,
        model_params=model_params(rig.model, rig.parameters),
    )
    env.task.encoders = NoisyEncoders(control, rig)
    bus = SimulatedBus(epoch_s=time.time() if epoch_s is None else epoch_s)
    dsp_bus = bus.attach()
    if drop > 0:
        dsp_bus = FaultyBus(dsp_bus, Faults(drop=drop, seed=rig.seed), clock=lambda: bus.now_s)
    dsp_config = DSPConfig(
        on_heartbeat_loss="hold",
        bring_down_after_upright_s=0.0 if params is None else 20.0,
        noise_seed=rig.seed,
    )
    dsp = DSP(dsp_bus, env, agent, control, dsp_config)
    if params is None:
        steps = int(round(seconds / control.dt_s))
        ecd = Exciter(bus.attach(), np.resize(excitation.commands(control.dt_s), steps))
    else:
        ecd = ActorDeployment(bus.attach(), params)
    node_buses = [dsp_bus, ecd.bus]
    with contextlib.ExitStack() as files:
        loggers = [can.Logger(files.enter_context(written_atomically(path))) for path in paths]
        bus.listeners.extend(loggers)
        try:
            for k in range(int(round(seconds / control.dt_s))):
                t_s = k * control.dt_s
                bus.advance(t_s)
                dsp.tick(t_s)
                bus.advance(t_s + control.dt_s / 2)
                ecd.poll(t_s + control.dt_s / 2)
            bus.advance(seconds + control.dt_s)
        finally:
            for node_bus in node_buses:
                node_bus.shutdown()
            for logger in loggers:
                logger.stop()
    metadata = {
        "synthetic": True,
        "made_by": command or "eval.make_recording.make_recording",
        "experiment": experiment,
        "policy": str(policy) if experiment == "policy" else None,
        "model": rig.model,
        "true_parameters": rig.parameters,
        "noise": {"x_noise_m": rig.x_noise_m, "theta_noise_rad": rig.theta_noise_rad},
        "encoder_resolution": {
            "x_m": control.x_resolution_m,
            "theta_rad": control.theta_resolution_rad,
        },
        "drop": drop,
        "seed": rig.seed,
        "seconds": round(seconds, 6),
        "files": [path.name for path in paths],
        "frames": bus.stats.frames,
        "bus_load": bus.stats.load(bus.now_s),
        "dsp": dict(dsp.counters),
        "actor_active_at_s": None if params is None else ecd.active_at_s,
    }
    for sidecar in {metadata_path(path) for path in paths}:
        write_text_atomically(sidecar, json.dumps(metadata, indent=1))
    return metadata


def recording_name(model: str | Path, experiment: str, seed: int, nominal: bool) -> str:
    return f"synthetic-{Path(model).stem}{'-nominal' if nominal else ''}-{experiment}-seed{seed}"


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(
        prog="python -m eval.make_recording",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--model", default="long_rod", help="model name or MJCF path")
    parser.add_argument(
        "--experiment", choices=("identification", "policy"), default="identification"
    )
    parser.add_argument(
        "--policy", default="long_rod", help="policy experiment: shipped actor or path"
    )
    parser.add_argument(
        "--seconds",
        type=positive(float),
        help="default: one excitation (identification), 30 s (policy)",
    )
    parser.add_argument("--formats", nargs="+", choices=FORMATS, default=["blf", "asc", "log"])
    parser.add_argument(
        "--out", type=Path, default=RECORDINGS_DIR, help=f"directory (default {RECORDINGS_DIR})"
    )
    parser.add_argument(
        "--seed", type=number(int, at_least=0), default=0, help="sensor noise and faults"
    )
    parser.add_argument("--nominal", action="store_true", help="the unmodified twin, no noise")
    parser.add_argument(
        "--drop",
        type=number(float, at_least=0, below=1),
        default=0.0,
        help="share of the DSP's frames lost",
    )
    args = parser.parse_args(argv)
    with user_errors_reported(parser):
        return _make_recordings(args, command_line("eval.make_recording", argv))


def _make_recordings(args: argparse.Namespace, command: str) -> dict:
    """The tool's body: the recordings its options ask for."""
    control = ControlConfig()
    seconds = args.seconds
    if seconds is None:
        excitation_s = len(EXCITATION.commands(control.dt_s)) * control.dt_s
        seconds = excitation_s if args.experiment == "identification" else 30.0
    rig = SyntheticRig(
        model=args.model,
        parameters=true_parameters(args.model, args.nominal),
        x_noise_m=0.0 if args.nominal else SyntheticRig.x_noise_m,
        theta_noise_rad=0.0 if args.nominal else SyntheticRig.theta_noise_rad,
        seed=args.seed,
    )
    args.out.mkdir(parents=True, exist_ok=True)
    name = recording_name(args.model, args.experiment, args.seed, args.nominal)
    paths = [args.out / f"{name}.{suffix}" for suffix in args.formats]
    started = time.perf_counter()
    metadata = make_recording(
        rig,
        paths,
        seconds=seconds,
        experiment=args.experiment,
        policy=args.policy,
        drop=args.drop,
        control=control,
        command=command,
    )
    rig_model = models.write_variant(
        args.model,
        model_params(args.model, rig.parameters),
        args.out / f"{name}-rig.xml",
        f"the true rig of the synthetic recordings {name} (without their encoder noise)",
    )
    load = 100 * metadata["bus_load"]
    print(
        f"{len(paths)} synthetic recordings of {seconds:g} s ({metadata['frames']} frames, "
        f"bus load {load:.1f} %) in {time.perf_counter() - started:.1f} s: "
        + ", ".join(str(p) for p in paths)
        + f"; the true rig as a model: {rig_model}"
    )
    return metadata


if __name__ == "__main__":
    main()

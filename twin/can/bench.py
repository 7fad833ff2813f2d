"""The learner's headroom, bus load, actor-transfer time and the DSP's step time.

    python -m twin.can.bench [--seconds 60] [--model long_rod] [--config RECIPE] [--agent F=V]

First the learner's headroom on one core: the DDPG updates per second it makes (the best of
a few timings of the run's agent configuration, from a filled memory) over those the recipe
needs to keep up with the rig (``updates_per_step`` × f_s); below 1 a ``--realtime`` run
falls behind the DSP's 50 Hz. Then the link: it runs the DSP emulator and the ECD (training
as in ``--link can``) for the given simulated time in seven settings: int8 sets every half
second (the default: back to back), the same with 0.1 % and 1 % of the frames corrupted and
with 5 % dropped (``--faults``), float16 sets every second and float32 ones every 2 s (each
back to back), and one float32 set only (the bus idle after it). Prints the bus load
(overall, lowest and highest second), each transfer's duration (WeightsBegin at the DSP to
the switch), the delivery delay of each set (the ECD starting it to the DSP switching to
it), the blocks sent again, the longest queueing of a step frame, and the DSP's compute time
per step (mean, 99th percentile, max) against the 20 ms budget, apart for steps during a
transfer and without. The DSP's times and the headroom are wall times on this machine,
including any time other processes took.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

import twin
from agents.bench import best_rate, filled_agent
from agents.config import DDPGConfig
from agents.ddpg import DDPG
from twin import overrides, recipes
from twin.can.ecd import ECDConfig
from twin.can.faults import Faults
from twin.can.link import Link, LinkConfig
from twin.can.protocol import DATABASE, STEP_FRAMES
from twin.cli import InputError, positive, user_errors_reported
from twin.config import ControlConfig
from twin.recipes import AGENT_SET_BY


def _sets(fmt: str, period_s: float) -> LinkConfig:
    return LinkConfig(ecd=ECDConfig(training_format=fmt, weight_period_s=period_s))


SETTINGS = {
    "int8 every 0.5 s (default)": LinkConfig(),
    "int8 every 0.5 s, corrupt=0.001": LinkConfig(faults=Faults(corrupt=0.001)),
    "int8 every 0.5 s, corrupt=0.01": LinkConfig(faults=Faults(corrupt=0.01)),
    "int8 every 0.5 s, drop=0.05": LinkConfig(faults=Faults(drop=0.05)),
    "float16 every 1 s": _sets("float16", 1.0),
    "float32 every 2 s": _sets("float32", 2.0),
    "one float32 set": _sets("float32", math.inf),
}


#: The step frames' identifiers (of any observation), whose queueing the bench reports.
_STEP_FRAME_IDS = tuple(DATABASE.get_message_by_name(name).frame_id for name in STEP_FRAMES)
#: Updates per timing of the headroom, and timings (the best counts).
HEADROOM_UPDATES, HEADROOM_REPEATS = 500, 3


def headroom(agent_config: DDPGConfig, control: ControlConfig) -> dict:
    """The learner's updates/s on this core, those the recipe needs, and their ratio."""
    available = best_rate(filled_agent(agent_config).update, HEADROOM_UPDATES, HEADROOM_REPEATS)
    needed = agent_config.updates_per_step / control.dt_s
    return {"available_per_s": available, "needed_per_s": needed, "headroom": available / needed}


def headroom_line(figures: dict, agent_config: DDPGConfig, control: ControlConfig) -> str:
    return (
        f"learner headroom: {figures['headroom']:.2f} ({figures['available_per_s']:.0f} "
        f"updates/s available on one core / {figures['needed_per_s']:.0f} needed: "
        f"{agent_config.updates_per_step} per step at {1 / control.dt_s:g} Hz)"
    )


def measure(
    model: str, seconds: float, config: LinkConfig, agent_config: DDPGConfig, control: ControlConfig
) -> dict:
    env = twin.make_env(model, seed=0, config=control, time_limit_s=float("inf"))
    agent = DDPG(agent_config)
    link = Link(env, agent, control, config)
    started_s = {}  # version -> when the ECD started sending it
    start = link.ecd.sender.start

    def noting_start(version, params, fmt, now_s):
        started_s[version] = now_s
        start(version, params, fmt, now_s)

    link.ecd.sender.start = noting_start
    compute_s, transferring = [], []
    for _ in range(round(seconds / control.dt_s)):
        transferring.append(link.ecd.sender.transfer is not None)
        compute_s.append(link.step().compute_s)
    link.close()
    compute_s, transferring = np.array(compute_s), np.array(transferring)
    stats = link.bus.stats
    loads = np.array(stats.window_loads()[:-1])  # whole seconds only
    durations = [switched - begun for _, begun, switched in link.dsp.accepted]
    delays = [switched - started_s[version] for version, _, switched in link.dsp.accepted]
    if not (len(loads) and durations):
        raise InputError(
            f"{seconds:g} s are too short to measure: the figures need a whole second of bus "
            "traffic and a completed actor transfer"
        )
    return {
        "load_overall": stats.load(link.bus.now_s),
        "load_idle": float(loads.min()),
        "load_transfer": float(loads.max()),
        "transfers": len(durations),
        "transfer_s": (float(np.min(durations)), float(np.max(durations))),
        "delivery_s": f"mean {np.mean(delays):.3f}, max {np.max(delays):.3f}",
        "weights": link.dsp.receiver.counts | link.ecd.sender.counts,
        "rejected_sets": link.dsp.counters["rejected_sets"],
        "compute_us": {
            name: _summary(compute_s[mask])
            for name, mask in (
                ("all", slice(None)),
                ("idle", ~transferring),
                ("transfer", transferring),
            )
        },
        "overruns": link.dsp.counters["overruns"],
        "max_queued_frames": stats.max_queued,
        "step_frames_max_wait_us": 1e6 * max(stats.max_wait_s.get(i, 0.0) for i in _STEP_FRAME_IDS),
    }


def _summary(values: np.ndarray) -> str:
    us = 1e6 * values
    return f"mean {us.mean():.0f}, p99 {np.percentile(us, 99):.0f}, max {us.max():.0f} µs"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m twin.can.bench", description=__doc__)
    parser.add_argument("--model", default="long_rod")
    parser.add_argument(
        "--seconds", type=positive(float), default=60.0, help="simulated time per format"
    )
    parser.add_argument(
        "--config",
        default=recipes.DEFAULT,
        metavar="RECIPE",
        help=f"the run's recipe, named or a file (twin.train --config; default {recipes.DEFAULT})",
    )
    overrides.add_option(parser, "--agent", DDPGConfig, AGENT_SET_BY, "updates_per_step=4")
    args = parser.parse_args(argv)
    with user_errors_reported(parser):
        twin.models.load(args.model)  # its error before the timings
        recipe = recipes.named_or_read(args.config)
        try:
            agent_fields = recipe["agent"] | dict(args.agent)
            control = ControlConfig(**recipes.control_fields(recipe["control"], agent_fields))
            agent_config = DDPGConfig(**agent_fields, seed=0, obs_dim=control.obs_dim)
        except ValueError as error:
            parser.error(str(error))
        print(f"recipe {args.config}: the {control.observation} observation")
        print(headroom_line(headroom(agent_config, control), agent_config, control))
        for name, config in SETTINGS.items():
            result = measure(args.model, args.seconds, config, agent_config, control)
            print(f"{name}:")
            for name, value in result.items():
                print(f"  {name}: {value}")


if __name__ == "__main__":
    main()

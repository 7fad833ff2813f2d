"""Update speed of `agents.DDPG` beside the plain autograd implementation, in the same run.

    python -m agents.bench [--updates N] [--repeats R]

Both agents start from the same weights and the same memory (random transitions); each
figure is the best of R timings of N updates after a warm-up. Also times `act` (one
observation, numpy), one training step without an environment (`explore`, `memory.add`,
`update`), the agent's share of a training step, and the updates with TD3's parts, the
critics' layer normalisation, prioritised and mirrored replay and the smoothness penalty
(`VARIANTS`), whose cost a recipe with several updates per step pays. The memory holds
10,000 rows, about what a 3-minute run fills (prioritised replay's draw grows with the rows
held).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from collections.abc import Callable

import numpy as np

from agents.config import DDPGConfig
from agents.ddpg import DDPG
from agents.reference import AutogradDDPG

#: Options of DDPGConfig timed beside the baseline: TD3's parts alone and together, and the
#: critics' layer normalisation.
VARIANTS = {
    "twin_critics": {"twin_critics": True},
    "actor_delay=2": {"actor_delay": 2},
    "target_noise_sigma=0.2": {"target_noise_sigma": 0.2},
    "all three": {"twin_critics": True, "actor_delay": 2, "target_noise_sigma": 0.2},
    "critic_layer_norm": {"critic_layer_norm": True},
    "priority_exponent=0.6": {"priority_exponent": 0.6},
    "mirror_signs (--mirror)": {"mirror_signs": (-1, -1, 1, -1, -1, -1, -1, -1)},
    "actor_smoothness_penalty=0.1": {"actor_smoothness_penalty": 0.1},
}


def best_rate(run: Callable[[int], object], n: int, repeats: int) -> float:
    """Calls per second of run(k), k = 0..n-1: the best of `repeats` timings."""
    for k in range(min(n, 50)):
        run(k)
    best = 0.0
    for _ in range(repeats):
        start = time.perf_counter()
        for k in range(n):
            run(k)
        best = max(best, n / (time.perf_counter() - start))
    return best


def filled_agent(config: DDPGConfig) -> DDPG:
    """A fresh agent of ``config`` whose memory holds random transitions (up to 10,000)."""
    agent = DDPG(config)
    rng = np.random.default_rng(config.seed)
    for _ in range(min(config.memory_size, 10_000)):
        obs, next_obs = rng.uniform(-1, 1, (2, config.obs_dim))
        agent.memory.add(obs, rng.uniform(-1, 1, config.action_dim), -rng.random(), next_obs)
    return agent


def benchmark_updates(
    n: int = 2000, repeats: int = 3, config: DDPGConfig | None = None
) -> dict[str, float]:
    """Print and return updates/s of AutogradDDPG and DDPG, act() in µs, agent steps/s, and
    DDPG's updates/s with each of `VARIANTS` (under "option_updates_per_s")."""
    config = config if config is not None else DDPGConfig()
    agent = filled_agent(config)
    rng = np.random.default_rng(0)
    reference = AutogradDDPG(agent)
    obs = rng.uniform(-1, 1, config.obs_dim)

    def agent_step(k: int) -> None:
        action = agent.explore(obs, k)
        agent.memory.add(obs, action, -0.05, obs)
        agent.update(k)

    results = {
        "autograd_updates_per_s": best_rate(reference.update, n, repeats),
        "updates_per_s": best_rate(agent.update, n, repeats),
        "act_us": 1e6 / best_rate(lambda _: agent.act(obs), 20 * n, repeats),
        "agent_steps_per_s": best_rate(agent_step, n, repeats),
    }
    options = {
        name: best_rate(filled_agent(dataclasses.replace(config, **fields)).update, n, repeats)
        for name, fields in VARIANTS.items()
    }
    results["option_updates_per_s"] = options
    speed_up = results["updates_per_s"] / results["autograd_updates_per_s"]
    print(f"DDPG updates, batch {config.batch_size}, one thread, best of {repeats} x {n}:")
    print(f"  plain autograd (agents.reference)  {results['autograd_updates_per_s']:8.0f} /s")
    ours = results["updates_per_s"]
    print(f"  agents.DDPG                        {ours:8.0f} /s  x{speed_up:.2f}")
    print(f"  agents.DDPG.act, one observation   {results['act_us']:8.1f} µs")
    print(f"  explore + memory.add + update      {results['agent_steps_per_s']:8.0f} /s")
    print("  agents.DDPG with options:")
    for name, rate in options.items():
        print(f"    {name:<31}  {rate:8.0f} /s  x{rate / ours:.2f} of agents.DDPG")
    return results


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m agents.bench", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--updates", type=int, default=2000, help="updates per timing")
    parser.add_argument("--repeats", type=int, default=3, help="timings, the best counts")
    args = parser.parse_args(argv)
    for option in ("updates", "repeats"):  # agents do not import twin.cli: argparse's own error
        if getattr(args, option) < 1:
            parser.error(f"argument --{option}: must be an int > 0, got {getattr(args, option)}")
    benchmark_updates(args.updates, args.repeats)


if __name__ == "__main__":
    main()

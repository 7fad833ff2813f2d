"""DDPG for the CO3620 pendulum twin, after the report's Alg.: numpy in, numpy out.

The torch-free parts (config, noise, schedules, memory, the numpy actor and its loader) import
without torch, so a controller can run a saved actor where torch is not installed; `DDPG`
and the benchmark import torch when first used.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from agents.config import DDPGConfig
from agents.memory import ReplayMemory
from agents.noise import OUNoise
from agents.policy import NumpyActor, load_actor
from agents.schedule import LinearSchedule

if TYPE_CHECKING:
    from agents.bench import benchmark_updates
    from agents.ddpg import DDPG

__all__ = [
    "DDPG",
    "DDPGConfig",
    "LinearSchedule",
    "NumpyActor",
    "OUNoise",
    "ReplayMemory",
    "benchmark_updates",
    "load_actor",
]


def __getattr__(name: str) -> Any:
    if name == "DDPG":
        from agents.ddpg import DDPG

        return DDPG
    if name == "benchmark_updates":
        from agents.bench import benchmark_updates

        return benchmark_updates
    raise AttributeError(f"module 'agents' has no attribute {name!r}")

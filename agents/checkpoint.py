"""Safetensors checkpoints with the DDPGConfig as JSON metadata; checked on load. Torch-free.

Three kinds share one layout, each a superset of the one before, so that the actor can be read
from any of them:

- "actor": actor.{i}.weight / actor.{i}.bias (what the rig's controller needs),
- "agent": plus critic.* (and critic2.* with twin critics),
- "training-state": plus target_actor.*, target_critic.* (target_critic2.*), the Adam moments,
  the replay memory rows and, as JSON, the Adam step counts, memory index/size, RNG states and
  counters.

Files are written to a temporary file in the target directory and renamed over the target,
so a reader never sees a half-written checkpoint. Nothing is pickled.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from safetensors import SafetensorError, safe_open
from safetensors.numpy import save

from agents.config import DDPGConfig
from agents.dense import param_count, tensor_shapes
from agents.memory import DEMONSTRATION_MEMORY_SIZE, ReplayMemory

ACTOR = "actor"
AGENT = "agent"
TRAINING_STATE = "training-state"
_FORMAT_PREFIX = "co3620-agents/"


class CheckpointError(ValueError):
    """A file that is not a checkpoint of the kind asked for, or does not fit its config."""


@dataclass(frozen=True)
class Checkpoint:
    kind: str
    config: DDPGConfig
    tensors: dict[str, np.ndarray]
    state: dict[str, Any]


def critic_names(config: DDPGConfig) -> tuple[str, ...]:
    """The critics of an agent of `config`: critic, and critic2 with twin critics."""
    return ("critic", "critic2") if config.twin_critics else ("critic",)


def networks_by_name(config: DDPGConfig, actor, target_actor, critics, target_critics) -> dict:
    """The networks of an agent of `config` by their checkpoint names: actor, target_actor, and
    each of `critic_names` with its target_*."""
    networks = {"actor": actor, "target_actor": target_actor}
    for name, critic, target in zip(critic_names(config), critics, target_critics, strict=True):
        networks |= {name: critic, f"target_{name}": target}
    return networks


def expected_shapes(config: DDPGConfig, kind: str) -> dict[str, tuple[int, ...]]:
    """Every tensor name a checkpoint of `kind` holds, with its shape under `config`."""
    if kind not in (ACTOR, AGENT, TRAINING_STATE):
        raise ValueError(f"unknown checkpoint kind {kind!r}")
    shapes = tensor_shapes("actor", config.actor_sizes)
    critics = critic_names(config)
    if kind in (AGENT, TRAINING_STATE):
        for critic in critics:
            shapes |= tensor_shapes(critic, config.critic_sizes)
    if kind == TRAINING_STATE:
        shapes |= tensor_shapes("target_actor", config.actor_sizes)
        for critic in critics:
            shapes |= tensor_shapes(f"target_{critic}", config.critic_sizes)
        sizes_of = {"actor": config.actor_sizes} | dict.fromkeys(critics, config.critic_sizes)
        for net, sizes in sizes_of.items():
            shapes[f"adam.{net}.exp_avg"] = (param_count(sizes),)
            shapes[f"adam.{net}.exp_avg_sq"] = (param_count(sizes),)
        width = ReplayMemory.row_width(config.obs_dim, config.action_dim)
        shapes["memory.data"] = (config.memory_size, width)
        if config.priority_exponent > 0:
            shapes["memory.priorities"] = (config.memory_size,)
        if config.demonstration_rows > 0:
            shapes["demonstrations.data"] = (DEMONSTRATION_MEMORY_SIZE, width)
    return shapes


def write(
    path: str | os.PathLike[str],
    kind: str,
    config: DDPGConfig,
    tensors: dict[str, np.ndarray],
    state: dict[str, Any] | None = None,
) -> None:
    """Atomically write `tensors` (checked against `config`) and the metadata to `path`."""
    _check(
        f"writing {os.fspath(path)}",
        expected_shapes(config, kind),
        {n: t.shape for n, t in tensors.items()},
    )
    metadata = {"format": _FORMAT_PREFIX + kind, "config": config.to_json()}
    if state is not None:
        metadata["state"] = json.dumps(state)
    payload = save({name: np.ascontiguousarray(t) for name, t in tensors.items()}, metadata)
    target = Path(path)
    fd, tmp_name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as tmp:
            os.fchmod(tmp.fileno(), 0o644)  # mkstemp makes it 0600
            tmp.write(payload)
            tmp.flush()
            os.fsync(tmp.fileno())
        os.replace(tmp_name, target)
    except BaseException:
        Path(tmp_name).unlink(missing_ok=True)
        raise


def read(path: str | os.PathLike[str], kinds: tuple[str, ...]) -> Checkpoint:
    """Read a checkpoint of one of `kinds`; every tensor's name and shape must match its config.

    Raises CheckpointError naming the file and, for a mismatch, the tensor, the expected shape and
    the shape found.
    """
    where = os.fspath(path)
    try:
        with safe_open(where, framework="numpy") as file:
            metadata = file.metadata() or {}
            kind = metadata.get("format", "").removeprefix(_FORMAT_PREFIX)
            if kind not in kinds or "config" not in metadata:
                raise CheckpointError(
                    f"{where}: expected a checkpoint of kind {' or '.join(kinds)}, "
                    f"found format {metadata.get('format')!r}"
                )
            try:
                config = DDPGConfig.from_json(metadata["config"])
            except (ValueError, TypeError) as error:
                raise CheckpointError(f"{where}: invalid config metadata: {error}") from error
            found = {name: tuple(file.get_slice(name).get_shape()) for name in file.keys()}
            _check(where, expected_shapes(config, kind), found)
            tensors = {name: file.get_tensor(name) for name in found}
    except SafetensorError as error:
        raise CheckpointError(f"{where}: not a readable safetensors file ({error})") from error
    state = json.loads(metadata["state"]) if "state" in metadata else {}
    return Checkpoint(kind, config, tensors, state)


def _check(
    where: str, expected: dict[str, tuple[int, ...]], found: dict[str, tuple[int, ...]]
) -> None:
    for name, shape in expected.items():
        if name not in found:
            raise CheckpointError(f"{where}: tensor {name!r} of shape {shape} is missing")
        if tuple(found[name]) != shape:
            raise CheckpointError(
                f"{where}: tensor {name!r} has shape {tuple(found[name])}, expected {shape}"
            )
    unexpected = sorted(set(found) - set(expected))
    if unexpected:
        raise CheckpointError(f"{where}: unexpected tensors {unexpected}")

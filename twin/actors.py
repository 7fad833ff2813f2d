"""Trained actors by name or path: the ones shipped in ``models/policies/``, files, run folders.

A shipped actor is named by its file's stem (``long_rod``, ``short_rod``); any other is a
``.safetensors`` path (an actor, agent or training-state checkpoint of ``agents``). A
training run's folder stands for its ``agent.safetensors`` (actor and critic). A shipped
policy's agent, the actor with the critic it learned beside (``eval.ship``), lies in
``models/policies/agents/``: a fine-tuning run started from the policy's name starts from both.
"""

from __future__ import annotations

import json
from pathlib import Path

from twin.cli import InputError
from twin.config import OBSERVATIONS
from twin.models import MODELS_DIR

POLICIES_DIR = MODELS_DIR / "policies"
#: Where in POLICIES_DIR the shipped policies' agents (actor and critic) lie.
AGENTS_SUBDIR = "agents"
SHIPPED_AGENTS_DIR = POLICIES_DIR / AGENTS_SUBDIR


def shipped_policies() -> list[str]:
    return sorted(p.stem for p in POLICIES_DIR.glob("*.safetensors"))


def is_name(policy: str | Path) -> bool:
    """Whether ``policy`` names a shipped policy rather than giving a path: no folder, and not
    a ``.safetensors`` file."""
    path = Path(policy)
    return path.suffix != ".safetensors" and path.parent == Path(".")


def actor_file(policy: str | Path, *, also_allowed: str = "") -> Path:
    """The ``.safetensors`` file of an actor given by path or by a shipped actor's name; an
    unknown name is an error listing the shipped actors (and ``also_allowed``)."""
    path = Path(policy)
    if not is_name(policy):
        if not path.is_file():
            raise FileNotFoundError(f"policy file {str(policy)!r} does not exist")
        return path
    if (POLICIES_DIR / f"{policy}.safetensors").is_file():
        return POLICIES_DIR / f"{policy}.safetensors"
    raise InputError(
        f"unknown policy {str(policy)!r}; shipped actors: {', '.join(shipped_policies()) or '-'}"
        f"{also_allowed}; or a .safetensors path"
    )


def actor_or_run_file(source: str | Path) -> Path:
    """The checkpoint to start from: a run folder's ``agent.safetensors``, a shipped policy's
    agent where one was shipped, or ``actor_file``."""
    path = Path(source)
    shipped_agent = SHIPPED_AGENTS_DIR / f"{source}.safetensors"
    if is_name(source) and shipped_agent.is_file():
        return shipped_agent
    if path.is_dir():
        agent = path / "agent.safetensors"
        if not agent.is_file():
            raise InputError(f"{path} is not a finished training run: it has no agent.safetensors")
        return agent
    return actor_file(source, also_allowed="; a run folder")


def observation_taken_by(path: Path, obs_dim: int, preferred: str | None = None) -> str:
    """The twin's observation (``ControlConfig.observation``) an actor with ``obs_dim`` inputs
    takes; a checkpoint of another shape is the user's mistake, not a failure in the first
    step. Observations of the same width (``rod``, ``integral``) are told apart by
    ``preferred`` (what the caller's run or configuration names), else by the ``config.json``
    of the run folder the actor lies in, else the first of OBSERVATIONS is taken."""
    fitting = [name for name, width in OBSERVATIONS.items() if width == obs_dim]
    for candidate in (preferred, _run_observation(path)):
        if candidate in fitting:
            return candidate
    if fitting:
        return fitting[0]
    raise InputError(
        f"{path}: the actor takes {obs_dim} inputs; the twin's observations have "
        + ", ".join(f"{width} ({name})" for name, width in OBSERVATIONS.items())
    )


def _run_observation(path: Path) -> str | None:
    """The observation named in the ``config.json`` beside an actor file (a run's), else in
    the card of a shipped one (``<name>.json``, eval.ship), if any."""
    path = Path(path)
    for described_by in (path.parent / "config.json", path.with_suffix(".json")):
        try:
            return json.loads(described_by.read_text())["control"]["observation"]
        except (OSError, ValueError, KeyError, TypeError):
            continue
    return None


def check_fits_the_twin(
    path: Path, obs_dim: int, observation: str = "report", remedy: str | None = None
) -> None:
    """An actor with ``obs_dim`` inputs takes the twin's ``observation``, or the user erred:
    the error names the actor's own, and ``remedy`` (its ``{}`` that observation) if given."""
    own = observation_taken_by(path, obs_dim, observation)
    if own != observation:
        raise InputError(
            f"{path}: the actor takes {obs_dim} inputs, the {observation!r} observation has "
            f"{OBSERVATIONS[observation]} features; the actor's is {own!r}"
            + ("" if remedy is None else f": {remedy.format(own)}")
        )

"""Policies by name or path: trained actors (files, or shipped in models/policies/) and the
classical reference controllers of ``eval.reference``."""

from __future__ import annotations

from pathlib import Path

from agents.config import DDPGConfig
from agents.policy import load_actor
from twin.cli import InputError
from twin.models import MODELS_DIR
from twin.trial import Policy

POLICIES_DIR = MODELS_DIR / "policies"
#: The width of the twin's observation (eq. obs_design), the input an actor must take.
OBS_DIM = DDPGConfig().obs_dim


def shipped_policies() -> list[str]:
    return sorted(p.stem for p in POLICIES_DIR.glob("*.safetensors"))


def actor_file(policy: str | Path, *, also_allowed: str = "") -> Path:
    """The ``.safetensors`` file of an actor given by path or by a shipped actor's name; an
    unknown name is an error listing the shipped actors (and ``also_allowed``)."""
    path = Path(policy)
    if path.suffix == ".safetensors" or path.parent != Path("."):
        if not path.is_file():
            raise FileNotFoundError(f"policy file {str(policy)!r} does not exist")
        return path
    if (POLICIES_DIR / f"{policy}.safetensors").is_file():
        return POLICIES_DIR / f"{policy}.safetensors"
    raise InputError(
        f"unknown policy {str(policy)!r}; shipped actors: {', '.join(shipped_policies()) or '-'}"
        f"{also_allowed}; or a .safetensors path"
    )


def check_fits_the_twin(path: Path, obs_dim: int) -> None:
    """An actor for the twin takes its observation's features; a checkpoint of another shape is
    the user's mistake, not a failure in the first step."""
    if obs_dim != OBS_DIM:
        raise InputError(
            f"{path}: the actor takes {obs_dim} inputs; the twin's observation (eq. obs_design) "
            f"has {OBS_DIM} features"
        )


def make_policy(policy: str | Path, model: str | Path) -> Policy:
    """A fresh policy for ``model``: a safetensors path, a shipped actor, or a reference name."""
    from eval.reference import REFERENCE_CONTROLLERS

    if str(policy) in REFERENCE_CONTROLLERS:
        return REFERENCE_CONTROLLERS[str(policy)](model)
    path = actor_file(
        policy, also_allowed=f"; reference controllers: {', '.join(REFERENCE_CONTROLLERS)}"
    )
    actor = load_actor(path)
    check_fits_the_twin(path, actor.weights[0].shape[1])
    return actor

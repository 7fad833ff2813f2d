"""Policies by name or path: trained actors (files, or shipped in models/policies/) and the
classical reference controllers of ``eval.reference``."""

from __future__ import annotations

from pathlib import Path

from agents.config import DDPGConfig
from agents.policy import load_actor
from twin.actors import actor_file
from twin.cli import InputError
from twin.trial import Policy

#: The width of the twin's observation (eq. obs_design), the input an actor must take.
OBS_DIM = DDPGConfig().obs_dim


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

"""Policies by name or path: trained actors (files, or shipped in models/policies/) and the
classical reference controllers of ``eval.reference``."""

from __future__ import annotations

from pathlib import Path

from agents.policy import load_actor
from twin.actors import actor_file, check_fits_the_twin
from twin.trial import Policy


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

"""Policies by name or path: trained actors (files, or shipped in models/policies/) and the
classical reference controllers of ``eval.reference``."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from agents.policy import load_actor
from twin.actors import actor_file, observation_taken_by
from twin.config import ControlConfig
from twin.trial import Policy


def make_policy(policy: str | Path, model: str | Path) -> Policy:
    """A fresh policy for ``model``: a safetensors path, a shipped actor, or a reference name."""
    from eval.reference import REFERENCE_CONTROLLERS

    if str(policy) in REFERENCE_CONTROLLERS:
        return REFERENCE_CONTROLLERS[str(policy)](model)
    return _actor(policy)[0]


def control_for(policy: str | Path, control: ControlConfig = ControlConfig()) -> ControlConfig:
    """``control`` with the observation ``policy`` takes: an actor's by its inputs' width, the
    report's for the reference controllers."""
    from eval.reference import REFERENCE_CONTROLLERS

    observation = "report" if str(policy) in REFERENCE_CONTROLLERS else _actor(policy)[1]
    return dataclasses.replace(control, observation=observation)


def _actor(policy: str | Path) -> tuple[Policy, str]:
    """The actor of a file or shipped name and the observation it takes."""
    from eval.reference import REFERENCE_CONTROLLERS

    path = actor_file(
        policy, also_allowed=f"; reference controllers: {', '.join(REFERENCE_CONTROLLERS)}"
    )
    actor = load_actor(path)
    return actor, observation_taken_by(path, actor.weights[0].shape[1])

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
    return policy_and_control(policy, model)[0]


def policy_and_control(
    policy: str | Path, model: str | Path, control: ControlConfig = ControlConfig()
) -> tuple[Policy, ControlConfig]:
    """``make_policy`` and ``control`` with the observation the policy takes: an actor's by its
    inputs' width (``control``'s if it has that width), the report's for the reference
    controllers."""
    from eval.reference import REFERENCE_CONTROLLERS

    if str(policy) in REFERENCE_CONTROLLERS:
        reference = REFERENCE_CONTROLLERS[str(policy)](model)
        return reference, dataclasses.replace(control, observation="report")
    path = actor_file(
        policy, also_allowed=f"; reference controllers: {', '.join(REFERENCE_CONTROLLERS)}"
    )
    actor = load_actor(path)
    observation = observation_taken_by(path, actor.weights[0].shape[1], control.observation)
    return actor, dataclasses.replace(control, observation=observation)

"""Policies by name or path: trained actors (files, or shipped in models/policies/) and the
classical reference controllers of ``eval.reference``."""

from __future__ import annotations

from pathlib import Path

from agents.policy import load_actor
from twin.models import MODELS_DIR
from twin.trial import Policy

POLICIES_DIR = MODELS_DIR / "policies"


def shipped_policies() -> list[str]:
    return sorted(p.stem for p in POLICIES_DIR.glob("*.safetensors"))


def make_policy(policy: str | Path, model: str | Path) -> Policy:
    """A fresh policy for ``model``: a safetensors path, a shipped actor, or a reference name."""
    from eval.reference import REFERENCE_CONTROLLERS

    path = Path(policy)
    if path.suffix == ".safetensors" or path.parent != Path("."):
        if not path.is_file():
            raise FileNotFoundError(f"policy file {str(policy)!r} does not exist")
        return load_actor(path)
    if str(policy) in REFERENCE_CONTROLLERS:
        return REFERENCE_CONTROLLERS[str(policy)](model)
    if (POLICIES_DIR / f"{policy}.safetensors").is_file():
        return load_actor(POLICIES_DIR / f"{policy}.safetensors")
    raise ValueError(
        f"unknown policy {str(policy)!r}; shipped actors: {', '.join(shipped_policies()) or '-'}; "
        f"reference controllers: {', '.join(REFERENCE_CONTROLLERS)}; or a .safetensors path"
    )

"""Swing-up regression: the shipped actors still swing their rods up fast and hold them.

Bounds are the measured swing-up times plus a small margin (MuJoCo 4.0.1; the metrics on record
are in models/policies/<name>.json). The reference controller's bounds are in test_reference.
"""

import json

import pytest

from eval.rollout import rollout
from twin.actors import POLICIES_DIR

TRIAL_S = 20.0
SWING_UP_BOUND_S = {
    "long_rod": 3.0,  # measured 2.74 s
    "short_rod": 2.0,  # measured 1.74 s
}


@pytest.mark.parametrize("name", sorted(SWING_UP_BOUND_S))
def test_shipped_policy_swings_up_and_holds(name):
    _, metrics = rollout(name, name, seconds=TRIAL_S)
    assert metrics["held"], metrics
    assert metrics["swing_up_time_s"] <= SWING_UP_BOUND_S[name]
    assert metrics["hard_limit_hits"] == 0


@pytest.mark.parametrize("name", sorted(SWING_UP_BOUND_S))
def test_shipped_policy_card_names_its_command_and_metrics(name):
    card = json.loads((POLICIES_DIR / f"{name}.json").read_text())
    assert card["command"].startswith(
        f"python -m twin.train --config report --model {name} --seed "
    )
    assert card["metrics"]["held"]
    assert (POLICIES_DIR / f"{name}.safetensors").stat().st_size < 100_000

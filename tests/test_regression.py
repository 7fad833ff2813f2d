"""Swing-up regression: the shipped actors still swing their rods up fast and hold them, on
their rods and on rigs at the corners of the default uncertainty box.

Bounds are the measured swing-up times plus a small margin (MuJoCo 4.0.1; the metrics on record
are in models/policies/<name>.json). The reference controller's bounds are in test_reference.
"""

import json

import pytest

from eval.robustness import rig_trial
from eval.rollout import rollout
from twin import boxes
from twin.actors import POLICIES_DIR

TRIAL_S = 20.0
SWING_UP_BOUND_S = {
    "long_rod": 3.1,  # measured 2.82 s
    "short_rod": 2.0,  # measured 1.74 s
}
#: The recipe each shipped policy was trained with (its card's command).
RECIPES = {"long_rod": "robust", "short_rod": "report"}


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
        f"python -m twin.train --config {RECIPES[name]} --model {name} --seed "
    )
    assert card["metrics"]["held"]
    assert (POLICIES_DIR / f"{name}.safetensors").stat().st_size < 100_000


#: Rigs at corners of the default box (twin.boxes): the ends that make swinging up and holding
#: hardest together, one story each.
CORNERS = {
    "slow, late and weak drive": dict(
        servo_time_constant_s="high", servo_delay_s="high", servo_force_limit_n="low"
    ),
    "weight out and heavy, worn bearing": dict(
        rod_length_m="high", bob_mass_kg="high", hinge_damping_nms="high", hinge_friction_nm="high"
    ),
    "weight in and light, new bearing, light cart": dict(
        rod_length_m="low", bob_mass_kg="low", hinge_damping_nms="low", cart_mass_kg="low"
    ),
    "encoder zero off, late drive": dict(theta_offset_rad="high", servo_delay_s="high"),
}
#: The shipped policies and the rods they are for.
ROBUST = [("long_rod", "long_rod"), ("short_rod", "short_rod")]


@pytest.mark.parametrize("corner", sorted(CORNERS))
@pytest.mark.parametrize(("policy", "model"), ROBUST)
def test_shipped_policy_holds_on_a_corner_of_the_default_box(policy, model, corner):
    rig = boxes.corner(boxes.DEFAULT, model, **CORNERS[corner])
    metrics = rig_trial(policy, model, rig, seconds=TRIAL_S)
    assert metrics["held"], (rig, metrics)
    assert metrics["hard_limit_hits"] == 0

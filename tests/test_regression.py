"""Swing-up regression: the shipped actors still swing their rods up fast and hold them, on
their rods and on rigs at the corners of the default uncertainty box; ``any_rod`` on both.

Bounds are the measured swing-up times plus a small margin (MuJoCo 4.0.1; the metrics on record
are in models/policies/<name>.json). The reference controller's bounds are in test_reference.
"""

import dataclasses
import json

import numpy as np
import pytest

import twin
from agents.policy import NumpyActor
from eval.metrics import trial_metrics
from eval.policies import make_policy, policy_and_control
from eval.robustness import rig_trial
from eval.rollout import rollout
from eval.study import to_x_ref_after_swing_up_s
from twin import boxes
from twin.actors import POLICIES_DIR
from twin.can.protocol import Format
from twin.can.weights import image_params, weight_image
from twin.config import ControlConfig
from twin.trial import run_trial
from twin.x_ref import X_REF_STEP, X_REF_STEP_TRIAL_S

TRIAL_S = 20.0
#: (policy, rod): the swing-up time bound [s].
SWING_UP_BOUND_S = {
    ("long_rod", "long_rod"): 3.1,  # measured 2.82 s
    ("short_rod", "short_rod"): 2.0,  # measured 1.74 s
    ("any_rod", "long_rod"): 3.9,  # measured 3.56 s
    ("any_rod", "short_rod"): 2.8,  # measured 2.54 s
    ("long_rod_tracking", "long_rod"): 2.9,  # measured 2.64 s
    ("short_rod_tracking", "short_rod"): 1.3,  # measured 1.08 s
}
#: The start of each shipped policy's card command: its recipe and the model it trained on.
COMMANDS = {
    "long_rod": "python -m twin.train --config robust --model long_rod --seed ",
    "short_rod": "python -m twin.train --config report --model short_rod --seed ",
    "any_rod": "python -m twin.train --config report --model long_rod --seed ",
    "long_rod_tracking": (
        "python -m twin.train --config validated_tracking --model long_rod --seed "
    ),
    "short_rod_tracking": (
        "python -m twin.train --config validated_tracking --model short_rod --seed "
    ),
}
#: The tracking policies (issue 13): bounds on what they do beyond swinging up (measured
#: values in the comments): RMS |x − x_ref| upright, the time from swing-up to within ±1 cm of
#: x_ref, and the settling time of eval.study's 0.1 m x_ref step; neither uses a safeguard.
TRACKING_BOUNDS = {
    "long_rod_tracking": {
        "rms_x_error_m": 0.004,  # 0.19 cm
        "to_x_ref_after_swing_up_s": 1.0,  # 0.32 s
        "step_settling_time_s": 2.2,  # 1.72 s
    },
    "short_rod_tracking": {
        "rms_x_error_m": 0.007,  # 0.53 cm
        "to_x_ref_after_swing_up_s": 1.0,  # 0.34 s
        "step_settling_time_s": 1.0,  # 0.58 s
    },
}


@pytest.mark.parametrize(("policy", "model"), sorted(SWING_UP_BOUND_S))
def test_shipped_policy_swings_up_and_holds(policy, model):
    _, metrics = rollout(policy, model, seconds=TRIAL_S)
    assert metrics["held"], metrics
    assert metrics["swing_up_time_s"] <= SWING_UP_BOUND_S[policy, model]
    assert metrics["hard_limit_hits"] == 0


@pytest.mark.parametrize(("policy", "model"), sorted(SWING_UP_BOUND_S))
def test_shipped_policy_sent_as_an_int8_set_still_swings_up_and_holds(policy, model):
    """The DSP runs the int8 sets while training: rounding costs a policy no swing-up."""
    actor, control = policy_and_control(policy, model)
    pairs = zip(actor.weights, actor.biases, strict=True)
    flat = np.concatenate([p.ravel() for pair in pairs for p in pair])
    held = image_params(weight_image(flat, Format.INT8), Format.INT8)
    assert 0 < np.abs(held - flat).max() < 0.02
    sizes = [actor.weights[0].shape[1], *(w.shape[0] for w in actor.weights)]
    rounded = NumpyActor.from_flat(held, sizes, actor.leaky_alpha, actor.output_bound)
    env = twin.make_env(model, config=control, time_limit_s=float("inf"))
    metrics = trial_metrics(run_trial(env, rounded, TRIAL_S))
    assert metrics["held"], metrics
    assert metrics["swing_up_time_s"] <= SWING_UP_BOUND_S[policy, model]


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_shipped_policy_card_names_its_command_and_metrics(name):
    card = json.loads((POLICIES_DIR / f"{name}.json").read_text())
    assert card["command"].startswith(COMMANDS[name])
    assert card["metrics"]["held"]
    assert all(metrics["held"] for metrics in card.get("metrics_also_on", {}).values())
    assert (POLICIES_DIR / f"{name}.safetensors").stat().st_size < 100_000


def test_the_any_rod_card_names_the_rod_observation_and_both_rods():
    card = json.loads((POLICIES_DIR / "any_rod.json").read_text())
    assert "--randomize any_rod --control observation=rod" in card["command"]
    assert set(card["metrics_also_on"]) == {"short_rod"}


def test_any_rod_told_the_other_rod_does_not_hold():
    """The stated rod length is what lets one policy serve both rods: stated wrong, it fails."""
    env = twin.make_env(
        "short_rod",
        config=ControlConfig(observation="rod"),
        time_limit_s=float("inf"),
        stated_rod_length_m=twin.models.ROD_POSITIONS_M[1],
    )
    assert not trial_metrics(run_trial(env, make_policy("any_rod", "short_rod"), TRIAL_S))["held"]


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
ROBUST = sorted(SWING_UP_BOUND_S)


@pytest.mark.parametrize("corner", sorted(CORNERS))
@pytest.mark.parametrize(("policy", "model"), ROBUST)
def test_shipped_policy_holds_on_a_corner_of_the_default_box(policy, model, corner):
    rig = boxes.corner(boxes.DEFAULT, model, **CORNERS[corner])
    metrics = rig_trial(policy, model, rig, seconds=TRIAL_S)
    assert metrics["held"], (rig, metrics)
    assert metrics["hard_limit_hits"] == 0


@pytest.mark.parametrize("policy", sorted(TRACKING_BOUNDS))
def test_shipped_tracking_policy_holds_x_ref_and_needs_no_safeguard(policy):
    bounds, model = TRACKING_BOUNDS[policy], policy.removesuffix("_tracking")
    control = policy_and_control(policy, model)[1]
    assert control.observation == "integral"  # told by its card
    for safeguards in (True, False):
        on = dataclasses.replace(control, safeguards=safeguards)
        _, metrics = rollout(policy, model, seconds=TRIAL_S, control=on)
        assert metrics["held"] and metrics["hard_limit_hits"] == 0, metrics
        used = [guard["activations"] for guard in metrics["safeguards"].values()]
        assert used == [0, 0], metrics["safeguards"]
        assert metrics["rms_x_error_m"] <= bounds["rms_x_error_m"]
        after_s = to_x_ref_after_swing_up_s(metrics)
        assert after_s is not None and after_s <= bounds["to_x_ref_after_swing_up_s"]
    _, stepped = rollout(
        policy, model, seconds=X_REF_STEP_TRIAL_S, x_ref_m=X_REF_STEP, control=control
    )
    (step,) = stepped["x_ref_steps"]
    assert step["pole_up"] and step["settling_time_s"] <= bounds["step_settling_time_s"], step

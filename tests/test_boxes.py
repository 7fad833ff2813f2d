"""Uncertainty boxes: seeded draws within the ranges, the named boxes, a fitted box."""

import json

import numpy as np
import pytest

from twin import boxes, models
from twin.cli import InputError


def test_the_same_seed_draws_the_same_rigs_and_another_seed_others():
    def rigs(seed):
        rng = np.random.default_rng(seed)
        return [boxes.sample(boxes.DEFAULT, "long_rod", rng) for _ in range(3)]

    assert rigs(4) == rigs(4)
    assert rigs(4) != rigs(5)


@pytest.mark.parametrize("name", ["default", "wide", "any_rod"])
def test_draws_lie_in_the_box_around_the_models_values(name):
    box = boxes.box(name)
    nominal = boxes.model_values("short_rod")
    rng = np.random.default_rng(0)
    draws = [boxes.draw(box, "short_rod", rng) for _ in range(200)]
    for r in box.ranges:
        values = np.array([d[r.parameter] for d in draws])
        value = nominal[r.parameter]
        u = (
            values / value
            if r.kind == "factor"
            else values - value
            if r.kind == "shift"
            else values
        )
        assert np.all((u >= r.low - 1e-12) & (u <= r.high + 1e-12)), r.parameter
        assert u.max() - u.min() > 0.8 * (r.high - r.low), r.parameter  # spread over it
        assert r.why, r.parameter


def test_the_any_rod_box_spans_both_rods_default_boxes_and_is_the_default_otherwise():
    lengths = {r.parameter: r for r in boxes.ANY_ROD.ranges}["rod_length_m"]
    for model in ("long_rod", "short_rod"):
        nominal = boxes.model_values(model)["rod_length_m"]
        assert lengths.low <= 0.95 * nominal and 1.05 * nominal <= lengths.high
    assert boxes.ANY_ROD.ranges[1:] == boxes.DEFAULT.ranges[1:]
    assert boxes.ANY_ROD.parameters == boxes.DEFAULT.parameters


def test_a_drawn_time_constant_sets_kv_at_the_models_kp():
    values = {"servo_time_constant_s": 0.04, "servo_delay_s": 0.01}
    params = boxes.variant_params("long_rod", values)
    assert params == {"servo_kv": pytest.approx(320.0), "servo_delay_s": 0.01}
    servo = models.variant("long_rod", **params).actuator("cart_servo")
    assert -servo.biasprm[2] / servo.gainprm[0] == pytest.approx(0.04)


def test_the_fitted_box_ranges_over_three_sigma_of_identifys_fit(tmp_path):
    fit = {
        "values": {"rod_length_m": 0.3, "hinge_damping_nms": 0.001},
        "sigmas": {"rod_length_m": 0.002, "hinge_damping_nms": 0.001},
    }
    (tmp_path / "identify.json").write_text(json.dumps({"fit": fit}))
    box = boxes.box(f"fitted:{tmp_path}")
    ranges = {r.parameter: r for r in box.ranges}
    assert (ranges["rod_length_m"].low, ranges["rod_length_m"].high) == pytest.approx(
        (0.294, 0.306)
    )
    assert ranges["hinge_damping_nms"].low == 0.0  # clipped to identify's bound
    assert ranges["servo_delay_s"] == boxes.DEFAULT.ranges[7]  # not fitted: the default's
    assert box.parameters == boxes.DEFAULT.parameters


def test_an_unknown_box_or_a_foreign_report_is_a_clear_error(tmp_path):
    with pytest.raises(InputError, match="unknown box 'narrow'; known: default, wide, any_rod"):
        boxes.box("narrow")
    (tmp_path / "identify.json").write_text('{"model": "long_rod"}')
    with pytest.raises(InputError, match="is not a twin.identify report"):
        boxes.box(f"fitted:{tmp_path / 'identify.json'}")
    with pytest.raises(FileNotFoundError):
        boxes.box(f"fitted:{tmp_path / 'gone.json'}")


def test_a_corner_sets_the_named_ends_and_leaves_the_rest():
    nominal = boxes.model_values("long_rod")
    rig = boxes.corner(boxes.DEFAULT, "long_rod", rod_length_m="high", servo_delay_s="high")
    assert rig == {
        "rod_length_m": pytest.approx(1.05 * nominal["rod_length_m"]),
        "servo_delay_s": 0.015,
    }
    low = boxes.corner(boxes.DEFAULT, "long_rod", theta_offset_rad="low")
    assert low["theta_offset_rad"] == pytest.approx(nominal["theta_offset_rad"] - 0.01)
    with pytest.raises(ValueError, match="unknown"):
        boxes.corner(boxes.DEFAULT, "long_rod", rod_length_m="middle")
    with pytest.raises(ValueError, match="unknown"):
        boxes.corner(boxes.DEFAULT, "long_rod", servo_kp="low")

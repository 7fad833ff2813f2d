"""The rig models: names, errors, variants, and the servo and bearing figures of models/README."""

import math

import mujoco
import numpy as np
import pytest

from twin import models
from twin.cli import InputError
from twin.environment import make_physics

# Speed-loop figures documented in models/README.md (measured with twin.models defaults).
SERVO_T63_RANGE_S = (0.020, 0.030)  # measured 0.025 s, both rods
# Peak acceleration of a 0 -> 0.5 m/s step (measured 20.0 m/s², both rods); the 25 N force limit
# allows 21.5 m/s² on cart and weight.
ACCELERATION_RANGE_M_S2 = (15.0, 25.0)
# The cart held at v* = 0 while the pole spins at ω_safe+ = 6π (measured 4.9 mm long rod; a
# 14 N limit let the long rod's pull of m ω² l ≈ 31 N drag the cart 14 cm).
HELD_EXCURSION_M = 0.01
# Free-swing decay from 90° with the servo holding v* = 0 (measured 1.97 % / 4.92 % per period).
DECAY_PER_PERIOD_RANGE = {"long_rod": (0.015, 0.025), "short_rod": (0.04, 0.06)}


def test_known_models_and_unknown_name():
    assert {"long_rod", "short_rod"} <= set(models.known_models())
    with pytest.raises(ValueError, match=r"unknown model 'medium_rod'.*long_rod, short_rod"):
        models.load("medium_rod")
    with pytest.raises(ValueError, match="unknown model"):
        models.load("co3620_rig")  # the shared part is not a model


def test_load_by_name_and_by_path():
    by_name = models.load("short_rod")
    by_path = models.load(models.MODELS_DIR / "short_rod.xml")
    assert by_name.nq == by_path.nq == 2
    assert by_name.opt.timestep == pytest.approx(0.001)


def test_missing_file_and_malformed_mjcf(tmp_path):
    with pytest.raises(FileNotFoundError, match="nowhere.xml"):
        models.load(tmp_path / "nowhere.xml")
    broken = tmp_path / "broken.xml"
    broken.write_text("<mujoco><worldbody><body></mujoco>")
    with pytest.raises(ValueError, match=r"malformed MJCF in .*broken.xml"):
        models.load(broken)
    no_servo = tmp_path / "no_servo.xml"
    no_servo.write_text(
        "<mujoco><worldbody><body><joint name='cart_slide' type='slide'/><geom size='.1'/>"
        "<body><joint name='pole_hinge'/><geom size='.1'/></body></body></worldbody></mujoco>"
    )
    with pytest.raises(
        InputError, match=r"not a rig model: it has no actuator 'cart_servo'; no body"
    ):
        models.load(no_servo)
    with pytest.raises(InputError, match="is not an MJCF model: a model is an .xml file"):
        models.load(tmp_path)
    unbuildable = tmp_path / "unbuildable.xml"
    unbuildable.write_text(
        models.spec("long_rod").to_xml().replace('<geom name="bob"', '<geom name="bob" mesh="none"')
    )
    with pytest.raises(InputError, match=r"unbuildable.xml' does not compile: .*mesh 'none'"):
        models.load(unbuildable)


def test_plant_parameters_of_the_table():
    for name, length_m in (("long_rod", 0.29), ("short_rod", 0.135)):
        model = models.load(name)
        assert model.body("cart").mass[0] == pytest.approx(0.865)  # m_cart
        assert model.geom("bob").pos[2] == pytest.approx(length_m)  # l
        assert model.body("pole").mass[0] == pytest.approx(0.3, abs=0.002)  # m_rod, rod ~1 g


def test_variant_changes_physical_parameters():
    model = models.variant(
        "long_rod",
        rod_length_m=0.2,
        bob_mass_kg=0.5,
        cart_mass_kg=1.0,
        hinge_damping_nms=0.01,
        hinge_friction_nm=0.02,
        servo_kp=5000,
        servo_kv=100,
        servo_force_limit_n=9,
    )
    assert model.geom("bob").pos[2] == pytest.approx(0.2)
    assert model.body("pole").mass[0] == pytest.approx(0.501)  # weight + 1 g rod
    assert model.body("cart").mass[0] == pytest.approx(1.0)
    hinge = model.joint("pole_hinge").dofadr[0]
    assert model.dof_damping[hinge] == pytest.approx(0.01)
    assert model.dof_frictionloss[hinge] == pytest.approx(0.02)
    servo = model.actuator("cart_servo")
    assert servo.gainprm[0] == 5000 and servo.biasprm[1] == -5000 and servo.biasprm[2] == -100
    assert list(servo.forcerange) == [-9, 9]
    with pytest.raises(ValueError, match="unknown model parameter"):
        models.variant("long_rod", rod_length=0.2)
    with pytest.raises(ValueError, match="must be a number >= 0"):
        models.variant("long_rod", bob_mass_kg=float("nan"))


def test_a_written_variant_loads_and_varies_as_the_model_it_came_from(tmp_path):
    changed = {"rod_length_m": 0.31, "hinge_damping_nms": 0.001, "servo_delay_s": 0.01}
    path = models.write_variant("long_rod", changed, tmp_path / "rig.xml", "a test rig")
    assert models.spec(path).text("origin").data == "a test rig"
    for again in ({}, {"rod_length_m": 0.28, "bob_mass_kg": 0.33}):
        written, direct = (
            models.variant(path, **again),
            models.variant("long_rod", **changed | again),
        )
        for field in (
            "geom_size",
            "geom_pos",
            "body_mass",
            "body_inertia",
            "body_ipos",
            "dof_damping",
        ):
            np.testing.assert_allclose(getattr(written, field), getattr(direct, field), atol=1e-12)


def test_theta_offset_is_a_signed_custom_numeric(tmp_path):
    assert models.theta_offset_rad(models.load("long_rod")) == 0.0
    assert models.theta_offset_rad(models.variant("long_rod", theta_offset_rad=-0.02)) == -0.02
    offset_model = tmp_path / "offset.xml"
    offset_model.write_text(models.spec("long_rod", theta_offset_rad=0.01).to_xml())
    assert models.theta_offset_rad(models.load(offset_model)) == pytest.approx(0.01)
    replaced = models.variant(offset_model, theta_offset_rad=0.03)
    assert replaced.nnumeric == 1
    assert models.theta_offset_rad(replaced) == pytest.approx(0.03)
    with pytest.raises(ValueError, match="theta_offset_rad must be a finite number"):
        models.variant("long_rod", theta_offset_rad=float("inf"))


def _step_response(model):
    data = mujoco.MjData(model)
    data.qpos[1] = math.pi
    data.ctrl[0] = 0.5
    v, a = [], []
    for _ in range(300):
        mujoco.mj_step(model, data)
        v.append(data.qvel[0])
        a.append(data.qacc[0])
    return np.array(v), np.array(a)


@pytest.mark.parametrize("name", ["long_rod", "short_rod"])
def test_speed_loop_time_constant_and_acceleration_limit(name):
    model = models.load(name)
    v, a = _step_response(model)
    t63_s = (np.argmax(v >= 0.63 * 0.5) + 1) * model.opt.timestep
    assert SERVO_T63_RANGE_S[0] <= t63_s <= SERVO_T63_RANGE_S[1]
    assert v[-1] == pytest.approx(0.5, abs=1e-3)  # integral action: no steady-state error
    assert v.max() < 0.5 * 1.05
    assert ACCELERATION_RANGE_M_S2[0] <= np.abs(a).max() <= ACCELERATION_RANGE_M_S2[1]


@pytest.mark.parametrize("name", ["long_rod", "short_rod"])
def test_servo_holds_the_cart_against_a_spinning_pole(name):
    model = models.load(name)
    data = mujoco.MjData(model)
    data.qpos[1] = math.pi
    data.qvel[1] = 6 * math.pi
    excursion = 0.0
    for _ in range(3000):
        mujoco.mj_step(model, data)
        excursion = max(excursion, abs(data.qpos[0]))
    assert excursion < HELD_EXCURSION_M


def free_swing_rad(model, start_rad: float, steps: int) -> np.ndarray:
    """The pole's signed angle from hanging over ``steps`` physics steps of a free swing let go
    ``start_rad`` from hanging, the servo holding v* = 0."""
    data = mujoco.MjData(model)
    data.qpos[1] = math.pi - start_rad
    deviation = []
    for _ in range(steps):
        mujoco.mj_step(model, data)
        deviation.append(math.remainder(data.qpos[1] - math.pi, 2 * math.pi))
    return np.array(deviation)


def free_swing_decay_per_period(model, periods=10):
    """Mean relative loss of amplitude per period of a free swing from 90°, servo at v* = 0."""
    d = np.abs(free_swing_rad(model, math.pi / 2, 20000))
    peaks = d[1:-1][(d[1:-1] >= d[:-2]) & (d[1:-1] > d[2:])][::2]
    return 1 - np.mean(peaks[1 : periods + 1] / peaks[:periods])


@pytest.mark.parametrize("name", ["long_rod", "short_rod"])
def test_free_swing_decays_visibly_over_twenty_periods(name):
    decay = free_swing_decay_per_period(models.load(name))
    low, high = DECAY_PER_PERIOD_RANGE[name]
    assert low <= decay <= high
    frictionless = models.variant(name, hinge_damping_nms=0.0, hinge_friction_nm=0.0)
    # The stiff PI servo alone barely damps (measured 0.27 % / 0.74 % per period; a P-type
    # velocity actuator took 14 % / 23 %, recipe-findings §5).
    assert free_swing_decay_per_period(frictionless) < 0.01


@pytest.mark.parametrize("name, length_m", [("long_rod", 0.29), ("short_rod", 0.135)])
def test_the_swing_frequency_is_the_twins_small_swing_frequency(name, length_m):
    omega0_rad_s = make_physics(name).swing_frequency_rad_s()
    assert omega0_rad_s == pytest.approx(math.sqrt(9.81 / length_m))
    model = models.variant(name, hinge_damping_nms=0.0, hinge_friction_nm=0.0)
    deviation = free_swing_rad(model, 0.05, 5000)
    crossings = np.flatnonzero(np.diff(np.sign(deviation)) > 0) * model.opt.timestep
    period_s = np.mean(np.diff(crossings))
    assert 2 * math.pi / period_s == pytest.approx(omega0_rad_s, rel=0.005)


def test_end_stops_hold_the_cart_just_beyond_x_max():
    model = models.load("long_rod")
    data = mujoco.MjData(model)
    data.qpos[1] = math.pi
    data.act[0] = 0.3  # a reference beyond the end stop
    for _ in range(2000):
        mujoco.mj_step(model, data)
    assert 0.2 < data.qpos[0] < 0.225

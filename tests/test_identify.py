"""System identification from synthetic recordings: recovery, the fitted model, the command.

Tolerances (the synthetic rig has σ 0.05 mm / 0.5 mrad encoder noise before quantisation):
all seven parameters from the full identification experiment — bearing damping and Coulomb
friction ±5 %, servo time constant ±3 %, force limit ±5 %, rod length ±0.5 mm, θ offset
±1 mrad, latency ±0.5 ms; three of them from a 15 s experiment — rod length ±0.5 mm, θ offset
±2 mrad, damping ±15 %. Every start must get there, not only the best.
"""

import json

import mujoco
import numpy as np
import pytest

import twin
from eval.make_recording import SyntheticRig, make_recording, true_parameters
from twin import identify, models
from twin.can.bus_log import read_recording
from twin.excitation import Excitation
from twin.replay import load_plant, replay_error, replay_open_loop

SHORT = Excitation(pulse_pause_s=1.5, chirp_s=6.0, decay_s=4.0)
FULL_TOLERANCES = {
    "hinge_damping_nms": ("relative", 0.05),
    "hinge_friction_nm": ("relative", 0.05),
    "servo_time_constant_s": ("relative", 0.03),
    "servo_force_limit_n": ("relative", 0.05),
    "rod_length_m": ("absolute", 5e-4),
    "theta_offset_rad": ("absolute", 1e-3),
    "servo_delay_s": ("absolute", 5e-4),
}
SHORT_TOLERANCES = {
    "rod_length_m": ("absolute", 5e-4),
    "theta_offset_rad": ("absolute", 2e-3),
    "hinge_damping_nms": ("relative", 0.15),
}


def seconds(excitation: Excitation) -> float:
    return len(excitation.commands(0.02)) * 0.02


def synthetic(tmp_path, parameters: dict, excitation: Excitation, seed: int = 0):
    path = tmp_path / f"synthetic-seed{seed}.blf"
    rig = SyntheticRig(parameters=parameters, seed=seed)
    make_recording(rig, [path], seconds=seconds(excitation), excitation=excitation, epoch_s=0.0)
    return path


def assert_recovered(values: dict, truth: dict, tolerances: dict) -> None:
    for name, (kind, tolerance) in tolerances.items():
        allowed = tolerance * abs(truth[name]) if kind == "relative" else tolerance
        assert abs(values[name] - truth[name]) <= allowed, (name, values[name], truth[name])


@pytest.fixture(scope="module")
def three_differences():
    """The model but for the rod length, the θ offset and the bearing damping."""
    return true_parameters("long_rod", nominal=True) | {
        "rod_length_m": 0.30,
        "theta_offset_rad": 0.01,
        "hinge_damping_nms": 0.0006,
    }


def test_a_reduced_fit_recovers_its_parameters_from_two_starts(tmp_path, three_differences):
    recording = read_recording(synthetic(tmp_path, three_differences, SHORT))
    config = identify.FitConfig(parameters=tuple(SHORT_TOLERANCES), starts=2, seed=1)
    result = identify.fit([recording], "long_rod", config)
    assert len(result.starts) == 2
    assert result.starts[1]["initial"] != result.starts[0]["initial"]
    for start in result.starts:
        assert_recovered(start["final"], three_differences, SHORT_TOLERANCES)
    before = replay_error(recording, replay_open_loop(recording, load_plant("long_rod")))
    plant = identify.plant_for("long_rod", result.values)
    after = replay_error(recording, replay_open_loop(recording, plant))
    assert after.theta_rms_rad < before.theta_rms_rad / 10
    assert all(0 < result.sigmas[n] < 0.1 * identify.PARAMETERS[n].scale for n in result.sigmas)


def test_the_fitted_model_loads_trains_and_keeps_every_value(tmp_path):
    values = true_parameters("long_rod")
    path = identify.write_model("long_rod", values, tmp_path / "fitted.xml", ["run.blf"])
    assert "<include" not in path.read_text()
    read_back = identify.nominal_values(path)
    for name, value in values.items():
        assert read_back[name] == pytest.approx(value, rel=1e-9, abs=1e-12), name
    assert load_plant(path).theta_offset_rad == pytest.approx(values["theta_offset_rad"])
    env = twin.make_env(path)
    env.reset()
    # Training in the fitted model sees the rig's θ offset.
    assert env.task.encoders.theta_offset_rad == pytest.approx(values["theta_offset_rad"])
    assert env.step([0.5]).observation["true_state"].shape == (4,)
    assert models.load(path).actuator_delay[0] == pytest.approx(values["servo_delay_s"])


def test_the_recordings_true_rig_is_written_as_a_model(tmp_path):
    from eval import make_recording as tool

    tool.main(["--seconds", "0.5", "--formats", "log", "--out", str(tmp_path)])
    (rig,) = tmp_path.glob("*-rig.xml")
    assert rig.name == "synthetic-long_rod-identification-seed0-rig.xml"
    read_back = identify.nominal_values(rig)
    for name, value in true_parameters("long_rod").items():
        assert read_back[name] == pytest.approx(value, rel=1e-9, abs=1e-12), name


def test_the_models_own_values_give_the_model():
    nominal = identify.nominal_values("long_rod")
    same, original = (
        models.variant("long_rod", **identify.model_params("long_rod", nominal)),
        (models.load("long_rod")),
    )
    for field in ("actuator_gainprm", "actuator_biasprm", "dof_damping", "dof_frictionloss"):
        np.testing.assert_array_equal(getattr(same, field), getattr(original, field), err_msg=field)
    a, b = (mujoco.MjData(m) for m in (same, original))
    for m, d in ((same, a), (original, b)):
        d.ctrl[0] = 0.3
        mujoco.mj_step(m, d, nstep=200)
    np.testing.assert_array_equal(a.qpos, b.qpos)


def test_the_excitation_keeps_the_cart_on_the_rail():
    commands = Excitation().commands(0.02)
    assert np.abs(commands).max() <= 0.5
    assert np.abs(np.cumsum(commands) * 0.02).max() < 0.1  # the cart's travel [m]
    assert (commands[-int(20.0 / 0.02) :] == 0).all()  # the free decay


def test_bad_fit_configurations_are_refused():
    with pytest.raises(ValueError, match="unknown or no parameters"):
        identify.FitConfig(parameters=("rod_mass",))
    with pytest.raises(ValueError, match="starts"):
        identify.FitConfig(starts=0)


def test_the_command_writes_model_and_report(tmp_path, three_differences):
    recording = synthetic(tmp_path, three_differences, SHORT, seed=2)
    out, report_dir = tmp_path / "fitted_short.xml", tmp_path / "report"
    args = [
        str(recording),
        "--model",
        "long_rod",
        "--out",
        str(out),
        "--report-dir",
        str(report_dir),
    ]
    summary = identify.main(
        args + ["--params", "rod_length_m", "theta_offset_rad", "--starts", "1"]
    )
    assert out.is_file() and (report_dir / "identify.png").is_file()
    saved = json.loads((report_dir / "identify.json").read_text())
    assert saved["fitted_model"] == str(out) == summary["fitted_model"]
    entry = saved["recordings"][0]
    assert entry["after"]["theta_rms_rad"] < entry["before"]["theta_rms_rad"]
    assert saved["true_parameters"]["rod_length_m"] == 0.30
    with pytest.raises(SystemExit):
        identify.main(args)  # the model exists: no overwriting without --force


@pytest.mark.slow
def test_all_parameters_are_recovered_from_two_recordings_and_two_starts(tmp_path):
    """The full identification experiment, recorded twice (other noise), all seven parameters;
    the fitted model's replay error is at the noise, far below the model's."""
    truth = true_parameters("long_rod")
    excitation = Excitation()
    recordings = [
        read_recording(synthetic(tmp_path, truth, excitation, seed=seed)) for seed in (0, 1)
    ]
    result = identify.fit(recordings, "long_rod", identify.FitConfig(starts=2, seed=0))
    for start in result.starts:
        assert_recovered(start["final"], truth, FULL_TOLERANCES)
    summary = identify.report(recordings, "long_rod", result)
    for entry in summary["recordings"]:
        assert entry["after"]["theta_rms_rad"] < 2e-3
        assert entry["after"]["theta_rms_rad"] < entry["before"]["theta_rms_rad"] / 50
        assert entry["after"]["x_rms_m"] < entry["before"]["x_rms_m"] / 5


@pytest.mark.slow
def test_the_fitted_model_trains(tmp_path):
    from twin import train

    path = identify.write_model("long_rod", true_parameters("long_rod"), tmp_path / "m.xml", [])
    run = train.main(
        ["--model", str(path), "--minutes", "0.05", "--out", str(tmp_path / "run"), "--no-progress"]
    )
    assert (run / "actor.safetensors").is_file()

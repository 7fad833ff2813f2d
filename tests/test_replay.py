"""Replaying recordings in the twin, and the replay error's metrics."""

import dataclasses

import numpy as np
import pytest

from eval.compare import recorded_actors
from eval.make_recording import SyntheticRig, make_recording, true_parameters
from twin import identify
from twin.can.bus_log import read_recording
from twin.can.protocol import Mode
from twin.excitation import Excitation
from twin.recorded_run import Recording, RecordingInfo
from twin.replay import (
    energy_decay_rate_1_s,
    load_plant,
    replay_closed_loop,
    replay_error,
    replay_open_loop,
    wrapped_difference,
)

EXCITATION = Excitation(pulse_pause_s=1.5, chirp_s=6.0, decay_s=4.0)
SECONDS = len(EXCITATION.commands(0.02)) * 0.02


def record(tmp_path_factory, name: str, parameters: dict, noise: bool, **kwargs) -> Recording:
    out = tmp_path_factory.mktemp(name)
    rig = SyntheticRig(parameters=parameters, seed=1)
    if not noise:
        rig = dataclasses.replace(rig, x_noise_m=0.0, theta_noise_rad=0.0)
    path = out / f"synthetic-{name}.blf"
    make_recording(rig, [path], excitation=EXCITATION, epoch_s=0.0, **kwargs)
    return read_recording(path)


@pytest.fixture(scope="module")
def unmodified(tmp_path_factory):
    """The unmodified twin plays the rig, without noise."""
    return record(
        tmp_path_factory,
        "nominal",
        true_parameters("long_rod", nominal=True),
        False,
        seconds=SECONDS,
    )


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    """A twin with other parameters, noise, quantisation and latency plays the rig."""
    return record(tmp_path_factory, "different", true_parameters("long_rod"), True, seconds=SECONDS)


def test_replay_of_the_unmodified_twin_reproduces_it(unmodified):
    error = replay_error(unmodified, replay_open_loop(unmodified, load_plant("long_rod")))
    assert error.samples == len(unmodified)
    assert error.theta_rms_rad < 1e-3 and error.theta_max_rad < 2e-3  # the encoder's 1.5 mrad
    assert error.x_rms_m < 5e-5 and error.x_max_m < 1.5e-4  # the encoder's 0.1 mm
    assert abs(error.phase_lag_s) < 1e-3
    assert error.energy_decay_replayed_1_s == pytest.approx(
        error.energy_decay_recorded_1_s, rel=0.02
    )


def test_replay_with_the_true_parameters_is_near_the_noise(synthetic):
    truth = synthetic.info.metadata["true_parameters"]
    true_error = replay_error(
        synthetic, replay_open_loop(synthetic, identify.plant_for("long_rod", truth))
    )
    nominal_error = replay_error(synthetic, replay_open_loop(synthetic, load_plant("long_rod")))
    assert true_error.theta_rms_rad < 2e-3 and true_error.x_rms_m < 1.5e-4
    assert nominal_error.theta_rms_rad > 20 * true_error.theta_rms_rad
    assert nominal_error.x_rms_m > 5 * true_error.x_rms_m
    assert len(nominal_error.theta_rms_window_rad) == len(nominal_error.window_start_s) == 3


def test_offset_and_latency_act_as_said(unmodified):
    """The θ encoder reads θ_true + offset; the servo's delay holds the command back."""
    t_s = np.arange(200) * 0.02
    at_rest = Recording.build(
        RecordingInfo("test", synthetic=True),
        t_s,
        x_m=np.zeros(200),
        theta_rad=np.full(200, np.pi + 0.05),
        v_star_applied_m_s=np.zeros(200),
    )
    for offset_rad, swing_rad in ((0.05, 0.0), (0.0, 0.05)):
        replayed = replay_open_loop(at_rest, load_plant("long_rod", theta_offset_rad=offset_rad))
        error = wrapped_difference(replayed.theta_rad, at_rest.theta_rad)
        assert np.abs(error).max() == pytest.approx(2 * swing_rad, abs=0.01)
    base = replay_open_loop(unmodified, load_plant("long_rod"))
    delayed = replay_open_loop(unmodified, load_plant("long_rod", servo_delay_s=0.02))
    np.testing.assert_allclose(delayed.x_m[1:], base.x_m[:-1], atol=1e-9)  # one step late


def sinusoid(t_s, amplitude, omega, lag_s=0.0, decay_1_s=0.0) -> np.ndarray:
    envelope = amplitude * np.exp(-0.5 * decay_1_s * t_s)
    return np.pi + envelope * np.sin(omega * (t_s - lag_s))


def test_phase_lag_and_energy_decay_of_a_known_swing():
    t_s = np.arange(1000) * 0.02
    info = RecordingInfo("test", synthetic=True)
    still = np.zeros(len(t_s))
    recorded = Recording.build(
        info,
        t_s,
        theta_rad=sinusoid(t_s, 0.3, 5.8, decay_1_s=0.1),
        x_m=still,
        v_star_applied_m_s=still,
    )
    lagging = Recording.build(info, t_s, theta_rad=sinusoid(t_s, 0.3, 5.8, 0.037, 0.1), x_m=still)
    error = replay_error(recorded, lagging)
    assert error.phase_lag_s == pytest.approx(0.037, abs=2e-3)
    assert error.energy_decay_recorded_1_s == pytest.approx(0.1, rel=0.03)
    valid = np.ones(len(t_s), dtype=bool)
    moving = dataclasses.replace(recorded, v_star_applied_m_s=np.full(len(t_s), 0.1))
    assert energy_decay_rate_1_s(recorded, moving, valid) is None  # no free swing


def test_closed_loop_replay_with_the_actor_from_the_log(tmp_path_factory):
    """The DSP receives a shipped actor over the bus and swings the pole up with it; the
    weights read back from the log drive the unmodified twin the same way."""
    recording = record(
        tmp_path_factory,
        "policy",
        true_parameters("long_rod", nominal=True),
        False,
        seconds=7.0,
        experiment="policy",
    )
    first_run = int(np.flatnonzero(recording.mode == Mode.RUN)[0])
    assert recording.actor_version[first_run] == 1 and recording.actor_version[first_run - 1] == 0
    actors = recorded_actors(recording.info.source, recording)
    replayed = replay_closed_loop(recording, "long_rod", actors)
    error = replay_error(recording, replayed)
    # The swing-up (the first 5 s window) replays to the log's resolution. Upright, the small
    # differences that remain grow in the balancing limit cycle (the shipped long rod's: 2.6 mm
    # RMS x over the whole 7 s, measured), so the whole run is held to a looser bound.
    assert error.theta_rms_window_rad[0] < 1e-3 and error.x_rms_window_m[0] < 1e-4
    assert error.theta_rms_rad < 0.01 and error.x_rms_m < 5e-3
    np.testing.assert_allclose(replayed.a[:first_run], 0.0)
    assert np.abs(recording.theta_rad[-50:]).max() < 0.3  # it did swing up


def test_closed_loop_replay_of_an_excite_run_plays_the_ecds_commands(unmodified):
    """Excite-mode rows carry the ECD's command, not an actor's: no actor is needed."""
    replayed = replay_closed_loop(unmodified, "long_rod", actors={})
    np.testing.assert_allclose(replayed.a[:-1], unmodified.a[:-1], atol=1e-6)
    error = replay_error(unmodified, replayed)
    assert error.theta_rms_rad < 2e-3 and error.x_rms_m < 1e-4

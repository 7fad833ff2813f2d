"""Replay a recorded run in the twin, and measure how far the twin's run is from the recording.

Open loop: from the recorded state at each plant start, the physics (1 ms steps) is driven
with the recorded applied command, held for each 20 ms control step; the command latency is
the model's servo delay (``servo_delay_s``, MuJoCo's actuator delay, exact also between
physics steps) and the θ encoder offset is added to the simulated angle. Closed loop: the
recorded actor versions (weights from the log) act on the twin's own observations, in
``twin.make_env``; in train-mode rows the recorded exploration noise is added to their
command. A replay is a ``Recording`` on the recording's own rows: row k of both is step k, so
they are aligned by construction, and what is left of a time shift shows as the phase lag.

Errors (``replay_error``): RMS and max of θ (wrapped difference) and x, overall and per time
window; the phase lag of the swing, from the cross-correlation of sin θ; and the decay rate of
the swing's energy in the final free swing (no command), from its turning points.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from dm_control.mujoco import wrapper
from scipy import signal

import twin
from twin import models
from twin.can.protocol import Mode
from twin.config import ControlConfig
from twin.physics import RigPhysics
from twin.recorded_run import Recording, RecordingInfo
from twin.trial import Policy

#: The longest phase lag looked for: half the long rod's swing period.
MAX_LAG_S = 0.5


@dataclass(frozen=True)
class Plant:
    """A compiled model to replay in; its θ encoder reads θ_true + the model's offset."""

    model: mujoco.MjModel
    name: str

    @property
    def theta_offset_rad(self) -> float:
        return models.theta_offset_rad(self.model)


def load_plant(model: str | Path, **model_params: float) -> Plant:
    """The plant of a model by name or path, its parameters (``twin.models.spec``: also the
    latency ``servo_delay_s`` and the ``theta_offset_rad``) changed if given."""
    return Plant(models.variant(model, **model_params), Path(model).stem)


def replay_open_loop(
    recording: Recording, plant: Plant, control: ControlConfig = ControlConfig()
) -> Recording:
    """The twin driven with the recorded applied command from each recorded plant start.

    Each stretch begins at the first measured row at or after a ``start`` row, in the state
    ``initial_state`` estimates, with the servo in steady state. A command the log lacks (a
    missing step) is held from the step before.
    """
    physics = RigPhysics.from_model(wrapper.MjModel(plant.model))
    model, data = physics.model.ptr, physics.data.ptr
    substeps = _substeps(model, control)
    x_m = np.full(len(recording), np.nan)
    theta_rad = np.full(len(recording), np.nan)
    command = _held(recording.v_star_applied_m_s, recording.start)
    for begin, end in _stretches(recording):
        x0, theta0, v0, omega0 = initial_state(recording, begin)
        _place(physics, x0, theta0 - plant.theta_offset_rad, v0, omega0)
        for k in range(begin, end):
            x_m[k], theta_rad[k] = physics.cart_position_m(), physics.pole_angle_rad()
            if k + 1 < end:
                physics.set_speed_command(command[k] if math.isfinite(command[k]) else v0)
                mujoco.mj_step(model, data, nstep=substeps)
    measured = wrapped_difference(theta_rad, -plant.theta_offset_rad)
    info = RecordingInfo(
        source=f"open-loop replay of {recording.info.source} in {plant.name}", synthetic=True
    )
    return Recording.build(
        info,
        recording.t_s,
        step=recording.step,
        x_m=x_m,
        theta_rad=measured,
        v_star_applied_m_s=command,
        missing=np.isnan(x_m),
        start=recording.start,
    )


def replay_closed_loop(
    recording: Recording,
    model: str | Path,
    actors: Mapping[int, Policy],
    control: ControlConfig = ControlConfig(),
    **model_params: float,
) -> Recording:
    """The recorded actor versions acting on the twin's own observations, from each recorded
    plant start; ``actors`` maps version -> policy. Rows in stop mode, or whose version has
    no policy, command 0 (as the DSP without an actor). A stretch ends at the hard limit."""
    env = twin.make_env(model, config=control, time_limit_s=float("inf"), model_params=model_params)
    task, physics = env.task, env.physics
    columns = {
        name: np.full(len(recording), np.nan)
        for name in ("x_m", "theta_rad", "v_hat_m_s", "omega_hat_rad_s", "a", "v_star_applied_m_s")
    }
    safeguard = np.full(len(recording), -1, dtype=np.int64)
    for begin, end in _stretches(recording):
        env.reset()
        _place_task(task, physics, recording, begin)
        features = task.features()
        for k in range(begin, end):
            columns["x_m"][k], columns["theta_rad"][k] = task.x_measured_m, task.theta_measured_rad
            columns["v_hat_m_s"][k], columns["omega_hat_rad_s"][k] = (
                task.v_pll.speed,
                task.omega_pll.speed,
            )
            if k + 1 == end:
                break
            a = _closed_loop_action(recording, k, actors, features, task)
            step = env.step([a])
            columns["a"][k] = a
            columns["v_star_applied_m_s"][k] = step.observation["command"][1]
            safeguard[k] = int(step.observation["safeguard"])
            features = step.observation["features"]
            if step.last():
                break
    info = RecordingInfo(
        source=f"closed-loop replay of {recording.info.source} in {Path(model).stem}",
        synthetic=True,
    )
    return Recording.build(
        info,
        recording.t_s,
        step=recording.step,
        **columns,
        v_star_agent_m_s=columns["a"] * control.v_max_m_s,
        safeguard=safeguard,
        mode=recording.mode,
        actor_version=recording.actor_version,
        missing=np.isnan(columns["x_m"]),
        start=recording.start,
    )


def initial_state(
    recording: Recording, begin: int, rows: int = 5
) -> tuple[float, float, float, float]:
    """(x, θ, v, ω) at row ``begin``: a quadratic fitted to its first ``rows`` measurements
    while the command stays the same (the motion is smooth then), its value and slope at the
    start; otherwise the measurement and the PLL estimates. The estimates alone would start
    the swing off: they lag, and from a noisy encoder one count between two readings is
    already ±0.09 rad/s."""
    window = slice(begin, begin + rows)
    x_m, theta_rad = recording.x_m[window], np.unwrap(recording.theta_rad[window])
    command = recording.v_star_applied_m_s[begin : begin + rows - 1]
    smooth = (
        len(x_m) == rows
        and not recording.start[begin + 1 : begin + rows].any()
        and np.isfinite(np.r_[x_m, theta_rad, command]).all()
        and np.ptp(command) == 0
    )
    if not smooth:
        speeds = (recording.v_hat_m_s[begin], recording.omega_hat_rad_s[begin])
        return (recording.x_m[begin], recording.theta_rad[begin], *np.nan_to_num(speeds))
    t_s = recording.t_s[window] - recording.t_s[begin]
    (_, v_m_s, x0_m), (_, omega_rad_s, theta0_rad) = (
        np.polyfit(t_s, y, 2) for y in (x_m, theta_rad)
    )
    return float(x0_m), float(theta0_rad), float(v_m_s), float(omega_rad_s)


@dataclass(frozen=True)
class ReplayError:
    """How far a replay is from its recording (over the rows both have)."""

    samples: int
    theta_rms_rad: float
    theta_max_rad: float
    x_rms_m: float
    x_max_m: float
    window_s: float
    window_start_s: tuple[float, ...]
    theta_rms_window_rad: tuple[float, ...]
    x_rms_window_m: tuple[float, ...]
    phase_lag_s: float | None  # > 0: the twin's swing lags the recorded one
    energy_decay_recorded_1_s: float | None  # E ∝ exp(−rate·t) in the final free swing
    energy_decay_replayed_1_s: float | None

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def summary(self) -> str:
        lag = "—" if self.phase_lag_s is None else f"{1e3 * self.phase_lag_s:+.1f} ms"
        return (
            f"θ RMS {self.theta_rms_rad:.4f} rad (max {self.theta_max_rad:.4f}), "
            f"x RMS {1e3 * self.x_rms_m:.2f} mm (max {1e3 * self.x_max_m:.2f}), lag {lag}, "
            f"energy decay {_rate(self.energy_decay_recorded_1_s)} recorded / "
            f"{_rate(self.energy_decay_replayed_1_s)} replayed"
        )


def replay_error(
    recorded: Recording,
    replayed: Recording,
    *,
    window_s: float = 5.0,
    control: ControlConfig = ControlConfig(),
) -> ReplayError:
    """RMS and max errors (overall, per ``window_s``), phase lag and energy decay rates."""
    if len(recorded) != len(replayed):
        raise ValueError(f"replay has {len(replayed)} rows, the recording {len(recorded)}")
    valid = ~recorded.missing & np.isfinite(replayed.x_m) & np.isfinite(replayed.theta_rad)
    if not valid.any():
        raise ValueError(f"{recorded.info.source}: no row with both a measurement and a replay")
    theta_error = wrapped_difference(replayed.theta_rad, recorded.theta_rad)[valid]
    x_error = (replayed.x_m - recorded.x_m)[valid]
    t_s = recorded.t_s[valid]
    edges = np.arange(0.0, recorded.t_s[-1] + window_s, window_s)
    window = np.digitize(t_s, edges) - 1
    windows = range(len(edges) - 1) if len(edges) > 1 else range(1)
    return ReplayError(
        samples=int(valid.sum()),
        theta_rms_rad=_rms(theta_error),
        theta_max_rad=float(np.max(np.abs(theta_error))),
        x_rms_m=_rms(x_error),
        x_max_m=float(np.max(np.abs(x_error))),
        window_s=window_s,
        window_start_s=tuple(float(edges[w]) for w in windows),
        theta_rms_window_rad=tuple(_rms(theta_error[window == w]) for w in windows),
        x_rms_window_m=tuple(_rms(x_error[window == w]) for w in windows),
        phase_lag_s=phase_lag_s(recorded, replayed, valid, control.dt_s),
        energy_decay_recorded_1_s=energy_decay_rate_1_s(recorded, recorded, valid),
        energy_decay_replayed_1_s=energy_decay_rate_1_s(replayed, recorded, valid),
    )


def phase_lag_s(
    recorded: Recording, replayed: Recording, valid: np.ndarray, dt_s: float
) -> float | None:
    """The shift of the replayed swing against the recorded one (sin θ, mean removed) at the
    peak of their cross-correlation, sub-sample by a parabola; None without a swing."""
    a = np.where(valid, np.sin(recorded.theta_rad), 0.0)
    b = np.where(valid, np.sin(replayed.theta_rad), 0.0)
    a[valid] -= a[valid].mean()
    b[valid] -= b[valid].mean()
    if not (np.std(a) > 1e-6 and np.std(b) > 1e-6):
        return None
    correlation = signal.correlate(b, a, mode="full", method="fft")
    lags = signal.correlation_lags(len(b), len(a), mode="full")
    near = np.abs(lags) <= max(1, round(MAX_LAG_S / dt_s))
    correlation, lags = correlation[near], lags[near]
    peak = int(np.argmax(correlation))
    shift = float(lags[peak])
    if 0 < peak < len(correlation) - 1:
        left, centre, right = correlation[peak - 1 : peak + 2]
        curvature = left - 2 * centre + right
        if curvature < 0:
            shift += 0.5 * (left - right) / curvature
    return shift * dt_s


def energy_decay_rate_1_s(
    series: Recording, recorded: Recording, valid: np.ndarray, min_amplitude_rad: float = 0.02
) -> float | None:
    """The decay rate λ of the swing's energy, E ∝ exp(−λ t), over the recording's final free
    swing (after its last non-zero command, the pole hanging): a fit of log(1 − cos A) over
    the half-swings' amplitudes A (half the difference of consecutive turning points, so that
    a θ offset does not matter). None with fewer than four half-swings above
    ``min_amplitude_rad``."""
    moving = np.flatnonzero(np.nan_to_num(recorded.v_star_applied_m_s) != 0)
    first = moving[-1] + 2 if len(moving) else 0  # the step after the last command has acted
    if first >= len(series):
        return None
    stretch = np.arange(first, len(series))
    stretch = stretch[valid[stretch]]
    phi = wrapped_difference(series.theta_rad[stretch], np.pi)
    if len(phi) < 3 or np.max(np.abs(phi)) > np.pi / 2:
        return None
    extremes = np.sort(np.r_[signal.find_peaks(phi)[0], signal.find_peaks(-phi)[0]])
    if len(extremes) < 5:
        return None
    amplitude = 0.5 * np.abs(np.diff(phi[extremes]))
    t_s = 0.5 * (series.t_s[stretch][extremes][1:] + series.t_s[stretch][extremes][:-1])
    big = amplitude > min_amplitude_rad
    if np.count_nonzero(big) < 4:
        return None
    slope, _ = np.polyfit(t_s[big], np.log(1 - np.cos(amplitude[big])), 1)
    return float(-slope)


def _place(physics: RigPhysics, x_m, theta_rad, v_m_s, omega_rad_s) -> None:
    """The plant reset to the state (x, θ, v, ω), its servo in steady state at v."""
    physics.reset()
    physics.set_state(x_m, theta_rad, v_m_s, omega_rad_s)
    physics.forward()


def _place_task(task, physics, recording: Recording, k: int) -> None:
    """The twin at recorded row k: the physics in ``initial_state`` (as in the open-loop
    replay); the task as the DSP was, with the recorded measurement, its PLLs locked onto the
    recorded estimates, the previous applied command and x_ref, the safeguards released."""
    x_m, theta_rad, v_m_s, omega_rad_s = initial_state(recording, k)
    _place(physics, x_m, theta_rad - task.encoders.theta_offset_rad, v_m_s, omega_rad_s)
    task.x_ref_m = float(np.nan_to_num(recording.x_ref_m[k]))
    task.x_measured_m, task.theta_measured_rad = recording.x_m[k], recording.theta_rad[k]
    for pll, measured, speed in (
        (task.v_pll, task.x_measured_m, recording.v_hat_m_s[k]),
        (task.omega_pll, task.theta_measured_rad, recording.omega_hat_rad_s[k]),
    ):
        pll.reset(measured)
        pll.integral = pll.speed = float(np.nan_to_num(speed))
    task.v_star_applied_m_s = _previous_command(recording, k)
    task.safeguards.reset()


def _closed_loop_action(recording, k, actors, features, task) -> float:
    """a_k of the recorded actor on the twin's features, with the recorded exploration noise
    (the recorded a_k minus the actor's command on the recorded features) in train mode; the
    recorded a_k in excite mode (the ECD's script)."""
    if recording.mode[k] == Mode.EXCITE:  # the ECD's command, not an actor's
        return float(np.nan_to_num(recording.a[k]))
    policy = actors.get(int(recording.actor_version[k]))
    if policy is None or recording.mode[k] == Mode.STOP:
        return 0.0
    a = float(policy(features)[0])
    if recording.mode[k] == Mode.TRAIN and math.isfinite(recording.a[k]):
        a += recording.a[k] - float(policy(_recorded_features(task, recording, k))[0])
    return a


def _recorded_features(task, recording: Recording, k: int) -> np.ndarray:
    """The observation o_k the DSP computed from recorded row k (through the task's own
    ``features``, on a copy of its state that is put back)."""
    state = task.get_state()
    task.x_measured_m, task.theta_measured_rad = recording.x_m[k], recording.theta_rad[k]
    task.v_pll.speed, task.omega_pll.speed = recording.v_hat_m_s[k], recording.omega_hat_rad_s[k]
    task.v_star_applied_m_s = _previous_command(recording, k)
    features = task.features()
    task.set_state(state)
    return features


def _previous_command(recording: Recording, k: int) -> float:
    """The command applied in the step before row k (0 at a plant start, or unknown)."""
    previous = recording.v_star_applied_m_s[k - 1] if k > 0 and not recording.start[k] else 0.0
    return float(np.nan_to_num(previous))


def _stretches(recording: Recording) -> list[tuple[int, int]]:
    """[begin, end) per plant start: from its first measured row to the next start."""
    starts = np.r_[np.flatnonzero(recording.start), len(recording)]
    stretches = []
    for first, stop in zip(starts[:-1], starts[1:], strict=True):
        measured = np.flatnonzero(~recording.missing[first:stop])
        if len(measured):
            stretches.append((int(first + measured[0]), int(stop)))
    return stretches


def _held(command: np.ndarray, start: np.ndarray) -> np.ndarray:
    """The command with each unknown value held from the step before (not across a start)."""
    held = command.copy()
    for k in range(1, len(held)):
        if not math.isfinite(held[k]) and not start[k]:
            held[k] = held[k - 1]
    return held


def _substeps(model: mujoco.MjModel, control: ControlConfig) -> int:
    substeps = round(control.dt_s / model.opt.timestep)
    if not math.isclose(substeps * model.opt.timestep, control.dt_s, rel_tol=1e-9):
        raise ValueError(
            f"the control step {control.dt_s} s is not a multiple of the physics step "
            f"{model.opt.timestep} s"
        )
    return substeps


def wrapped_difference(a, b) -> np.ndarray:
    """a − b for angles [rad], wrapped to [-π, π)."""
    return np.remainder(np.asarray(a) - b + np.pi, 2 * np.pi) - np.pi


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(values)))) if len(values) else float("nan")


def _rate(value: float | None) -> str:
    return "—" if value is None else f"{value:.4f}/s"

"""The time-optimal swing-up of a rig model: the physical limit a swing-up time is measured
against (issue 13's T*).

    python -m eval.optimal [--model long_rod] [--limits safeguards] [--out logs/optimal-…]

Direct shooting on the twin's own MuJoCo physics, not on a model of it: the unknowns are the
speed commands v*_k = u_k v_max, |u_k| ≤ 1, each held for T_s (the rig's 50 Hz zero-order
hold). From hanging rest the pole must stand upright at rest (θ = 0, ω = 0; the cart may still
move) after N steps, within the limits of ``--limits``:

- ``rail``: |x| ≤ x_safe at every step, the rail as the report's parameter table bounds it
  (the limits of the time-optimal swing-ups in notes/recipe-findings.md).
- ``safeguards``: neither safeguard acts: the position safeguard's prediction
  |x_k + 3 T_s v*_k| stays below x_safe, and |ω_k| below ω_safe+ less a margin for the PLL's
  estimate ω̂ (twin.safeguard). Issue 13 asks for swing-ups without a safeguard acting; this is
  the fastest of them.

The least feasible N is searched one step shorter at a time, each N solved by SLSQP (scipy)
from the shortest solution so far compressed to N steps, the first from the energy+LQR
reference's commands (eval.reference): a continuation, since a jump to a much shorter N starts
SLSQP too far from any solution. Gradients chain each control step's map of the state
z = (x, θ, v, ω, the servo's activation), linearised by finite differences on MuJoCo. SLSQP is
a local method, so T* is the least N it finds feasible: an upper bound of the true optimum.

The solution is then replayed through the whole twin (encoders, PLLs, safeguards), the
reference's LQR catching the pole after the N steps, and judged by the study's metrics
(eval.metrics): the swing-up time on that trial, whether a safeguard acted. Printed, and
written into ``--out``: ``optimal.json`` (T*, the commands, the replay's metrics) and the
replay as eval.rollout writes a trial (``metrics.json``, ``timeseries.png``, ``rollout.rrd``).
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from scipy import optimize
from tqdm import tqdm

import twin
from eval.metrics import REGION_A_RAD, trial_metrics
from eval.reference import REFERENCE_CONTROLLERS
from eval.rollout import write_rollout
from twin.cli import InputError, command_line, user_errors_reported
from twin.config import ControlConfig
from twin.environment import make_physics
from twin.files import timestamped_output, write_text_atomically
from twin.physics import RigPhysics
from twin.replay import wrapped_difference
from twin.safeguard import PREDICTION_STEPS
from twin.trainer import TrainConfig
from twin.trial import UPRIGHT_RAD, Trial, run_trial

LIMITS = ("rail", "safeguards")
#: The share of ω_safe+ that |ω| is kept below with ``safeguards``: the PLL's ω̂ overshoots ω
#: by a few per cent in the fastest part of a swing (the replay checks it).
OMEGA_MARGIN = 0.05
#: A solution is feasible if its final |θ| [rad] and |ω| [rad/s] are below this, and it
#: breaks no limit by more than it (in m and rad/s).
TOLERANCE = 1e-3
#: The reference controller whose commands start the search and whose LQR catches the pole.
REFERENCE = "energy_lqr"
#: The state of a control step's map, RigPhysics.dynamic_state: the cart's and pole's
#: positions and speeds and the speed servo's position reference.
STATE_SIZE = 5
#: SLSQP's iterations for one N: a feasible start (the resampled shorter solution) needs tens.
MAX_ITERATIONS = 200
#: The search stops when this many lengths in a row below the shortest found fail.
MISSES = 3
_FD_STEP = 1e-6


class Shooting:
    """The swing-up from hanging rest in N control steps of the twin's physics: the trajectory
    of commands u (v* = u v_max), its sensitivities, and the limits and goal as constraints."""

    def __init__(self, physics: RigPhysics, config: ControlConfig, limits: str):
        if limits not in LIMITS:
            raise ValueError(f"unknown limits {limits!r}; known: {', '.join(LIMITS)}")
        if physics.servo_delayed():
            raise InputError(
                "eval.optimal takes models whose servo has no delay (servo_delay_s = 0): a "
                "delayed command is state that its linearisation does not carry"
            )
        self.physics, self.config, self.limits = physics, config, limits
        model = physics.model.ptr
        self.substeps = round(config.dt_s / model.opt.timestep)
        self.spec = mujoco.mjtState.mjSTATE_INTEGRATION
        physics.set_state(0.0, math.pi)
        self.start = self._state()
        self._lead_m = PREDICTION_STEPS * config.dt_s * config.v_max_m_s
        self._trajectory: tuple[bytes, np.ndarray, np.ndarray] | None = None
        self._sensitivities: np.ndarray | None = None

    def _state(self) -> np.ndarray:
        model, data = self.physics.model.ptr, self.physics.data.ptr
        state = np.empty(mujoco.mj_stateSize(model, self.spec))
        mujoco.mj_getState(model, data, state, self.spec)
        return state

    def _control_step(self, state: np.ndarray, u: float, z: np.ndarray | None = None):
        """z after one control step from ``state`` (with z replaced, if given) under u."""
        model, data = self.physics.model.ptr, self.physics.data.ptr
        mujoco.mj_setState(model, data, state, self.spec)
        if z is not None:
            self.physics.set_dynamic_state(z)
        self.physics.set_speed_command(u * self.config.v_max_m_s)
        mujoco.mj_step(model, data, self.substeps)
        return self.physics.dynamic_state()

    def simulate(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """z_0 … z_N under the commands u_0 … u_{N-1} (θ unwrapped, π at the start), and the
        physics' full state before each step."""
        states = np.empty((len(u), len(self.start)))
        zs = np.empty((len(u) + 1, STATE_SIZE))
        state = self.start
        model, data = self.physics.model.ptr, self.physics.data.ptr
        mujoco.mj_setState(model, data, state, self.spec)
        zs[0] = self.physics.dynamic_state()
        for k, u_k in enumerate(u):
            states[k] = state
            zs[k + 1] = self._control_step(state, u_k)
            state = self._state()
        return zs, states

    def trajectory(self, u: np.ndarray) -> np.ndarray:
        """z_0 … z_N under u, cached for the last u (SLSQP asks for each function apart)."""
        key = u.tobytes()
        if self._trajectory is None or self._trajectory[0] != key:
            self._trajectory = (key, *self.simulate(u))
            self._sensitivities = None
        return self._trajectory[1]

    def sensitivities(self, u: np.ndarray) -> np.ndarray:
        """S[k, j] = ∂z_k/∂u_j (zero for j ≥ k), cached for the last u: only at the iterates,
        not at a line search's trial points."""
        zs = self.trajectory(u)
        if self._sensitivities is None:
            states = self._trajectory[2]
            n = len(u)
            sensitivity = np.zeros((n + 1, n, STATE_SIZE))
            for k in range(n):
                a, b = self._linearised(states[k], u[k], zs[k], zs[k + 1])
                sensitivity[k + 1, :k] = sensitivity[k, :k] @ a.T
                sensitivity[k + 1, k] = b
            self._sensitivities = sensitivity
        return self._sensitivities

    def _linearised(self, state, u_k, z, z_next) -> tuple[np.ndarray, np.ndarray]:
        """∂z_{k+1}/∂z_k and ∂z_{k+1}/∂u_k of one control step, by forward differences."""
        a = np.empty((STATE_SIZE, STATE_SIZE))
        for i in range(STATE_SIZE):
            shifted = z.copy()
            shifted[i] += _FD_STEP
            a[:, i] = (self._control_step(state, u_k, shifted) - z_next) / _FD_STEP
        b = (self._control_step(state, u_k + _FD_STEP) - z_next) / _FD_STEP
        return a, b

    def goal(self, u: np.ndarray, target_rad: float) -> np.ndarray:
        """(θ_N - target, ω_N), zero at the goal."""
        z_end = self.trajectory(u)[-1]
        return np.array([z_end[1] - target_rad, z_end[3]])

    def goal_jacobian(self, u: np.ndarray) -> np.ndarray:
        return self.sensitivities(u)[-1][:, [1, 3]].T

    def margins(self, u: np.ndarray) -> np.ndarray:
        """The limits as g(u) ≥ 0: bound - q and bound + q for each limited quantity q."""
        limited, bounds = self._limited(self.trajectory(u), u)
        return np.concatenate([bounds - limited, bounds + limited])

    def margins_jacobian(self, u: np.ndarray) -> np.ndarray:
        d_limited = self._limited_jacobian(self.sensitivities(u))
        return np.concatenate([-d_limited, d_limited])

    def _limited(self, zs: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The quantities the limits bound, one per step (and kind), and their bounds: x
        (``rail``); the safeguard's prediction x_k + 3 T_s v*_k and ω_k (``safeguards``)."""
        c = self.config
        x = zs[:, 0]
        if self.limits == "rail":
            return x, np.full(len(x), c.x_safe_m)
        predicted = np.append(x[:-1] + self._lead_m * u, x[-1])
        omega_max = (1 - OMEGA_MARGIN) * c.omega_safe_plus_rad_s
        bounds = np.repeat([c.x_safe_m - TOLERANCE, omega_max], len(x))
        return np.concatenate([predicted, zs[:, 3]]), bounds

    def _limited_jacobian(self, sensitivity: np.ndarray) -> np.ndarray:
        dx = sensitivity[:, :, 0]
        if self.limits == "rail":
            return dx
        d_predicted = dx + self._lead_m * np.eye(*dx.shape)
        return np.concatenate([d_predicted, sensitivity[:, :, 3]])

    def feasible(self, u: np.ndarray, target_rad: float) -> bool:
        """Whether u meets the goal and the limits within ``TOLERANCE``."""
        miss = np.max(np.abs(self.goal(u, target_rad)))
        return bool(miss < TOLERANCE and self.margins(u).min() > -TOLERANCE)

    def solve(self, u0: np.ndarray, target_rad: float) -> tuple[np.ndarray, bool]:
        """SLSQP from u0 toward the goal within the limits (a small ‖u‖² as its objective),
        stopped at the first feasible iterate: the commands found and whether they are."""
        n = len(u0)

        def stop_when_feasible(u: np.ndarray) -> None:
            if self.feasible(np.clip(u, -1.0, 1.0), target_rad):
                raise StopIteration

        result = optimize.minimize(
            lambda u: float(u @ u) / n,
            u0,
            jac=lambda u: 2 * u / n,
            bounds=[(-1.0, 1.0)] * n,
            constraints=[
                {
                    "type": "eq",
                    "fun": lambda u: self.goal(u, target_rad),
                    "jac": self.goal_jacobian,
                },
                {
                    "type": "ineq",
                    "fun": self.margins,
                    "jac": self.margins_jacobian,
                },
            ],
            method="SLSQP",
            callback=stop_when_feasible,
            options={"maxiter": MAX_ITERATIONS, "ftol": 1e-9},
        )
        u = np.clip(result.x, -1.0, 1.0)
        return u, self.feasible(u, target_rad)


@dataclass(frozen=True)
class Optimum:
    """The fastest swing-up found: its commands (v* = u v_max) and trajectory z_0 … z_N."""

    model: str
    limits: str
    u: np.ndarray
    z: np.ndarray
    dt_s: float

    @property
    def time_s(self) -> float:
        """T* = N T_s, hanging rest to upright at rest."""
        return len(self.u) * self.dt_s


def reference_trial(model: str | Path, config: ControlConfig, policy=None) -> Trial:
    """A trial of the reference controller from hanging rest (or of ``policy`` standing in
    for it), as long as the study's (twin.trainer.TrainConfig.eval_seconds)."""
    reference = REFERENCE_CONTROLLERS[REFERENCE](model)
    env = twin.make_env(model, config=config, time_limit_s=float("inf"))
    return run_trial(env, policy(reference) if policy else reference, TrainConfig().eval_seconds)


def time_optimal(
    model: str | Path,
    limits: str = "safeguards",
    config: ControlConfig = ControlConfig(),
    progress: bool = True,
) -> Optimum:
    """The least N at which ``Shooting`` finds a swing-up: from the reference controller's
    (its commands, a few steps past its swing-up time) one step shorter at a time, each from
    the shortest found so far compressed in time, until ``MISSES`` lengths in a row fail;
    InputError (the model's) if not even the first is found."""
    shooting = Shooting(make_physics(model), config, limits)
    trial = reference_trial(model, config)
    swing_up_s = trial_metrics(trial)["swing_up_time_s"]
    if swing_up_s is None:
        raise InputError(f"the reference controller does not swing {model} up to start from")
    longest = round(swing_up_s / config.dt_s) + 5
    guess = np.clip(trial.a[1 : longest + 1], -1.0, 1.0)
    theta_end = shooting.trajectory(guess)[-1, 1]
    target_rad = 2 * math.pi * round(theta_end / (2 * math.pi))
    best, found = shooting.solve(guess, target_rad)
    if not found:
        raise InputError(f"no swing-up of {model} within the {limits} limits in {longest} steps")
    bar = tqdm(unit="solve", disable=not progress, desc=f"{model}, {limits}")
    n = len(best)
    while n > len(best) - MISSES and n > 1:
        n -= 1
        start = np.interp(np.linspace(0, 1, n), np.linspace(0, 1, len(best)), best)
        u, found = shooting.solve(start, target_rad)
        if found:
            best = u
        bar.set_postfix_str(f"T* ≤ {len(best) * config.dt_s:.2f} s")
        bar.update()
    bar.close()
    return Optimum(str(model), limits, best, shooting.trajectory(best), config.dt_s)


def replay(optimum: Optimum, config: ControlConfig = ControlConfig()) -> Trial:
    """The optimum's commands through the whole twin, open loop, then the reference's LQR
    catching and holding the pole."""

    def commands_then(reference):
        steps = iter(optimum.u)

        def policy(features: np.ndarray) -> np.ndarray:
            u = next(steps, None)
            return reference(features) if u is None else np.array([u])

        return policy

    return reference_trial(optimum.model, config, commands_then)


def optimum_metrics(optimum: Optimum, trial: Trial) -> dict:
    """T*, and along the optimum itself the instants the study's metrics mark (the first within
    π/4 of upright, region A; the first from which |θ| < 0.2 rad to T*, the swing-up time's
    band) and its extremes; and the study's metrics of the replay."""
    z = optimum.z
    t_s = np.arange(len(z)) * optimum.dt_s
    theta_rad = wrapped_difference(z[:, 1], 0.0)
    outside_band = np.flatnonzero(np.abs(theta_rad) >= UPRIGHT_RAD)
    return {
        "model": optimum.model,
        "limits": optimum.limits,
        "optimal_time_s": optimum.time_s,
        "steps": len(optimum.u),
        "region_a_time_s": float(t_s[np.argmax(np.abs(theta_rad) <= REGION_A_RAD)]),
        "upright_band_time_s": float(t_s[outside_band[-1] + 1]),
        "peak_abs_x_m": float(np.max(np.abs(z[:, 0]))),
        "peak_abs_omega_rad_s": float(np.max(np.abs(z[:, 3]))),
        "replay": trial_metrics(trial),
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(
        prog="python -m eval.optimal",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--model", default="long_rod", help="model name or MJCF path")
    parser.add_argument(
        "--limits",
        choices=LIMITS,
        default="safeguards",
        help="rail: |x| <= x_safe; safeguards: neither safeguard acts (module docstring)",
    )
    parser.add_argument("--out", type=Path, help="output directory (default logs/optimal-...)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    with user_errors_reported(parser):
        optimum = time_optimal(args.model, args.limits, progress=not args.no_progress)
        trial = replay(optimum)
        metrics = {"command": command_line("eval.optimal", argv)} | optimum_metrics(optimum, trial)
        out = args.out or timestamped_output("optimal", Path(args.model).stem, args.limits)
        title = f"time-optimal swing-up of {args.model} ({args.limits} limits)"
        write_rollout(trial, metrics["replay"], args.model, out, title)
        document = metrics | {"commands_m_s": (optimum.u * ControlConfig().v_max_m_s).tolist()}
        write_text_atomically(out / "optimal.json", json.dumps(document, indent=2))
    replayed = metrics["replay"]
    safeguards = replayed["safeguards"]
    acted = [name for name, entry in safeguards.items() if entry["activations"]]
    print(
        f"{out}: T* = {optimum.time_s:.2f} s to upright at rest ({args.limits} limits), "
        f"within {UPRIGHT_RAD} rad of upright from {metrics['upright_band_time_s']:.2f} s; "
        f"replayed with the LQR catch: swing-up {replayed['swing_up_time_s']} s, "
        f"{'held' if replayed['held'] else 'not held'}, safeguards acting: "
        f"{', '.join(acted) or 'none'}"
    )
    return metrics


if __name__ == "__main__":
    main()

"""The classical yardstick: an energy-based swing-up with an LQR catch, as a trial `Policy`.

`ReferenceController` acts through the agent's interface: it maps the report's observation o_k
(eq. obs_design) to the normalised speed command a_k (v* = a v_max) at T_s = 20 ms, sees only the
encoders' x, θ and the PLL estimates v̂, ω̂, and leaves the safeguards and the clipping to the
environment. It is designed from the rig model's parameters (`PlantParameters`), with no
per-rod numbers:

- Swing-up: Åström and Furuta's energy law, in speed form. Their commanded acceleration
  a = k (E_top - E) ω cos θ integrates, since d(sin θ)/dt = ω cos θ, to the speed command
  v* = k (E_top - E) sin θ; saturated at v_max it reverses the cart as the weight passes the
  bottom, where a speed change feeds the pendulum most energy (eq. model2: l θ'' = cos θ v*' + …).
  A proportional pull toward the middle of the rail keeps the swing centred.
- Catch and hold: an LQR on eq. model2 linearised at θ = 0, the cart speed following v* through
  the servo's first-order lag, discretised at T_s; its state is (x - x_ref, v̂, θ, ω̂).
- The swing-up stops the cart short of the position safeguard (section Safeguarding): its
  command never lets the safeguard's 3-step prediction |x + 3 T_s v*| reach x_safe. The
  stabiliser holds x_ref, clipped to the same ±(x_safe - margin).

Tuned in the twin from hanging rest, it swings up in 2.86 s (long rod) and 1.66 s (short rod)
without a safeguard acting (tests/test_reference.py). A command line such as
``python -m eval.rollout --policy energy_lqr --model long_rod`` finds it through `named`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import mujoco
import numpy as np
from scipy import linalg, signal

from twin import models
from twin.cli import InputError
from twin.config import ControlConfig
from twin.safeguard import PREDICTION_STEPS


@dataclass(frozen=True)
class PlantParameters:
    """What the design takes from a rig model, read from its compiled MJCF.

    The cart's mass does not appear: eq. model2, the plant seen through the rig's speed servo,
    has none, and the servo's lag kv/kp is the mean delay of its loop kp / (M s² + kv s + kp),
    in which the moving mass M drops out.
    """

    length_m: float  # l, hinge to the weight's centre: the bob geom's height on the pole
    rod_mass_kg: float  # m_rod, the pole body's mass (weight and near-weightless rod)
    gravity_m_s2: float  # g
    servo_lag_s: float  # τ of v ≈ v* / (1 + τ s): kv / kp of the intvelocity servo cart_servo

    @classmethod
    def from_model(cls, model: str | Path | mujoco.MjModel) -> PlantParameters:
        """The parameters of a model given by name, MJCF path, or as a compiled `MjModel`."""
        if not isinstance(model, mujoco.MjModel):
            model = models.load(model)
        servo = model.actuator("cart_servo")
        return cls(
            length_m=float(model.geom("bob").pos[2]),
            rod_mass_kg=float(model.body("pole").mass[0]),
            gravity_m_s2=float(-model.opt.gravity[2]),
            servo_lag_s=float(-servo.biasprm[2] / servo.gainprm[0]),
        )

    def energy_j(self, theta_rad: float, omega_rad_s: float) -> float:
        """The pendulum's energy relative to resting upright (E - E_top); -2 m g l hanging."""
        m, length, g = self.rod_mass_kg, self.length_m, self.gravity_m_s2
        return 0.5 * m * length**2 * omega_rad_s**2 + m * g * length * (math.cos(theta_rad) - 1)


def speed_command_model(plant: PlantParameters, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(A_d, B_d) of eq. model2 linearised upright, with a lagging cart speed, held over T_s.

    State s = (x, v, θ, ω), input the speed command v*: x' = v, v' = (v* - v)/τ, θ' = ω and
    l ω' = g θ + v', i.e. eq. model2 at θ = 0 with v' the servo's first-order response.
    """
    length, g, tau = plant.length_m, plant.gravity_m_s2, plant.servo_lag_s
    a = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [0.0, -1.0 / tau, 0.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [0.0, -1.0 / (length * tau), g / length, 0.0],
        ]
    )
    b = np.array([[0.0], [1.0 / tau], [0.0], [1.0 / (length * tau)]])
    a_d, b_d, *_ = signal.cont2discrete((a, b, np.eye(4), np.zeros((4, 1))), dt_s, method="zoh")
    return a_d, b_d


def lqr_gain(a_d: np.ndarray, b_d: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The discrete LQR gain K of u_k = -K s_k minimising Σ s'Qs + u'Ru."""
    p = linalg.solve_discrete_are(a_d, b_d, q, r)
    return np.linalg.solve(r + b_d.T @ p @ b_d, b_d.T @ p @ a_d)


@dataclass(frozen=True)
class Tuning:
    """The controller's settings, one set for every rod (tuned in the twin on both rods)."""

    # Swing-up: v* = v_max sat(k_E (E_top - E)/(m g l) sin θ) - k_x x.
    energy_gain: float = 6.0  # k_E: full-speed reversals at the bottom until E nears E_top
    centring_gain_1_s: float = 2.5  # k_x, the pull toward the rail's middle
    # |sin θ| is floored at this in the swing-up law, so that it also starts from hanging rest
    # (sin θ = 0) and reverses the cart cleanly as the weight passes the bottom.
    sin_floor: float = 0.05
    # The cart is stopped this short of x_safe, so that the position safeguard never acts.
    safeguard_margin_m: float = 0.02
    # Catch when |θ| and |E - E_top|/(m g l) are below these; fall back beyond fall_angle_rad.
    catch_angle_rad: float = 0.6
    catch_energy: float = 0.3
    fall_angle_rad: float = 1.0
    # LQR weights by Bryson's rule: Q, R = diag(1/s_max²) for the largest acceptable excursions
    # of (x - x_ref [m], v [m/s], θ [rad], ω [rad/s]) and of v* [m/s].
    state_scales: tuple[float, float, float, float] = (0.05, 0.5, 0.05, 1.0)
    command_scale_m_s: float = 0.25
    # The stabiliser sees at most this much position error, so that it moves the cart toward a
    # distant x_ref at a bounded pace instead of tipping the pole for speed.
    max_position_error_m: float = 0.05


class MeasuredState(NamedTuple):
    """What o_k tells of the rig, in SI units."""

    x_m: float
    v_m_s: float  # v̂
    theta_rad: float
    omega_rad_s: float  # ω̂
    x_ref_m: float

    @classmethod
    def from_features(cls, features: np.ndarray, config: ControlConfig) -> MeasuredState:
        """Undo the normalisation of eq. obs_design (ω_max = ω_safe+)."""
        o = np.asarray(features, dtype=np.float64).reshape(-1)
        if o.shape != (8,):
            raise ValueError(f"expected the 8 features of eq. obs_design, got shape {o.shape}")
        return cls(
            x_m=o[0] * config.x_max_m,
            v_m_s=o[1] * config.v_max_m_s,
            theta_rad=math.atan2(o[3], o[2]),
            omega_rad_s=o[4] * config.omega_safe_plus_rad_s,
            x_ref_m=o[6] * config.x_max_m,
        )


class ReferenceController:
    """Energy swing-up, LQR catch: a `twin.trial.Policy` from o_k to a_k, shape (1,), |a| ≤ 1.

    Its only state is the mode (``balancing``), switched with hysteresis on |θ|. A trial from
    hanging rest starts outside the catch zone, so one instance may serve trial after trial
    (`twin.trial.run_trial` resets the environment, not the policy); `reset` returns it to
    swing-up for starts near the top.
    """

    def __init__(
        self,
        plant: PlantParameters,
        config: ControlConfig = ControlConfig(),
        tuning: Tuning = Tuning(),
    ):
        self.plant = plant
        self.config = config
        self.tuning = tuning
        self.design_model = speed_command_model(plant, config.dt_s)
        q = np.diag(1.0 / np.square(tuning.state_scales))
        r = np.array([[1.0 / tuning.command_scale_m_s**2]])
        self.gain = lqr_gain(*self.design_model, q, r)
        self.x_limit_m = config.x_safe_m - tuning.safeguard_margin_m
        self.reset()

    @classmethod
    def for_model(
        cls, model: str | Path | mujoco.MjModel, config: ControlConfig = ControlConfig()
    ) -> ReferenceController:
        """A fresh controller designed for a rig model (name, MJCF path or `MjModel`)."""
        return cls(PlantParameters.from_model(model), config)

    def reset(self) -> None:
        """Back to swing-up."""
        self.balancing = False

    def __call__(self, features: np.ndarray) -> np.ndarray:
        s = MeasuredState.from_features(features, self.config)
        energy = self.plant.energy_j(s.theta_rad, s.omega_rad_s) / self._energy_unit_j
        self.balancing = self._next_mode(s.theta_rad, energy)
        v_star_m_s = self._stabilise(s) if self.balancing else self._swing_up(s, energy)
        v_max = self.config.v_max_m_s
        return np.array([min(max(v_star_m_s, -v_max), v_max) / v_max])

    @property
    def _energy_unit_j(self) -> float:
        """m g l: the energies the switching rule and the swing-up gain are measured in."""
        p = self.plant
        return p.rod_mass_kg * p.gravity_m_s2 * p.length_m

    def _next_mode(self, theta_rad: float, energy: float) -> bool:
        """Balancing or not, given θ and (E - E_top)/(m g l): catch near the top, drop on a fall."""
        t = self.tuning
        if self.balancing:
            return abs(theta_rad) <= t.fall_angle_rad
        return abs(theta_rad) < t.catch_angle_rad and abs(energy) < t.catch_energy

    def _swing_up(self, s: MeasuredState, energy: float) -> float:
        """v* = v_max sat(k_E (E_top - E)/(m g l) sin θ) - k_x x, kept off the safeguard.

        The swing is centred on the rail's middle whatever x_ref: there it has the most travel.
        """
        t = self.tuning
        sin_theta = math.copysign(max(abs(math.sin(s.theta_rad)), t.sin_floor), s.theta_rad)
        pump = min(max(-t.energy_gain * energy * sin_theta, -1.0), 1.0)
        v_star_m_s = pump * self.config.v_max_m_s - t.centring_gain_1_s * s.x_m
        return self._stop_short_of_safeguard(v_star_m_s, s.x_m)

    def _stabilise(self, s: MeasuredState) -> float:
        """v* = -K (x - x_ref, v̂, θ, ω̂), x_ref clipped to ±(x_safe - margin).

        Held at ±x_safe itself, the cart would trip the position safeguard at the least motion.
        """
        t = self.tuning
        x_target_m = min(max(s.x_ref_m, -self.x_limit_m), self.x_limit_m)
        error_m = min(max(s.x_m - x_target_m, -t.max_position_error_m), t.max_position_error_m)
        state = np.array([error_m, s.v_m_s, s.theta_rad, s.omega_rad_s])
        return -float((self.gain @ state)[0])

    def _stop_short_of_safeguard(self, v_star_m_s: float, x_m: float) -> float:
        """Limit v* so that x + 3 T_s v* stays within ±(x_safe - margin): the cart slows down
        exponentially (time constant 3 T_s) toward that boundary and never trips the safeguard.
        """
        horizon_s = PREDICTION_STEPS * self.config.dt_s
        upper = (self.x_limit_m - x_m) / horizon_s
        lower = (-self.x_limit_m - x_m) / horizon_s
        return min(max(v_star_m_s, lower), upper)


#: Reference controllers by name: each makes a fresh policy for a rig model.
REFERENCE_CONTROLLERS: dict[str, Callable[..., ReferenceController]] = {
    "energy_lqr": ReferenceController.for_model,
}


def named(
    name: str, model: str | Path | mujoco.MjModel, config: ControlConfig = ControlConfig()
) -> ReferenceController:
    """A fresh reference controller by name (see `REFERENCE_CONTROLLERS`) for a rig model."""
    try:
        make = REFERENCE_CONTROLLERS[name]
    except KeyError:
        known = ", ".join(sorted(REFERENCE_CONTROLLERS))
        raise InputError(f"unknown reference controller {name!r}; known: {known}") from None
    return make(model, config)

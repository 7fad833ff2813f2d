"""The swing-up task: sensors, PLL estimators, safeguards and reward around the rig's physics.

One control step k (T_s = 20 ms): the agent's action a_k is the normalised speed command,
v*_k = a_k v_max (any real value is accepted); the safeguards turn it into the applied command
(clipped to ±v_max at the servo); the physics runs T_s; the encoders measure x_{k+1}, θ_{k+1}
and the PLLs update v̂, ω̂. The reward r_{k+1} is the report's, evaluated as printed on the
agent's command v*_k and the measurements of step k (those the action was chosen on); the
reward options of ``ControlConfig.reward`` (twin.reward) also see what the safeguards made of
v*_k, and the energy option the pendulum's ω0 = √(g/l) of the twin's rig (a randomised rig's
own: on a rig, that of the rod length the user states).

Choices the report leaves open:
- v*_{k-1} in the observation is the *applied* command of the previous step (after safeguards
  and clipping): it is the command the speed loop is actually following, i.e. part of the
  plant's state, and it stays within [-1, 1] once normalised.
- The action an agent stores is its own a_k, also when a safeguard overrides it: the
  safeguards belong to the environment (the report notes the agent learns to use them).
- x_ref is a constant (``x_ref_m``, an attribute replay and the CAN learner set from
  recorded frames), a schedule (twin.x_ref.XRefSchedule), which sets x_ref_k at every step
  from the episode's time k T_s, or random steps to train on (twin.x_ref.PracticeSteps),
  drawn with the task's generator (so that the run's seed and checkpoints hold them).
- The ``rod`` observation (``ControlConfig.observation``) adds the rod length l_stated the user
  states for the weight's position, (l_stated − l̄)/Δl with l̄ ± Δl the two positions
  (twin.models.ROD_POSITIONS_M): −1 short, +1 long. It is a setting of the DSP, not a
  measurement; the rig's true length may differ from it (a box's ±5 %).
- The ``integral`` observation adds I_k/I_max, I_k = clip(I_{k−1} + T_s (x_ref_k − x_k),
  ±I_max) while the measured pole is within θ_thresh of upright (region A's band), and 0
  outside it: the integral of the position error over the upright stretch, which lets a
  policy act as a PI controller does on a steady offset; reset while swinging, so that it
  does not wind up before the pole is caught. With a band (``integral_band_m`` > 0) I_k
  holds while |x_ref_k − x_k| exceeds it, as a PI controller's conditional integration: the
  transient of an x_ref step does not wind it up, only the offset left near x_ref counts.
- κ's ramp (``guard_penalty_ramp_s``) counts the task's control steps over all its episodes
  (``steps_run``, kept in checkpoints): in training, the twin's steps since the run began. An
  evaluation's own task counts its own steps.
- Restarts anywhere (``anywhere_share`` > 0, a training aid the twin has and the rig has
  not): that share of the task's episodes starts at a state drawn with the task's generator,
  the cart at rest at x uniform within ±``ANYWHERE_X_M``, θ uniform over the
  circle and ω uniform within ±2 ω0 (ω0 = √(g/l): the speed through the bottom of a swing
  with the energy of resting upright), so that the agent meets every energy of a swing-up
  from the start, not only those its own pumping reaches; the PLLs lock on at rest and catch
  up within a few steps. The rest start from hanging rest.
- Reaching |x| > x_max is the rig's hard shutdown: the episode ends as a truncation
  (discount 1), not a terminal state. A terminal value of 0 would exceed the value of hanging
  (region B, about -0.5 to -1), which would reward crashing into the limit.
"""

from __future__ import annotations

import collections
import math
import operator

import numpy as np
from dm_control.suite import base
from dm_env import specs

from twin.cli import InputError
from twin.config import ControlConfig
from twin.estimators import PLL, PhaseDetectorPLL
from twin.models import ROD_POSITIONS_M
from twin.physics import RigPhysics
from twin.reward import Region, StepInputs, step_reward
from twin.safeguard import Safeguard, Safeguards
from twin.sensors import Encoders
from twin.x_ref import PracticeSteps, XRefSchedule

#: How far from x = 0 a restart anywhere puts the cart [m].
ANYWHERE_X_M = 0.1


def check_share(name: str, share: float) -> None:
    """ValueError naming ``name`` unless ``share``, a share of restarts (anywhere, or with a
    demonstration: twin.demonstration), is in [0, 1]."""
    if not 0 <= share <= 1:
        raise ValueError(f"{name} must lie in [0, 1], got {share}")


#: The centre and half-span of the two rod positions: the ``rod`` feature's scale [m].
_ROD_CENTRE_M = (ROD_POSITIONS_M[0] + ROD_POSITIONS_M[1]) / 2
_ROD_HALF_SPAN_M = (ROD_POSITIONS_M[1] - ROD_POSITIONS_M[0]) / 2

#: The task's state between steps (attribute paths), as ``get_state`` returns it.
_STATE = (
    "v_pll.y",
    "v_pll.integral",
    "v_pll.speed",
    "omega_pll.y",
    "omega_pll.integral",
    "omega_pll.speed",
    "safeguards.position.active",
    "safeguards.position.direction",
    "safeguards.angular_speed.active",
    "x_measured_m",
    "theta_measured_rad",
    "a",
    "v_star_applied_m_s",
    "active_safeguard",
    "last_reward",
    "region",
)


class SwingUp(base.Task):
    """Swing the pole up from hanging rest and hold it upright at x_ref."""

    def __init__(
        self,
        config: ControlConfig = ControlConfig(),
        *,
        x_ref_m: float | XRefSchedule | PracticeSteps = 0.0,
        randomize_initial_state: bool = False,
        anywhere_share: float = 0.0,
        stated_rod_length_m: float | None = None,
        random=None,
    ):
        schedule = x_ref_m if isinstance(x_ref_m, XRefSchedule) else None
        practice = x_ref_m if isinstance(x_ref_m, PracticeSteps) else None
        values = schedule.x_m if schedule else (practice.range_m,) if practice else (x_ref_m,)
        for value in values:
            if not abs(value) <= config.x_safe_m:
                raise InputError(
                    f"x_ref_m must lie within ±x_safe = ±{config.x_safe_m} m, got {value}"
                )
        if config.observation == "rod" and stated_rod_length_m is None:
            raise ValueError("the rod observation needs the stated rod length")
        check_share("anywhere_share", anywhere_share)
        super().__init__(random=random)
        self.config = config
        self.stated_rod_length_m = stated_rod_length_m
        self.x_ref_schedule = schedule
        self.x_ref_practice = practice
        self.x_ref_m = schedule(0.0) if schedule else 0.0 if practice else float(x_ref_m)
        self.x_ref_next_s = math.inf  # when practice draws the next x_ref
        self.x_error_integral_m_s = 0.0  # I_k of the integral observation
        self.steps_run = 0  # control steps over all episodes, for κ's ramp
        self.randomize_initial_state = randomize_initial_state
        self.anywhere_share = anywhere_share
        self.encoders = Encoders(config.x_resolution_m, config.theta_resolution_rad)
        self.v_pll = PLL(config.pll_f0_hz, config.pll_d, config.dt_s)
        self.omega_pll = PhaseDetectorPLL(config.pll_f0_hz, config.pll_d, config.dt_s)
        self.safeguards = Safeguards(config)

    def action_spec(self, physics: RigPhysics) -> specs.Array:
        """One unbounded normalised speed command a (v* = a v_max); |a| > 1 is region C."""
        return specs.Array(shape=(1,), dtype=np.float64, name="a")

    def initialize_episode(self, physics: RigPhysics) -> None:
        """Hanging at rest at x = 0 (θ = π), or near it when randomised; or, the share
        ``anywhere_share`` of episodes, anywhere (module docstring)."""
        x_m, theta_rad, omega_rad_s = 0.0, math.pi, 0.0
        if self.anywhere_share and self.random.uniform() < self.anywhere_share:
            x_m = self.random.uniform(-ANYWHERE_X_M, ANYWHERE_X_M)
            theta_rad = self.random.uniform(-math.pi, math.pi)
            omega_max_rad_s = 2 * physics.swing_frequency_rad_s()
            omega_rad_s = self.random.uniform(-omega_max_rad_s, omega_max_rad_s)
        elif self.randomize_initial_state:
            x_m = self.random.uniform(-0.05, 0.05)
            theta_rad += self.random.uniform(-0.1, 0.1)
        physics.set_state(x_m, theta_rad, omega_rad_s=omega_rad_s)
        physics.set_speed_command(0.0)
        self.encoders.theta_offset_rad = physics.theta_encoder_offset_rad()
        self.safeguards.reset()
        self.x_measured_m, self.theta_measured_rad = self.encoders.measure(x_m, theta_rad)
        self.v_pll.reset(self.x_measured_m)
        self.omega_pll.reset(self.theta_measured_rad)
        self.a = 0.0
        self.v_star_applied_m_s = 0.0
        self.active_safeguard = Safeguard.NONE
        self.last_reward, self.region = 0.0, Region.B
        self.x_error_integral_m_s = 0.0
        if self.x_ref_schedule is not None:
            self.x_ref_m = self.x_ref_schedule(0.0)
        if self.x_ref_practice is not None:
            self.x_ref_m, self.x_ref_next_s = 0.0, self.x_ref_practice.hold_s
        super().initialize_episode(physics)

    def before_step(self, action, physics: RigPhysics) -> None:
        a = float(np.asarray(action, dtype=np.float64).reshape(-1)[0])
        if not math.isfinite(a):
            raise ValueError(f"action must be a finite normalised speed command, got {a}")
        c = self.config
        v_star_m_s = a * c.v_max_m_s
        self.v_star_applied_m_s, self.active_safeguard = self.safeguards.apply(
            v_star_m_s, self.x_measured_m, self.omega_pll.speed
        )
        step = StepInputs(
            v_star_m_s,
            self.theta_measured_rad,
            self.omega_pll.speed,
            self.x_measured_m,
            self.x_ref_m,
            self.v_star_applied_m_s,
            self.active_safeguard != Safeguard.NONE,
            physics.swing_frequency_rad_s(),
        )
        self.last_reward, self.region = step_reward(step, c, self.penalty_share)
        self.steps_run += 1
        self.a = a
        physics.set_speed_command(self.v_star_applied_m_s)

    @property
    def penalty_share(self) -> float:
        """How much of the safeguard penalty the next step takes: min(1, n T_s / R) at step n
        with a ramp R (``guard_penalty_ramp_s``), else 1."""
        ramp_s = self.config.guard_penalty_ramp_s
        return min(1.0, self.steps_run * self.config.dt_s / ramp_s) if ramp_s > 0 else 1.0

    def after_step(self, physics: RigPhysics) -> None:
        self.x_measured_m, self.theta_measured_rad = self.encoders.measure(
            physics.cart_position_m(), physics.pole_angle_rad()
        )
        self.v_pll.update(self.x_measured_m)
        self.omega_pll.update(self.theta_measured_rad)
        if self.x_ref_schedule is not None:  # x_ref_{k+1} at t = (k+1) T_s; a step's time on
            k = round(physics.time() / self.config.dt_s)  # the grid holds despite rounding
            self.x_ref_m = self.x_ref_schedule(k * self.config.dt_s + 1e-9)
        practice = self.x_ref_practice
        if practice is not None and physics.time() >= self.x_ref_next_s - 1e-9:
            self.x_ref_m = self.random.uniform(-practice.range_m, practice.range_m)
            self.x_ref_next_s += practice.hold_s
        if self.config.observation == "integral":
            self._integrate_x_error()

    def _integrate_x_error(self) -> None:
        """I_k of the ``integral`` observation (module docstring), on the measurements of k."""
        c = self.config
        if abs(self.theta_measured_rad) >= c.theta_thresh_rad:
            self.x_error_integral_m_s = 0.0
            return
        error_m = self.x_ref_m - self.x_measured_m
        if c.integral_band_m > 0 and abs(error_m) > c.integral_band_m:
            return
        integral = self.x_error_integral_m_s + c.dt_s * error_m
        limit = c.integral_limit_m_s
        self.x_error_integral_m_s = min(max(integral, -limit), limit)

    def features(self) -> np.ndarray:
        """The report's observation o_k (eq. obs_design), ω_max = ω_safe+; with the ``rod``
        observation the stated rod length after it, with ``integral`` I_k/I_max."""
        c = self.config
        report = [
            self.x_measured_m / c.x_max_m,
            self.v_pll.speed / c.v_max_m_s,
            math.cos(self.theta_measured_rad),
            math.sin(self.theta_measured_rad),
            self.omega_pll.speed / c.omega_safe_plus_rad_s,
            self.v_star_applied_m_s / c.v_max_m_s,
            self.x_ref_m / c.x_max_m,
            (self.x_ref_m - self.x_measured_m) / (2 * c.x_max_m),
        ]
        if c.observation == "rod":
            return np.array(
                [*report, (self.stated_rod_length_m - _ROD_CENTRE_M) / _ROD_HALF_SPAN_M]
            )
        if c.observation == "integral":
            return np.array([*report, self.x_error_integral_m_s / c.integral_limit_m_s])
        return np.array(report)

    def get_observation(self, physics: RigPhysics) -> collections.OrderedDict:
        """``features`` is what an agent sees; the rest is for logging and evaluation."""
        return collections.OrderedDict(
            features=self.features(),
            true_state=np.array(
                [
                    physics.cart_position_m(),
                    physics.cart_velocity_m_s(),
                    physics.pole_angle_rad(),
                    physics.pole_angular_velocity_rad_s(),
                ]
            ),
            measured=np.array([self.x_measured_m, self.theta_measured_rad]),
            estimates=np.array([self.v_pll.speed, self.omega_pll.speed]),
            command=np.array([self.a, self.v_star_applied_m_s]),
            x_ref=np.array(self.x_ref_m),
            safeguard=np.array(int(self.active_safeguard)),
            region=np.array(int(self.region)),
        )

    def get_reward(self, physics: RigPhysics) -> float:
        return self.last_reward

    def get_state(self) -> np.ndarray:
        """Everything the task carries from step to step, for exact checkpoints (with x_ref
        practice also x_ref and when the next is drawn, with the integral observation I_k,
        with κ's ramp the steps run)."""
        return np.array([float(operator.attrgetter(path)(self)) for path in self._state_paths])

    def set_state(self, state: np.ndarray) -> None:
        """Restore what ``get_state`` returned; flags and enums get their types back."""
        if len(state) != len(self._state_paths):
            raise InputError(
                f"a task state of {len(state)} values, this task has {len(self._state_paths)}: "
                "was it saved with x_ref practice, the integral observation or κ's ramp, and "
                "restored without, or the other way?"
            )
        for path, value in zip(self._state_paths, state, strict=True):
            owner_path, _, name = path.rpartition(".")
            owner = operator.attrgetter(owner_path)(self) if owner_path else self
            kind = type(getattr(owner, name))
            setattr(owner, name, kind(int(value)) if issubclass(kind, int) else float(value))

    @property
    def _state_paths(self) -> tuple[str, ...]:
        practice = ("x_ref_m", "x_ref_next_s") if self.x_ref_practice else ()
        integral = ("x_error_integral_m_s",) if self.config.observation == "integral" else ()
        ramp = ("steps_run",) if self.config.guard_penalty_ramp_s > 0 else ()
        return _STATE + practice + integral + ramp

    def get_termination(self, physics: RigPhysics) -> float | None:
        """Discount 1 (truncation) at the hard shutdown |x| > x_max, else None (continue)."""
        return 1.0 if abs(physics.cart_position_m()) > self.config.x_max_m else None

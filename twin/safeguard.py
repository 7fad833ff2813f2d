"""The report's two safeguards (section Safeguarding) as small state machines.

Each takes the agent's speed command and the measurements of step k and either passes the
command through or overrides it, reporting whether it is active. The position safeguard wins
when both are active: it protects the hardware (the hard shutdown at |x| > x_max). With
``ControlConfig.safeguards`` False neither acts (the command is only clipped): a trial then
shows whether a controller needs them; the hard shutdown stays.
"""

from __future__ import annotations

import enum
import math

import numpy as np

from twin.config import ControlConfig


class Safeguard(enum.IntEnum):
    """Which safeguard set the applied command (0 = none, the agent's command applied)."""

    NONE = 0
    POSITION = 1
    ANGULAR_SPEED = 2


#: How far ahead the position safeguard predicts the cart, in control steps (the report's 3).
PREDICTION_STEPS = 3


class PositionSafeguard:
    """If |x + 3 T_s v*| >= x_safe, drive -sign(x) v_max until x ≈ 0 (|x| <= x_release).

    The report's listing compares with x_max but its table names x_safe = 0.17 m as the
    safeguarded position; we use x_safe so that the cart stops before the hard limit. v* in the
    prediction is the command clipped to ±v_max, the speed the servo will actually run.
    """

    def __init__(self, config: ControlConfig):
        self.config = config
        self.reset()

    def reset(self) -> None:
        self.active = False
        self.direction = 0.0

    def __call__(self, x_m: float, v_star_m_s: float) -> float | None:
        """The override command, or None when inactive."""
        c = self.config
        if not self.active:
            v_clipped = min(max(v_star_m_s, -c.v_max_m_s), c.v_max_m_s)
            if abs(x_m + PREDICTION_STEPS * c.dt_s * v_clipped) >= c.x_safe_m:
                self.active = True
                self.direction = -math.copysign(1.0, x_m)
        elif self.direction * x_m >= -c.x_release_m:
            self.active = False
        return self.direction * c.v_max_m_s if self.active else None


class AngularSpeedSafeguard:
    """If |ω̂| >= ω_safe+, command v* = 0 until |ω̂| <= ω_safe−: no energy is fed in."""

    def __init__(self, config: ControlConfig):
        self.config = config
        self.reset()

    def reset(self) -> None:
        self.active = False

    def __call__(self, omega_hat_rad_s: float) -> float | None:
        """The override command, or None when inactive."""
        if abs(omega_hat_rad_s) >= self.config.omega_safe_plus_rad_s:
            self.active = True
        elif abs(omega_hat_rad_s) <= self.config.omega_safe_minus_rad_s:
            self.active = False
        return 0.0 if self.active else None


class Safeguards:
    """Both safeguards in front of the servo: the agent's command in, the applied command out
    (or only clipped, if ``config.safeguards`` is False)."""

    def __init__(self, config: ControlConfig):
        self.position = PositionSafeguard(config)
        self.angular_speed = AngularSpeedSafeguard(config)
        self.v_max_m_s = config.v_max_m_s
        self.enabled = config.safeguards

    def reset(self) -> None:
        self.position.reset()
        self.angular_speed.reset()

    def apply(
        self, v_star_m_s: float, x_m: float, omega_hat_rad_s: float
    ) -> tuple[float, Safeguard]:
        """The applied command (clipped to ±v_max) and the safeguard that set it."""
        clipped = min(max(v_star_m_s, -self.v_max_m_s), self.v_max_m_s)
        if not self.enabled:
            return clipped, Safeguard.NONE
        position_override = self.position(x_m, v_star_m_s)
        speed_override = self.angular_speed(omega_hat_rad_s)
        if position_override is not None:
            return position_override, Safeguard.POSITION
        if speed_override is not None:
            return speed_override, Safeguard.ANGULAR_SPEED
        return clipped, Safeguard.NONE


def count_activations(active: np.ndarray) -> int:
    """How often a safeguard switched on in a series of its active flags (rising edges)."""
    active = np.concatenate([[False], np.asarray(active, dtype=bool)]).astype(int)
    return int(np.sum(np.diff(active) == 1))

"""The report's reward (section Reward Design): three regions of priority C < B < A.

All rewards scale with (1 - γ) so that returns stay within [-1, 1] outside region C.

Region C, the command outside the servo's range (|v*| > v_max). The printed formula
(1-γ)((|v*| - v_max)/v_max - 1) grows with |v*|, contradicting its stated range
[-∞, -(1-γ)] and the text (the reward must rise as v* moves back toward its allowed range).
We implement the reading consistent with both: r = -(1-γ)((|v*| - v_max)/v_max + 1), which
is -(1-γ) at |v*| = v_max and falls without bound beyond.

Boundaries the report leaves open: |v*| = v_max belongs to B/A (the command is feasible, and
C's value there equals B's minimum); |θ| = θ_thresh belongs to A. In region A, |ω̂|/ω_safe+ is
capped at 1, and so is |x_ref - x|/(2 x_max), so that the stated range [-(1-γ)/2, (1-γ)] holds
also when the estimate overshoots ω_safe+ before the safeguard brings it down, or the cart
stands beyond x_max against an end stop.
"""

from __future__ import annotations

import enum
import math

from twin.config import ControlConfig


class Region(enum.IntEnum):
    """The reward region of a step, in ascending priority."""

    C = 0
    B = 1
    A = 2


def reward(
    v_star_m_s: float,
    theta_rad: float,
    omega_hat_rad_s: float,
    x_m: float,
    x_ref_m: float,
    config: ControlConfig,
) -> tuple[float, Region]:
    """r_{k+1} and its region for the agent's command v*_k and the measurements of step k."""
    scale = 1.0 - config.gamma
    if abs(v_star_m_s) > config.v_max_m_s:
        return -scale * ((abs(v_star_m_s) - config.v_max_m_s) / config.v_max_m_s + 1), Region.C
    if abs(theta_rad) > config.theta_thresh_rad:
        return 0.25 * scale * (math.cos(theta_rad) - 3), Region.B
    omega_share = min(abs(omega_hat_rad_s) / config.omega_safe_plus_rad_s, 1.0)
    position_share = min(abs(x_ref_m - x_m) / (2 * config.x_max_m), 1.0)
    return 0.25 * (3 * (1 - omega_share) + 3 * (1 - position_share) - 2) * scale, Region.A

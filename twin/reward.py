"""The report's reward (section Reward Design): three regions of priority C < B < A; and
named options that account for the safeguards and for x_ref (``REWARDS``).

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

The options (``ControlConfig.reward``; κ = ``guard_penalty``, σ_x = ``tracking_scale_m``),
with e = x_ref - x, v*_S the applied command and clip(v*) the agent's command clipped to
±v_max:

- ``report``: the report's, as above. Region A's position term is p(e) = 1 - |e|/(2 x_max):
  its slope, 1/(2 x_max) = 2.5 /m, is the same everywhere, so a cart 1 cm beside x_ref loses
  only 0.019 (1-γ) (under a fortieth of A's range), little against the ω̂ term.
- ``tracking``: region A with p(e) = ½ (1 - |e|/(2 x_max)) + ½ exp(-|e|/σ_x): the report's
  slope far away (halved), and near x_ref one of 1/(2 σ_x) = 25 /m more; 1 cm costs
  0.16 (1-γ). p stays within [0, 1], so the regions' ranges hold.
- ``guarded``: the report's r minus κ (1-γ) in every step in which a safeguard set the
  command (its activity): using a safeguard costs, so relying on it does not pay.
- ``guard_gap``: the report's r minus κ (1-γ) |clip(v*) - v*_S| / (2 v_max), the gap between
  what the agent commanded and what was applied (its intervention, 0 to 1 per step).
- ``guarded_tracking``: ``tracking`` minus the activity penalty of ``guarded``.
- ``guarded_tracking_energy``: ``guarded_tracking`` with region B's cos θ replaced by the
  swing's energy term ε = max(-1, 1 - |e - 1|), e = ω̂²/(2 ω0²) + cos θ the pole's energy in
  units of m g l (1 resting upright, -1 hanging; ω0 = √(g/l), the pendulum's small-swing
  frequency): r_B = ¼ (1-γ)(ε - 3). At rest ε is the report's cos θ; in a swing it pays
  every step's gain of energy at once, where the height pays it only at the swing's turning
  point, and it pays least an excess that would carry the pole over the top. ε ∈ [-1, 1], so
  r_B ∈ [-(1-γ), -(1-γ)/2] and the regions' order holds.

With the penalties r lies κ (1-γ) lower at most than the region's range. With a ramp
(``guard_penalty_ramp_s`` = R > 0) the penalty of step n of the task (counted over all its
episodes) is taken min(1, n T_s / R) times: κ grows from 0 over training's first R seconds.
"""

from __future__ import annotations

import enum
import math
import typing
from collections.abc import Callable
from typing import NamedTuple

if typing.TYPE_CHECKING:
    from twin.config import ControlConfig


class Region(enum.IntEnum):
    """The reward region of a step, in ascending priority."""

    C = 0
    B = 1
    A = 2


class StepInputs(NamedTuple):
    """What a step's reward is evaluated on: the agent's command v*_k and the measurements of
    step k, and what the safeguards made of the command."""

    v_star_m_s: float
    theta_rad: float
    omega_hat_rad_s: float
    x_m: float
    x_ref_m: float
    v_star_applied_m_s: float = 0.0
    guarded: bool = False  # a safeguard set the applied command
    omega0_rad_s: float = 0.0  # ω0 = √(g/l) of the rig's pendulum, for the energy term; 0: unknown


PositionTerm = Callable[[float, "ControlConfig"], float]
SwingTerm = Callable[[StepInputs], float]


def report_swing(step: StepInputs) -> float:
    """The report's region-B term: the pole's height cos θ."""
    return math.cos(step.theta_rad)


def energy_swing(step: StepInputs) -> float:
    """ε = max(-1, 1 - |e - 1|), e = ω̂²/(2 ω0²) + cos θ: the swing's energy, in units of
    m g l, short of or beyond that of resting upright (1)."""
    if not step.omega0_rad_s > 0:
        raise ValueError("the energy term needs the pendulum's ω0 = √(g/l) (StepInputs)")
    energy = 0.5 * (step.omega_hat_rad_s / step.omega0_rad_s) ** 2 + math.cos(step.theta_rad)
    return max(-1.0, 1.0 - abs(energy - 1.0))


def report_position(error_m: float, config: ControlConfig) -> float:
    """The report's region-A position term 1 - |x_ref - x|/(2 x_max), capped to [0, 1]."""
    return 1 - min(abs(error_m) / (2 * config.x_max_m), 1.0)


def tracking_position(error_m: float, config: ControlConfig) -> float:
    """½ (report's term) + ½ exp(-|x_ref - x|/σ_x): steep near x_ref, in [0, 1]."""
    near = math.exp(-abs(error_m) / config.tracking_scale_m)
    return 0.5 * report_position(error_m, config) + 0.5 * near


def regions(
    step: StepInputs,
    config: ControlConfig,
    position: PositionTerm = report_position,
    swing: SwingTerm = report_swing,
) -> tuple[float, Region]:
    """The report's regions C, B, A, region A with the position term ``position`` and region B
    with the swing term ``swing``."""
    scale = 1.0 - config.gamma
    v_star_m_s, theta_rad = step.v_star_m_s, step.theta_rad
    if abs(v_star_m_s) > config.v_max_m_s:
        return -scale * ((abs(v_star_m_s) - config.v_max_m_s) / config.v_max_m_s + 1), Region.C
    if abs(theta_rad) > config.theta_thresh_rad:
        return 0.25 * scale * (swing(step) - 3), Region.B
    omega_share = min(abs(step.omega_hat_rad_s) / config.omega_safe_plus_rad_s, 1.0)
    x_term = position(step.x_ref_m - step.x_m, config)
    return 0.25 * (3 * (1 - omega_share) + 3 * x_term - 2) * scale, Region.A


def reward(
    v_star_m_s: float,
    theta_rad: float,
    omega_hat_rad_s: float,
    x_m: float,
    x_ref_m: float,
    config: ControlConfig,
) -> tuple[float, Region]:
    """The report's r_{k+1} and its region for the agent's command v*_k and the measurements
    of step k."""
    return regions(StepInputs(v_star_m_s, theta_rad, omega_hat_rad_s, x_m, x_ref_m), config)


def guard_activity(step: StepInputs, config: ControlConfig) -> float:
    """κ (1-γ) if a safeguard set the command, else 0."""
    return config.guard_penalty * (1 - config.gamma) * step.guarded


def guard_gap(step: StepInputs, config: ControlConfig) -> float:
    """κ (1-γ) |clip(v*) - v*_S| / (2 v_max): how far the safeguards moved the command."""
    v_max = config.v_max_m_s
    clipped = min(max(step.v_star_m_s, -v_max), v_max)
    gap = abs(clipped - step.v_star_applied_m_s) / (2 * v_max)
    return config.guard_penalty * (1 - config.gamma) * gap


class RewardOption(NamedTuple):
    """A named reward: region A's position term, a safeguard penalty subtracted (or None), and
    region B's swing term."""

    position: PositionTerm
    penalty: Callable[[StepInputs, ControlConfig], float] | None
    swing: SwingTerm = report_swing


#: The rewards by name (``ControlConfig.reward``), each defined in the module's docstring.
REWARDS = {
    "report": RewardOption(report_position, None),
    "tracking": RewardOption(tracking_position, None),
    "guarded": RewardOption(report_position, guard_activity),
    "guard_gap": RewardOption(report_position, guard_gap),
    "guarded_tracking": RewardOption(tracking_position, guard_activity),
    "guarded_tracking_energy": RewardOption(tracking_position, guard_activity, energy_swing),
}


def step_reward(
    step: StepInputs, config: ControlConfig, penalty_share: float = 1.0
) -> tuple[float, Region]:
    """r_{k+1} of the reward ``config.reward`` and the step's region (the report's), its
    safeguard penalty taken ``penalty_share`` times (κ's ramp, ``guard_penalty_ramp_s``)."""
    option = REWARDS[config.reward]
    value, region = regions(step, config, option.position, option.swing)
    if option.penalty is not None:
        value -= penalty_share * option.penalty(step, config)
    return value, region

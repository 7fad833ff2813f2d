"""The control framework's parameters, with the defaults of the report's Tab. symbollist.

The plant's parameters (m_rod, m_cart, l) live in the MJCF models; everything the DSP-side
control framework uses lives here, each field with the table's symbol.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from twin.reward import REWARDS

#: What an agent can see, by name, and its width: ``report`` is the report's 8-vector
#: o_k (eq. obs_design); ``rod`` is o_k and the rod length the user states for the weight's
#: position (twin.task), so that one policy can serve both positions; ``integral`` is o_k and
#: the integral of x_ref − x over the upright stretch (twin.task), so that a policy can
#: remove a steady offset from x_ref.
OBSERVATIONS = {"report": 8, "rod": 9, "integral": 9}
#: Each observation's mirror image feature by feature (the rig reflected about x = 0: x, θ,
#: every speed and command, x_ref negated; cos θ and the stated rod length kept), for
#: mirrored replay (twin.train --mirror): the rig, the safeguards and every reward are even
#: under it (tests/test_mirror.py).
_REPORT_MIRROR = (-1, -1, 1, -1, -1, -1, -1, -1)
MIRROR_SIGNS = {
    "report": _REPORT_MIRROR,
    "rod": (*_REPORT_MIRROR, 1),
    "integral": (*_REPORT_MIRROR, -1),
}


@dataclass(frozen=True)
class ControlConfig:
    """What the real-time side of the rig knows: limits, thresholds, estimator tuning."""

    f_s_hz: float = 50.0  # f_s, sampling frequency
    x_max_m: float = 0.2  # x_max, maximum linear position (hard shutdown beyond it)
    x_safe_m: float = 0.17  # x_safe, safeguarded linear position
    v_max_m_s: float = 0.5  # v_max, maximum linear velocity
    theta_thresh_rad: float = math.pi / 4  # θ_thresh, angle-minimisation threshold
    omega_safe_plus_rad_s: float = 6 * math.pi  # ω_safe+, safeguarded upper limit for ω
    omega_safe_minus_rad_s: float = math.pi / 10  # ω_safe−, safeguarded lower limit for ω
    pll_f0_hz: float = 7.0  # f_0, PLL bandwidth
    pll_d: float = 1.0  # d, PLL damping factor
    gamma: float = 0.95  # γ, discount factor (scales the reward ranges)
    # Not in the table: the position safeguard releases once |x| <= this ("until x ≈ 0"),
    # one control step of travel at v_max.
    x_release_m: float = 0.01
    # Not in the table: encoder resolutions (0 = ideal). 0.1 mm on the rail; 4096 counts/rev.
    x_resolution_m: float = 1e-4
    theta_resolution_rad: float = 2 * math.pi / 4096
    # Not in the report: the reward, by name (twin.reward.REWARDS); "report" is the report's.
    reward: str = "report"
    # κ, the weight of the safeguard penalty of the "guarded" rewards, in units of (1 - γ).
    guard_penalty: float = 0.5
    # The guarded rewards' κ grows linearly from 0 to guard_penalty over the task's first this
    # many seconds of control steps (across episodes: training time), so that the cost does not
    # stand in the way of learning to swing up; 0: κ from the first step [s].
    guard_penalty_ramp_s: float = 0.0
    # σ_x, the length scale of the "tracking" rewards' position term (twin.reward) [m].
    tracking_scale_m: float = 0.02
    # Not in the report: what the agent sees, by name (OBSERVATIONS); "report" is eq. obs_design.
    observation: str = "report"
    # I_max, the bound of the ``integral`` observation's ∫ (x_ref − x) dt [m·s]: 2.5 cm for 2 s.
    integral_limit_m_s: float = 0.05
    # The ``integral`` observation's band: I integrates only while |x_ref − x| ≤ this [m], and
    # holds outside it (conditional integration), so that a step of x_ref does not wind it up;
    # 0: at any error.
    integral_band_m: float = 0.0
    # Not in the report: False disables both safeguards (the hard limit |x| > x_max stays),
    # to see whether a controller needs them.
    safeguards: bool = True

    def __post_init__(self) -> None:
        if self.reward not in REWARDS:
            raise ValueError(
                f"unknown reward {self.reward!r}; known: {', '.join(REWARDS)} (twin.reward)"
            )
        if self.observation not in OBSERVATIONS:
            raise ValueError(
                f"unknown observation {self.observation!r}; known: {', '.join(OBSERVATIONS)}"
            )
        if not isinstance(self.safeguards, bool):
            raise ValueError(f"ControlConfig.safeguards must be a bool, got {self.safeguards!r}")
        for field in fields(self):
            value = getattr(self, field.name)
            if field.name in ("reward", "observation", "safeguards"):
                continue
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(
                    f"ControlConfig.{field.name} must be finite and >= 0, got {value!r}"
                )
        positive = ("f_s_hz", "x_max_m", "v_max_m_s", "omega_safe_plus_rad_s", "pll_f0_hz")
        for name in (*positive, "tracking_scale_m", "integral_limit_m_s"):
            if getattr(self, name) <= 0:
                raise ValueError(f"ControlConfig.{name} must be > 0")
        if not self.x_safe_m < self.x_max_m:
            raise ValueError("ControlConfig.x_safe_m must be below x_max_m")
        if not self.omega_safe_minus_rad_s < self.omega_safe_plus_rad_s:
            raise ValueError(
                "ControlConfig.omega_safe_minus_rad_s must be below omega_safe_plus_rad_s"
            )
        if not self.gamma < 1:
            raise ValueError("ControlConfig.gamma must lie in [0, 1)")

    @property
    def obs_dim(self) -> int:
        """dim(o), the width of what the agent sees."""
        return OBSERVATIONS[self.observation]

    @property
    def mirror_signs(self) -> tuple[int, ...]:
        """The sign of each feature in the observation's mirror image (``MIRROR_SIGNS``)."""
        return MIRROR_SIGNS[self.observation]

    @property
    def dt_s(self) -> float:
        """T_s = 1/f_s, the control period."""
        return 1.0 / self.f_s_hz

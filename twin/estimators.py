"""The report's PLL speed estimators (appendix State Estimation), discretised at the control rate.

Both are a virtual integrator y' = u "controlled" by a PI element u = K_P e + K_I ∫e; at lock,
u tracks the derivative of the input (eq. locked_PLL), so u is the speed estimate. No plant
parameter is used. The linear PLL uses e = x - y; the phase-detector PLL uses
e = sin θ cos y - sin y cos θ = sin(θ - y), smooth across the ±π wrap of θ.

Discretisation (our choice, the report is silent): the loop runs at T_s as

    e_k = detector(input_k, y_k),  u_k = K_P e_k + i_k,
    y_{k+1} = y_k + T_s u_k,       i_{k+1} = i_k + T_s K_I e_k,

with the gains placed so that the discrete closed loop has the poles z = exp(s T_s) of the
continuous design s^2 + 2 d ω0 s + ω0^2 (pole matching): both at exp(-ω0 T_s) ≈ 0.415 for the
table's f0 = 7 Hz, d = 1. Taking the continuous gains K_P = 2 d ω0, K_I = ω0^2 instead is
fragile at ω0 T_s ≈ 0.88: in the common Euler form whose u_k uses the already-updated integral
it puts a pole at -1.18 (recipe-findings §4).
"""

from __future__ import annotations

import cmath
import math

import numpy as np


def pll_gains(f0_hz: float, d: float, dt_s: float) -> tuple[float, float]:
    """K_P, K_I of the discrete loop whose poles match those of the continuous PLL."""
    omega0 = 2 * math.pi * f0_hz
    root = cmath.sqrt(d * d - 1)
    z1, z2 = (cmath.exp(omega0 * (-d + sign * root) * dt_s) for sign in (1, -1))
    k_p = (2 - (z1 + z2).real) / dt_s
    k_i = ((1 - z1) * (1 - z2)).real / dt_s**2
    return k_p, k_i


def closed_loop_poles(k_p: float, k_i: float, dt_s: float) -> np.ndarray:
    """Poles of the discrete loop: roots of z^2 - (2 - T_s K_P) z + (1 - T_s K_P + T_s^2 K_I)."""
    return np.roots([1.0, -(2 - dt_s * k_p), 1 - dt_s * k_p + dt_s**2 * k_i])


class PLL:
    """Linear PLL: estimates the speed of a position signal (v̂ from x)."""

    def __init__(self, f0_hz: float, d: float, dt_s: float):
        self.k_p, self.k_i = pll_gains(f0_hz, d, dt_s)
        self.dt_s = dt_s
        self.reset(0.0)

    def reset(self, value: float) -> None:
        """Lock onto ``value`` at rest: y = value, zero speed."""
        self.y = value
        self.integral = 0.0
        self.speed = 0.0

    def error(self, measured: float) -> float:
        return measured - self.y

    def update(self, measured: float) -> float:
        """Feed one sample, return the speed estimate u_k."""
        error = self.error(measured)
        self.speed = self.k_p * error + self.integral
        self.integral += self.dt_s * self.k_i * error
        self.y += self.dt_s * self.speed
        return self.speed


class PhaseDetectorPLL(PLL):
    """PLL with the report's phase detector: estimates ω̂ from an angle wrapped to [-π, π]."""

    def error(self, measured: float) -> float:
        return math.sin(measured) * math.cos(self.y) - math.sin(self.y) * math.cos(measured)

    def update(self, measured: float) -> float:
        speed = super().update(measured)
        self.y = math.remainder(self.y, 2 * math.pi)  # keep the virtual phase bounded
        return speed

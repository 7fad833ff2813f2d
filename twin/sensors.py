"""The rig's encoders: it measures only the cart position x and the pole angle θ."""

from __future__ import annotations

import math


def wrap_angle(theta_rad: float) -> float:
    """θ wrapped to [-π, π], as the rig's angle sensor reports it."""
    return math.remainder(theta_rad, 2 * math.pi)


def quantise(value: float, resolution: float) -> float:
    """An encoder reading: ``value`` rounded to whole counts of ``resolution`` (0 = ideal)."""
    return round(value / resolution) * resolution if resolution > 0 else value


class Encoders:
    """Position and angle encoders with configurable resolution; the angle encoder may be
    mounted ``theta_offset_rad`` off (a rig's model says how far: ``models.theta_offset_rad``)."""

    def __init__(
        self, x_resolution_m: float, theta_resolution_rad: float, theta_offset_rad: float = 0.0
    ):
        self.x_resolution_m = x_resolution_m
        self.theta_resolution_rad = theta_resolution_rad
        self.theta_offset_rad = theta_offset_rad

    def measure(self, x_m: float, theta_rad: float) -> tuple[float, float]:
        """Measured (x, θ) for the true state: θ + offset, quantised, then wrapped to [-π, π]."""
        return (
            quantise(x_m, self.x_resolution_m),
            wrap_angle(quantise(theta_rad + self.theta_offset_rad, self.theta_resolution_rad)),
        )

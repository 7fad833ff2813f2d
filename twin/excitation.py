"""The identification experiment: the speed-command script that excites the hanging pole.

``twin.can.excite`` plays it on the rig through the DSP's excite mode and
``eval.make_recording`` on a synthetic rig; ``twin.identify`` fits the twin to what it
recorded. It needs numpy only, so that what runs beside a real DSP stays light.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np


@dataclass(frozen=True)
class Excitation:
    """An identification experiment with the pole hanging: rest, speed pulses (each +v, −v,
    +v for w, 2w, w: back to the start), a tapered linear chirp of the speed command, then a
    free decay. The pulses at v_max saturate the drive's force; the chirp crosses the swing's
    resonance; the decay shows the bearing friction; the rest shows the θ offset."""

    rest_s: float = 1.0
    pulses_m_s: tuple[float, ...] = (0.25, 0.5)
    pulse_width_s: float = 0.1
    pulse_pause_s: float = 2.5
    chirp_amplitude_m_s: float = 0.15
    chirp_start_hz: float = 0.4
    chirp_stop_hz: float = 3.0
    chirp_s: float = 12.0
    chirp_taper_s: float = 1.0
    decay_s: float = 20.0

    def __post_init__(self) -> None:
        negative = [
            f.name for f in fields(self) if f.name != "pulses_m_s" and getattr(self, f.name) < 0
        ]
        if negative:
            raise ValueError(f"Excitation: {', '.join(negative)} must be >= 0")
        if self.chirp_s > 0 and not 0 < self.chirp_taper_s <= self.chirp_s / 2:
            raise ValueError(
                f"Excitation: chirp_taper_s must be in (0, chirp_s/2 = {self.chirp_s / 2:g}], "
                f"got {self.chirp_taper_s:g}"
            )

    def commands(self, dt_s: float) -> np.ndarray:
        """The speed command v* of each control step [m/s]."""

        def steps(seconds: float) -> int:
            return int(round(seconds / dt_s))

        parts = [np.zeros(steps(self.rest_s))]
        width = steps(self.pulse_width_s)
        for v_m_s in self.pulses_m_s:
            parts += [np.full(width, v_m_s), np.full(2 * width, -v_m_s), np.full(width, v_m_s)]
            parts.append(np.zeros(steps(self.pulse_pause_s)))
        t_s = np.arange(steps(self.chirp_s)) * dt_s
        sweep_hz_s = (self.chirp_stop_hz - self.chirp_start_hz) / self.chirp_s
        phase = 2 * np.pi * (self.chirp_start_hz * t_s + 0.5 * sweep_hz_s * t_s**2)
        taper = np.clip(np.minimum(t_s, self.chirp_s - t_s) / self.chirp_taper_s, 0.0, 1.0)
        parts.append(self.chirp_amplitude_m_s * taper * np.sin(phase))
        parts.append(np.zeros(steps(self.decay_s)))
        return np.concatenate(parts)

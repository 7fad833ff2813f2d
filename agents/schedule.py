"""Linear decay of the learning rates β and the OU diffusion factor σ over the training time."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class LinearSchedule:
    """value(k) = start + (end - start)·min(k / steps, 1) for step index k >= 0.

    The report decreases β_q, β_p and σ "in a linear fashion" from their initial to their final
    values over the training phase T_t; with steps = T_t / T_s the value reaches `end` exactly
    when the training time is over and stays there.
    """

    start: float
    end: float
    steps: int

    def __post_init__(self) -> None:
        if not isinstance(self.steps, int) or self.steps <= 0:
            raise ValueError(f"LinearSchedule.steps must be a positive int, got {self.steps!r}")

    def __call__(self, step: int) -> float:
        if step < 0:
            raise ValueError(f"LinearSchedule: step must be >= 0, got {step}")
        return self.start + (self.end - self.start) * min(step / self.steps, 1.0)

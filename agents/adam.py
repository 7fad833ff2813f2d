"""Adam on one flat parameter vector, with the fused CPU kernel of torch.optim.Adam(fused=True).

Calling the kernel directly skips torch.optim's per-step Python work (grouping, hooks), which
costs as much as the arithmetic at these sizes. Parameters and gradients are single flat,
contiguous vectors of the same layout, which the fused CPU kernel needs to be correct
(libraries.md: it silently goes wrong when a gradient's layout differs from its parameter's).
tests/test_agents_math.py checks it against torch.optim.Adam.
"""

from __future__ import annotations

import torch

# The report does not give Adam's constants; these are torch's defaults (Keras': eps = 1e-7).
BETA1 = 0.9
BETA2 = 0.999
EPS = 1e-8


class FlatAdam:
    """w <- w - β·m̂ / (√v̂ + ε) with m, v the bias-corrected moment estimates of ∇J."""

    def __init__(self, params: torch.Tensor, grad: torch.Tensor) -> None:
        if not (params.is_contiguous() and grad.is_contiguous() and params.shape == grad.shape):
            raise ValueError("FlatAdam needs contiguous parameters and gradients of one shape")
        self.params = params
        self.grad = grad
        self.exp_avg = torch.zeros_like(params)
        self.exp_avg_sq = torch.zeros_like(params)
        self.steps = torch.zeros((), dtype=torch.float32)  # as torch.optim keeps it

    def step(self, lr: float) -> None:
        self.steps += 1
        torch._fused_adam_(
            [self.params],
            [self.grad],
            [self.exp_avg],
            [self.exp_avg_sq],
            [],
            [self.steps],
            lr=lr,
            beta1=BETA1,
            beta2=BETA2,
            weight_decay=0.0,
            eps=EPS,
            amsgrad=False,
            maximize=False,
        )

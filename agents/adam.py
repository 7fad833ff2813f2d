"""Adam on one flat parameter vector: torch's fused CPU kernel where it is tested, else torch.optim.

The fast path calls `torch._fused_adam_`, the kernel of torch.optim.Adam(fused=True), directly:
that skips torch.optim's per-step Python work (grouping, hooks), which costs as much as the
arithmetic at these sizes. The kernel is private, so it is used only on the torch releases in
`TESTED_TORCH`, where tests/test_agents_math.py checks it against torch.optim.Adam. On any other
release, or with the environment variable `CO3620_PUBLIC_ADAM=1` (read at import; the tests
set `USE_FUSED` instead), the same update runs through public torch.optim.Adam (single-tensor
implementation, 0.4–0.6 ms more per DDPG update here: agents/README.md); the two agree to float
rounding, so a checkpoint resumes bit-identically only on the path that wrote it.

Parameters and gradients are single flat, contiguous vectors of the same layout, which the
fused CPU kernel needs to be correct (libraries.md: it silently goes wrong when a gradient's
layout differs from its parameter's).
"""

from __future__ import annotations

import os
import re
import warnings

import torch

# The report does not give Adam's constants; these are torch's defaults (Keras': eps = 1e-7).
BETA1 = 0.9
BETA2 = 0.999
EPS = 1e-8

#: (major, minor) releases of torch on which the fused kernel is tested (pyproject admits < 2.15).
TESTED_TORCH = ((2, 13), (2, 14))
FORCE_PUBLIC_ENV = "CO3620_PUBLIC_ADAM"


def _torch_release() -> tuple[int, int]:
    """(major, minor) of the torch in use; local builds such as 2.13.0a0+git1234 included."""
    found = re.match(r"(\d+)\.(\d+)", torch.__version__)
    if found is None:
        raise RuntimeError(f"cannot read a release from torch.__version__ {torch.__version__!r}")
    return int(found[1]), int(found[2])


def _fused_by_default() -> bool:
    forced = os.environ.get(FORCE_PUBLIC_ENV, "0")
    if forced == "1":
        return False
    if forced not in ("0", ""):
        # Both paths compute the same update: a wrong value is worth a warning, not a stop.
        warnings.warn(f"{FORCE_PUBLIC_ENV} must be 0 or 1, got {forced!r}: ignored", stacklevel=2)
    if _torch_release() in TESTED_TORCH:
        return True
    tested = ", ".join(f"{major}.{minor}" for major, minor in TESTED_TORCH)
    warnings.warn(
        f"torch {torch.__version__} is not a release the fused Adam kernel is tested on "
        f"({tested}): using torch.optim.Adam, the same update but slower",
        stacklevel=2,
    )
    return False


#: Whether a new FlatAdam uses the fused kernel (False: torch.optim.Adam).
USE_FUSED = _fused_by_default()


class FlatAdam:
    """w <- w - β·m̂ / (√v̂ + ε) with m, v the bias-corrected moment estimates of ∇J.

    `exp_avg`, `exp_avg_sq` (m, v) and `steps` are the state, updated in place on both paths.
    """

    def __init__(self, params: torch.Tensor, grad: torch.Tensor) -> None:
        if not (params.is_contiguous() and grad.is_contiguous() and params.shape == grad.shape):
            raise ValueError("FlatAdam needs contiguous parameters and gradients of one shape")
        self.params = params
        self.grad = grad
        self.exp_avg = torch.zeros_like(params)
        self.exp_avg_sq = torch.zeros_like(params)
        self.steps = torch.zeros((), dtype=torch.float32)  # as torch.optim keeps it
        self.fused = USE_FUSED
        self._optimizer: torch.optim.Adam | None = None
        if not self.fused:
            params.grad = grad
            self._optimizer = torch.optim.Adam(
                [params], betas=(BETA1, BETA2), eps=EPS, foreach=False, fused=False
            )
            # torch.optim.Adam takes a parameter's state as given when it is not empty.
            self._optimizer.state[params] = {
                "step": self.steps,
                "exp_avg": self.exp_avg,
                "exp_avg_sq": self.exp_avg_sq,
            }

    def step(self, lr: float) -> None:
        if self._optimizer is not None:
            self._optimizer.param_groups[0]["lr"] = lr
            self._optimizer.step()
            return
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

"""The deterministic actor p̂_{w_p}(o) in plain numpy, for control loops and deployment.

It needs neither torch nor the critic: this is the part of the agent that the report runs in
real time on the DSP (Sec. Implementation). Torch-free.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from agents import checkpoint
from agents.dense import split_flat


class NumpyActor:
    """y_{i+1} = LeakyReLU(P_i y_i + b_i) on hidden layers; the output is P y + b (report) or
    bound·tanh(P y + b) (`output_bound`, against the divergence of recipe-findings §2).

    The arrays are used as given, not copied: built on views of a training agent's
    parameters, the policy follows every in-place update of them.
    """

    def __init__(
        self,
        weights: Sequence[np.ndarray],
        biases: Sequence[np.ndarray],
        leaky_alpha: float,
        output_bound: float | None,
    ) -> None:
        self.weights = list(weights)
        self.biases = list(biases)
        self.leaky_alpha = leaky_alpha
        self.output_bound = output_bound
        self._dtype = self.weights[0].dtype
        # (Pᵀ, b) views, so that a row vector or a batch of rows goes through as y·Pᵀ + b.
        layers = [(weight.T, bias) for weight, bias in zip(self.weights, self.biases, strict=True)]
        self._hidden, self._output = layers[:-1], layers[-1]

    @classmethod
    def from_flat(
        cls, flat: np.ndarray, sizes: Sequence[int], leaky_alpha: float, output_bound: float | None
    ) -> NumpyActor:
        return cls(*split_flat(flat, sizes), leaky_alpha, output_bound)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Action(s) for one observation (obs_dim,) -> (action_dim,) or a batch (N, obs_dim).

        Returns a new array in the parameters' dtype. A wrong width or a non-finite value is a
        clear error: a NaN would otherwise pass straight through to the speed command.
        """
        y = np.asarray(obs, dtype=self._dtype)
        if y.shape[-1:] != (self.weights[0].shape[1],) or not np.isfinite(y).all():
            raise ValueError(
                f"observation must be finite with {self.weights[0].shape[1]} features "
                f"(last axis), got shape {y.shape}: {y}"
            )
        for weight_t, bias in self._hidden:
            y = np.dot(y, weight_t) + bias
            y = np.maximum(y, self.leaky_alpha * y)
        y = np.dot(y, self._output[0]) + self._output[1]
        if self.output_bound is not None:
            y = self.output_bound * np.tanh(y)
        return y


def load_actor(path: str | os.PathLike[str]) -> NumpyActor:
    """The actor of any checkpoint written by `agents` (actor, agent or training state)."""
    ckpt = checkpoint.read(path, (checkpoint.ACTOR, checkpoint.AGENT, checkpoint.TRAINING_STATE))
    n_layers = len(ckpt.config.actor_sizes) - 1
    return NumpyActor(
        [ckpt.tensors[f"actor.{i}.weight"] for i in range(n_layers)],
        [ckpt.tensors[f"actor.{i}.bias"] for i in range(n_layers)],
        ckpt.config.leaky_alpha,
        ckpt.config.actor_output_bound,
    )

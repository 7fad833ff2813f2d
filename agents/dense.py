"""Shapes, names and initial values of the report's dense layers y_{i+1} = f_act(P y_i + b).

A network with layer widths `sizes` = (n_0, ..., n_L) has L dense layers; layer i maps n_i to
n_{i+1} with P_i of shape (n_{i+1}, n_i) and b_i of shape (n_{i+1},). All parameters of a
network live in one flat vector in the order P_0, b_0, P_1, b_1, ..., so that Adam, the soft
target update and checkpoints each handle a network as one array. Torch-free.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, TypeVar

import numpy as np

Array = TypeVar("Array", bound=Any)  # a numpy array or a torch tensor: both slice to views


def layer_shapes(sizes: Sequence[int]) -> list[tuple[tuple[int, int], tuple[int]]]:
    """(P_i shape, b_i shape) for each layer."""
    return [((n_out, n_in), (n_out,)) for n_in, n_out in zip(sizes[:-1], sizes[1:], strict=True)]


def tensor_shapes(prefix: str, sizes: Sequence[int]) -> dict[str, tuple[int, ...]]:
    """Checkpoint names and shapes, e.g. "actor.0.weight": (128, 8), in flat-vector order."""
    shapes: dict[str, tuple[int, ...]] = {}
    for i, (weight, bias) in enumerate(layer_shapes(sizes)):
        shapes[f"{prefix}.{i}.weight"] = weight
        shapes[f"{prefix}.{i}.bias"] = bias
    return shapes


def param_count(sizes: Sequence[int]) -> int:
    return sum(n_out * n_in + n_out for (n_out, n_in), _ in layer_shapes(sizes))


def split_flat(flat: Array, sizes: Sequence[int]) -> tuple[list[Array], list[Array]]:
    """Views (P_i, b_i) into a flat parameter vector (numpy or torch); they share its memory."""
    views = list(named_views("", sizes, flat).values())
    return views[0::2], views[1::2]


def named_views(prefix: str, sizes: Sequence[int], flat: Array) -> dict[str, Array]:
    """The tensors of `tensor_shapes` as views into the flat vector."""
    views, start = {}, 0
    for name, shape in tensor_shapes(prefix, sizes).items():
        count = int(np.prod(shape))
        views[name] = flat[start : start + count].reshape(shape)
        start += count
    return views


def join_named(prefix: str, sizes: Sequence[int], tensors: dict[str, np.ndarray]) -> np.ndarray:
    """Inverse of `named_views`: the flat vector from named tensors."""
    return np.concatenate([tensors[name].ravel() for name in tensor_shapes(prefix, sizes)])


def glorot_uniform(sizes: Sequence[int], rng: np.random.Generator) -> np.ndarray:
    """Flat vector with P ~ U(±√(6 / (n_in + n_out))) and b = 0.

    That is Keras' default initialisation, which the report's kerasRL/TensorFlow setup used.
    """
    flat = np.zeros(param_count(sizes))
    for weight in split_flat(flat, sizes)[0]:
        n_out, n_in = weight.shape
        limit = np.sqrt(6.0 / (n_in + n_out))
        weight[...] = rng.uniform(-limit, limit, size=weight.shape)
    return flat

"""Dense networks with a hand-written backward pass: torch kernels, no autograd.

The actor and critic are plain multilayer perceptrons, so their gradients are a few matrix
products. Writing them out (i) skips autograd's graph bookkeeping, (ii) lets every result go
into a buffer allocated once, through views fixed once, so that an update allocates and
slices nothing (torch's per-call overhead is the cost that remains: about 200 µs of an
update), and (iii) lets one backward pass serve two cost functions: in the report's Alg. the
critic sees the fused batch [(o, a); (o, p̂(o))], where the first rows train w_q (J_q) and the
other rows only carry ∂J_p/∂a back to the actor. tests/test_agents_math.py checks the
gradients against torch.autograd in float64.

With ``layer_norm`` each hidden layer's P y + b is normalised per row before the activation,
z = (u - mean u)/sqrt(var u + ε), without a gain or a bias of its own (so the parameters, and
checkpoints, are those of the plain network): DroQ and CrossQ keep a critic stable at many
updates per control step so.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch.nn import functional

from agents.dense import split_flat

_leaky_relu_backward = torch.ops.aten.leaky_relu_backward.grad_input
_tanh_backward = torch.ops.aten.tanh_backward.grad_input
_layer_norm = torch.ops.aten.native_layer_norm.out
_leaky_relu = torch.ops.aten.leaky_relu.out
LAYER_NORM_EPS = 1e-5  # ε, torch.nn.LayerNorm's default


class MLP:
    """y_{i+1} = LeakyReLU_α(P_i y_i + b_i) on hidden layers (LeakyReLU_α(LN(P_i y_i + b_i))
    with ``layer_norm``); output P y + b or bound·tanh(P y + b).

    The parameters are views into the flat vector `params`, and their gradients views into
    the flat vector `grad`. Updating `params` in place (Adam, the soft target update,
    loading) keeps every view valid, numpy views of it included.
    """

    def __init__(
        self,
        sizes: Sequence[int],
        leaky_alpha: float,
        output_bound: float | None,
        params: torch.Tensor,
        layer_norm: bool = False,
    ) -> None:
        self.sizes = tuple(sizes)
        self.leaky_alpha = leaky_alpha
        self.output_bound = output_bound
        self.layer_norm = layer_norm
        self.params = params
        self.grad = torch.zeros_like(params)
        self.weights, self.biases = split_flat(params, sizes)
        self.grad_weights, self.grad_biases = split_flat(self.grad, sizes)

    def copy(self) -> MLP:
        return MLP(
            self.sizes, self.leaky_alpha, self.output_bound, self.params.clone(), self.layer_norm
        )

    def batch_pass(
        self,
        x: torch.Tensor,
        n_weight_rows: int | None = None,
        grad_output: torch.Tensor | None = None,
        preactivation_penalty: float = 0.0,
    ) -> BatchPass:
        """Forward (and, given n_weight_rows, backward) pass on the rows of the tensor x."""
        return BatchPass(self, x, n_weight_rows, grad_output, preactivation_penalty)


class BatchPass:
    """One network's passes over a fixed input tensor, with buffers allocated once.

    `forward()` reads whatever x holds at the time. `backward()` reads ∂J/∂y from
    `grad_output` (per row, already scaled by 1/|B|): rows [:n_weight_rows] give ∂J/∂w,
    written into the network's `grad`; the other rows add nothing to `grad` and only pass on
    their ∂J/∂x, written into `grad_input`.

    With `preactivation_penalty` λ > 0 (a bounded output only) the cost is J + λ·mean(‖u‖²)
    over the weight rows, u = P y + b the output layer's pre-tanh value, kept in `u`: its
    gradient 2λu/n_weight_rows keeps u off tanh's flat tails. With λ = 0 u is not kept.
    """

    def __init__(
        self,
        net: MLP,
        x: torch.Tensor,
        n_weight_rows: int | None,
        grad_output: torch.Tensor | None,
        preactivation_penalty: float = 0.0,
    ) -> None:
        if preactivation_penalty > 0 and net.output_bound is None:
            raise ValueError("BatchPass: a pre-activation penalty needs a bounded output")
        self.net = net
        rows, n_out = len(x), net.sizes[-1]
        new = x.new_empty
        # Layer outputs after the activation; with a bounded output the last one is tanh(P y + b).
        self.outputs = [x] + [new((rows, width)) for width in net.sizes[1:]]
        self._weights_t = [weight.t() for weight in net.weights]
        bounded = net.output_bound is not None
        self.y = new((rows, n_out)) if bounded else self.outputs[-1]
        # Where each layer's P y + b goes: in place of its output, but u of its own if penalised.
        self.u = new((rows, n_out)) if preactivation_penalty > 0 else None
        self._linear_outputs = self.outputs[1:-1] + [self.outputs[-1] if self.u is None else self.u]
        if net.layer_norm:  # hidden layers: u_i into a buffer of its own, z_i and its row stats
            self._linear_outputs[:-1] = [new((rows, width)) for width in net.sizes[1:-1]]
            self._normed = [new((rows, width)) for width in net.sizes[1:-1]]
            self._row_mean = [new((rows, 1)) for _ in net.sizes[1:-1]]
            self._row_rstd = [new((rows, 1)) for _ in net.sizes[1:-1]]
        if n_weight_rows is None:
            return
        n = n_weight_rows
        self.grad_output = grad_output if grad_output is not None else new((rows, n_out))
        last = len(net.weights) - 1
        # ∂J/∂(P_i y_i + b_i); for a linear output layer that is ∂J/∂y itself.
        self._grad_pre = [new((rows, width)) for width in net.sizes[1:]]
        if not bounded:
            self._grad_pre[last] = self.grad_output
        self._grad_pre_n = [grad[:n] for grad in self._grad_pre]
        self._grad_pre_n_t = [grad.t() for grad in self._grad_pre_n]
        self._outputs_n = [output[:n] for output in self.outputs]
        # ∂J/∂y_i for the inputs of layers 1...; ∂J/∂x for rows [n:] of layer 0.
        self._grad_in = [None] + [new((rows, width)) for width in net.sizes[1:-1]]
        self.grad_input = new((rows - n, net.sizes[0])) if rows > n else None
        self._grad_pre0_pass_on = self._grad_pre[0][n:]
        self._penalty_scale = 2.0 * preactivation_penalty / n  # ∂(λ·mean ‖u‖²)/∂u = 2λu/n
        self._u_n = self.u[:n] if self.u is not None else None
        if net.layer_norm:
            self._grad_normed = [new((rows, width)) for width in net.sizes[1:-1]]
            self._mean_grad, self._mean_grad_normed = new((rows, 1)), new((rows, 1))

    def forward(self) -> torch.Tensor:
        """The output rows p̂(x) (a buffer, overwritten by the next call)."""
        net, outputs = self.net, self.outputs
        last = len(net.weights) - 1
        linear = zip(self._weights_t, net.biases, self._linear_outputs, strict=True)
        for i, (weight_t, bias, linear_output) in enumerate(linear):
            torch.addmm(bias, outputs[i], weight_t, out=linear_output)
            if i < last and net.layer_norm:
                normed, width = self._normed[i], net.sizes[i + 1]
                mean, rstd = self._row_mean[i], self._row_rstd[i]
                _layer_norm(
                    linear_output,
                    [width],
                    None,
                    None,
                    LAYER_NORM_EPS,
                    out0=normed,
                    out1=mean,
                    out2=rstd,
                )
                _leaky_relu(normed, net.leaky_alpha, out=outputs[i + 1])
            elif i < last:
                functional.leaky_relu_(outputs[i + 1], net.leaky_alpha)
        if net.output_bound is not None:
            if self.u is None:
                outputs[-1].tanh_()
            else:
                torch.tanh(self.u, out=outputs[-1])
            torch.mul(outputs[-1], net.output_bound, out=self.y)
        return self.y

    def backward(self) -> None:
        """∂J/∂w into the network's `grad` and ∂J/∂x into `grad_input`, after `forward()`."""
        net, outputs = self.net, self.outputs
        last = len(net.weights) - 1
        for i in range(last, -1, -1):
            grad_pre = self._grad_pre[i]
            if i < last and net.layer_norm:
                self._layer_norm_backward(i, grad_pre)
            elif i < last:
                _leaky_relu_backward(
                    self._grad_in[i + 1], outputs[i + 1], net.leaky_alpha, True, grad_input=grad_pre
                )
            elif net.output_bound is not None:
                torch.mul(self.grad_output, net.output_bound, out=grad_pre)
                _tanh_backward(grad_pre, outputs[i + 1], grad_input=grad_pre)
                if self._u_n is not None:
                    self._grad_pre_n[i].add_(self._u_n, alpha=self._penalty_scale)
            torch.mm(self._grad_pre_n_t[i], self._outputs_n[i], out=net.grad_weights[i])
            torch.sum(self._grad_pre_n[i], 0, out=net.grad_biases[i])
            if i > 0:
                torch.mm(grad_pre, net.weights[i], out=self._grad_in[i])
        if self.grad_input is not None:
            torch.mm(self._grad_pre0_pass_on, net.weights[0], out=self.grad_input)

    def _layer_norm_backward(self, i: int, grad_pre: torch.Tensor) -> None:
        """∂J/∂u_i into grad_pre from ∂J/∂y_{i+1}: through the activation to g = ∂J/∂z, then
        through the normalisation, ∂J/∂u = rstd·(g - mean g - z·mean(g z)) per row."""
        normed, rstd, grad_normed = self._normed[i], self._row_rstd[i], self._grad_normed[i]
        _leaky_relu_backward(
            self._grad_in[i + 1], normed, self.net.leaky_alpha, False, grad_input=grad_normed
        )
        mean_grad, mean_grad_normed = self._mean_grad, self._mean_grad_normed
        torch.mean(grad_normed, 1, keepdim=True, out=mean_grad)
        torch.mul(grad_normed, normed, out=grad_pre)
        torch.mean(grad_pre, 1, keepdim=True, out=mean_grad_normed)
        torch.mul(normed, mean_grad_normed, out=grad_pre)
        torch.sub(grad_normed, grad_pre, out=grad_pre)
        grad_pre.sub_(mean_grad).mul_(rstd)

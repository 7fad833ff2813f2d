"""The hand-written backward pass, Adam and whole DDPG updates against torch autograd."""

import numpy as np
import pytest
import torch

from agents import DDPG, DDPGConfig
from agents.adam import FlatAdam
from agents.dense import glorot_uniform, param_count, split_flat
from agents.mlp import MLP
from agents.reference import AutogradDDPG


def autograd_forward(params, sizes, alpha, bound, x):
    weights, biases = split_flat(params, sizes)
    y = x
    for i, (weight, bias) in enumerate(zip(weights, biases, strict=True)):
        y = torch.nn.functional.linear(y, weight, bias)
        if i < len(weights) - 1:
            y = torch.nn.functional.leaky_relu(y, alpha)
    return y if bound is None else bound * torch.tanh(y)


@pytest.mark.parametrize("bound", [None, 1.5])
@pytest.mark.parametrize("n_weight_rows", [10, 6])
def test_hand_gradients_equal_autograd(bound, n_weight_rows):
    sizes, alpha, rows = (5, 7, 6, 2), 0.3, 10
    rng = np.random.default_rng(1)
    params = torch.from_numpy(glorot_uniform(sizes, rng) + rng.normal(0, 0.1, param_count(sizes)))
    net = MLP(sizes, alpha, bound, params)
    x = torch.from_numpy(rng.normal(size=(rows, sizes[0])))
    batch_pass = net.batch_pass(x, n_weight_rows)
    batch_pass.grad_output.copy_(torch.from_numpy(rng.normal(size=(rows, sizes[-1]))))
    y = batch_pass.forward().clone()
    batch_pass.backward()

    w = params.clone().requires_grad_()
    x_grad = x.clone().requires_grad_()
    y_ref = autograd_forward(w, sizes, alpha, bound, x_grad)
    torch.testing.assert_close(y, y_ref.detach(), rtol=0, atol=1e-14)
    n, g = n_weight_rows, batch_pass.grad_output
    (grad_w,) = torch.autograd.grad((g[:n] * y_ref[:n]).sum(), w, retain_graph=True)
    torch.testing.assert_close(net.grad, grad_w, rtol=0, atol=1e-13)
    if n < rows:
        (grad_x,) = torch.autograd.grad((g[n:] * y_ref[n:]).sum(), x_grad)
        torch.testing.assert_close(batch_pass.grad_input, grad_x[n:], rtol=0, atol=1e-13)
        assert grad_x[:n].abs().max() == 0  # the weight rows pass nothing to the input
    else:
        assert batch_pass.grad_input is None


def test_flat_adam_equals_torch_adam():
    rng = np.random.default_rng(2)
    start = torch.from_numpy(rng.normal(size=50))
    ours, theirs = start.clone(), start.clone().requires_grad_()
    grad = torch.zeros(50, dtype=torch.float64)
    adam = FlatAdam(ours, grad)
    optimizer = torch.optim.Adam([theirs])
    for k, lr in enumerate([1e-3, 5e-3, 2e-2, 1e-4, 3e-3]):
        step_grad = torch.from_numpy(rng.normal(size=50) * 10.0**-k)
        grad.copy_(step_grad)
        adam.step(lr)
        theirs.grad = step_grad.clone()
        optimizer.param_groups[0]["lr"] = lr
        optimizer.step()
        torch.testing.assert_close(ours, theirs.detach(), rtol=0, atol=1e-14)
    assert not torch.equal(ours, start)


def filled_agent(config: DDPGConfig, dtype=torch.float32, transitions=300) -> DDPG:
    agent = DDPG(config, dtype)
    rng = np.random.default_rng(3)
    for k in range(transitions):
        obs, next_obs = rng.uniform(-1, 1, (2, config.obs_dim))
        discount = 0.0 if k % 7 == 0 else 1.0
        agent.memory.add(obs, rng.uniform(-2, 2, 1), rng.normal(), next_obs, discount)
    return agent


@pytest.mark.parametrize(
    "options",
    [
        {},
        {"actor_output_bound": None},
        {"huber_critic_loss": True, "critic_grad_clip_norm": 0.05},
    ],
)
def test_updates_equal_the_autograd_reference(options):
    """Ten whole updates (both costs, Adam, targets) in float64, from the same batches."""
    agent = filled_agent(DDPGConfig(seed=4, **options), torch.float64)
    reference = AutogradDDPG(agent)
    for step in range(10):
        ours, theirs = agent.update(step), reference.update(step)
        assert ours == pytest.approx(theirs, rel=1e-10, abs=1e-12)
    for name, params in reference.flat_params().items():
        found = agent._networks()[name].params
        torch.testing.assert_close(found, params, rtol=0, atol=1e-11, msg=name)
        assert not torch.equal(found, DDPG(agent.config, torch.float64)._networks()[name].params)


def test_the_clip_option_is_active_in_the_comparison():
    """Without clipping the same updates differ, so the comparison above covers clipping."""
    clipped = filled_agent(DDPGConfig(seed=4, critic_grad_clip_norm=0.05), torch.float64)
    free = filled_agent(DDPGConfig(seed=4), torch.float64)
    clipped.update(0)
    free.update(0)
    assert torch.linalg.vector_norm(clipped.critic.grad) == pytest.approx(0.05, rel=1e-4)
    assert torch.linalg.vector_norm(free.critic.grad) > 0.1

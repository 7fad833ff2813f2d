"""The hand-written backward pass, Adam and whole DDPG updates against torch autograd.

Adam and the updates are checked on both of FlatAdam's paths: torch's private fused kernel
(used on the releases it is tested on) and public torch.optim.Adam (any other release).
"""

import warnings

import numpy as np
import pytest
import torch

from agents import DDPG, DDPGConfig, adam
from agents.adam import FlatAdam
from agents.dense import glorot_uniform, param_count, split_flat
from agents.mlp import LAYER_NORM_EPS, MLP
from agents.reference import AutogradDDPG


def autograd_forward(params, sizes, alpha, bound, x, layer_norm=False):
    weights, biases = split_flat(params, sizes)
    y = x
    for i, (weight, bias) in enumerate(zip(weights, biases, strict=True)):
        y = torch.nn.functional.linear(y, weight, bias)
        if i < len(weights) - 1:
            if layer_norm:
                y = torch.nn.functional.layer_norm(y, y.shape[1:], eps=LAYER_NORM_EPS)
            y = torch.nn.functional.leaky_relu(y, alpha)
    return y if bound is None else bound * torch.tanh(y)


def passed(sizes, alpha, bound, rows, n_weight_rows, seed, layer_norm=False, **options):
    """A random network's batch pass (forward, then backward of a random ∂J/∂y) on random rows:
    (net, its params, x, the pass, its output)."""
    rng = np.random.default_rng(seed)
    params = torch.from_numpy(glorot_uniform(sizes, rng) + rng.normal(0, 0.1, param_count(sizes)))
    net = MLP(sizes, alpha, bound, params, layer_norm)
    x = torch.from_numpy(rng.normal(size=(rows, sizes[0])))
    batch_pass = net.batch_pass(x, n_weight_rows, **options)
    batch_pass.grad_output.copy_(torch.from_numpy(rng.normal(size=(rows, sizes[-1]))))
    y = batch_pass.forward().clone()
    batch_pass.backward()
    return net, params, x, batch_pass, y


@pytest.mark.parametrize("layer_norm, alpha", [(False, 0.3), (True, 0.3), (True, 0.0)])
@pytest.mark.parametrize("bound", [None, 1.5])
@pytest.mark.parametrize("n_weight_rows", [10, 6])
def test_hand_gradients_equal_autograd(bound, n_weight_rows, layer_norm, alpha):
    sizes, rows = (5, 7, 6, 2), 10
    net, params, x, batch_pass, y = passed(
        sizes, alpha, bound, rows, n_weight_rows, seed=1, layer_norm=layer_norm
    )

    w = params.clone().requires_grad_()
    x_grad = x.clone().requires_grad_()
    y_ref = autograd_forward(w, sizes, alpha, bound, x_grad, layer_norm)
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


@pytest.mark.parametrize("n_weight_rows", [10, 6])
def test_the_pre_activation_penalty_adds_its_gradient_on_the_weight_rows(n_weight_rows):
    """J + λ·mean(‖u‖²) over the weight rows, u = P y + b of the bounded output layer; the
    rows that pass ∂J/∂x on carry no penalty."""
    sizes, alpha, bound, penalty, rows = (5, 7, 6, 2), 0.3, 1.5, 0.7, 10
    net, params, x, batch_pass, y = passed(
        sizes, alpha, bound, rows, n_weight_rows, seed=8, preactivation_penalty=penalty
    )

    w = params.clone().requires_grad_()
    x_grad = x.clone().requires_grad_()
    u = autograd_forward(w, sizes, alpha, None, x_grad)
    torch.testing.assert_close(batch_pass.u, u.detach(), rtol=0, atol=1e-14)
    torch.testing.assert_close(y, bound * torch.tanh(u.detach()), rtol=0, atol=1e-14)
    n, g = n_weight_rows, batch_pass.grad_output
    cost = (g[:n] * bound * torch.tanh(u[:n])).sum() + penalty * u[:n].square().sum(1).mean()
    (grad_w,) = torch.autograd.grad(cost, w, retain_graph=True)
    torch.testing.assert_close(net.grad, grad_w, rtol=0, atol=1e-13)
    if n < rows:
        (grad_x,) = torch.autograd.grad((g[n:] * bound * torch.tanh(u[n:])).sum(), x_grad)
        torch.testing.assert_close(batch_pass.grad_input, grad_x[n:], rtol=0, atol=1e-13)


FUSED_IS_TESTED = adam._torch_release() in adam.TESTED_TORCH


def _no_private_kernel(*args, **kwargs):
    raise AssertionError("the public path called torch._fused_adam_")


def use_adam_path(monkeypatch, path: str) -> None:
    """New FlatAdams take `path`; on the public one, torch._fused_adam_ fails if called."""
    monkeypatch.setattr(adam, "USE_FUSED", path == "fused")
    if path == "public":
        monkeypatch.setattr(torch, "_fused_adam_", _no_private_kernel)


@pytest.fixture(params=["fused", "public"])
def adam_path(request, monkeypatch) -> str:
    if request.param == "fused" and not FUSED_IS_TESTED:
        pytest.skip(f"the fused kernel is not used on torch {torch.__version__}")
    use_adam_path(monkeypatch, request.param)
    return request.param


def test_flat_adam_equals_torch_adam(adam_path):
    rng = np.random.default_rng(2)
    start = torch.from_numpy(rng.normal(size=50))
    ours, theirs = start.clone(), start.clone().requires_grad_()
    grad = torch.zeros(50, dtype=torch.float64)
    flat_adam = FlatAdam(ours, grad)
    assert flat_adam.fused == (adam_path == "fused")
    optimizer = torch.optim.Adam([theirs])
    for k, lr in enumerate([1e-3, 5e-3, 2e-2, 1e-4, 3e-3]):
        step_grad = torch.from_numpy(rng.normal(size=50) * 10.0**-k)
        grad.copy_(step_grad)
        flat_adam.step(lr)
        theirs.grad = step_grad.clone()
        optimizer.param_groups[0]["lr"] = lr
        optimizer.step()
        torch.testing.assert_close(ours, theirs.detach(), rtol=0, atol=1e-14)
    assert not torch.equal(ours, start)
    assert flat_adam.steps.item() == 5


@pytest.mark.parametrize(
    "version, forced, fused",
    [
        ("2.13.0+cpu", None, True),
        ("2.14.1", None, True),
        ("2.13.0a0+git1b2c3d4", None, True),  # a user's own build of a tested release
        ("2.13.0+cpu", "0", True),
        ("2.13.0+cpu", "1", False),
        ("2.12.1", None, False),
        ("2.15.0.dev20270101", None, False),
        ("3.0.0", None, False),
    ],
)
def test_the_fused_kernel_runs_only_on_tested_releases_unless_forced_off(
    monkeypatch, version, forced, fused
):
    monkeypatch.setattr(torch, "__version__", version)
    if forced is None:
        monkeypatch.delenv(adam.FORCE_PUBLIC_ENV, raising=False)
    else:
        monkeypatch.setenv(adam.FORCE_PUBLIC_ENV, forced)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert adam._fused_by_default() == fused
    untested = adam._torch_release() not in adam.TESTED_TORCH
    assert [str(w.message) for w in caught] == (
        [
            f"torch {version} is not a release the fused Adam kernel is tested on (2.13, 2.14): "
            "using torch.optim.Adam, the same update but slower"
        ]
        if untested
        else []
    )


def test_a_bad_force_value_is_named_and_ignored(monkeypatch):
    monkeypatch.setenv(adam.FORCE_PUBLIC_ENV, "yes")
    monkeypatch.setattr(torch, "__version__", "2.13.0")
    with pytest.warns(UserWarning, match=r"^CO3620_PUBLIC_ADAM must be 0 or 1, got 'yes': ignored"):
        assert adam._fused_by_default()


def filled_agent(config: DDPGConfig, dtype=torch.float32, transitions=300) -> DDPG:
    agent = DDPG(config, dtype)
    rng = np.random.default_rng(3)
    for k in range(transitions):
        obs, next_obs = rng.uniform(-1, 1, (2, config.obs_dim))
        discount = 0.0 if k % 7 == 0 else 1.0
        agent.memory.add(obs, rng.uniform(-2, 2, 1), rng.normal(), next_obs, discount)
        if agent.demonstrations is not None and k % 3 == 0:
            action = rng.choice([-1.0, 1.0], 1)
            agent.remember(obs, action, rng.normal() + 1, next_obs, demonstrated=True)
    return agent


@pytest.mark.parametrize(
    "options",
    [
        {},
        {"actor_output_bound": None},
        {"huber_critic_loss": True, "critic_grad_clip_norm": 0.05},
        {"twin_critics": True},
        {"target_noise_sigma": 0.3},
        {"target_noise_sigma": 0.5, "target_noise_clip": 0.2, "actor_output_bound": None},
        {"actor_delay": 3},
        {"twin_critics": True, "target_noise_sigma": 0.2, "actor_delay": 2},
        {
            "twin_critics": True,
            "target_noise_sigma": 0.2,
            "actor_delay": 2,
            "huber_critic_loss": True,
            "critic_grad_clip_norm": 0.05,
        },
        {"actor_preactivation_penalty": 0.1},
        {"critic_layer_norm": True},
        {"critic_layer_norm": True, "twin_critics": True, "n_step": 3},
        {"priority_exponent": 0.6},
        {"priority_exponent": 0.6, "huber_critic_loss": True, "twin_critics": True, "n_step": 3},
        {"mirror_signs": (-1, -1, 1, -1, -1, -1, -1, -1), "priority_exponent": 0.6},
        {"actor_smoothness_penalty": 0.5},
        {
            "actor_smoothness_penalty": 0.5,
            "actor_preactivation_penalty": 0.1,
            "actor_delay": 2,
            "n_step": 3,
            "twin_critics": True,
        },
        {
            "actor_preactivation_penalty": 0.1,
            "twin_critics": True,
            "target_noise_sigma": 0.2,
            "actor_delay": 2,
        },
        {"demonstration_rows": 16},
        {"demonstration_rows": 16, "demonstration_bc_weight": 2.0},
        {
            "demonstration_rows": 8,
            "demonstration_bc_weight": 0.5,
            "actor_smoothness_penalty": 0.5,
            "mirror_signs": (-1, -1, 1, -1, -1, -1, -1, -1),
            "n_step": 3,
            "twin_critics": True,
            "actor_delay": 2,
        },
    ],
)
def test_updates_equal_the_autograd_reference(options, adam_path):
    """Ten whole updates (both costs, Adam, targets) in float64, from the same batches; with
    TD3's options and the actor's pre-activation penalty alone and together (all networks,
    targets and critic 2 included)."""
    agent = filled_agent(DDPGConfig(seed=4, **options), torch.float64)
    reference = AutogradDDPG(agent)
    for step in range(10):
        ours, theirs = agent.update(step), reference.update(step)
        assert ours == pytest.approx(theirs, rel=1e-10, abs=1e-12)
    networks = reference.flat_params()
    assert networks.keys() == agent._networks().keys()
    for name, params in networks.items():
        found = agent._networks()[name].params
        torch.testing.assert_close(found, params, rtol=0, atol=1e-11, msg=name)
        assert not torch.equal(found, DDPG(agent.config, torch.float64)._networks()[name].params)
    assert agent.update_count == reference.update_count == 10
    np.testing.assert_array_equal(
        agent.target_noise_rng.standard_normal(3), reference.target_noise_rng.standard_normal(3)
    )


def test_the_clip_option_is_active_in_the_comparison():
    """Without clipping the same updates differ, so the comparison above covers clipping."""
    clipped = filled_agent(DDPGConfig(seed=4, critic_grad_clip_norm=0.05), torch.float64)
    free = filled_agent(DDPGConfig(seed=4), torch.float64)
    clipped.update(0)
    free.update(0)
    assert torch.linalg.vector_norm(clipped.critic.grad) == pytest.approx(0.05, rel=1e-4)
    assert torch.linalg.vector_norm(free.critic.grad) > 0.1


@pytest.mark.skipif(not FUSED_IS_TESTED, reason="the fused kernel is not used on this torch")
@pytest.mark.parametrize("dtype, atol", [(torch.float32, 1e-6), (torch.float64, 1e-14)])
def test_the_public_path_follows_the_fused_one(monkeypatch, dtype, atol):
    """100 updates on each path end at the same weights to a few units in the last place.

    Adam moves each weight by up to β ≈ 1e-3 a step, so a different update would show; the
    paths round differently (≈ 1e-7 apart in float32 here), so they are not compared bit for bit.
    """
    agents = {}
    for path in ("fused", "public"):
        use_adam_path(monkeypatch, path)
        agents[path] = filled_agent(DDPGConfig(seed=5), dtype)
        for step in range(100):
            agents[path].update(step)
    for name, net in agents["public"]._networks().items():
        fused = agents["fused"]._networks()[name].params
        torch.testing.assert_close(net.params, fused, rtol=0, atol=atol, msg=name)
    for name in ("actor_adam", "critic_adam"):
        assert getattr(agents["public"], name).steps.item() == 100

"""The report's Alg. in plain eager PyTorch: nn.Sequential, autograd, torch.optim.Adam.

This is the straightforward implementation (CleanRL-style) that `agents.ddpg.DDPG` must
match: tests compare whole updates of the two in float64, and `agents.bench` measures the
speed-up over it. It is not meant for training.
"""

from __future__ import annotations

import copy

import numpy as np
import torch
from torch import nn
from torch.nn import functional

from agents.checkpoint import networks_by_name
from agents.ddpg import DDPG, HUBER_DELTA
from agents.dense import split_flat
from agents.mlp import LAYER_NORM_EPS, MLP


class _Bound(nn.Module):
    def __init__(self, bound: float) -> None:
        super().__init__()
        self.bound = bound

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.bound * torch.tanh(x)


def _module(net: MLP) -> nn.Sequential:
    """nn.Sequential with the layers and current weights of `net`."""
    layers: list[nn.Module] = []
    weights, biases = split_flat(net.params, net.sizes)
    for i, (weight, bias) in enumerate(zip(weights, biases, strict=True)):
        linear = nn.Linear(weight.shape[1], weight.shape[0], dtype=weight.dtype)
        with torch.no_grad():
            linear.weight.copy_(weight)
            linear.bias.copy_(bias)
        layers.append(linear)
        if i == len(weights) - 1:
            break
        if net.layer_norm:
            width = weight.shape[0]
            norm = nn.LayerNorm(width, LAYER_NORM_EPS, elementwise_affine=False, dtype=weight.dtype)
            layers.append(norm)
        layers.append(nn.LeakyReLU(net.leaky_alpha))
    if net.output_bound is not None:
        layers.append(_Bound(net.output_bound))
    return nn.Sequential(*layers)


class AutogradDDPG:
    """A copy of `agent` (weights, targets, memory and target noise with their RNG states,
    update count) updated by autograd, TD3's options, prioritised replay and the
    demonstrations' rows and cloning included."""

    def __init__(self, agent: DDPG) -> None:
        torch.set_num_threads(1)
        self.config = agent.config
        self.actor = _module(agent.actor)
        self.critics = [_module(critic) for critic in agent.critics]
        self.target_actor = _module(agent.target_actor)
        self.target_critics = [_module(target) for target in agent.target_critics]
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters())
        self.critic_optimizers = [torch.optim.Adam(critic.parameters()) for critic in self.critics]
        self.actor_lr, self.critic_lr = agent.actor_lr, agent.critic_lr
        self.importance_exponent = agent.importance_exponent
        self.memory = copy.deepcopy(agent.memory)
        self.demonstrations = copy.deepcopy(agent.demonstrations)
        self.target_noise_rng = copy.deepcopy(agent.target_noise_rng)
        self.update_count = agent.update_count

    def update(self, step: int) -> dict[str, float]:
        config, memory = self.config, self.memory
        demonstrations = self.demonstrations is not None and len(self.demonstrations) > 0
        shown = config.demonstration_rows if demonstrations else 0  # the rows drawn from them
        if memory.prioritized:
            sampled, drawn, weights = memory.sample_prioritized(
                config.batch_size, self.importance_exponent(step)
            )
            weights = torch.from_numpy(weights.astype(sampled.dtype))
        else:
            sampled, weights = memory.sample(config.batch_size - shown), None
        if shown:
            sampled = np.concatenate([sampled, self.demonstrations.sample(shown)])
        batch = torch.from_numpy(sampled)
        obs, action = batch[:, memory.obs], batch[:, memory.action]
        reward, discount = batch[:, memory.reward], batch[:, memory.discount]
        next_obs = batch[:, memory.next_obs]
        with torch.no_grad():
            next_action = self.target_actor(next_obs)
            if config.target_noise_sigma > 0:
                shape = tuple(next_action.shape)
                normal = self.target_noise_rng.standard_normal(shape, dtype=memory.data.dtype)
                noise = config.target_noise_sigma * torch.from_numpy(normal)
                clip = config.target_noise_clip
                next_action = next_action + noise.clamp(-clip, clip)
                if config.actor_output_bound is not None:
                    bound = config.actor_output_bound
                    next_action = next_action.clamp(-bound, bound)
            next_input = torch.cat([next_obs, next_action], 1)
            next_qs = [target(next_input)[:, 0] for target in self.target_critics]
            next_q = torch.stack(next_qs).min(0).values
            target = reward + config.gamma * discount * next_q
        critic_losses = []
        reduction = "mean" if weights is None else "none"
        for critic in self.critics:
            q = critic(torch.cat([obs, action], 1))[:, 0]
            if config.huber_critic_loss:
                loss = functional.huber_loss(q, target, reduction, HUBER_DELTA)
            else:
                loss = functional.mse_loss(q, target, reduction=reduction)
            critic_losses.append(loss if weights is None else (weights * loss).mean())
            if weights is not None and critic is self.critics[0]:
                memory.update_priorities(drawn, (q - target).detach().numpy())
        smoothing = config.actor_smoothness_penalty > 0
        policy_input = torch.cat([obs, next_obs]) if smoothing else obs
        actions = self.actor(policy_input)
        policy_action = actions[: len(obs)]
        actor_loss = -self.critics[0](torch.cat([obs, policy_action], 1)).mean()
        actor_cost = actor_loss
        if config.actor_preactivation_penalty > 0:
            u = self.actor[:-1](policy_input)  # the layers before the bound: the pre-tanh output
            actor_cost = actor_cost + config.actor_preactivation_penalty * u.square().mean()
        if config.demonstration_bc_weight > 0 and shown:
            demonstrated = slice(len(obs) - shown, len(obs))
            with torch.no_grad():
                q_action = self.critics[0](torch.cat([obs, action], 1))[demonstrated, 0]
                q_policy = self.critics[0](torch.cat([obs, policy_action], 1))[demonstrated, 0]
            error = (policy_action[demonstrated] - action[demonstrated]).square().sum(1)
            cloning = (error * (q_action > q_policy)).sum() / shown
            actor_cost = actor_cost + config.demonstration_bc_weight * cloning
        if smoothing:
            change = policy_action - actions[len(obs) :]
            actor_cost = (
                actor_cost + config.actor_smoothness_penalty * change.square().sum(1).mean()
            )
        self.update_count += 1
        actor_steps = self.update_count % config.actor_delay == 0

        for optimizer in self.critic_optimizers:
            optimizer.zero_grad()
        sum(critic_losses).backward()
        self.actor_optimizer.zero_grad()
        if actor_steps:
            actor_cost.backward(inputs=list(self.actor.parameters()))
        critic_lr, actor_lr = self.critic_lr(step), self.actor_lr(step)
        for critic, optimizer in zip(self.critics, self.critic_optimizers, strict=True):
            if config.critic_grad_clip_norm is not None:
                nn.utils.clip_grad_norm_(critic.parameters(), config.critic_grad_clip_norm)
            optimizer.param_groups[0]["lr"] = critic_lr
            optimizer.step()
        if actor_steps:
            self.actor_optimizer.param_groups[0]["lr"] = actor_lr
            self.actor_optimizer.step()
            with torch.no_grad():
                for net, target_net in zip(
                    [self.actor, *self.critics],
                    [self.target_actor, *self.target_critics],
                    strict=True,
                ):
                    for param, target_param in zip(
                        net.parameters(), target_net.parameters(), strict=True
                    ):
                        target_param.copy_((1 - config.kappa) * target_param + config.kappa * param)
        return {
            "critic_loss": sum(loss.item() for loss in critic_losses) / len(critic_losses),
            "actor_loss": actor_loss.item(),
            "critic_lr": critic_lr,
            "actor_lr": actor_lr,
        }

    def flat_params(self) -> dict[str, torch.Tensor]:
        """Each network's parameters as one vector in the layout of agents.dense, by the
        network's checkpoint name."""
        networks = networks_by_name(
            self.config, self.actor, self.target_actor, self.critics, self.target_critics
        )
        return {
            name: torch.cat([p.detach().reshape(-1) for p in net.parameters()])
            for name, net in networks.items()
        }

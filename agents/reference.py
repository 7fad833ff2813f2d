"""The report's Alg. in plain eager PyTorch: nn.Sequential, autograd, torch.optim.Adam.

This is the straightforward implementation (CleanRL-style) that `agents.ddpg.DDPG` must
match: tests compare whole updates of the two in float64, and `agents.bench` measures the
speed-up over it. It is not meant for training.
"""

from __future__ import annotations

import copy

import torch
from torch import nn
from torch.nn import functional

from agents.ddpg import DDPG, HUBER_DELTA
from agents.dense import split_flat
from agents.mlp import MLP


class _Bound(nn.Module):
    def __init__(self, bound: float) -> None:
        super().__init__()
        self.bound = bound

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.bound * torch.tanh(x)


def _module(net: MLP) -> nn.Sequential:
    """nn.Sequential with the layers and current weights of `net`."""
    layers: list[nn.Module] = []
    for weight, bias in zip(*split_flat(net.params, net.sizes), strict=True):
        linear = nn.Linear(weight.shape[1], weight.shape[0], dtype=weight.dtype)
        with torch.no_grad():
            linear.weight.copy_(weight)
            linear.bias.copy_(bias)
        layers += [linear, nn.LeakyReLU(net.leaky_alpha)]
    layers.pop()
    if net.output_bound is not None:
        layers.append(_Bound(net.output_bound))
    return nn.Sequential(*layers)


class AutogradDDPG:
    """A copy of `agent` (weights, targets, memory with its RNG state) updated by autograd."""

    def __init__(self, agent: DDPG) -> None:
        torch.set_num_threads(1)
        self.config = agent.config
        self.actor, self.critic = _module(agent.actor), _module(agent.critic)
        self.target_actor = _module(agent.target_actor)
        self.target_critic = _module(agent.target_critic)
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters())
        self.critic_optimizer = torch.optim.Adam(self.critic.parameters())
        self.actor_lr, self.critic_lr = agent.actor_lr, agent.critic_lr
        self.memory = copy.deepcopy(agent.memory)

    def update(self, step: int) -> dict[str, float]:
        config, memory = self.config, self.memory
        batch = torch.from_numpy(memory.sample(config.batch_size))
        obs, action = batch[:, memory.obs], batch[:, memory.action]
        reward, discount = batch[:, memory.reward], batch[:, memory.discount]
        next_obs = batch[:, memory.next_obs]
        with torch.no_grad():
            next_q = self.target_critic(torch.cat([next_obs, self.target_actor(next_obs)], 1))
            target = reward + config.gamma * discount * next_q[:, 0]
        q = self.critic(torch.cat([obs, action], 1))[:, 0]
        if config.huber_critic_loss:
            critic_loss = functional.huber_loss(q, target, delta=HUBER_DELTA)
        else:
            critic_loss = functional.mse_loss(q, target)
        actor_loss = -self.critic(torch.cat([obs, self.actor(obs)], 1)).mean()

        self.critic_optimizer.zero_grad()
        critic_loss.backward()
        self.actor_optimizer.zero_grad()
        actor_loss.backward(inputs=list(self.actor.parameters()))
        if config.critic_grad_clip_norm is not None:
            nn.utils.clip_grad_norm_(self.critic.parameters(), config.critic_grad_clip_norm)
        critic_lr, actor_lr = self.critic_lr(step), self.actor_lr(step)
        self.critic_optimizer.param_groups[0]["lr"] = critic_lr
        self.actor_optimizer.param_groups[0]["lr"] = actor_lr
        self.critic_optimizer.step()
        self.actor_optimizer.step()
        with torch.no_grad():
            for net, target_net in (
                (self.actor, self.target_actor),
                (self.critic, self.target_critic),
            ):
                for param, target_param in zip(
                    net.parameters(), target_net.parameters(), strict=True
                ):
                    target_param.copy_((1 - config.kappa) * target_param + config.kappa * param)
        return {
            "critic_loss": critic_loss.item(),
            "actor_loss": actor_loss.item(),
            "critic_lr": critic_lr,
            "actor_lr": actor_lr,
        }

    def flat_params(self) -> dict[str, torch.Tensor]:
        """Each network's parameters as one vector in the layout of agents.dense."""
        networks = {
            "actor": self.actor,
            "critic": self.critic,
            "target_actor": self.target_actor,
            "target_critic": self.target_critic,
        }
        return {
            name: torch.cat([p.detach().reshape(-1) for p in net.parameters()])
            for name, net in networks.items()
        }

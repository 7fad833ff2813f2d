"""Deep Deterministic Policy Gradient as in the report's Alg. (pseudocode), numpy in, numpy out.

One `update` is one pass of the Alg.'s training part on a batch B from the memory M:

    J_q = 1/|B| Σ (q̂_{w_q}(o_k, a_k) - (r_{k+1} + γ·d·q̂_{w̃_q}(o_{k+1}, p̂_{w̃_p}(o_{k+1}))))²
    J_p = -1/|B| Σ q̂_{w_q}(o_k, p̂_{w_p}(o_k))
    w_q <- Adam(∇_{w_q} J_q, β_q),  w_p <- Adam(∇_{w_p} J_p, β_p)
    w̃ <- (1 - κ) w̃ + κ w   for both networks

Both costs are computed before either update is applied, so ∇_{w_p} J_p uses the critic
before its step. That lets the two critic evaluations on B share one forward and one backward
pass over the 2|B| rows [(o, a); (o, p̂(o))] (see agents/mlp.py); the J_p rows only carry
∂J_p/∂a to the actor and add nothing to ∇_{w_q}. d is the transition's
discount (1, or 0 across a reset); the report's continuing task has d = 1 throughout.

torch runs with one thread (set in the constructor, for the whole process): these matrices
are small, and a second thread on a 2-core machine under load made them 6-10 times slower
(libraries.md).
"""

from __future__ import annotations

import os

import numpy as np
import torch
from torch.nn import functional

from agents import checkpoint
from agents.adam import FlatAdam
from agents.config import DDPGConfig
from agents.dense import glorot_uniform, join_named, named_views
from agents.memory import ReplayMemory
from agents.mlp import MLP
from agents.noise import OUNoise
from agents.policy import NumpyActor
from agents.schedule import LinearSchedule

HUBER_DELTA = 1.0  # of the optional Huber critic cost


class DDPG:
    """Actor p̂_{w_p}, critic q̂_{w_q}, their targets, Adam, the memory M and the OU noise.

    `dtype` is float32 for training; the tests use float64 to compare with autograd.
    """

    def __init__(
        self, config: DDPGConfig | None = None, dtype: torch.dtype = torch.float32
    ) -> None:
        torch.set_num_threads(1)
        self.config = config = config if config is not None else DDPGConfig()
        init_seed, memory_seed, noise_seed = np.random.SeedSequence(config.seed).spawn(3)
        init_rng = np.random.default_rng(init_seed)

        def network(sizes: tuple[int, ...], output_bound: float | None) -> MLP:
            params = torch.from_numpy(glorot_uniform(sizes, init_rng)).to(dtype)
            return MLP(sizes, config.leaky_alpha, output_bound, params)

        self.actor = network(config.actor_sizes, config.actor_output_bound)
        self.critic = network(config.critic_sizes, None)
        self.target_actor = self.actor.copy()  # w̃_p <- w_p
        self.target_critic = self.critic.copy()  # w̃_q <- w_q
        self.actor_adam = FlatAdam(self.actor.params, self.actor.grad)
        self.critic_adam = FlatAdam(self.critic.params, self.critic.grad)
        self.actor_lr = LinearSchedule(
            config.actor_lr_init, config.actor_lr_final, config.total_steps
        )
        self.critic_lr = LinearSchedule(
            config.critic_lr_init, config.critic_lr_final, config.total_steps
        )
        self.sigma = LinearSchedule(config.ou_sigma_init, config.ou_sigma_final, config.total_steps)
        self.noise = OUNoise(config.ou_mu, config.dt_s, noise_seed)
        numpy_params = self.actor.params.numpy()
        self.memory = ReplayMemory(
            config.memory_size, config.obs_dim, config.action_dim, memory_seed, numpy_params.dtype
        )
        # Views of the actor's parameters: act() needs no copy after an update.
        self.policy = NumpyActor.from_flat(
            numpy_params, config.actor_sizes, config.leaky_alpha, config.actor_output_bound
        )
        self.update_count = 0
        self._work = _Workspace(self, dtype)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic action p̂_{w_p}(o) for one observation (the application phase)."""
        return self.policy(obs)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic actions for observations of shape (N, obs_dim)."""
        return self.policy(obs)

    def explore(self, obs: np.ndarray, step: int) -> np.ndarray:
        """p̂_{w_p}(o_k) + n_k, the training-phase action, with σ decayed to `step`."""
        return self.policy(obs) + self.noise.sample(self.sigma(step))

    def update(self, step: int) -> dict[str, float]:
        """One training pass of the Alg. on a batch from `memory`, learning rates at `step`.

        Returns J_q, J_p (= -mean q̂ of the policy) and both learning rates as floats. On the
        CPU a float costs no device sync; the two extra reductions are about 1 % of an update.
        """
        config, work = self.config, self._work
        work.fill(self.memory)

        # Estimation target r + γ·d·q̂_{w̃_q}(o_{k+1}, p̂_{w̃_p}(o_{k+1})).
        work.next_input_action.copy_(work.target_actor.forward())
        work.target_critic.forward()
        torch.addcmul(work.reward, work.discount, work.next_q, value=config.gamma, out=work.target)

        # One critic pass over [(o, a); (o, p̂_{w_p}(o))]: J_q on the first half, J_p on the second.
        work.input_policy_action.copy_(work.actor.forward())
        work.critic.forward()
        td_error = torch.sub(work.q_sampled, work.target, out=work.td_error)
        if config.huber_critic_loss:
            torch.clamp(td_error, -HUBER_DELTA, HUBER_DELTA, out=work.grad_q_sampled)
            work.grad_q_sampled.mul_(1.0 / config.batch_size)
            critic_loss = functional.huber_loss(td_error, work.zeros, delta=HUBER_DELTA).item()
        else:
            torch.mul(td_error, 2.0 / config.batch_size, out=work.grad_q_sampled)
            critic_loss = td_error.dot(td_error).item() / config.batch_size
        work.critic.backward()
        work.actor.backward()
        if config.critic_grad_clip_norm is not None:
            _clip_norm_(self.critic.grad, config.critic_grad_clip_norm)

        critic_lr, actor_lr = self.critic_lr(step), self.actor_lr(step)
        self.critic_adam.step(critic_lr)
        self.actor_adam.step(actor_lr)
        self.target_actor.params.lerp_(self.actor.params, config.kappa)
        self.target_critic.params.lerp_(self.critic.params, config.kappa)
        self.update_count += 1
        return {
            "critic_loss": critic_loss,
            "actor_loss": -work.q_policy.mean().item(),
            "critic_lr": critic_lr,
            "actor_lr": actor_lr,
        }

    def train_step(self, step: int) -> tuple[np.ndarray, int]:
        """The updates of control step ``step``: ``updates_per_step`` passes of ``update`` once
        the memory holds a batch, none before; the sum of their (J_q, J_p), and their number."""
        losses = np.zeros(2)
        if len(self.memory) < self.config.batch_size:
            return losses, 0
        for _ in range(self.config.updates_per_step):
            info = self.update(step)
            losses += (info["critic_loss"], info["actor_loss"])
        return losses, self.config.updates_per_step

    def save_actor(self, path: str | os.PathLike[str]) -> None:
        """The actor alone, for `agents.load_actor` (the controller needs nothing else)."""
        checkpoint.write(path, checkpoint.ACTOR, self.config, self._named("actor"))

    def save_agent(self, path: str | os.PathLike[str]) -> None:
        """Actor and critic weights, for `DDPG.load` and `agents.load_actor`."""
        tensors = self._named("actor", "critic")
        checkpoint.write(path, checkpoint.AGENT, self.config, tensors)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> DDPG:
        """An agent from `save_agent`: its weights, targets equal to them, the rest fresh."""
        ckpt = checkpoint.read(path, (checkpoint.AGENT,))
        agent = cls(ckpt.config, _dtype(ckpt))
        agent._start_from(ckpt)
        return agent

    def start_from(self, path: str | os.PathLike[str]) -> bool:
        """Start from the actor, and the critic where saved, of any checkpoint (a prior),
        targets equal to them; the rest (Adam, memory, noise) stays fresh. True if a critic
        was loaded. CheckpointError if its networks are not shaped as this agent's."""
        ckpt = checkpoint.read(
            path, (checkpoint.ACTOR, checkpoint.AGENT, checkpoint.TRAINING_STATE)
        )
        mine, theirs = self.config, ckpt.config
        for field in ("actor_sizes", "leaky_alpha", "actor_output_bound") + (
            ("critic_sizes",) if ckpt.kind != checkpoint.ACTOR else ()
        ):
            if getattr(mine, field) != getattr(theirs, field):
                raise checkpoint.CheckpointError(
                    f"{os.fspath(path)}: its {field} is {getattr(theirs, field)}, this agent's "
                    f"{getattr(mine, field)}"
                )
        return self._start_from(ckpt)

    def _start_from(self, ckpt: checkpoint.Checkpoint) -> bool:
        with_critic = ckpt.kind != checkpoint.ACTOR
        pairs = [("actor", self.actor, self.target_actor)]
        if with_critic:
            pairs.append(("critic", self.critic, self.target_critic))
        for name, net, target in pairs:
            net.params.copy_(_joined(ckpt, name, net))
            target.params.copy_(net.params)
        return with_critic

    def save_training_state(self, path: str | os.PathLike[str]) -> None:
        """Everything `load_training_state` needs to continue bit-identically."""
        tensors = self._named("actor", "critic", "target_actor", "target_critic")
        for name, adam in (("actor", self.actor_adam), ("critic", self.critic_adam)):
            tensors[f"adam.{name}.exp_avg"] = adam.exp_avg.numpy()
            tensors[f"adam.{name}.exp_avg_sq"] = adam.exp_avg_sq.numpy()
        tensors["memory.data"] = self.memory.data
        state = {
            "update_count": self.update_count,
            "adam_steps": {
                "actor": self.actor_adam.steps.item(),
                "critic": self.critic_adam.steps.item(),
            },
            "memory": self.memory.get_state(),
            "noise": self.noise.get_state(),
        }
        checkpoint.write(path, checkpoint.TRAINING_STATE, self.config, tensors, state)

    @classmethod
    def load_training_state(cls, path: str | os.PathLike[str]) -> DDPG:
        """The agent as `save_training_state` left it; copied in place, so views stay valid."""
        ckpt = checkpoint.read(path, (checkpoint.TRAINING_STATE,))
        agent = cls(ckpt.config, _dtype(ckpt))
        for name, net in agent._networks().items():
            net.params.copy_(_joined(ckpt, name, net))
        for name, adam in (("actor", agent.actor_adam), ("critic", agent.critic_adam)):
            adam.exp_avg.copy_(torch.from_numpy(ckpt.tensors[f"adam.{name}.exp_avg"]))
            adam.exp_avg_sq.copy_(torch.from_numpy(ckpt.tensors[f"adam.{name}.exp_avg_sq"]))
            adam.steps.fill_(ckpt.state["adam_steps"][name])
        agent.memory.set_state(ckpt.tensors["memory.data"], ckpt.state["memory"])
        agent.noise.set_state(ckpt.state["noise"])
        agent.update_count = int(ckpt.state["update_count"])
        return agent

    def _networks(self) -> dict[str, MLP]:
        return {
            "actor": self.actor,
            "critic": self.critic,
            "target_actor": self.target_actor,
            "target_critic": self.target_critic,
        }

    def _named(self, *names: str) -> dict[str, np.ndarray]:
        networks = self._networks()
        tensors: dict[str, np.ndarray] = {}
        for name in names:
            tensors |= named_views(name, networks[name].sizes, networks[name].params.numpy())
        return tensors


class _Workspace:
    """Preallocated batch tensors, the four network passes wired to them, and fixed views.

    Built once, so that `update` allocates and slices nothing. `batch_numpy` receives the
    sampled rows [o | a | r | d | o']; `critic_input` is the fused critic batch
    [(o, a); (o, p̂(o))]; `grad_q` is ∂J/∂q̂ for it, whose second half is the constant
    ∂J_p/∂q̂ = -1/|B|.
    """

    def __init__(self, agent: DDPG, dtype: torch.dtype) -> None:
        memory, batch_size = agent.memory, agent.config.batch_size
        obs_dim, input_dim = memory.obs.stop, memory.obs_action.stop
        self.batch_numpy = np.zeros((batch_size, memory.data.shape[1]), memory.data.dtype)
        batch = torch.from_numpy(self.batch_numpy)
        obs, next_obs = batch[:, memory.obs], batch[:, memory.next_obs]
        self.reward = batch[:, memory.reward]
        self.discount = batch[:, memory.discount]
        next_input = torch.zeros((batch_size, input_dim), dtype=dtype)
        self.next_input_action = next_input[:, obs_dim:]
        critic_input = torch.zeros((2 * batch_size, input_dim), dtype=dtype)
        self.input_policy_action = critic_input[batch_size:, obs_dim:]
        self._copies = [  # (destination, source) for each batch
            (next_input[:, :obs_dim], next_obs),
            (critic_input[:batch_size], batch[:, memory.obs_action]),
            (critic_input[batch_size:, :obs_dim], obs),
        ]
        self.target = torch.zeros(batch_size, dtype=dtype)
        self.td_error = torch.zeros(batch_size, dtype=dtype)
        self.zeros = torch.zeros(batch_size, dtype=dtype)
        grad_q = torch.full((2 * batch_size, 1), -1.0 / batch_size, dtype=dtype)
        self.grad_q_sampled = grad_q[:batch_size, 0]

        self.target_actor = agent.target_actor.batch_pass(next_obs)
        self.target_critic = agent.target_critic.batch_pass(next_input)
        self.critic = agent.critic.batch_pass(critic_input, batch_size, grad_q)
        grad_policy_action = self.critic.grad_input[:, obs_dim:]  # ∂J_p/∂p̂(o)
        self.actor = agent.actor.batch_pass(obs, batch_size, grad_policy_action)
        self.next_q = self.target_critic.y[:, 0]
        self.q_sampled = self.critic.y[:batch_size, 0]
        self.q_policy = self.critic.y[batch_size:, 0]

    def fill(self, memory: ReplayMemory) -> None:
        """Sample a batch and lay it out in the network inputs."""
        memory.sample(len(self.batch_numpy), out=self.batch_numpy)
        for destination, source in self._copies:
            destination.copy_(source)


def _clip_norm_(grad: torch.Tensor, max_norm: float) -> None:
    """Scale `grad` to norm <= max_norm, as torch.nn.utils.clip_grad_norm_ (without a sync)."""
    scale = max_norm / (torch.linalg.vector_norm(grad) + 1e-6)
    grad.mul_(scale.clamp_(max=1.0))


def _dtype(ckpt: checkpoint.Checkpoint) -> torch.dtype:
    return torch.from_numpy(ckpt.tensors["actor.0.weight"]).dtype


def _joined(ckpt: checkpoint.Checkpoint, name: str, net: MLP) -> torch.Tensor:
    return torch.from_numpy(join_named(name, net.sizes, ckpt.tensors))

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

`actor_preactivation_penalty` λ > 0 (off by default) adds λ·mean_B(u²) to J_p, u = P y + b the
bounded actor's pre-tanh output, so that the actor's gradient keeps u off tanh's flat tails
(a saturated actor does not come back: agents/README.md, "Short runs").

`actor_smoothness_penalty` λ_T > 0 (off by default) adds λ_T·mean_B ‖p̂(o) - p̂(o')‖² to J_p,
the change of the policy's action from o to its successor o' (CAPS's temporal term, Mysore
et al. 2021, squared): a policy that flips its command every step goes nowhere from hanging
rest (agents/README.md, "Short runs"). The actor then runs over the 2|B| rows [o; o'], whose
second half only carries the penalty's gradient; with the pre-activation penalty too, its
mean runs over those 2|B| rows.

TD3's three parts (Fujimoto et al. 2018) are options of DDPGConfig, all off by default:

- `twin_critics`: critics q̂_1, q̂_2 with their own targets and Adam; the target is
  r + γ·d·min(q̃_1, q̃_2)(o', ã'), both regress on it (J_q1 + J_q2), and J_p uses q̂_1 alone.
  q̂_1 keeps the fused pass; q̂_2 sees only the (o, a) rows.
- `target_noise_sigma`, `target_noise_clip`: target policy smoothing,
  ã' = clip(p̃(o') + clip(ε̃, -c, c), -bound, bound) with ε̃ ~ N(0, σ̃²) from a seeded
  Generator (no clip on ã' with a linear actor output); without it ã' = p̃(o').
- `actor_delay`: the actor's step and the soft updates of all targets happen on every
  actor_delay-th update only (update_count % actor_delay == 0, counting from 1 as TD3), the
  critics' on every update. When the actor steps, its gradient still uses q̂_1 before q̂_1's
  step, as above.

`priority_exponent` α > 0 (0 by default) draws the batch by prioritised replay (Schaul et al.
2016; agents.memory) and weighs each row's error by its importance weight w_i, with β rising
linearly from `importance_exponent_init` to 1 over total_steps:

    J_q = 1/|B| Σ w_i·(q̂_{w_q}(o_i, a_i) - y_i)²    (the Huber cost likewise)

and gives the memory |δ_i| = |q̂_1(o_i, a_i) - y_i| of critic 1 (the one the actor follows),
before its step, as the rows' new priorities. J_p stays unweighted: the weights correct the
critic's regression, which the non-uniform draw biases.

`critic_warmup_steps` N (0 by default): in control steps k < N only the critics step (and the
soft updates go on; the target actor stays equal to the unchanged actor). A prior's actor
with a fresh critic would otherwise follow that critic's random gradient away from what it
knew before the critic has learned anything (fine-tuning, twin.train --init-from).

`mirror_signs` s (empty by default): the memory hands out each drawn row as its mirror image
(o·s, -a, r, d, o'·s) with probability ½ (agents.memory), so that a plant symmetric under s
teaches both sides from every experience; the update itself is unchanged.

`demonstration_rows` D > 0 (0 by default) gives the demonstrations a replay memory of their own
(``remember`` stores a demonstrated transition there, not in M) and draws D of each batch's
|B| rows from it once it holds any, the other |B| - D from M, as Nair et al. 2018 do
(twin.demonstration plays the demonstrations). `demonstration_bc_weight` λ_BC then adds their
Q-filtered behaviour cloning to J_p,

    λ_BC/D · Σ_{i ∈ D} ‖p̂(o_i) - a_i‖² · [q̂_1(o_i, a_i) > q̂_1(o_i, p̂(o_i))]

so that the actor is drawn to a demonstrated action only where the critic rates it above the
actor's own. The memory (``DEMONSTRATION_MEMORY_SIZE`` rows) stores n-step transitions and
mirrors as M does, and draws uniformly (not combined with prioritised replay).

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
from agents.memory import DEMONSTRATION_MEMORY_SIZE, ReplayMemory
from agents.mlp import MLP
from agents.noise import OUNoise
from agents.policy import NumpyActor
from agents.schedule import LinearSchedule

HUBER_DELTA = 1.0  # of the optional Huber critic cost


class DDPG:
    """Actor p̂_{w_p}, critic q̂_{w_q} (two with twin critics), their targets, Adam, the memory M,
    the OU noise and the target noise.

    `dtype` is float32 for training; the tests use float64 to compare with autograd.
    """

    def __init__(
        self, config: DDPGConfig | None = None, dtype: torch.dtype = torch.float32
    ) -> None:
        torch.set_num_threads(1)
        self.config = config = config if config is not None else DDPGConfig()
        # The first children are those of a shorter spawn: a later stream changed no other seed.
        seeds = np.random.SeedSequence(config.seed).spawn(5)
        init_seed, memory_seed, noise_seed, target_noise_seed, demonstration_seed = seeds
        init_rng = np.random.default_rng(init_seed)

        def network(sizes: tuple[int, ...], output_bound: float | None, norm: bool) -> MLP:
            params = torch.from_numpy(glorot_uniform(sizes, init_rng)).to(dtype)
            return MLP(sizes, config.leaky_alpha, output_bound, params, norm)

        self.actor = network(config.actor_sizes, config.actor_output_bound, False)
        # Critic 2 is drawn after the actor and critic 1, so that without it the init is as before.
        self.critics = tuple(
            network(config.critic_sizes, None, config.critic_layer_norm)
            for _ in checkpoint.critic_names(config)
        )
        self.target_actor = self.actor.copy()  # w̃_p <- w_p
        self.target_critics = tuple(critic.copy() for critic in self.critics)  # w̃_q <- w_q
        self.actor_adam = FlatAdam(self.actor.params, self.actor.grad)
        self.critic_adams = tuple(FlatAdam(critic.params, critic.grad) for critic in self.critics)
        # Critic 1, which the actor's cost uses (the only critic without twin critics).
        self.critic, self.target_critic = self.critics[0], self.target_critics[0]
        self.critic_adam = self.critic_adams[0]
        self.actor_lr = LinearSchedule(
            config.actor_lr_init, config.actor_lr_final, config.total_steps
        )
        self.critic_lr = LinearSchedule(
            config.critic_lr_init, config.critic_lr_final, config.total_steps
        )
        self.sigma = LinearSchedule(config.ou_sigma_init, config.ou_sigma_final, config.total_steps)
        self.noise = OUNoise(config.ou_mu, config.dt_s, noise_seed)
        self.target_noise_rng = np.random.default_rng(target_noise_seed)  # ε̃ of the smoothing
        numpy_params = self.actor.params.numpy()

        def memory(size: int, seed: np.random.SeedSequence, priority_exponent: float):
            mirror_signs = np.array(config.mirror_signs) if config.mirror_signs else None
            return ReplayMemory(
                size,
                config.obs_dim,
                config.action_dim,
                seed,
                numpy_params.dtype,
                config.n_step,
                config.gamma,
                priority_exponent,
                mirror_signs,
            )

        self.memory = memory(config.memory_size, memory_seed, config.priority_exponent)
        #: The demonstrations' own memory (``demonstration_rows`` > 0), else None.
        self.demonstrations = (
            memory(DEMONSTRATION_MEMORY_SIZE, demonstration_seed, 0.0)
            if config.demonstration_rows
            else None
        )
        self.importance_exponent = LinearSchedule(
            config.importance_exponent_init, 1.0, config.total_steps
        )
        # Views of the actor's parameters: act() needs no copy after an update.
        self.policy = NumpyActor.from_flat(
            numpy_params, config.actor_sizes, config.leaky_alpha, config.actor_output_bound
        )
        self.update_count = 0
        self._soft_updated = [
            (self.target_actor, self.actor),
            *zip(self.target_critics, self.critics, strict=True),
        ]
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

    def remember(
        self,
        obs: np.ndarray,
        action: np.ndarray,
        reward: float,
        next_obs: np.ndarray,
        demonstrated: bool = False,
    ) -> None:
        """Store a transition: a demonstrated one in the demonstrations' memory if the agent
        has one (``demonstration_rows``), else, as every other, in M."""
        shown = demonstrated and self.demonstrations is not None
        (self.demonstrations if shown else self.memory).add(obs, action, reward, next_obs)

    def update(self, step: int) -> dict[str, float]:
        """One training pass of the Alg. on a batch from `memory`, learning rates at `step`.

        Returns J_q (with twin critics the mean of J_q1 and J_q2), J_p (= -mean q̂_1 of the
        policy, also on updates where the actor does not step; without the pre-activation
        penalty, which the actor's gradient includes) and both learning rates as
        floats. On the CPU a float costs no device sync; the two extra reductions are about
        1 % of an update.
        """
        config, work = self.config, self._work
        work.fill(self.memory, self.importance_exponent(step), self.demonstrations)
        self.update_count += 1
        actor_steps = self.update_count % config.actor_delay == 0
        actor_learns = actor_steps and step >= config.critic_warmup_steps

        # Estimation target r + γ·d·min_i q̂_{w̃_q,i}(o_{k+1}, ã_{k+1}), ã = p̂_{w̃_p}(o_{k+1}) (+ ε̃).
        work.next_input_action.copy_(work.target_actor.forward())
        if config.target_noise_sigma > 0:
            work.smooth_next_action(self.target_noise_rng, config)
        next_q = work.next_value()
        torch.addcmul(work.reward, work.discount, next_q, value=config.gamma, out=work.target)

        # One pass of critic 1 over [(o, a); (o, p̂_{w_p}(o))]: J_q on the first half, J_p on the
        # second; critic 2 on the (o, a) rows.
        work.actor.forward()
        work.input_policy_action.copy_(work.policy_action)
        critic_loss = 0.0
        for i, critic_pass in enumerate(work.critics):
            critic_pass.forward()
            critic_loss += work.critic_cost(i, config.huber_critic_loss)
            critic_pass.backward()
        if self.memory.prioritized:
            self.memory.update_priorities(work.rows, work.td_errors[0].numpy())
        if actor_learns:
            if config.demonstration_bc_weight > 0 and work.demonstrated:
                work.add_cloning_gradient(config.demonstration_bc_weight)
            if config.actor_smoothness_penalty > 0:
                work.add_smoothness_gradient(config.actor_smoothness_penalty)
            work.actor.backward()

        critic_lr, actor_lr = self.critic_lr(step), self.actor_lr(step)
        for critic, adam in zip(self.critics, self.critic_adams, strict=True):
            if config.critic_grad_clip_norm is not None:
                _clip_norm_(critic.grad, config.critic_grad_clip_norm)
            adam.step(critic_lr)
        if actor_learns:
            self.actor_adam.step(actor_lr)
        if actor_steps:
            for target, net in self._soft_updated:
                target.params.lerp_(net.params, config.kappa)
        return {
            "critic_loss": critic_loss / len(self.critics),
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

    def actor_snapshot(self) -> np.ndarray:
        """A copy of the actor's parameters w_p as they stand, for `save_actor` later."""
        return self.actor.params.numpy().copy()

    def save_actor(self, path: str | os.PathLike[str], snapshot: np.ndarray | None = None) -> None:
        """The actor alone (or an earlier `actor_snapshot` of it), for `agents.load_actor`
        (the controller needs nothing else)."""
        if snapshot is None:
            tensors = self._named("actor")
        else:
            tensors = named_views("actor", self.actor.sizes, snapshot)
        checkpoint.write(path, checkpoint.ACTOR, self.config, tensors)

    def save_agent(self, path: str | os.PathLike[str]) -> None:
        """Actor and critic(s) weights, for `DDPG.load` and `agents.load_actor`."""
        tensors = self._named("actor", *checkpoint.critic_names(self.config))
        checkpoint.write(path, checkpoint.AGENT, self.config, tensors)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> DDPG:
        """An agent from `save_agent`: its weights, targets equal to them, the rest fresh."""
        ckpt = checkpoint.read(path, (checkpoint.AGENT,))
        agent = cls(ckpt.config, _dtype(ckpt))
        agent._start_from(ckpt)
        return agent

    def start_from(self, path: str | os.PathLike[str]) -> bool:
        """Start from the actor, and the critic(s) where saved, of any checkpoint (a prior),
        targets equal to them; the rest (Adam, memory, noise) stays fresh. True if critics
        were loaded (of a prior with twin critics, critic 1 alone for an agent without).
        CheckpointError if its networks are not shaped as this agent's, or if this agent has
        twin critics and the prior one critic (a second critic would be a copy of the first,
        or untrained under the min: start from its actor file instead)."""
        ckpt = checkpoint.read(
            path, (checkpoint.ACTOR, checkpoint.AGENT, checkpoint.TRAINING_STATE)
        )
        mine, theirs = self.config, ckpt.config
        for field in ("actor_sizes", "leaky_alpha", "actor_output_bound") + (
            ("critic_sizes", "critic_layer_norm") if ckpt.kind != checkpoint.ACTOR else ()
        ):
            if getattr(mine, field) != getattr(theirs, field):
                raise checkpoint.CheckpointError(
                    f"{os.fspath(path)}: its {field} is {getattr(theirs, field)}, this agent's "
                    f"{getattr(mine, field)}"
                )
        if ckpt.kind != checkpoint.ACTOR and mine.twin_critics and not theirs.twin_critics:
            raise checkpoint.CheckpointError(
                f"{os.fspath(path)}: it holds one critic, this agent has twin critics; start "
                "from an actor file (kind actor) or a checkpoint with twin critics"
            )
        return self._start_from(ckpt)

    def _start_from(self, ckpt: checkpoint.Checkpoint) -> bool:
        with_critic = ckpt.kind != checkpoint.ACTOR
        pairs = [("actor", self.actor, self.target_actor)]
        if with_critic:
            names = checkpoint.critic_names(self.config)
            pairs += zip(names, self.critics, self.target_critics, strict=True)
        for name, net, target in pairs:
            net.params.copy_(_joined(ckpt, name, net))
            target.params.copy_(net.params)
        return with_critic

    def save_training_state(self, path: str | os.PathLike[str]) -> None:
        """Everything `load_training_state` needs to continue bit-identically."""
        tensors = self._named(*self._networks())
        for name, adam in self._adams().items():
            tensors[f"adam.{name}.exp_avg"] = adam.exp_avg.numpy()
            tensors[f"adam.{name}.exp_avg_sq"] = adam.exp_avg_sq.numpy()
        tensors["memory.data"] = self.memory.data
        if self.memory.prioritized:
            tensors["memory.priorities"] = self.memory.priorities
        if self.demonstrations is not None:
            tensors["demonstrations.data"] = self.demonstrations.data
        state = {
            "update_count": self.update_count,
            "adam_steps": {name: adam.steps.item() for name, adam in self._adams().items()},
            "memory": self.memory.get_state(),
            "noise": self.noise.get_state(),
            "target_noise": self.target_noise_rng.bit_generator.state,
        }
        if self.demonstrations is not None:
            state["demonstrations"] = self.demonstrations.get_state()
        checkpoint.write(path, checkpoint.TRAINING_STATE, self.config, tensors, state)

    @classmethod
    def load_training_state(cls, path: str | os.PathLike[str]) -> DDPG:
        """The agent as `save_training_state` left it; copied in place, so views stay valid."""
        ckpt = checkpoint.read(path, (checkpoint.TRAINING_STATE,))
        agent = cls(ckpt.config, _dtype(ckpt))
        for name, net in agent._networks().items():
            net.params.copy_(_joined(ckpt, name, net))
        for name, adam in agent._adams().items():
            adam.exp_avg.copy_(torch.from_numpy(ckpt.tensors[f"adam.{name}.exp_avg"]))
            adam.exp_avg_sq.copy_(torch.from_numpy(ckpt.tensors[f"adam.{name}.exp_avg_sq"]))
            adam.steps.fill_(ckpt.state["adam_steps"][name])
        memory = ckpt.tensors["memory.data"], ckpt.state["memory"]
        agent.memory.set_state(*memory, ckpt.tensors.get("memory.priorities"))
        if agent.demonstrations is not None:
            demonstrations = ckpt.tensors["demonstrations.data"], ckpt.state["demonstrations"]
            agent.demonstrations.set_state(*demonstrations)
        agent.noise.set_state(ckpt.state["noise"])
        if "target_noise" in ckpt.state:  # files written before the option have none (σ̃ = 0)
            agent.target_noise_rng.bit_generator.state = ckpt.state["target_noise"]
        agent.update_count = int(ckpt.state["update_count"])
        return agent

    def _networks(self) -> dict[str, MLP]:
        """Every network by its checkpoint name: actor, critic(s) and their targets."""
        return checkpoint.networks_by_name(
            self.config, self.actor, self.target_actor, self.critics, self.target_critics
        )

    def _adams(self) -> dict[str, FlatAdam]:
        """Each trained network's Adam by the network's checkpoint name."""
        names = checkpoint.critic_names(self.config)
        return {"actor": self.actor_adam} | dict(zip(names, self.critic_adams, strict=True))

    def _named(self, *names: str) -> dict[str, np.ndarray]:
        networks = self._networks()
        tensors: dict[str, np.ndarray] = {}
        for name in names:
            tensors |= named_views(name, networks[name].sizes, networks[name].params.numpy())
        return tensors


class _Workspace:
    """Preallocated batch tensors, the network passes wired to them, and fixed views.

    Built once, so that `update` allocates and slices nothing. `batch_numpy` receives the
    sampled rows [o | a | r | d | o']; `critic_input` is critic 1's fused batch
    [(o, a); (o, p̂(o))], whose first half is critic 2's input; `grad_q` is ∂J/∂q̂_1 for it,
    whose second half is the constant ∂J_p/∂q̂_1 = -1/|B|. With prioritised replay `rows` are
    the sampled rows' indices and `weights` their importance weights. The batch's last
    `demonstrated` rows were drawn from the demonstrations' memory (0 without one).
    """

    def __init__(self, agent: DDPG, dtype: torch.dtype) -> None:
        memory, batch_size = agent.memory, agent.config.batch_size
        obs_dim, input_dim = memory.obs.stop, memory.obs_action.stop
        self.batch_size = batch_size
        self.batch_numpy = np.zeros((batch_size, memory.data.shape[1]), memory.data.dtype)
        self.rows = np.zeros(batch_size, np.int64)
        self.weights_numpy = np.ones(batch_size, memory.data.dtype)
        self.weights = torch.from_numpy(self.weights_numpy)
        self.weighted = memory.prioritized
        self.demonstration_rows = agent.config.demonstration_rows
        self.demonstrated = 0
        batch = torch.from_numpy(self.batch_numpy)
        self.sampled_action = batch[:, memory.action]
        obs, next_obs = batch[:, memory.obs], batch[:, memory.next_obs]
        self.reward = batch[:, memory.reward]
        self.discount = batch[:, memory.discount]
        next_input = torch.zeros((batch_size, input_dim), dtype=dtype)
        self.next_input_action = next_input[:, obs_dim:]
        self.noise_numpy = np.zeros((batch_size, input_dim - obs_dim), memory.data.dtype)
        self.noise = torch.from_numpy(self.noise_numpy)  # ε̃ of the target smoothing
        critic_input = torch.zeros((2 * batch_size, input_dim), dtype=dtype)
        self.input_policy_action = critic_input[batch_size:, obs_dim:]
        self._copies = [  # (destination, source) for each batch
            (next_input[:, :obs_dim], next_obs),
            (critic_input[:batch_size], batch[:, memory.obs_action]),
            (critic_input[batch_size:, :obs_dim], obs),
        ]
        self.target = torch.zeros(batch_size, dtype=dtype)
        self.zeros = torch.zeros(batch_size, dtype=dtype)
        grad_q = torch.full((2 * batch_size, 1), -1.0 / batch_size, dtype=dtype)

        self.target_actor = agent.target_actor.batch_pass(next_obs)
        self.target_critics = [target.batch_pass(next_input) for target in agent.target_critics]
        critic = agent.critic.batch_pass(critic_input, batch_size, grad_q)
        sampled_input = critic_input[:batch_size]
        others = [net.batch_pass(sampled_input, batch_size) for net in agent.critics[1:]]
        self.critics = [critic, *others]
        grad_policy_action = critic.grad_input[:, obs_dim:]  # ∂J_p/∂p̂(o)
        penalty = agent.config.actor_preactivation_penalty
        if agent.config.actor_smoothness_penalty > 0:  # the actor over [o; o']
            actor_input = obs.new_zeros((2 * batch_size, obs_dim))
            self._copies += [(actor_input[:batch_size], obs), (actor_input[batch_size:], next_obs)]
            self.actor = agent.actor.batch_pass(actor_input, 2 * batch_size, None, penalty)
            self.action_change = torch.zeros_like(self.actor.y[:batch_size])
        else:
            self.actor = agent.actor.batch_pass(obs, batch_size, grad_policy_action, penalty)
        self.policy_action = self.actor.y[:batch_size]  # p̂(o)
        self.grad_policy_action = grad_policy_action
        self.q_sampled = [critic_pass.y[:batch_size, 0] for critic_pass in self.critics]
        self.grad_q_sampled = [grad_q[:batch_size, 0]] + [p.grad_output[:, 0] for p in others]
        self.td_errors = [torch.zeros(batch_size, dtype=dtype) for _ in self.critics]
        self.q_policy = critic.y[batch_size:, 0]
        # The demonstrated rows' views, for their cloning: a, p̂(o), q̂_1(o, a), q̂_1(o, p̂(o))
        # and ∂J_p/∂p̂(o).
        shown = slice(batch_size - self.demonstration_rows, batch_size)
        self.shown_action = self.sampled_action[shown]
        self.shown_policy_action = self.policy_action[shown]
        self.shown_q, self.shown_q_policy = self.q_sampled[0][shown], self.q_policy[shown]
        self.shown_grad = grad_policy_action[shown]
        self.cloning_error = torch.zeros_like(self.shown_action)
        self.q_filter = torch.zeros(self.demonstration_rows, dtype=torch.bool)
        self._next_qs = [target.y[:, 0] for target in self.target_critics]
        self.next_q = self._next_qs[0] if len(self._next_qs) == 1 else torch.zeros_like(self.target)

    def fill(
        self,
        memory: ReplayMemory,
        importance_exponent: float,
        demonstrations: ReplayMemory | None = None,
    ) -> None:
        """Sample a batch (by priority if the memory is prioritized, with importance weights
        for ``importance_exponent``; its last ``demonstration_rows`` from ``demonstrations``
        if it holds any) and lay it out in the network inputs."""
        shown = demonstrations is not None and len(demonstrations) > 0
        self.demonstrated = self.demonstration_rows if shown else 0
        own = self.batch_size - self.demonstrated
        if memory.prioritized:
            _, self.rows[:], self.weights_numpy[:] = memory.sample_prioritized(
                self.batch_size, importance_exponent, out=self.batch_numpy
            )
        else:
            memory.sample(own, out=self.batch_numpy[:own])
        if self.demonstrated:
            demonstrations.sample(self.demonstrated, out=self.batch_numpy[own:])
        for destination, source in self._copies:
            destination.copy_(source)

    def add_cloning_gradient(self, weight: float) -> None:
        """The actor's ∂J_p/∂p̂ on the demonstrated rows with λ_BC/D·Σ ‖p̂(o) - a‖² where the
        critic rates a above p̂(o) (the Q filter): 2λ_BC/D·(p̂(o) - a) added there."""
        torch.gt(self.shown_q, self.shown_q_policy, out=self.q_filter)
        torch.sub(self.shown_policy_action, self.shown_action, out=self.cloning_error)
        self.cloning_error.mul_(self.q_filter.unsqueeze(1))
        self.shown_grad.add_(self.cloning_error, alpha=2 * weight / self.demonstration_rows)

    def add_smoothness_gradient(self, penalty: float) -> None:
        """The actor's ∂J_p/∂p̂ over [o; o'] with λ_T·mean_B ‖p̂(o) - p̂(o')‖²: the critic's
        ∂J_p/∂p̂(o) plus 2λ_T/|B|·(p̂(o) - p̂(o')) on the o rows, minus it on the o' rows."""
        n, y, grad = self.batch_size, self.actor.y, self.actor.grad_output
        torch.sub(y[:n], y[n:], out=self.action_change)
        torch.add(self.grad_policy_action, self.action_change, alpha=2 * penalty / n, out=grad[:n])
        torch.mul(self.action_change, -2 * penalty / n, out=grad[n:])

    def smooth_next_action(self, rng: np.random.Generator, config: DDPGConfig) -> None:
        """ã' = clip(p̃(o') + clip(ε̃, -c, c), ±bound), ε̃ ~ N(0, σ̃²), in place of p̃(o')."""
        rng.standard_normal(out=self.noise_numpy, dtype=self.noise_numpy.dtype)
        self.noise.mul_(config.target_noise_sigma)
        self.noise.clamp_(-config.target_noise_clip, config.target_noise_clip)
        self.next_input_action.add_(self.noise)
        if config.actor_output_bound is not None:
            bound = config.actor_output_bound
            self.next_input_action.clamp_(-bound, bound)

    def next_value(self) -> torch.Tensor:
        """q̃(o', ã') of the target critic, or min(q̃_1, q̃_2) with twin critics."""
        for target in self.target_critics:
            target.forward()
        if len(self._next_qs) > 1:
            torch.minimum(*self._next_qs, out=self.next_q)
        return self.next_q

    def critic_cost(self, i: int, huber: bool) -> float:
        """J_q of critic i (after its forward pass), with ∂J_q/∂q̂_i written for its backward;
        each row's share weighted by its importance weight with prioritised replay."""
        td_error = torch.sub(self.q_sampled[i], self.target, out=self.td_errors[i])
        grad = self.grad_q_sampled[i]
        if huber:
            torch.clamp(td_error, -HUBER_DELTA, HUBER_DELTA, out=grad)
            grad.mul_(1.0 / self.batch_size)
        else:
            torch.mul(td_error, 2.0 / self.batch_size, out=grad)
        if self.weighted:
            grad.mul_(self.weights)
            costs = (
                functional.huber_loss(td_error, self.zeros, "none", HUBER_DELTA)
                if huber
                else td_error.square()
            )
            return costs.dot(self.weights).item() / self.batch_size
        if huber:
            return functional.huber_loss(td_error, self.zeros, delta=HUBER_DELTA).item()
        return td_error.dot(td_error).item() / self.batch_size


def _clip_norm_(grad: torch.Tensor, max_norm: float) -> None:
    """Scale `grad` to norm <= max_norm, as torch.nn.utils.clip_grad_norm_ (without a sync)."""
    scale = max_norm / (torch.linalg.vector_norm(grad) + 1e-6)
    grad.mul_(scale.clamp_(max=1.0))


def _dtype(ckpt: checkpoint.Checkpoint) -> torch.dtype:
    return torch.from_numpy(ckpt.tensors["actor.0.weight"]).dtype


def _joined(ckpt: checkpoint.Checkpoint, name: str, net: MLP) -> torch.Tensor:
    return torch.from_numpy(join_named(name, net.sizes, ckpt.tensors))

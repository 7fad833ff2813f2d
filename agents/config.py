"""Hyperparameters of the report's DDPG (Tab. symbollist) as one frozen, validated record."""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass


@dataclass(frozen=True)
class DDPGConfig:
    """Every number of the report's DDPG part of Tab. symbollist, plus the twin's sizes.

    The table's "Actor Layers 3" and "Critic Layers 5" count dense layers including the output
    layer, so the actor has 2 hidden layers of 128 and the critic 4 hidden layers of 200.
    The critic sees the observation and the action concatenated at its input.

    The options after the table's values are departures from the report (None/False/0/1 is the
    report's recipe): the bounded actor output is on by default because the linear output
    diverged in simulation (recipe-findings §2); the others are for experiments, among them
    TD3's three parts (Fujimoto et al. 2018: twin critics, target policy smoothing, a delayed
    actor), which keep several updates per control step stable.
    """

    obs_dim: int = 8  # dim(o), eq. obs_design
    action_dim: int = 1  # dim(a), a = v*/v_max
    actor_hidden: tuple[int, ...] = (128, 128)  # Actor Layers 3, Neurons per Hidden Layer 128
    critic_hidden: tuple[int, ...] = (200, 200, 200, 200)  # Critic Layers 5, Neurons 200
    leaky_alpha: float = 0.3  # α
    gamma: float = 0.95  # γ
    kappa: float = 0.15  # κ
    critic_lr_init: float = 1e-3  # β_q^init
    critic_lr_final: float = 1e-4  # β_q^fin
    actor_lr_init: float = 2.5e-3  # β_p^init
    actor_lr_final: float = 2.5e-4  # β_p^fin
    batch_size: int = 64  # |B|
    memory_size: int = 60_000  # |M|
    ou_mu: float = 2.0  # μ
    ou_sigma_init: float = 0.2  # σ^init
    ou_sigma_final: float = 0.0  # σ^fin
    total_steps: int = 90_000  # T_t / T_s: 30 min at 50 Hz
    dt_s: float = 0.02  # T_s = 1 / f_s
    actor_output_bound: float | None = 1.5  # a = bound·tanh(P y + b); None: linear (report)
    # λ of J_p + λ·mean(u²), u the actor's pre-tanh output; 0: none (report)
    actor_preactivation_penalty: float = 0.0
    # λ_T of J_p + λ_T·mean_B ‖p̂(o) - p̂(o')‖², a change of action from one step to the next
    # (CAPS's temporal term, Mysore et al. 2021); 0: none (report)
    actor_smoothness_penalty: float = 0.0
    critic_grad_clip_norm: float | None = None  # max ‖∇_{w_q} J_q‖₂; None: no clipping (report)
    huber_critic_loss: bool = False  # J_q with Huber (δ = 1); False: squared errors (report)
    updates_per_step: int = 1  # passes of the Alg.'s training part per control step (report: 1)
    twin_critics: bool = False  # TD3's clipped double-Q: target min(q̃_1, q̃_2); False: one critic
    target_noise_sigma: float = 0.0  # σ̃ of TD3's target smoothing ã' = p̃(o') + ε̃; 0: none
    target_noise_clip: float = 0.5  # c: ε̃ ~ N(0, σ̃²) clipped to ±c (action units)
    actor_delay: int = 1  # TD3's policy delay: actor and targets step every actor_delay-th update
    n_step: int = 1  # steps of a stored transition's return (agents.memory; report: 1)
    critic_layer_norm: bool = False  # the critics' hidden layers normalised (agents.mlp)
    # α of prioritised replay, P(i) ∝ (|δ_i| + ε)^α (agents.memory; Schaul et al. 0.6); 0:
    # uniform (report)
    priority_exponent: float = 0.0
    # β of its importance weights at the start, rising linearly to 1 at total_steps (Schaul 0.4)
    importance_exponent_init: float = 0.4
    # Control steps at the start in which only the critic learns, the actor staying as it
    # started: a prior's actor with a fresh critic (fine-tuning); 0: none (report)
    critic_warmup_steps: int = 0
    # Signs of the observation's mirror image, one ±1 per feature: each drawn row is mirrored
    # with probability ½ (agents.memory); (): none (report)
    mirror_signs: tuple[float, ...] = ()
    # Rows of each batch drawn from the demonstrations' own memory once it holds any (Nair et
    # al. 2018; the source stores a demonstration's transitions there, DDPG.remember); 0: none,
    # demonstrated transitions go into M as any other
    demonstration_rows: int = 0
    # λ_BC of J_p + λ_BC·Σ_D ‖p̂(o) - a‖²·[q̂(o, a) > q̂(o, p̂(o))] / |D| over those rows: the
    # Q-filtered behaviour cloning of Nair et al. 2018; 0: none
    demonstration_bc_weight: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("actor_hidden", "critic_hidden", "mirror_signs"):  # JSON gives lists
            if isinstance(getattr(self, name), list):
                object.__setattr__(self, name, tuple(getattr(self, name)))
        for name in (
            "obs_dim",
            "batch_size",
            "memory_size",
            "total_steps",
            "updates_per_step",
            "actor_delay",
            "n_step",
        ):
            _require(
                self,
                _is_int(getattr(self, name)) and getattr(self, name) > 0,
                name,
                "a positive int",
            )
        _require(
            self, self.action_dim == 1, "action_dim", "1 (the OU noise and the rig are scalar)"
        )
        for name in ("actor_hidden", "critic_hidden"):
            sizes = getattr(self, name)
            _require(
                self,
                isinstance(sizes, tuple)
                and len(sizes) > 0
                and all(_is_int(n) and n > 0 for n in sizes),
                name,
                "a non-empty tuple of positive ints",
            )
        _require(
            self,
            _is_real(self.leaky_alpha) and 0 <= self.leaky_alpha < 1,
            "leaky_alpha",
            "in [0, 1)",
        )
        _require(self, _is_real(self.gamma) and 0 <= self.gamma < 1, "gamma", "in [0, 1)")
        _require(self, _is_real(self.kappa) and 0 < self.kappa < 1, "kappa", "in (0, 1)")
        for name in (
            "critic_lr_init",
            "critic_lr_final",
            "actor_lr_init",
            "actor_lr_final",
            "dt_s",
        ):
            _require(self, _is_real(getattr(self, name)) and getattr(self, name) > 0, name, "> 0")
        for name in ("ou_sigma_init", "ou_sigma_final"):
            _require(self, _is_real(getattr(self, name)) and getattr(self, name) >= 0, name, ">= 0")
        _require(
            self,
            _is_real(self.ou_mu) and 0 < self.ou_mu * self.dt_s < 2,
            "ou_mu",
            f"such that 0 < ou_mu·dt_s < 2 (a stable OU recursion), with dt_s = {self.dt_s}",
        )
        _require(
            self,
            self.batch_size <= self.memory_size,
            "batch_size",
            f"<= memory_size = {self.memory_size}",
        )
        for name in ("actor_output_bound", "critic_grad_clip_norm"):
            value = getattr(self, name)
            _require(self, value is None or (_is_real(value) and value > 0), name, "None or > 0")
        _require(
            self,
            _is_real(self.actor_preactivation_penalty) and self.actor_preactivation_penalty >= 0,
            "actor_preactivation_penalty",
            ">= 0",
        )
        _require(
            self,
            _is_real(self.actor_smoothness_penalty) and self.actor_smoothness_penalty >= 0,
            "actor_smoothness_penalty",
            ">= 0",
        )
        _require(
            self,
            self.actor_preactivation_penalty == 0 or self.actor_output_bound is not None,
            "actor_preactivation_penalty",
            "0 with actor_output_bound=None (a linear output has no tanh to keep off its bound)",
        )
        _require(
            self,
            _is_int(self.critic_warmup_steps) and self.critic_warmup_steps >= 0,
            "critic_warmup_steps",
            "an int >= 0",
        )
        for name in ("huber_critic_loss", "twin_critics", "critic_layer_norm"):
            _require(self, isinstance(getattr(self, name), bool), name, "a bool")
        _require(
            self,
            _is_real(self.target_noise_sigma) and self.target_noise_sigma >= 0,
            "target_noise_sigma",
            ">= 0",
        )
        _require(
            self,
            _is_real(self.target_noise_clip) and self.target_noise_clip > 0,
            "target_noise_clip",
            "> 0",
        )
        _require(
            self,
            _is_real(self.priority_exponent) and self.priority_exponent >= 0,
            "priority_exponent",
            ">= 0",
        )
        _require(
            self,
            _is_real(self.importance_exponent_init) and 0 <= self.importance_exponent_init <= 1,
            "importance_exponent_init",
            "in [0, 1]",
        )
        _require(
            self,
            self.mirror_signs == ()
            or (
                isinstance(self.mirror_signs, tuple)
                and len(self.mirror_signs) == self.obs_dim
                and all(
                    sign in (-1, 1) and not isinstance(sign, bool) for sign in self.mirror_signs
                )
            ),
            "mirror_signs",
            f"() or obs_dim = {self.obs_dim} signs, each -1 or 1",
        )
        _require(
            self,
            _is_int(self.demonstration_rows) and 0 <= self.demonstration_rows < self.batch_size,
            "demonstration_rows",
            f"an int in [0, batch_size = {self.batch_size})",
        )
        _require(
            self,
            self.demonstration_rows == 0 or self.priority_exponent == 0,
            "demonstration_rows",
            "0 with prioritised replay (priority_exponent > 0): the two are not combined",
        )
        _require(
            self,
            _is_real(self.demonstration_bc_weight) and self.demonstration_bc_weight >= 0,
            "demonstration_bc_weight",
            ">= 0",
        )
        _require(
            self,
            self.demonstration_bc_weight == 0 or self.demonstration_rows > 0,
            "demonstration_bc_weight",
            "0 without demonstration_rows (it weighs the cloning of the rows drawn from them)",
        )
        _require(self, _is_int(self.seed) and self.seed >= 0, "seed", "an int >= 0")

    @property
    def actor_sizes(self) -> tuple[int, ...]:
        """Widths of the actor's layer inputs and output: o -> hidden... -> a."""
        return (self.obs_dim, *self.actor_hidden, self.action_dim)

    @property
    def critic_sizes(self) -> tuple[int, ...]:
        """Widths of the critic's layer inputs and output: (o, a) -> hidden... -> q."""
        return (self.obs_dim + self.action_dim, *self.critic_hidden, 1)

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> DDPGConfig:
        values = json.loads(text)
        unknown = set(values) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ValueError(f"DDPGConfig: unknown fields {sorted(unknown)} in {text!r}")
        return cls(**values)


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_real(value: object) -> bool:
    return _is_int(value) or (isinstance(value, float) and math.isfinite(value))


def _require(config: DDPGConfig, ok: bool, name: str, expectation: str) -> None:
    if not ok:
        found = getattr(config, name)
        raise ValueError(f"DDPGConfig.{name} must be {expectation}, got {found!r}")

"""Config, schedules, OU noise and the replay memory."""

import dataclasses

import numpy as np
import pytest

from agents import DDPG, DDPGConfig, LinearSchedule, NumpyActor, OUNoise, ReplayMemory
from agents.dense import glorot_uniform

REPORT = {  # Tab. symbollist, DDPG part
    "gamma": 0.95,
    "leaky_alpha": 0.3,
    "critic_lr_init": 1e-3,
    "critic_lr_final": 1e-4,
    "actor_lr_init": 2.5e-3,
    "actor_lr_final": 2.5e-4,
    "kappa": 0.15,
    "batch_size": 64,
    "memory_size": 60_000,
    "ou_mu": 2.0,
    "ou_sigma_init": 0.2,
    "ou_sigma_final": 0.0,
    "total_steps": 90_000,  # T_t = 30 min at f_s = 50 Hz
    "dt_s": 0.02,
}


def test_the_config_holds_the_reports_values():
    c = DDPGConfig()
    assert {name: getattr(c, name) for name in REPORT} == REPORT
    assert c.actor_sizes == (8, 128, 128, 1)  # "Actor Layers 3": two hidden + output
    assert c.critic_sizes == (9, 200, 200, 200, 200, 1)  # "Critic Layers 5", (o, a) input
    assert (c.actor_output_bound, c.critic_grad_clip_norm, c.huber_critic_loss) == (
        1.5,
        None,
        False,
    )
    td3 = (c.twin_critics, c.target_noise_sigma, c.target_noise_clip, c.actor_delay)
    assert td3 == (False, 0.0, 0.5, 1)  # off: the report's DDPG
    assert DDPGConfig.from_json(c.to_json()) == c
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.gamma = 0.9


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("gamma", 1.0),
        ("kappa", 0.0),
        ("batch_size", 0),
        ("memory_size", 0),
        ("batch_size", 70_000),
        ("critic_lr_init", -1e-3),
        ("actor_output_bound", 0.0),
        ("critic_grad_clip_norm", -1.0),
        ("actor_hidden", ()),
        ("ou_mu", 200.0),
        ("huber_critic_loss", 1),
        ("action_dim", 2),
        ("seed", -1),
        ("total_steps", 1.5),
        ("updates_per_step", 0),
        ("twin_critics", 1),
        ("target_noise_sigma", -0.1),
        ("target_noise_sigma", float("nan")),
        ("target_noise_clip", 0.0),
        ("actor_delay", 0),
        ("actor_delay", 2.0),
    ],
)
def test_invalid_config_values_name_the_field(field, value):
    with pytest.raises(ValueError, match=rf"DDPGConfig\.{field} must be .*got {value!r}"):
        DDPGConfig(**{field: value})


def filled(config: DDPGConfig, transitions: int) -> DDPG:
    agent = DDPG(config)
    rng = np.random.default_rng(1)
    for _ in range(transitions):
        obs, next_obs = rng.uniform(-1, 1, (2, config.obs_dim))
        agent.memory.add(obs, rng.uniform(-1, 1, 1), -rng.random(), next_obs)
    return agent


def test_a_train_step_makes_updates_per_step_updates_once_a_batch_is_in():
    config = DDPGConfig(batch_size=8, memory_size=100, updates_per_step=3)
    assert filled(config, 7).train_step(0) == (pytest.approx([0, 0]), 0)
    stepped, by_hand = filled(config, 20), filled(config, 20)
    losses, updates = stepped.train_step(5)
    infos = [by_hand.update(5) for _ in range(3)]
    assert updates == 3 == stepped.update_count
    np.testing.assert_array_equal(stepped.actor.params, by_hand.actor.params)
    assert losses[0] == pytest.approx(sum(info["critic_loss"] for info in infos))
    assert losses[1] == pytest.approx(sum(info["actor_loss"] for info in infos))


def test_unknown_json_fields_are_rejected():
    with pytest.raises(ValueError, match="unknown fields.*tau"):
        DDPGConfig.from_json('{"tau": 0.1}')


def test_linear_schedules_at_the_ends_and_the_middle():
    schedule = LinearSchedule(1e-3, 1e-4, 90_000)
    assert schedule(0) == 1e-3
    assert schedule(45_000) == pytest.approx(5.5e-4)
    assert schedule(90_000) == pytest.approx(1e-4)
    assert schedule(200_000) == pytest.approx(1e-4)
    with pytest.raises(ValueError):
        schedule(-1)
    agent = DDPG(DDPGConfig(memory_size=100, total_steps=1000))
    assert (agent.critic_lr(0), agent.actor_lr(0), agent.sigma(0)) == (1e-3, 2.5e-3, 0.2)
    assert agent.actor_lr(500) == pytest.approx(1.375e-3)
    assert agent.sigma(500) == pytest.approx(0.1)
    assert (agent.critic_lr(1000), agent.sigma(1000)) == (pytest.approx(1e-4), 0.0)


def test_ou_noise_has_the_stationary_variance_of_its_recursion():
    noise, sigma = OUNoise(mu=2.0, dt_s=0.02, seed=5), 0.2
    samples = np.array([noise.sample(sigma) for _ in range(400_000)])[1000:]
    exact = sigma**2 * 0.02 / (1 - (1 - 2.0 * 0.02) ** 2)  # AR(1): σ²T_s / (1 - (1 - μT_s)²)
    assert noise.stationary_variance(sigma) == pytest.approx(exact)
    assert exact == pytest.approx(sigma**2 / (2 * 2.0), rel=0.03)  # continuous OU: σ²/(2μ)
    assert samples.var() == pytest.approx(exact, rel=0.05)
    assert abs(samples.mean()) < 0.01
    lag1 = np.corrcoef(samples[:-1], samples[1:])[0, 1]
    assert lag1 == pytest.approx(1 - 2.0 * 0.02, abs=0.005)  # correlated, not white


def test_ou_noise_is_seeded_and_resumable():
    a, b = OUNoise(2.0, 0.02, seed=1), OUNoise(2.0, 0.02, seed=1)
    assert [a.sample(0.2) for _ in range(5)] == [b.sample(0.2) for _ in range(5)]
    state = a.get_state()
    expected = [a.sample(0.1) for _ in range(5)]
    c = OUNoise(2.0, 0.02, seed=99)
    c.set_state(state)
    assert [c.sample(0.1) for _ in range(5)] == expected
    assert OUNoise(2.0, 0.02, seed=2).sample(0.2) != OUNoise(2.0, 0.02, seed=1).sample(0.2)
    assert OUNoise(2.0, 0.02, seed=1).sample(0.0) == 0.0


def transition(k: int):
    return np.full(3, k), np.array([-k]), float(k), np.full(3, k + 0.5)


def test_the_memory_overwrites_the_oldest_first():
    memory = ReplayMemory(capacity=5, obs_dim=3, action_dim=1, seed=0)
    for k in range(7):
        memory.add(*transition(k), discount=0.0 if k == 6 else 1.0)
    assert len(memory) == 5 and memory.index == 2
    assert list(memory.data[:, memory.reward]) == [5, 6, 2, 3, 4]
    row = memory.data[1]
    assert list(row[memory.obs]) == [6, 6, 6] and row[memory.action] == -6
    assert list(row[memory.next_obs]) == [6.5] * 3 and row[memory.discount] == 0
    assert memory.data[0, memory.discount] == 1


def test_the_memory_samples_uniformly_from_the_filled_rows():
    memory = ReplayMemory(capacity=100, obs_dim=3, action_dim=1, seed=0)
    with pytest.raises(ValueError, match="empty"):
        memory.sample(4)
    for k in range(10):
        memory.add(*transition(k))
    rewards = np.concatenate([memory.sample(64)[:, memory.reward] for _ in range(800)])
    counts = np.bincount(rewards.astype(int), minlength=10)
    assert len(counts) == 10  # nothing from the unfilled rows
    np.testing.assert_allclose(counts / len(rewards), 0.1, atol=0.006)


def test_the_memory_is_seeded_and_samples_into_a_buffer():
    a, b = (ReplayMemory(capacity=100, obs_dim=3, action_dim=1, seed=7) for _ in range(2))
    for k in range(10):
        a.add(*transition(k))
        b.add(*transition(k))
    out = np.empty((64, a.data.shape[1]), np.float32)
    assert b.sample(64, out=out) is out
    np.testing.assert_array_equal(out, a.sample(64))


def test_non_finite_or_misshapen_input_is_a_clear_error():
    config = DDPGConfig(memory_size=10, batch_size=2)
    memory = ReplayMemory(config.memory_size, config.obs_dim, config.action_dim, 0)
    with pytest.raises(ValueError, match="transition must be finite"):
        memory.add(np.full(8, np.nan), np.zeros(1), 0.0, np.zeros(8))
    assert len(memory) == 0
    actor = NumpyActor.from_flat(
        glorot_uniform(config.actor_sizes, np.random.default_rng(0)), config.actor_sizes, 0.3, 1.5
    )
    with pytest.raises(ValueError, match="must be finite with 8 features"):
        actor(np.array([0.0] * 7 + [np.nan]))
    with pytest.raises(ValueError, match=r"got shape \(5,\)"):
        actor(np.zeros(5))
    assert actor(np.zeros((3, 8))).shape == (3, 1)

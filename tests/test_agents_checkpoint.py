"""Checkpoints, exact resume, seeding, and the numpy actor's views of the parameters."""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors import safe_open
from safetensors.numpy import load_file, save_file

from agents import DDPG, DDPGConfig, NumpyActor, load_actor
from agents import adam as adam_module
from agents.checkpoint import CheckpointError

SMALL = DDPGConfig(seed=3, memory_size=500, total_steps=1000)
OBS = np.linspace(-0.5, 0.5, 8)


def world_step(obs: np.ndarray, action: np.ndarray) -> tuple[float, np.ndarray]:
    """A deterministic stand-in for the environment."""
    next_obs = np.tanh(0.9 * obs + 0.3 * np.roll(obs, 1) + 0.1 * action[0])
    return -float(np.abs(next_obs[0]) + 0.1 * action[0] ** 2), next_obs


def train(agent: DDPG, obs: np.ndarray, steps: range) -> np.ndarray:
    """explore, store and update as the trainer does; returns the last observation."""
    for k in steps:
        action = agent.explore(obs, k)
        reward, next_obs = world_step(obs, action)
        agent.memory.add(obs, action, reward, next_obs)
        agent.update(k)
        obs = next_obs
    return obs


@pytest.fixture(scope="module")
def trained() -> tuple[DDPG, np.ndarray]:
    agent = DDPG(SMALL)
    return agent, train(agent, np.linspace(-0.5, 0.5, 8), range(80))


def all_state(agent: DDPG) -> dict[str, np.ndarray]:
    arrays = {name: net.params.numpy().copy() for name, net in agent._networks().items()}
    for name, adam in agent._adams().items():
        arrays[f"{name}.exp_avg"] = adam.exp_avg.numpy().copy()
        arrays[f"{name}.exp_avg_sq"] = adam.exp_avg_sq.numpy().copy()
        arrays[f"{name}.steps"] = adam.steps.numpy().copy()
    arrays["memory"] = agent.memory.data.copy()
    return arrays


def assert_same_state(a: DDPG, b: DDPG) -> None:
    expected, found = all_state(a), all_state(b)
    assert found.keys() == expected.keys()
    for name in expected:
        np.testing.assert_array_equal(found[name], expected[name], err_msg=name)
    assert (a.memory.index, a.memory.size, a.update_count) == (
        b.memory.index,
        b.memory.size,
        b.update_count,
    )
    assert a.noise.get_state() == b.noise.get_state()
    assert a.target_noise_rng.bit_generator.state == b.target_noise_rng.bit_generator.state


def test_resume_continues_bit_identically(trained, tmp_path):
    agent, obs = trained
    path = tmp_path / "state.safetensors"
    agent.save_training_state(path)
    resumed = DDPG.load_training_state(path)
    assert_same_state(agent, resumed)
    train(agent, obs, range(80, 100))
    train(resumed, obs, range(80, 100))
    assert_same_state(agent, resumed)
    np.testing.assert_array_equal(resumed.act(obs), agent.act(obs))


TD3 = dataclasses.replace(SMALL, twin_critics=True, target_noise_sigma=0.2, actor_delay=2)


def test_resume_with_td3s_parts_continues_bit_identically(tmp_path):
    """Saved after an odd number of updates, between two steps of the delayed actor; `agent`
    runs on uninterrupted."""
    agent = DDPG(TD3)
    obs = train(agent, OBS, range(81))
    path = tmp_path / "state.safetensors"
    agent.save_training_state(path)
    assert {"critic2.0.weight", "target_critic2.0.weight", "adam.critic2.exp_avg"} <= set(
        load_file(path)
    )
    resumed = DDPG.load_training_state(path)
    assert_same_state(agent, resumed)
    train(agent, obs, range(81, 101))
    train(resumed, obs, range(81, 101))
    assert_same_state(agent, resumed)
    assert resumed.actor_adam.steps.item() == 50 and resumed.critic_adams[1].steps.item() == 101


def test_resume_with_prioritised_replay_continues_bit_identically(tmp_path):
    agent = DDPG(dataclasses.replace(SMALL, priority_exponent=0.6))
    obs = train(agent, OBS, range(81))
    agent.memory.update_priorities(np.array([0]), np.array([2.5]))  # the largest p seen
    path = tmp_path / "state.safetensors"
    agent.save_training_state(path)
    assert load_file(path)["memory.priorities"].shape == (SMALL.memory_size,)
    resumed = DDPG.load_training_state(path)
    for a in (agent, resumed):
        train(a, obs, range(81, 101))
    assert_same_state(agent, resumed)
    np.testing.assert_array_equal(resumed.memory.priorities, agent.memory.priorities)
    assert resumed.memory.max_priority == agent.memory.max_priority > 2.5


def test_resume_with_mirrored_replay_continues_bit_identically(tmp_path):
    signs = (-1, -1, 1, -1, -1, -1, -1, -1)
    agent = DDPG(dataclasses.replace(SMALL, mirror_signs=signs))
    obs = train(agent, OBS, range(81))
    path = tmp_path / "state.safetensors"
    agent.save_training_state(path)
    resumed = DDPG.load_training_state(path)
    assert resumed.config.mirror_signs == signs
    for a in (agent, resumed):
        train(a, obs, range(81, 101))
    assert_same_state(agent, resumed)


def test_twin_critics_are_saved_loaded_and_started_from(tmp_path):
    agent = DDPG(TD3)
    train(agent, OBS, range(40))
    agent.save_agent(tmp_path / "agent.safetensors")
    loaded = DDPG.load(tmp_path / "agent.safetensors")
    for i in range(2):
        np.testing.assert_array_equal(loaded.critics[i].params, agent.critics[i].params)
        np.testing.assert_array_equal(loaded.target_critics[i].params, agent.critics[i].params)
    assert not np.array_equal(agent.critics[0].params, agent.critics[1].params)
    np.testing.assert_array_equal(load_actor(tmp_path / "agent.safetensors")(OBS), agent.act(OBS))

    twin = DDPG(dataclasses.replace(TD3, seed=9))
    assert twin.start_from(tmp_path / "agent.safetensors")
    for i in range(2):
        np.testing.assert_array_equal(twin.target_critics[i].params, agent.critics[i].params)
    one = DDPG(dataclasses.replace(SMALL, seed=9))
    assert one.start_from(tmp_path / "agent.safetensors")  # critic 1, against which it acted
    np.testing.assert_array_equal(one.critic.params, agent.critic.params)

    one.save_agent(tmp_path / "one.safetensors")
    with pytest.raises(CheckpointError, match="holds one critic, this agent has twin critics"):
        twin.start_from(tmp_path / "one.safetensors")
    one.save_actor(tmp_path / "actor.safetensors")
    assert not twin.start_from(tmp_path / "actor.safetensors")
    np.testing.assert_array_equal(twin.actor.params, one.actor.params)


def test_a_critic_is_started_from_only_with_the_same_layer_normalisation(tmp_path):
    """The normalised critic has the plain one's parameters, but they mean something else."""
    plain = DDPG(SMALL)
    plain.save_agent(tmp_path / "agent.safetensors")
    plain.save_actor(tmp_path / "actor.safetensors")
    normed = DDPG(dataclasses.replace(SMALL, critic_layer_norm=True))
    with pytest.raises(CheckpointError, match="critic_layer_norm is False, this agent's True"):
        normed.start_from(tmp_path / "agent.safetensors")
    assert not normed.start_from(tmp_path / "actor.safetensors")
    np.testing.assert_array_equal(normed.actor.params, plain.actor.params)


def test_a_file_from_before_the_td3_options_loads_with_them_off(tmp_path):
    """Its config has no TD3 fields and its state no target noise: DDPGConfig's defaults."""
    agent = DDPG(SMALL)
    obs = train(agent, OBS, range(30))
    path = tmp_path / "state.safetensors"
    agent.save_training_state(path)
    with safe_open(path, framework="numpy") as file:
        metadata = file.metadata()
    td3_fields = ("twin_critics", "target_noise_sigma", "target_noise_clip", "actor_delay")
    config = {k: v for k, v in json.loads(metadata["config"]).items() if k not in td3_fields}
    state = json.loads(metadata["state"])
    del state["target_noise"]
    old = metadata | {"config": json.dumps(config), "state": json.dumps(state)}
    save_file(load_file(path), path, metadata=old)
    resumed = DDPG.load_training_state(path)
    assert resumed.config == agent.config
    train(agent, obs, range(30, 40))
    train(resumed, obs, range(30, 40))
    assert_same_state(agent, resumed)


def test_resume_on_the_public_adam_path_continues_bit_identically(monkeypatch, tmp_path):
    """As above with torch.optim.Adam (used on untested torch releases) saving and resuming."""
    monkeypatch.setattr(adam_module, "USE_FUSED", False)
    agent = DDPG(SMALL)
    obs = train(agent, np.linspace(-0.5, 0.5, 8), range(80))
    agent.save_training_state(tmp_path / "state.safetensors")
    resumed = DDPG.load_training_state(tmp_path / "state.safetensors")
    assert not resumed.actor_adam.fused and not resumed.critic_adam.fused
    train(agent, obs, range(80, 100))
    train(resumed, obs, range(80, 100))
    assert_same_state(agent, resumed)
    assert resumed.critic_adam.steps.item() == 100


def test_the_same_seed_gives_the_same_run_and_another_seed_another():
    obs = np.linspace(-0.5, 0.5, 8)
    runs = [DDPG(SMALL), DDPG(SMALL), DDPG(DDPGConfig(seed=4, memory_size=500))]
    for agent in runs:
        train(agent, obs, range(30))
    assert_same_state(runs[0], runs[1])
    assert not np.array_equal(runs[0].actor.params.numpy(), runs[2].actor.params.numpy())


def test_act_follows_the_in_place_updates(trained):
    agent, obs = trained
    fresh = DDPG(SMALL)
    train(fresh, obs, range(5))
    before = fresh.act(obs)
    train(fresh, obs, range(5, 10))
    copied = NumpyActor.from_flat(
        fresh.actor.params.numpy().copy(), SMALL.actor_sizes, SMALL.leaky_alpha, 1.5
    )
    np.testing.assert_array_equal(fresh.act(obs), copied(obs))
    assert fresh.act(obs) != before
    batch = np.stack([obs, -obs, 0 * obs])
    np.testing.assert_allclose(fresh.act_batch(batch)[0], fresh.act(obs), rtol=1e-6)
    assert fresh.act(obs).shape == (1,) and fresh.act_batch(batch).shape == (3, 1)


def test_agent_and_actor_files_round_trip(trained, tmp_path):
    agent, obs = trained
    agent.save_agent(tmp_path / "agent.safetensors")
    agent.save_actor(tmp_path / "actor.safetensors")
    agent.save_training_state(tmp_path / "state.safetensors")
    loaded = DDPG.load(tmp_path / "agent.safetensors")
    assert loaded.config == agent.config
    for name in ("actor", "critic"):
        np.testing.assert_array_equal(
            loaded._networks()[name].params.numpy(), agent._networks()[name].params.numpy()
        )
        np.testing.assert_array_equal(
            loaded._networks()[f"target_{name}"].params.numpy(),
            agent._networks()[name].params.numpy(),
        )
    for name in ("agent", "actor", "state"):
        actor = load_actor(tmp_path / f"{name}.safetensors")
        np.testing.assert_array_equal(actor(obs), agent.act(obs))
    assert set(load_file(tmp_path / "actor.safetensors")) == {
        f"actor.{i}.{kind}" for i in range(3) for kind in ("weight", "bias")
    }
    assert not list(tmp_path.glob(".*.tmp"))  # the atomic writes left no temporary files


def test_the_actor_loads_without_torch(trained, tmp_path):
    agent, obs = trained
    path = tmp_path / "actor.safetensors"
    agent.save_actor(path)
    script = (
        "import sys; sys.modules['torch'] = None\n"  # any import of torch now fails
        "import numpy as np, agents\n"
        f"print(agents.load_actor({str(path)!r})(np.array({obs.tolist()}))[0])\n"
    )
    root = Path(__file__).resolve().parents[1]
    result = subprocess.run(
        [sys.executable, "-c", script], cwd=root, capture_output=True, text=True, check=True
    )
    assert float(result.stdout) == pytest.approx(float(agent.act(obs)[0]), rel=1e-6)


def test_a_wrong_shape_names_the_tensor_and_both_shapes(trained, tmp_path):
    agent, _ = trained
    path = tmp_path / "agent.safetensors"
    agent.save_agent(path)
    tensors = load_file(path)
    tensors["critic.2.weight"] = np.zeros((200, 100), np.float32)
    metadata = {"format": "co3620-agents/agent", "config": agent.config.to_json()}
    save_file(tensors, path, metadata=metadata)
    message = r"critic\.2\.weight' has shape \(200, 100\), expected \(200, 200\)"
    with pytest.raises(ValueError, match=message):
        DDPG.load(path)
    del tensors["critic.2.weight"]
    save_file(tensors, path, metadata=metadata)
    with pytest.raises(ValueError, match=r"'critic\.2\.weight' of shape \(200, 200\) is missing"):
        DDPG.load(path)


def test_a_config_that_does_not_fit_the_tensors_is_refused(trained, tmp_path):
    agent, _ = trained
    path = tmp_path / "actor.safetensors"
    agent.save_actor(path)
    other = json.loads(agent.config.to_json()) | {"actor_hidden": [64, 64]}
    save_file(load_file(path), path, {"format": "co3620-agents/actor", "config": json.dumps(other)})
    with pytest.raises(
        ValueError, match=r"actor\.0\.weight' has shape \(128, 8\), expected \(64, 8\)"
    ):
        load_actor(path)


def test_the_wrong_kind_of_file_is_refused(trained, tmp_path):
    agent, _ = trained
    agent.save_actor(tmp_path / "actor.safetensors")
    with pytest.raises(ValueError, match="expected a checkpoint of kind agent"):
        DDPG.load(tmp_path / "actor.safetensors")
    with pytest.raises(ValueError, match="expected a checkpoint of kind training-state"):
        DDPG.load_training_state(tmp_path / "actor.safetensors")
    (tmp_path / "junk.safetensors").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a readable safetensors file"):
        load_actor(tmp_path / "junk.safetensors")


def test_a_float64_agent_resumes_in_float64(tmp_path):
    agent = DDPG(SMALL, torch.float64)
    obs = train(agent, np.linspace(-0.5, 0.5, 8), range(10))
    agent.save_training_state(tmp_path / "state.safetensors")
    resumed = DDPG.load_training_state(tmp_path / "state.safetensors")
    assert resumed.actor.params.dtype == torch.float64
    train(agent, obs, range(10, 15))
    train(resumed, obs, range(10, 15))
    assert_same_state(agent, resumed)

"""Demonstrations (twin.demonstration): the file read and checked, the restarts that play
one, the actions handed out, and their place in a training run's replay memory."""

import dataclasses
import json

import numpy as np
import pytest

import twin
from agents.config import DDPGConfig
from agents.ddpg import DDPG
from twin.cli import InputError
from twin.config import ControlConfig
from twin.demonstration import (
    SHIPPED_DIR,
    Demonstrations,
    demonstration_file,
    hanging_at_rest,
    read_commands,
)
from twin.safeguard import Safeguard
from twin.trainer import DirectSource, TrainConfig

V_MAX_M_S = ControlConfig().v_max_m_s


def written(tmp_path, document) -> str:
    path = tmp_path / "optimal.json"
    path.write_text(json.dumps(document))
    return str(path)


def bang_bang(steps: int) -> list[float]:
    """Speed commands [m/s]: ±v_max, reversing every 10 steps."""
    return [V_MAX_M_S * (-1) ** (k // 10) for k in range(steps)]


def test_the_commands_are_read_as_normalised_actions(tmp_path):
    path = written(tmp_path, {"model": "short_rod", "commands_m_s": [0.5, -0.25]})
    np.testing.assert_array_equal(read_commands(path, "short_rod", 0.5), [1.0, -0.5])
    path = written(tmp_path, {"model": "models/short_rod.xml", "commands_m_s": [0.1]})
    assert read_commands(path, "short_rod", 0.5) == pytest.approx([0.2])


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("{", "is not JSON"),
        ("[1, 2]", "no 'commands_m_s'"),
        ('{"model": "short_rod"}', "no 'commands_m_s'"),
        ('{"model": "long_rod", "commands_m_s": [0.5]}', "is of model 'long_rod'"),
        ('{"commands_m_s": [0.5]}', "is of model None"),
        ('{"model": "short_rod", "commands_m_s": []}', "must be a non-empty list"),
        ('{"model": "short_rod", "commands_m_s": [0.5, NaN]}', "must be a non-empty list"),
        ('{"model": "short_rod", "commands_m_s": [[0.5]]}', "must be a non-empty list"),
        ('{"model": "short_rod", "commands_m_s": ["fast"]}', "must be a non-empty list"),
        ('{"model": "short_rod", "commands_m_s": 0.5}', "must be a non-empty list"),
    ],
)
def test_a_bad_demonstration_file_is_an_input_error_naming_what_is_wrong(tmp_path, text, message):
    path = tmp_path / "optimal.json"
    path.write_text(text)
    with pytest.raises(InputError, match=message):
        read_commands(path, "short_rod", V_MAX_M_S)


def test_a_missing_demonstration_file_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="missing.json: no such file"):
        read_commands(tmp_path / "missing.json", "short_rod", V_MAX_M_S)


def test_a_demonstration_starts_from_hanging_rest_only():
    physics = twin.make_env("short_rod").physics
    physics.set_state(0.0, np.pi)
    assert hanging_at_rest(physics)
    physics.set_state(0.03, np.pi + 0.1)
    assert hanging_at_rest(physics)
    for pose in [(0.0, np.pi - 0.5), (0.0, 0.0), (0.0, np.pi, 0.1), (0.0, np.pi, 0.0, 0.5)]:
        physics.set_state(*pose)
        assert not hanging_at_rest(physics), pose


def test_a_demonstration_hands_out_its_actions_once_then_none():
    physics = twin.make_env("short_rod").physics
    physics.set_state(0.0, np.pi)
    shown = Demonstrations(np.array([0.5, -1.0, 1.0]), share=1.0, seed=0)
    assert shown.next_action() is None  # none plays before a restart
    shown.restarted(physics)
    actions = [shown.next_action() for _ in range(4)]
    assert [a.tolist() for a in actions[:3]] == [[0.5], [-1.0], [1.0]] and actions[3] is None
    assert shown.played == 1
    shown.restarted(physics)
    shown.next_action()
    physics.set_state(0.0, 0.0)
    shown.restarted(physics)  # a restart not from hanging rest ends the one playing
    assert shown.next_action() is None and shown.played == 2
    never = Demonstrations(np.array([0.5]), share=0.0, seed=0)
    never.restarted(twin.make_env("short_rod").physics)
    assert never.next_action() is None and never.played == 0
    with pytest.raises(ValueError, match=r"share must lie in \[0, 1\], got 1.5"):
        Demonstrations(np.array([0.5]), share=1.5, seed=0)


def test_the_share_of_restarts_is_drawn_by_the_seed_and_its_state_restores_the_draws():
    physics = twin.make_env("short_rod").physics
    physics.set_state(0.0, np.pi)

    def played(shown: Demonstrations, restarts: int) -> list[bool]:
        found = []
        for _ in range(restarts):
            shown.restarted(physics)
            found.append(shown.next_action() is not None)
        return found

    first = Demonstrations(np.array([1.0, 1.0]), share=0.3, seed=7)
    draws = played(first, 400)
    assert 0.22 < np.mean(draws) < 0.38
    assert draws == played(Demonstrations(np.array([1.0, 1.0]), share=0.3, seed=7), 400)
    assert draws != played(Demonstrations(np.array([1.0, 1.0]), share=0.3, seed=8), 400)
    state = json.loads(json.dumps(first.get_state()))
    later = played(first, 50)
    restored = Demonstrations(np.array([1.0, 1.0]), share=0.3, seed=0)
    restored.set_state(state)
    assert played(restored, 50) == later and restored.played == first.played


def test_a_direct_source_stores_the_demonstrations_actions_then_the_agents(tmp_path):
    """From the start (hanging rest) the demonstration acts for its 30 steps, the agent after;
    the memory holds both as transitions, and the minute's figures count the demonstration."""
    commands_m_s = bang_bang(30)
    path = written(tmp_path, {"model": "short_rod", "commands_m_s": commands_m_s})
    config = TrainConfig("short_rod", 0.1, demonstrations=path, demonstration_share=1.0)
    agent = DDPG(DDPGConfig(batch_size=4, total_steps=300))
    source = DirectSource(config, agent, ControlConfig())
    for k in range(40):
        source.step(k)
    stored = agent.memory.data[:40, agent.memory.action][:, 0]
    np.testing.assert_allclose(stored[:30], np.array(commands_m_s) / V_MAX_M_S, rtol=1e-6)
    assert not np.isin(stored[30:], (-1.0, 1.0)).any()  # the agent's, with its noise
    assert source.minute_figures()["demonstrations"] == 1
    x_m = source.env.physics.cart_position_m()
    assert abs(x_m) > 0.01  # the commands moved the cart
    none = DirectSource(TrainConfig(model="short_rod", minutes=0.1), agent, ControlConfig())
    assert "demonstrations" not in none.minute_figures()


def test_with_demonstration_rows_the_source_stores_a_demonstration_in_their_own_memory(tmp_path):
    commands_m_s = bang_bang(30)
    path = written(tmp_path, {"model": "short_rod", "commands_m_s": commands_m_s})
    config = TrainConfig("short_rod", 0.1, demonstrations=path, demonstration_share=1.0)
    agent = DDPG(DDPGConfig(batch_size=4, total_steps=300, demonstration_rows=2))
    source = DirectSource(config, agent, ControlConfig())
    for k in range(40):
        source.step(k)
    shown = agent.demonstrations
    assert len(shown) == 30 and len(agent.memory) == 10
    np.testing.assert_allclose(
        shown.data[:30, shown.action][:, 0], np.array(commands_m_s) / V_MAX_M_S, rtol=1e-6
    )


def test_the_first_demonstrations_play_in_a_row_each_asking_for_the_next():
    physics = twin.make_env("short_rod").physics
    physics.set_state(0.0, np.pi)
    shown = Demonstrations(np.array([0.5, -0.5]), share=0.0, seed=0, first=2)
    wanted = []
    for _ in range(3):
        shown.restarted(physics)
        while shown.next_action() is not None:
            wanted.append(shown.restart_wanted())
    assert wanted == [False, True, False, False] and shown.played == 2
    with pytest.raises(ValueError, match="first must be >= 0"):
        Demonstrations(np.array([0.5]), share=0.0, seed=0, first=-1)


def test_a_run_begins_with_its_first_demonstrations_each_from_hanging_rest(tmp_path):
    commands_m_s = bang_bang(30)
    path = written(tmp_path, {"model": "short_rod", "commands_m_s": commands_m_s})
    config = TrainConfig("short_rod", 0.1, demonstrations=path, demonstration_share=0.0)
    config = dataclasses.replace(config, demonstrations_first=3)
    agent = DDPG(DDPGConfig(batch_size=4, total_steps=300))
    source = DirectSource(config, agent, ControlConfig())
    for k in range(100):
        source.step(k)
    memory = agent.memory
    stored = memory.data[:100, memory.action][:, 0]
    np.testing.assert_allclose(stored[:90], np.tile(commands_m_s, 3) / V_MAX_M_S, rtol=1e-6)
    assert not np.isin(stored[90:], (-1.0, 1.0)).any()
    speeds = memory.data[:100, [1, 4]]  # v̂ and ω̂: 0 as the estimators restart
    assert (speeds[[0, 30, 60]] == 0).all() and (speeds[[29, 59, 89]] != 0).all()
    figures = source.minute_figures()
    assert figures["demonstrations"] == 3 and figures["bring_downs"] == 0


@pytest.mark.parametrize("model", ["long_rod", "short_rod"])
def test_the_shipped_demonstration_swings_the_model_up_with_no_safeguard_acting(model):
    """Through the whole twin (encoders, PLLs, safeguards), as eval.optimal's replay."""
    path = demonstration_file("optimal", model)
    assert path == SHIPPED_DIR / f"{model}.json"
    env = twin.make_env(model)
    env.reset()
    for action in read_commands(path, model, V_MAX_M_S):
        env.step(np.array([action]))
        assert env.task.active_safeguard == Safeguard.NONE
    assert abs(env.physics.pole_angle_rad()) < 0.05
    assert abs(env.physics.pole_angular_velocity_rad_s()) < 0.5


def test_a_model_without_a_shipped_demonstration_is_named_with_those_shipped():
    message = r"no shipped demonstration of 'my_rig.xml' \(shipped: long_rod, short_rod\)"
    with pytest.raises(InputError, match=message):
        demonstration_file("optimal", "my_rig.xml")

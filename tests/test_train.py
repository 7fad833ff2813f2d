"""The trainer's CLI: outputs, the rerun recording, exact resume, FIELD=VALUE overrides."""

import argparse
import dataclasses
import json
import re
import shutil
from pathlib import Path

import can
import numpy as np
import pytest
from rerun.chunk import RrdReader
from safetensors.numpy import load_file

from agents.config import DDPGConfig
from agents.ddpg import DDPG
from tests.test_demonstration import V_MAX_M_S, bang_bang, written
from twin import boxes, overrides, train, training_log, trial
from twin.can import protocol
from twin.can.dsp import DSPConfig
from twin.can.ecd import ECDConfig
from twin.can.link import Link
from twin.cli import STOPPED_STATUS
from twin.config import ControlConfig
from twin.models import MODELS_DIR
from twin.snapshot import load_state, save_state
from twin.trainer import DirectSource, Trainer, last_checkpoint

SHORT = ["--minutes", "0.1", "--eval-every", "0.05", "--checkpoint-every", "0.05"]
SHORT += ["--eval-seconds", "2", "--no-progress"]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    train.main(["--model", "short_rod", "--seed", "3", "--out", str(out), *SHORT])
    return out


def test_a_run_writes_every_output(run_dir):
    for name in (
        "config.json",
        "metrics.jsonl",
        "train.rrd",
        "trials.rrd",
        "actor.safetensors",
        "agent.safetensors",
    ):
        assert (run_dir / name).is_file(), name
    assert sorted(p.name for p in (run_dir / "checkpoints").iterdir()) == [
        "step-0000150",
        "step-0000300",
    ]
    assert not list(run_dir.glob("**/.partial*")) and not list(run_dir.glob("*.partial"))
    config = json.loads((run_dir / "config.json").read_text())
    assert config["agent"]["total_steps"] == 300 and config["agent"]["seed"] == 3
    assert config["control"]["x_safe_m"] == 0.17
    (line,) = [json.loads(text) for text in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert line["steps"] == 300 and line["minute"] == pytest.approx(0.1)
    assert set(line["region_share"]) == {"A", "B", "C"}
    assert line["eval"]["swing_up_time_s"] is None or line["eval"]["swing_up_time_s"] >= 0


def logged_samples(path) -> dict[str, int]:
    """Finite scalar samples per entity of a recording (θ's wrap breaks are NaN)."""
    samples = {}
    for chunk in RrdReader(path).stream():
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        if "Scalars:scalars" in batch.schema.names:
            values = np.concatenate(batch.column("Scalars:scalars").to_numpy(zero_copy_only=False))
            count = int(np.isfinite(values).sum())
            samples[chunk.entity_path] = samples.get(chunk.entity_path, 0) + count
    return samples


def test_the_recordings_hold_the_logged_series(run_dir):
    samples = logged_samples(run_dir / "train.rrd")
    for name in training_log.STEP_SERIES:
        assert samples[f"/train/{name}"] == 300, name
    assert samples["/minute/critic_loss"] == 1
    assert not [entity for entity in samples if entity.startswith(("/can", "/eval"))]
    trials = logged_samples(run_dir / "trials.rrd")
    assert trials["/eval/at_0006s/theta_rad"] == 101  # 2 s trial: reset + 100 steps
    assert trials["/eval/at_0003s/x_m"] == 101


def resumed_copy(run_dir, tmp_path, last_checkpoint):
    """A copy of the finished run in ``run_dir`` as if stopped at its second-last checkpoint."""
    resumed = tmp_path / "resumed"
    shutil.copytree(run_dir, resumed)
    shutil.rmtree(resumed / "checkpoints" / last_checkpoint)
    names = ("actor.safetensors", "agent.safetensors", "train.rrd", "trials.rrd", "metrics.jsonl")
    for name in names:
        (resumed / name).unlink()
    return resumed


def assert_same_agent(found_dir, expected_dir):
    expected = load_file(expected_dir / "agent.safetensors")
    found = load_file(found_dir / "agent.safetensors")
    assert expected.keys() == found.keys()
    for name in expected:
        np.testing.assert_array_equal(found[name], expected[name], err_msg=name)


#: Figures of a metrics line that are wall-clock times, and so differ from run to run.
WALL_CLOCK = {"steps_per_s", "dsp_compute_mean_us", "dsp_compute_max_us", "overruns"}


def deterministic(run):
    def strip(value):
        if isinstance(value, dict):
            return {k: strip(v) for k, v in value.items() if k not in WALL_CLOCK}
        return value

    return [strip(json.loads(t)) for t in (run / "metrics.jsonl").read_text().splitlines()]


def assert_resumes_bit_identically(run_dir, tmp_path, last_checkpoint):
    """The finished run in ``run_dir``, resumed from its checkpoint before ``last_checkpoint``,
    ends with the same agent and the same metrics."""
    resumed = resumed_copy(run_dir, tmp_path, last_checkpoint)
    train.main(["--resume", str(resumed), "--no-progress"])
    assert_same_agent(resumed, run_dir)
    assert deterministic(resumed) == deterministic(run_dir)


def test_a_direct_step_makes_the_agents_updates_per_step():
    config = train.TrainConfig(model="short_rod", minutes=0.1)
    agent = DDPG(DDPGConfig(batch_size=2, updates_per_step=4))
    source = DirectSource(config, agent, ControlConfig())
    updates = [source.step(k).updates for k in range(3)]
    assert updates == [0, 4, 4] and agent.update_count == 8


def test_a_run_by_trials_pauses_at_each_trial_and_a_run_left_there_writes_no_outputs(tmp_path):
    config = train.TrainConfig(model="short_rod", minutes=0.1, eval_every_minutes=0.04)
    config = dataclasses.replace(config, eval_seconds=1.0)
    trainer = Trainer(DirectSource(config, DDPG(DDPGConfig(total_steps=300)), ControlConfig()))
    trials = trainer.run_by_trials(tmp_path / "run", progress=False)
    assert next(trials)["minute"] == pytest.approx(0.04) and trainer.step == 120
    assert [t["minute"] for t in trials] == pytest.approx([0.08, 0.1])
    assert (tmp_path / "run" / "agent.safetensors").is_file()
    stopped = Trainer(DirectSource(config, DDPG(DDPGConfig(total_steps=300)), ControlConfig()))
    trials = stopped.run_by_trials(tmp_path / "stopped", progress=False)
    next(trials)
    trials.close()
    assert stopped.step == 120 and not (tmp_path / "stopped" / "agent.safetensors").exists()


def test_resume_continues_bit_identically(run_dir, tmp_path):
    assert_resumes_bit_identically(run_dir, tmp_path, "step-0000300")


def test_a_randomized_run_redraws_the_rig_at_each_restart_and_resumes_bit_identically(
    tmp_path, monkeypatch
):
    monkeypatch.setattr(trial, "UPRIGHT_RAD", 4.0)  # every pose upright: a bring-down each 1 s
    run_dir = tmp_path / "run"
    options = ["--randomize", "default", "--bring-down-after", "1"]
    train.main(["--model", "short_rod", "--seed", "2", "--out", str(run_dir), *SHORT, *options])
    (line,) = deterministic(run_dir)
    draws = line["rig_draws"]
    assert [d["step"] for d in draws] == list(range(0, 301, 50)) and line["bring_downs"] == 6
    lengths = [d["rod_length_m"] for d in draws]
    assert len(set(lengths)) == len(draws)
    assert all(0.95 * 0.135 <= length <= 1.05 * 0.135 for length in lengths)
    samples = logged_samples(run_dir / "train.rrd")
    assert all(samples[f"/rig/{name}"] == len(draws) for name in boxes.DEFAULT.parameters)
    assert_resumes_bit_identically(run_dir, tmp_path, "step-0000300")


def test_a_run_with_x_ref_practice_trains_at_its_steps_and_resumes_bit_identically(tmp_path):
    run_dir = tmp_path / "run"
    practice = ["--x-ref-practice", "0.08", "--x-ref-hold", "0.5"]
    train.main(["--model", "short_rod", "--seed", "1", "--out", str(run_dir), *SHORT, *practice])
    saved = json.loads((run_dir / "config.json").read_text())["train"]
    assert saved["x_ref_practice_m"] == 0.08 and saved["x_ref_practice_hold_s"] == 0.5
    last = run_dir / "checkpoints" / "step-0000300" / "agent.safetensors"
    memory = DDPG.load_training_state(last).memory
    x_ref = memory.data[: memory.size, 6] * ControlConfig().x_max_m  # o_k's x_ref / x_max
    assert (x_ref[:25] == 0).all()  # the first hold, 0.5 s: the swing-up from rest at 0
    assert len(np.unique(x_ref)) >= 6 and np.abs(x_ref).max() <= 0.08 + 1e-7  # 6 s of holds
    assert_resumes_bit_identically(run_dir, tmp_path, "step-0000150")


def test_a_run_restarting_anywhere_starts_there_and_resumes_bit_identically(tmp_path, monkeypatch):
    """Half the restarts anywhere: the first state of each restart is in the replay memory."""
    monkeypatch.setattr(trial, "UPRIGHT_RAD", 4.0)  # every pose upright: a bring-down each 1 s
    run_dir = tmp_path / "run"
    options = ["--restart-anywhere", "0.5", "--bring-down-after", "1", "--randomize", "default"]
    train.main(["--model", "short_rod", "--seed", "5", "--out", str(run_dir), *SHORT, *options])
    assert (
        json.loads((run_dir / "config.json").read_text())["train"]["restart_anywhere_share"] == 0.5
    )
    last = run_dir / "checkpoints" / "step-0000300" / "agent.safetensors"
    memory = DDPG.load_training_state(last).memory
    o = memory.data[: memory.size, :8]
    starts = o[(o[:, 1] == 0) & (o[:, 4] == 0)]  # v̂ = ω̂ = 0: the estimators just reset
    hanging = (starts[:, 0] == 0) & np.isclose(starts[:, 2], -1, atol=1e-3)
    assert len(starts) >= 5 and 0 < hanging.sum() < len(starts)
    assert_resumes_bit_identically(run_dir, tmp_path, "step-0000150")


def test_a_run_with_demonstrations_plays_them_after_restarts_and_resumes_bit_identically(
    tmp_path, monkeypatch
):
    """The start and the bring-downs at 2, 4 and 6 s (every pose upright, a bring-down after
    2 s) each play the 70-step demonstration: the checkpoint at step 150 falls inside the
    second."""
    monkeypatch.setattr(trial, "UPRIGHT_RAD", 4.0)
    commands_m_s = bang_bang(70)
    shown = Path(written(tmp_path, {"model": "short_rod", "commands_m_s": commands_m_s}))
    run_dir = tmp_path / "run"
    options = ["--demonstrations", str(shown), "--demonstration-share", "1"]
    options += ["--bring-down-after", "2", "--model", "short_rod", "--seed", "6"]
    train.main(["--out", str(run_dir), *SHORT, *options])
    (line,) = deterministic(run_dir)
    assert line["demonstrations"] == line["bring_downs"] + 1 == 4
    saved = json.loads((run_dir / "config.json").read_text())["train"]
    assert saved["demonstrations"] == str(shown.resolve()) and saved["demonstration_share"] == 1
    last = run_dir / "checkpoints" / "step-0000300" / "agent.safetensors"
    memory = DDPG.load_training_state(last).memory
    actions = memory.data[: memory.size, memory.action][:, 0]
    for start in (0, 100, 200):
        np.testing.assert_allclose(actions[start : start + 70], np.array(commands_m_s) / V_MAX_M_S)
    assert_resumes_bit_identically(run_dir, tmp_path, "step-0000300")


def test_a_run_of_the_fast_tracking_recipe_with_kappas_ramp_resumes_bit_identically(tmp_path):
    """The task state of such a run holds x_ref practice, the integral I_k and κ's ramp's count
    of steps: a run resumed before the ramp ends (3 s into 4) takes the same penalties."""
    run_dir = tmp_path / "run"
    ramp = ["--control", "guard_penalty_ramp_s=4", "--x-ref-hold", "1"]
    recipe = ["--config", "fast_tracking", "--model", "short_rod", "--seed", "4"]
    train.main([*recipe, "--out", str(run_dir), *SHORT, *ramp])
    saved = json.loads((run_dir / "config.json").read_text())["control"]
    assert saved["guard_penalty_ramp_s"] == 4 and saved["observation"] == "integral"
    assert_resumes_bit_identically(run_dir, tmp_path, "step-0000300")


def new_agent(argv):
    """The agent a new run with the options ``argv`` starts with."""
    parser = train.build_parser()
    _, config, agent_config, _ = train.new_run(parser, train.parse_args(parser, argv))
    return train.initial_agent(config, agent_config)


def params(net) -> np.ndarray:
    return net.params.numpy().copy()


def test_a_run_from_an_actor_alone_starts_from_it_with_short_run_defaults(tmp_path):
    actor = MODELS_DIR / "policies" / "long_rod.safetensors"  # the file, not its shipped agent
    prior = load_file(actor)
    start = ["--init-from", str(actor), "--control", "observation=report"]  # the actor's 8-vector
    agent = new_agent(start)
    for i in range(len(agent.config.actor_sizes) - 1):
        np.testing.assert_array_equal(agent.policy.weights[i], prior[f"actor.{i}.weight"])
    np.testing.assert_array_equal(params(agent.target_actor), params(agent.actor))
    c = agent.config
    assert c.ou_sigma_init == train.FINE_TUNING_SIGMA_INIT < DDPGConfig().ou_sigma_init
    assert c.actor_lr_init == pytest.approx(DDPGConfig().actor_lr_init * 0.1)
    assert c.critic_lr_init == DDPGConfig().critic_lr_init  # a fresh critic: the report's
    # ... which learns alone first, while the prior acts
    assert c.critic_warmup_steps == round(train.FINE_TUNING_CRITIC_WARMUP_S / 0.02) > 0
    assert new_agent([*start, "--agent", "ou_sigma_init=0.1"]).config.ou_sigma_init == 0.1
    out = tmp_path / "tuned"
    short = ["--minutes", "0.05", "--eval-seconds", "1", "--no-progress"]
    warm_up = ["--agent", "critic_warmup_steps=100"]  # of the run's 150 steps
    train.main([*start, "--out", str(out), *warm_up, *short])
    tuned = load_file(out / "actor.safetensors")
    assert not np.array_equal(tuned["actor.0.weight"], prior["actor.0.weight"])
    assert json.loads((out / "config.json").read_text())["train"]["init_from"] == str(actor)


def test_a_run_from_a_run_folder_starts_from_its_actor_and_critic(run_dir):
    saved = DDPG.load(run_dir / "agent.safetensors")
    agent = new_agent(["--model", "short_rod", "--init-from", str(run_dir)])
    for net in ("actor", "critic", "target_actor", "target_critic"):
        expected = getattr(saved, net.removeprefix("target_"))
        np.testing.assert_array_equal(params(getattr(agent, net)), params(expected), net)
    assert agent.config.critic_lr_init == pytest.approx(DDPGConfig().critic_lr_init * 0.1)
    assert agent.config.critic_warmup_steps == 0  # its critic knows the actor already


def test_a_finished_run_resumed_writes_its_outputs_again(run_dir, tmp_path):
    again = tmp_path / "again"
    shutil.copytree(run_dir, again)
    for name in ("actor.safetensors", "agent.safetensors", "metrics.jsonl"):
        (again / name).unlink()
    train.main(["--resume", str(again), "--no-progress"])
    assert_same_agent(again, run_dir)
    assert (again / "metrics.jsonl").read_text() == (run_dir / "metrics.jsonl").read_text()
    assert sorted(p.name for p in (again / "checkpoints").iterdir()) == [
        "step-0000150",
        "step-0000300",
    ]


def test_a_run_that_cannot_resume_is_one_clear_error(run_dir, tmp_path, capsys):
    def error(run, *options):
        with pytest.raises(SystemExit) as exit_:
            train.main(["--resume", str(run), "--no-progress", *options])
        assert exit_.value.code == 2
        return capsys.readouterr().err.splitlines()[-1]

    assert "--realtime needs --link can; the run in" in error(run_dir, "--realtime")
    broken = resumed_copy(run_dir, tmp_path, "step-0000300")
    config = json.loads((broken / "config.json").read_text())
    (broken / "config.json").write_text(json.dumps(config | {"link": {}}))  # now a CAN run's
    assert "step-0000150 is not a checkpoint of this run (KeyError: 'link')" in error(broken)
    (broken / "config.json").write_text(json.dumps(config))
    (broken / "checkpoints" / "step-0000150" / "trainer.safetensors").write_text("{}")
    assert "trainer.safetensors: not a checkpoint's state" in error(broken)
    shutil.rmtree(broken / "checkpoints")
    assert error(broken).endswith(f"no checkpoint to resume from in {broken / 'checkpoints'}")


CAN = ["--model", "short_rod", "--seed", "5", "--minutes", "0.04", "--checkpoint-every", "0.02"]
CAN += ["--eval-every", "0.04", "--eval-seconds", "1", "--no-progress", "--link", "can"]
CAN += ["--agent", "critic_hidden=[32,32]", "--agent", "batch_size=16"]  # the full actor
CAN += [f"--faults={fault}=0.02" for fault in ("drop", "delay", "reorder", "duplicate")]


def bus_frames(path):
    """(timestamp, id, data) of every frame of a BLF log, without the DspHeartbeat's
    StepTimeMax and Overruns (bytes 4, 5 and 7): wall-clock times of the emulator."""
    heartbeat = protocol.DATABASE.get_message_by_name("DspHeartbeat").frame_id
    frames = []
    for frame in can.LogReader(path):
        data = bytes(frame.data)
        if frame.arbitration_id == heartbeat:
            data = data[:4] + data[6:7]
        frames.append((frame.timestamp, frame.arbitration_id, data))
    return frames


def test_resume_of_a_can_run_continues_bit_identically(tmp_path):
    run_dir = tmp_path / "run"
    in_flight = ["--faults=seed=3"]  # faults that leave frames in flight at step 60
    train.main([*CAN, *in_flight, "--out", str(run_dir)])
    assert sorted(p.name for p in run_dir.glob("bus*")) == [
        "bus-2.blf",
        "bus-2.json",
        "bus.blf",
        "bus.json",
    ]
    # The checkpoint resumed from has a weight transfer under way and frames on the bus.
    saved = load_state(run_dir / "checkpoints" / "step-0000060" / "trainer.safetensors")
    link = saved["source"]["link"]
    assert link["ecd"]["sender"] is not None and saved["source"]["log_parts"] == 1
    assert link["bus"]["arrivals"] or link["bus"]["ready"]
    resumed = resumed_copy(run_dir, tmp_path, "step-0000120")
    (resumed / "bus-2.blf").write_bytes(b"left by the interrupted run")
    train.main(["--resume", str(resumed), "--no-progress"])
    assert_same_agent(resumed, run_dir)
    assert deterministic(resumed) == deterministic(run_dir)
    for part in ("bus.blf", "bus-2.blf"):
        expected = bus_frames(run_dir / part)
        assert len(expected) > 1000 and bus_frames(resumed / part) == expected, part
    assert (resumed / "bus-2.json").read_text() == (run_dir / "bus-2.json").read_text()


def test_a_randomized_can_run_redraws_the_dsps_twin_and_resumes_bit_identically(
    tmp_path, monkeypatch
):
    monkeypatch.setattr(trial, "UPRIGHT_RAD", 4.0)  # every pose upright: a bring-down each 1 s
    run_dir = tmp_path / "run"
    options = ["--randomize", "default", "--bring-down-after", "1"]
    train.main([*CAN, *options, "--out", str(run_dir)])
    draws = [draw for line in deterministic(run_dir) for draw in line["rig_draws"]]
    assert len(draws) >= 3 and len({d["rod_length_m"] for d in draws}) == len(draws)
    samples = logged_samples(run_dir / "train.rrd")
    # metrics.jsonl has the training minutes' draws; train.rrd also those of the deployment
    assert samples["/rig/servo_delay_s"] >= len(draws)
    assert_resumes_bit_identically(run_dir, tmp_path, "step-0000120")


def test_a_state_of_arrays_and_json_values_reads_back_as_written(tmp_path):
    state = {
        "a": np.arange(3, dtype=np.float32),
        "nested": [{"b": np.array([True, False])}, None, -np.inf, 2**70],
        "empty": np.zeros((0, 2)),
    }
    save_state(tmp_path / "s.safetensors", state)
    found = load_state(tmp_path / "s.safetensors")
    assert found.keys() == state.keys() and found["nested"][1:] == state["nested"][1:]
    for got, want in ((found["a"], state["a"]), (found["nested"][0]["b"], [True, False])):
        np.testing.assert_array_equal(got, want)
        assert got.dtype == np.asarray(want).dtype
    assert found["empty"].shape == (0, 2)


def test_bad_arguments_are_clear_errors(tmp_path, capsys):
    with pytest.raises(SystemExit):
        train.main(["--model", "middle_rod", "--out", str(tmp_path / "x"), *SHORT])
    assert "unknown model 'middle_rod'; known models: long_rod" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
    with pytest.raises(SystemExit):
        train.main(["--agent", "learning_rate=1", "--out", str(tmp_path / "y"), *SHORT])
    error = capsys.readouterr().err
    assert "argument --agent: unknown DDPGConfig field 'learning_rate'; allowed: " in error
    assert "critic_lr_init" in error
    for share, message in (("1.5", "restart_anywhere_share must lie in [0, 1], got 1.5"),):
        with pytest.raises(SystemExit):
            train.main(["--restart-anywhere", share, "--out", str(tmp_path / "z"), *SHORT])
        assert message in capsys.readouterr().err
    with pytest.raises(SystemExit):
        train.main(["--restart-anywhere", "0.5", "--link", "can", "--out", str(tmp_path / "z")])
    assert "--restart-anywhere is the twin's alone" in capsys.readouterr().err
    shown = written(tmp_path, {"model": "short_rod", "commands_m_s": [0.5]})
    for options, message in (
        (["--demonstrations", str(tmp_path / "none.json")], "none.json: no such file"),
        (["--demonstrations", shown], "is of model 'short_rod', the run's is 'long_rod'"),
        (["--demonstration-share", "1.5"], "demonstration_share must lie in [0, 1], got 1.5"),
        (["--demonstrations", shown, "--link", "can", "--model", "short_rod"], "alone"),
        (["--agent", "demonstration_rows=8"], "it needs --demonstrations OPTIMAL_JSON"),
    ):
        with pytest.raises(SystemExit) as exit_:
            train.main([*options, "--out", str(tmp_path / "z"), *SHORT])
        assert exit_.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "z").exists()
    with pytest.raises(SystemExit) as exit_:
        train.main(["--resume", str(tmp_path)])
    assert exit_.value.code == 2
    assert "is not a training run's folder: it has no config.json" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("config", "text", "expected"),
    [
        (ControlConfig, "safeguards=true", True),
        (ControlConfig, "safeguards=False", False),
        (ECDConfig, "training_format=float16", "float16"),
        (ECDConfig, "weight_period_s=1", 1.0),
        (ECDConfig, "window_steps=8", 8),
        (DSPConfig, "on_heartbeat_loss=stop", "stop"),
        (DSPConfig, "heartbeat_timeout_s=2.5e-1", 0.25),
        (DDPGConfig, "actor_hidden=[16,16]", (16, 16)),
        (DDPGConfig, "actor_output_bound=none", None),
        (DDPGConfig, "actor_output_bound=2", 2.0),
    ],
)
def test_an_override_is_parsed_to_its_fields_type(config, text, expected):
    name, value = overrides.parse(config, "--x", {}, text)
    assert name == text.partition("=")[0]
    assert value == expected and type(value) is type(expected)


@pytest.mark.parametrize(
    ("config", "text", "message"),
    [
        (ECDConfig, "training_format", "expected FIELD=VALUE, got 'training_format'"),
        (ControlConfig, "safeguards=1", "ControlConfig.safeguards must be bool, got '1'"),
        (
            ECDConfig,
            "training_format=int4",
            "training_format must be Literal['float32', 'float16', 'int8'], got 'int4'",
        ),
        (ECDConfig, "window_steps=1.5", "ECDConfig.window_steps must be int, got '1.5'"),
        (ECDConfig, "window_steps=true", "ECDConfig.window_steps must be int"),
        (ECDConfig, "weight_period_s=fast", "ECDConfig.weight_period_s must be float"),
        (DSPConfig, "on_heartbeat_loss=maybe", "must be Literal['hold', 'stop'], got 'maybe'"),
        (DDPGConfig, "actor_hidden=[1.5]", "must be tuple[int, ...]"),
    ],
)
def test_an_override_of_the_wrong_type_is_refused(config, text, message):
    with pytest.raises(argparse.ArgumentTypeError) as error:
        overrides.parse(config, "--x", {}, text)
    assert message in str(error.value)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--ecd", "speed=1"], "argument --ecd: unknown ECDConfig field 'speed'; allowed: "),
        (["--dsp", "speed=1"], "allowed: heartbeat_timeout_s, on_heartbeat_loss, nack_period_s"),
        (["--dsp", "noise_seed=1"], "DSPConfig.noise_seed is set by --seed, not by --dsp"),
        (
            ["--dsp", "bring_down_after_upright_s=0"],
            "DSPConfig.bring_down_after_upright_s is set by --bring-down-after, not by --dsp",
        ),
        (["--agent", "total_steps=5"], "DDPGConfig.total_steps is set by --minutes"),
        (["--agent", "seed=5"], "DDPGConfig.seed is set by --seed"),
        (["--agent", "dt_s=0.01"], "DDPGConfig.dt_s is set by the control period"),
        (["--ecd", "training_format=float16"], "--ecd needs --link can"),
        (["--dsp", "on_heartbeat_loss=stop"], "--dsp needs --link can"),
        (["--dsp", "step_frame_copies=0"], "DSPConfig.step_frame_copies must be an integer >= 1"),
        (["--x-ref-practice", "0.2"], "--x-ref-practice 0.2 m is beyond x_safe = 0.17 m"),
        (["--x-ref-practice", "-0.1"], "argument --x-ref-practice: must be a float >= 0"),
        (["--x-ref-hold", "0"], "argument --x-ref-hold: must be a float > 0"),
        (["--faults", "drop=0.01"], "--faults needs --link can"),
        (["--faults", "drop=2"], "Faults.drop is a probability"),
        (["--link", "direct", "--realtime"], "--realtime needs --link can"),
        (["--control", "reward=best"], "argument --control: unknown reward 'best'; known: report"),
        (["--control", "gamma=0.9"], "ControlConfig.gamma is set by --agent gamma=VALUE"),
        (["--control", "safeguards=2"], "ControlConfig.safeguards must be bool, got '2'"),
    ],
)
def test_override_options_refuse_with_a_parser_error(args, message, capsys, tmp_path):
    if "needs" not in message:
        args = [*args, "--link", "can"]
    with pytest.raises(SystemExit) as exit_:
        train.main([*args, "--out", str(tmp_path / "never"), *SHORT])
    assert exit_.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "never").exists()


def test_the_control_options_reach_the_run_and_its_config(tmp_path):
    parser = train.build_parser()
    options = ["--config", "report", "--control", "reward=guarded", "--control", "safeguards=false"]
    args = train.parse_args(parser, [*options, "--agent", "gamma=0.9"])
    control = train.control_config(parser, args)
    assert control == ControlConfig(reward="guarded", safeguards=False, gamma=0.9)
    out = tmp_path / "run"
    train.main([*options, "--out", str(out), *SHORT, "--minutes", "0.02", "--eval-every", "1"])
    saved = train.read_config(out)["control"]
    assert saved == ControlConfig(reward="guarded", safeguards=False)
    assert saved.reward == json.loads((out / "config.json").read_text())["control"]["reward"]


def test_the_allowed_fields_leave_out_what_the_trainer_sets():
    with pytest.raises(argparse.ArgumentTypeError) as error:
        overrides.parse(DDPGConfig, "--agent", train.AGENT_SET_BY, "x=1")
    allowed = str(error.value).partition("allowed: ")[2].split(", ")
    assert allowed == [
        f.name for f in dataclasses.fields(DDPGConfig) if f.name not in train.AGENT_SET_BY
    ]


def test_a_can_run_whose_dsp_leaves_the_bus_stops_cleanly_and_resumes(
    tmp_path, capsys, monkeypatch
):
    run_dir = tmp_path / "run"
    step = Link.step

    def unplugging(link, poll_ecd=True):
        if link.period == 100:  # some 50 training steps in
            link.connect_dsp(False)
        return step(link, poll_ecd)

    monkeypatch.setattr(Link, "step", unplugging)
    clean = [arg for arg in CAN if not arg.startswith("--faults")]
    with pytest.raises(SystemExit) as exit_:
        train.main([*clean, "--ecd", "stall_timeout_s=1", "--out", str(run_dir)])
    assert exit_.value.code == STOPPED_STATUS
    (line,) = capsys.readouterr().err.splitlines()  # one line, no traceback
    assert line.startswith(
        "python -m twin.train: error: the CAN link stalled: no training step for 1.0 s; "
        "no DSP heartbeat for 1."
    )
    saved = re.search(r"Stopped at step (\d+) of 120, its state saved in (\S+): ", line)
    assert line.endswith(f"--resume {run_dir} continues")
    checkpoint, stopped_step = Path(saved[2]), int(saved[1])
    assert 50 < stopped_step < 100  # learnt until unplugged, then not for the stall timeout
    assert (
        checkpoint
        == last_checkpoint(run_dir)
        == run_dir / "checkpoints" / f"step-{stopped_step:07d}"
    )
    assert load_state(checkpoint / "trainer.safetensors")["trainer"]["step"] == int(saved[1])
    assert (run_dir / "train.rrd").is_file() and (run_dir / "metrics.jsonl").is_file()
    assert bus_frames(run_dir / "bus-2.blf")  # the bus log up to the stop, complete
    monkeypatch.undo()  # the DSP is back
    again = tmp_path / "again"
    shutil.copytree(run_dir, again)
    for run in (run_dir, again):
        train.main(["--resume", str(run), "--no-progress"])
    (minute,) = [json.loads(t) for t in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert minute["steps"] == 120 and minute["bus"]["actor_version"] > 0
    assert_same_agent(again, run_dir)  # the saved state continues deterministically
    assert deterministic(again) == deterministic(run_dir)
    assert capsys.readouterr().err == ""

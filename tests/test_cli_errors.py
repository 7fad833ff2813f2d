"""Every command-line tool answers a user's mistake with one line ``prog: error: …`` on stderr
and exit status 2, never a traceback (twin.cli). Each case runs a tool's ``main`` in-process,
exactly as ``python -m`` does; one case also goes through a real ``python -m`` process.

The cases are grouped by the part of the project whose tools they exercise.
"""

from __future__ import annotations

import importlib
import re
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pytest
from safetensors.numpy import save_file

from agents import checkpoint
from agents.config import DDPGConfig
from twin.models import MODELS_DIR


class Case(NamedTuple):
    """A tool, its arguments, a fragment its error line must contain, and what to write into
    the case's fresh folder first; ``{tmp}`` in the arguments and the fragment is that folder."""

    module: str
    argv: list[str]
    fragment: str
    setup: Callable[[Path], None] | None = None


def broken_mjcf(tmp: Path) -> None:
    (tmp / "broken.xml").write_text("<mujoco><worldbody><body></mujoco>")


def plain_pendulum(tmp: Path) -> None:
    """A valid MJCF that is no rig model: no cart_slide, no servo."""
    (tmp / "pendulum.xml").write_text(
        "<mujoco><worldbody><body><joint name='hinge'/>"
        "<geom type='capsule' fromto='0 0 0 0 0 0.3' size='0.01'/></body></worldbody></mujoco>"
    )


def text_file(tmp: Path) -> None:
    (tmp / "notes.txt").write_text("not a model, not an actor\n")


def actors(tmp: Path) -> None:
    """``five_inputs.safetensors``: a sound actor for five inputs, not the twin's eight;
    ``misshapen.safetensors``: the same tensors under the config of an eight-input actor."""
    five = DDPGConfig(obs_dim=5)
    tensors = {
        name: np.zeros(shape, np.float32)
        for name, shape in checkpoint.expected_shapes(five, checkpoint.ACTOR).items()
    }
    checkpoint.write(tmp / "five_inputs.safetensors", checkpoint.ACTOR, five, tensors)
    metadata = {"format": "co3620-agents/actor", "config": DDPGConfig().to_json()}
    save_file(tensors, tmp / "misshapen.safetensors", metadata)


def not_a_run(tmp: Path) -> None:
    """Folders that are not finished twin.train runs: one with a log only, one whose
    config.json is not a run's."""
    (tmp / "half").mkdir()
    (tmp / "half" / "metrics.jsonl").write_text("")
    (tmp / "foreign").mkdir()
    (tmp / "foreign" / "config.json").write_text('{"name": "something else"}')
    for name in ("actor", "agent"):
        (tmp / "foreign" / f"{name}.safetensors").write_bytes(b"")


def recipe_file(text: str) -> Callable[[Path], None]:
    """A setup writing ``text`` into the case's ``recipe.json``."""
    return lambda tmp: (tmp / "recipe.json").write_text(text)


#: Cases, as tuples of the fields of ``Case``.
TRAINING_CASES = [
    ("twin.train", ["--init-from", "nobody", "--out", "{tmp}/run"], "unknown policy 'nobody'"),
    ("twin.train", ["--control", "reward=best", "--out", "{tmp}/run"], "unknown reward 'best'"),
    ("twin.train", ["--control", "x_safe_m=0.3", "--out", "{tmp}/run"], "must be below x_max_m"),
    (
        "twin.train",
        ["--init-from", "{tmp}/half", "--out", "{tmp}/run"],
        "{tmp}/half is not a finished training run: it has no agent.safetensors",
        not_a_run,
    ),
    (
        "twin.train",
        ["--init-from", "long_rod", "--control", "observation=report"]
        + ["--agent", "actor_hidden=[16,16]", "--out", "{tmp}/run"],
        "long_rod.safetensors: its actor_sizes is (8, 128, 128, 1), this agent's (8, 16, 16, 1)",
    ),
    (
        "twin.train",  # the default recipe's integral observation, the prior's report 8-vector
        ["--init-from", "long_rod", "--out", "{tmp}/run"],
        "has 9 features; the actor's is 'report': fine-tune it with --control observation=report",
    ),
    (
        "twin.train",
        ["--init-from", "{tmp}/five_inputs.safetensors", "--out", "{tmp}/run"],
        "the actor takes 5 inputs; the twin's observations have 8 (report), 9 (rod)",
        actors,
    ),
    (
        "twin.train",
        ["--control", "observation=rod", "--init-from", "long_rod", "--out", "{tmp}/run"],
        "long_rod.safetensors: the actor takes 8 inputs, the 'rod' observation has 9 features",
    ),
    (
        "twin.train",
        ["--control", "observation=stereo", "--out", "{tmp}/run"],
        "unknown observation 'stereo'; known: report, rod",
    ),
    (
        "twin.train",
        ["--agent", "obs_dim=9", "--out", "{tmp}/run"],
        "obs_dim is set by --control observation",
    ),
    (
        "twin.train",
        ["--control", "observation=rod", "--link", "can", "--out", "{tmp}/run"],
        "--link can: the step frames carry the report and integral observations, not 'rod'",
    ),
    ("twin.train", ["--randomize", "narrow", "--out", "{tmp}/run"], "unknown box 'narrow'"),
    ("twin.train", ["--config", "{tmp}/gone.json", "--out", "{tmp}/run"], "gone.json"),
    (
        "twin.train",
        ["--config", "{tmp}/notes.txt", "--out", "{tmp}/run"],
        "notes.txt is not a recipe (JSON)",
        text_file,
    ),
    *(
        ("twin.train", ["--config", "{tmp}/recipe.json"], message, recipe_file(text))
        for text, message in [
            ('{"agent": {"total_steps": 5}}', "recipe.json: agent: DDPGConfig.total_steps is set"),
            ('{"agent": {"updates_per_step": 0}}', "updates_per_step must be a positive int"),
        ]
    ),
    ("twin.train", ["--model", "middle_rod", "--out", "{tmp}/run"], "middle_rod"),
    ("twin.train", ["--model", "{tmp}/missing.xml"], "missing.xml"),
    (  # an MJCF file of another model: dm_control's cart-pole has no joint cart_slide
        "twin.train",
        [
            "--model",
            str(Path(importlib.import_module("dm_control.suite").__file__).parent / "cartpole.xml"),
        ],
        "cart_slide",
    ),
    ("twin.train", ["--resume", "{tmp}/missing"], "has no config.json"),
    ("twin.train", ["--resume", "{tmp}"], "is not a training run's folder"),
    ("twin.train", ["--resume", "{tmp}", "--realtime"], "is not a training run's folder"),
]
RECORDING_CASES = [
    ("eval.recording", ["{tmp}/missing.blf"], "missing.blf"),
    ("eval.recording", ["{tmp}"], "a folder, not a CAN log"),
    (
        "eval.recording",
        [str(Path(__file__).parent / "data/cut-short.log"), "--strict"],
        "truncated",
    ),
    ("eval.recording", [str(Path(__file__).parent / "data/corrupt.log")], "corrupt LOG log"),
    (
        "eval.recording",
        [str(Path(__file__).parent / "data/python-can/test_CanMessage.blf")],
        "none of the CO3620",
    ),
    (
        "eval.recording",
        [str(Path(__file__).parent / "data/python-can/README.md")],
        "not a readable",
    ),
    ("eval.compare", ["{tmp}/missing.log"], "missing.log"),
    ("eval.compare", [str(Path(__file__).parent / "data/cut-short.log"), "--strict"], "truncated"),
    (
        "eval.compare",
        [str(Path(__file__).parent / "data/python-can/logfile.asc")],
        "none of the CO3620",
    ),
    (
        "eval.compare",
        [str(Path(__file__).parent / "data/cut-short.log"), "--model", "{tmp}/nothing.xml"],
        "nothing.xml",
    ),
    (
        "eval.compare",
        [
            str(Path(__file__).parent / "data/cut-short.log"),
            "--agent-config",
            str(Path(__file__).parent / "data/python-can/README.md"),
        ],
        "not a training run's config.json",
    ),
    ("twin.identify", ["{tmp}/missing.blf", "--out", "{tmp}/m.xml"], "missing.blf"),
    (
        "twin.identify",
        [str(Path(__file__).parent / "data/cut-short.log"), "--out", "{tmp}/m.xml", "--strict"],
        "truncated LOG log",
    ),
    (
        "twin.identify",
        [
            str(Path(__file__).parent / "data/python-can/test_CanMessage_V2_1.trc"),
            "--out",
            "{tmp}/m",
        ],
        "a log of another bus?",
    ),
    ("twin.identify", ["x.blf", "--out", "{tmp}/m.xml", "--model", "{tmp}/no.xml"], "no.xml"),
    ("twin.identify", ["x.blf", "--out", "{tmp}/m.xml", "--starts", "0"], "starts must be >= 1"),
    (
        "twin.can.excite",
        ["--interface", "no-such-interface", "--out", "{tmp}/x.blf"],
        "cannot open",
    ),
    (
        "twin.can.excite",
        ["--interface", "virtual", "--excitation", "chirp_s=-1", "--out", "{tmp}/x.blf"],
        "chirp_s must be >= 0",
    ),
]
TUNE = ["--models", "short_rod", "--storage", "sqlite:///{tmp}/s.db", "--out", "{tmp}"]


def tune_study(tmp: Path) -> None:
    """A study in {tmp}/s.db started with one seed of the short rod."""
    import optuna

    study = optuna.create_study(storage=f"sqlite:///{tmp}/s.db", study_name="co3620")
    settings = {"models": ["short_rod"], "seeds": 1, "minutes": 5.0}
    study.set_user_attr("settings", settings | {"eval_every_minutes": 1.0, "eval_seconds": 20.0})


ROBUSTNESS = ["--policy", "energy_lqr", "--rigs", "1", "--seconds", "0.1", "--out", "{tmp}/out"]
ROLLOUT = ["--policy", "long_rod", "--seconds", "0.1", "--out", "{tmp}/out"]
EVALUATION_CASES = [
    ("eval.robustness", [*ROBUSTNESS, "--rigs", "0"], "argument --rigs: must be an int > 0"),
    ("eval.robustness", [*ROBUSTNESS, "--workers", "0"], "argument --workers: must be"),
    ("eval.robustness", [*ROBUSTNESS, "--box", "narrow"], "unknown box 'narrow'; known:"),
    ("eval.robustness", [*ROBUSTNESS, "--box", "fitted:{tmp}/gone.json"], "gone.json"),
    (
        "eval.robustness",
        [*ROBUSTNESS, "--box", "fitted:{tmp}/notes.txt"],
        "is not a twin.identify report",
        text_file,
    ),
    ("eval.robustness", [*ROBUSTNESS, "--policy", "nobody"], "unknown policy 'nobody'"),
    ("eval.robustness", [*ROBUSTNESS, "--model", "middle_rod"], "unknown model 'middle_rod'"),
    ("eval.screenshots", ["{tmp}/gone.rrd"], "no such recording: {tmp}/gone.rrd"),
    ("eval.screenshots", ["{tmp}/gone.rrd", "--wait-s", "0"], "argument --wait-s: must be"),
    ("eval.rollout", ["--policy", "long_rod", "--seconds", "x"], "--seconds"),
    ("eval.rollout", [*ROLLOUT, "--seconds", "-1"], "argument --seconds: must be a float > 0"),
    ("eval.rollout", [*ROLLOUT, "--x-ref", "0.5"], "x_ref_m must lie within ±x_safe"),
    ("eval.rollout", [*ROLLOUT, "--x-ref-steps", "0:0,8"], "argument --x-ref-steps: expected"),
    ("eval.rollout", [*ROLLOUT, "--x-ref-steps", "1:0.1"], "schedule starts at t = 0, not 1 s"),
    ("eval.rollout", [*ROLLOUT, "--x-ref-steps", "0:0,2:0,1:0"], "times must ascend"),
    ("eval.rollout", [*ROLLOUT, "--x-ref-steps", "0:0,1:0.3"], "±x_safe = ±0.17 m, got 0.3"),
    (
        "eval.rollout",
        [*ROLLOUT, "--x-ref", "0.1", "--x-ref-steps", "0:0"],
        "argument --x-ref-steps: not allowed with argument --x-ref",
    ),
    ("eval.rollout", [*ROLLOUT, "--policy", "nobody"], "unknown policy 'nobody'; shipped"),
    ("eval.rollout", [*ROLLOUT, "--policy", "{tmp}/gone.safetensors"], "gone.safetensors"),
    ("eval.rollout", [*ROLLOUT, "--model", "middle_rod"], "unknown model 'middle_rod'"),
    ("eval.rollout", [*ROLLOUT, "--model", "{tmp}/gone.xml"], "'{tmp}/gone.xml' does not exist"),
    ("eval.rollout", [*ROLLOUT, "--model", "{tmp}/broken.xml"], "malformed MJCF", broken_mjcf),
    ("eval.rollout", [*ROLLOUT, "--model", "{tmp}/notes.txt"], "not an MJCF model", text_file),
    (
        "eval.rollout",
        [*ROLLOUT, "--model", "{tmp}/pendulum.xml"],
        "not a rig model: it has no joint 'cart_slide'",
        plain_pendulum,
    ),
    (
        "eval.rollout",
        [*ROLLOUT, "--policy", "{tmp}/misshapen.safetensors"],
        "tensor 'actor.0.weight' has shape (128, 5), expected (128, 8)",
        actors,
    ),
    (
        "eval.rollout",
        [*ROLLOUT, "--policy", "{tmp}/five_inputs.safetensors"],
        "the actor takes 5 inputs; the twin's observations have 8 (report), 9 (rod)",
        actors,
    ),
    ("eval.ship", ["{tmp}/half", "--name", "x"], "not a finished twin.train run", not_a_run),
    ("eval.ship", ["{tmp}/foreign", "--name", "x"], "not a twin.train run's config", not_a_run),
    ("eval.ship", ["{tmp}/gone", "--name", "x"], "{tmp}/gone: no such run folder"),
    ("eval.ship", ["{tmp}", "--name", "../x"], "argument --name: '../x' is not a policy name"),
    ("eval.study", ["--out", "{tmp}", "--models", "middle_rod"], "unknown model 'middle_rod'"),
    (
        "eval.study",
        ["--out", "{tmp}", "--models", "{tmp}/pendulum.xml"],
        "no joint 'cart_slide'",
        plain_pendulum,
    ),
    ("eval.study", ["--out", "{tmp}", "--seeds", "0"], "argument --seeds: must be an int > 0"),
    ("eval.study", ["--out", "{tmp}", "--first-seed", "-1"], "argument --first-seed: must be"),
    ("eval.study", ["--out", "{tmp}", "--workers", "0"], "argument --workers"),
    ("eval.study", ["--out", "{tmp}", "--address", "auto"], "--address needs --backend ray"),
    (
        "eval.study",
        ["--out", "{tmp}", "--train-arg=--agent=kappa=2"],
        "--train-arg: DDPGConfig.kappa",
    ),
    ("eval.study", ["--out", "{tmp}", "--train-arg=--bogus"], "unrecognized arguments: --bogus"),
    (
        "eval.study",
        ["--out", "{tmp}", "--train-arg=--control=reward=best"],
        "--train-arg: argument --control: unknown reward 'best'; known: report, tracking",
    ),
    ("eval.study", ["--out", "{tmp}", "--train-arg=--config={tmp}/gone.json"], "gone.json"),
    ("eval.tune", ["--trials", "0"], "argument --trials: must be an int > 0"),
    ("eval.tune", ["--eval-every", "0"], "argument --eval-every: must be a float > 0"),
    ("eval.tune", ["--seed", "-1"], "argument --seed: must be an int >= 0"),
    ("eval.tune", [*TUNE, "--models", "middle_rod"], "unknown model 'middle_rod'"),
    ("eval.tune", [*TUNE, "--draw", "gama"], "argument --draw: invalid choice: 'gama'"),
    ("eval.tune", [*TUNE, "--storage", "bogus://x"], "--storage bogus://x: "),
    (
        "eval.tune",
        [*TUNE, "--seeds", "2"],
        "runs {'models': ['short_rod'], 'seeds': 1, 'minutes': 5.0, 'eval_every_minutes': 1.0, "
        "'eval_seconds': 20.0}, not {'models': ['short_rod'], 'seeds': 2,",
        tune_study,
    ),
    ("eval.reward_map", ["--out", "{tmp}/notes.txt/map.png"], "notes.txt", text_file),
    (
        "eval.reward_map",
        ["--reward", "best", "--out", "{tmp}/map.png"],
        "argument --reward: invalid choice: 'best'",
    ),
    ("eval.reward_map", ["--x-error-m", "nan"], "argument --x-error-m: must be a float"),
    (
        "eval.reward_map",
        ["--model", "middle_rod", "--out", "{tmp}/map.png"],
        "unknown model 'middle_rod'",
    ),
    ("eval.optimal", ["--model", "middle_rod", "--no-progress"], "unknown model 'middle_rod'"),
    ("eval.optimal", ["--limits", "none"], "argument --limits: invalid choice: 'none'"),
    ("eval.bench", ["env", "--steps", "0"], "argument --steps: must be an int > 0"),
    ("eval.bench", ["train", "--model", "middle_rod"], "train: error: unknown model 'middle_rod'"),
    ("eval.bench", ["recording", "--minutes", "0.00001"], "hold no control step"),
    (
        "eval.bench",
        ["validation", "--model", "middle_rod"],
        "validation: error: unknown model 'middle_rod'",
    ),
    (
        "eval.bench",
        ["validation", "--config", "slow"],
        "validation: error: slow: neither a named recipe",
    ),
    ("eval.make_recording", ["--out", "{tmp}", "--model", "middle_rod"], "unknown model"),
    (
        "eval.make_recording",
        ["--out", "{tmp}", "--model", "{tmp}/broken.xml"],
        "malformed MJCF",
        broken_mjcf,
    ),
    ("eval.make_recording", ["--out", "{tmp}", "--drop", "1"], "must be a float >= 0 and < 1"),
    ("eval.make_recording", ["--out", "{tmp}", "--seconds", "0"], "argument --seconds"),
    (
        "eval.make_recording",
        ["--out", "{tmp}", "--experiment", "policy", "--policy", "nobody"],
        "unknown policy 'nobody'",
    ),
    (
        "eval.make_recording",
        ["--out", "{tmp}", "--experiment", "policy", "--policy", "{tmp}/five_inputs.safetensors"],
        "the actor takes 5 inputs",
        actors,
    ),
    ("twin.can.bench", ["--seconds", "0"], "argument --seconds: must be a float > 0"),
    ("twin.can.bench", ["--seconds", "1"], "1 s are too short to measure"),
    ("twin.can.bench", ["--agent", "updates_per_step=0"], "updates_per_step must be a positive"),
    ("twin.can.bench", ["--config", "{tmp}/gone.json"], "gone.json"),
    ("twin.can.bench", ["--model", "{tmp}/pendulum.xml"], "no joint 'cart_slide'", plain_pendulum),
    ("agents.bench", ["--updates", "0"], "argument --updates: must be an int > 0"),
    ("twin.train", ["--model", "{tmp}/gone.xml", "--out", "{tmp}/run"], "gone.xml' does not exist"),
    (
        "twin.train",
        ["--model", "{tmp}/notes.txt", "--out", "{tmp}/run"],
        "not an MJCF model",
        text_file,
    ),
]


def run_main(module: str, argv: list[str]) -> int | str | None:
    """The exit status of ``python -m module argv``, run in this process."""
    try:
        importlib.import_module(module).main(argv)
    except SystemExit as stop:
        return stop.code
    return 0


@pytest.mark.parametrize(
    "case",
    [Case(*case) for case in TRAINING_CASES + RECORDING_CASES + EVALUATION_CASES],
    ids=lambda case: f"{case.module} {' '.join(case.argv)}",
)
def test_a_users_mistake_is_one_line_and_status_2(case, tmp_path, capsys):
    if case.setup is not None:
        case.setup(tmp_path)
    argv = [a.replace("{tmp}", str(tmp_path)) for a in case.argv]
    models_before = sorted(MODELS_DIR.rglob("*"))
    status = run_main(case.module, argv)
    assert sorted(MODELS_DIR.rglob("*")) == models_before  # a mistake ships or writes no model
    err = capsys.readouterr().err
    assert status == 2, err
    assert "Traceback" not in err
    last = err.splitlines()[-1]
    assert re.match(rf"python -m {re.escape(case.module)}( \w+)?: error: ", last), err  # ( sub)
    assert case.fragment.replace("{tmp}", str(tmp_path)) in last


def test_the_same_through_a_real_process(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "eval.recording", str(tmp_path / "missing.blf")],
        capture_output=True,
        text=True,
        cwd=Path(__file__).parents[1],
    )
    assert result.returncode == 2
    assert result.stderr.splitlines()[-1].startswith("python -m eval.recording: error: ")
    assert "Traceback" not in result.stderr

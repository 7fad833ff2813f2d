"""Every command-line tool answers a user's mistake with one line ``prog: error: …`` on stderr
and exit status 2, never a traceback (twin.cli). Each case runs a tool's ``main`` in-process,
exactly as ``python -m`` does; one case also goes through a real ``python -m`` process.

The cases are grouped by the part of the project whose tools they exercise.
"""

from __future__ import annotations

import importlib
import subprocess
import sys
from pathlib import Path

import pytest

#: (module, arguments, a fragment the error line must contain); ``{tmp}`` is a fresh folder.
TRAINING_CASES = [
    ("twin.train", ["--model", "middle_rod", "--out", "{tmp}/run"], "middle_rod"),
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
EVALUATION_CASES = [
    ("eval.rollout", ["--policy", "long_rod", "--seconds", "x"], "--seconds"),
]


def run_main(module: str, argv: list[str]) -> int | str | None:
    """The exit status of ``python -m module argv``, run in this process."""
    try:
        importlib.import_module(module).main(argv)
    except SystemExit as stop:
        return stop.code
    return 0


@pytest.mark.parametrize(
    ("module", "argv", "fragment"), TRAINING_CASES + RECORDING_CASES + EVALUATION_CASES
)
def test_a_users_mistake_is_one_line_and_status_2(module, argv, fragment, tmp_path, capsys):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    status = run_main(module, argv)
    err = capsys.readouterr().err
    assert status == 2, err
    assert "Traceback" not in err
    last = err.splitlines()[-1]
    assert last.startswith(f"python -m {module}: error: "), err
    assert fragment.replace("{tmp}", str(tmp_path)) in last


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

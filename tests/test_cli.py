"""The shared way every tool reports a user's mistake: one line, status 2; bugs keep tracebacks."""

import argparse

import pytest

from agents.checkpoint import CheckpointError
from twin.cli import InputError, user_errors_reported


@pytest.mark.parametrize(
    "error",
    [
        InputError("recording.blf: truncated in its header"),
        CheckpointError("actor.safetensors: tensor 'actor.0.weight' has shape (3, 8)"),
        FileNotFoundError("model file 'nope.xml' does not exist"),
    ],
)
def test_a_users_mistake_is_one_line_and_status_2(error, capsys):
    parser = argparse.ArgumentParser(prog="python -m eval.tool")
    with pytest.raises(SystemExit) as exit_info, user_errors_reported(parser):
        raise error
    assert exit_info.value.code == 2
    assert capsys.readouterr().err == f"python -m eval.tool: error: {error}\n"


def test_a_bug_keeps_its_traceback():
    parser = argparse.ArgumentParser(prog="python -m eval.tool")
    with pytest.raises(ZeroDivisionError), user_errors_reported(parser):
        1 / 0  # noqa: B018
    with pytest.raises(ValueError), user_errors_reported(parser):
        raise ValueError("a plain ValueError is a bug's, not a user's")

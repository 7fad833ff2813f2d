"""The shared way every tool reports a user's mistake: one line, status 2; bugs keep tracebacks."""

import argparse

import pytest

from agents.checkpoint import CheckpointError
from twin.cli import InputError, number, user_errors_reported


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


def test_a_message_of_several_lines_is_folded_into_one(capsys):
    parser = argparse.ArgumentParser(prog="python -m eval.tool")
    with pytest.raises(SystemExit), user_errors_reported(parser):
        raise InputError("malformed MJCF in m.xml: XML parse error 14:\nLine number=1\n")
    assert capsys.readouterr().err == (
        "python -m eval.tool: error: malformed MJCF in m.xml: XML parse error 14: Line number=1\n"
    )


@pytest.mark.parametrize(
    ("kind", "bounds", "text", "value_or_message"),
    [
        (float, {"above": 0}, "2.5", 2.5),
        (float, {"above": 0}, "0", "must be a float > 0, got '0'"),
        (float, {"above": 0}, "nan", "must be a float > 0, got 'nan'"),
        (float, {"above": 0}, "inf", "must be a float > 0, got 'inf'"),
        (int, {"above": 0}, "3", 3),
        (int, {"above": 0}, "1.5", "must be an int > 0, got '1.5'"),
        (int, {"at_least": 0}, "0", 0),
        (float, {"at_least": 0, "below": 1}, "1", "must be a float >= 0 and < 1, got '1'"),
        (int, {}, "x", "must be an int, got 'x'"),
    ],
)
def test_an_option_out_of_range_is_the_parsers_error(kind, bounds, text, value_or_message, capsys):
    parser = argparse.ArgumentParser(prog="python -m eval.tool")
    parser.add_argument("--n", type=number(kind, **bounds))
    if not isinstance(value_or_message, str):
        assert parser.parse_args(["--n", text]).n == value_or_message
        return
    with pytest.raises(SystemExit) as exit_info:
        parser.parse_args(["--n", text])
    assert exit_info.value.code == 2
    last = capsys.readouterr().err.splitlines()[-1]
    assert last == f"python -m eval.tool: error: argument --n: {value_or_message}"

"""How every command-line tool meets a user's mistake: one line ``prog: error: …`` on stderr and
exit status 2, as argparse answers a bad option; never a traceback. A run stopped by what
is outside the program and the command (:class:`RunStopped`: the CAN link stalled) ends
alike, one line, with exit status 3 (``STOPPED_STATUS``): its state is saved, it resumes.

A user's mistake is an :class:`InputError` (something the user handed over is wrong: a file
missing, unreadable, malformed, truncated or foreign, an unknown name, a folder that is not a
run, a value out of range), a checkpoint that does not fit (:class:`CheckpointError`), or an
``OSError`` on a file the user named. Anything else is a bug and keeps its traceback.
Option values out of range are the parser's own errors: ``type=positive(float)`` and the like.
And how a tool's run is named in what it writes: ``command_line``.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import operator
import shlex
import sys
from collections.abc import Callable, Iterator

from agents.checkpoint import CheckpointError


class InputError(ValueError):
    """What the user handed over is wrong; the message names what, and what is allowed.

    A ``ValueError``, so that code calling the library catches it as one."""


class RunStopped(RuntimeError):
    """A run that cannot go on for a reason outside the program and the user's command (a
    stalled CAN link); the message is the diagnosis. The trainer saves the run's state first,
    so that ``--resume`` continues it once the cause is gone."""


USER_ERRORS = (InputError, CheckpointError, OSError)
STOPPED_STATUS = 3  # exit status of a RunStopped (2 is a user's mistake)


@contextlib.contextmanager
def user_errors_reported(parser: argparse.ArgumentParser) -> Iterator[None]:
    """Run a tool's body; a user's mistake ends it as ``parser.prog: error: …``, status 2, a
    stopped run likewise with status 3 (on one line: a message quoting a library's several
    lines is folded)."""
    try:
        yield
    except (*USER_ERRORS, RunStopped) as error:
        status = STOPPED_STATUS if isinstance(error, RunStopped) else 2
        parser.exit(status, f"{parser.prog}: error: {' '.join(str(error).split())}\n")


def number(
    kind: type[int] | type[float],
    *,
    above: float | None = None,
    at_least: float | None = None,
    below: float | None = None,
) -> Callable[[str], int | float]:
    """An argparse ``type=``: the option's text as a finite ``kind`` within the bounds given;
    anything else is the parser's error saying what is allowed (e.g. "a float >= 0 and < 1")."""
    given = ((">", above, operator.gt), (">=", at_least, operator.ge), ("<", below, operator.lt))
    limits = [(sign, bound, test) for sign, bound, test in given if bound is not None]
    bounds = " and ".join(f"{sign} {bound:g}" for sign, bound, _ in limits)
    allowed = f"a{'n' if kind is int else ''} {kind.__name__} {bounds}".strip()

    def parse(text: str) -> int | float:
        try:
            value = kind(text)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and all(test(value, bound) for _, bound, test in limits)):
            raise argparse.ArgumentTypeError(f"must be {allowed}, got {text!r}")
        return value

    return parse


def positive(kind: type[int] | type[float]) -> Callable[[str], int | float]:
    """An argparse ``type=``: a finite ``kind`` > 0 (a duration, a count)."""
    return number(kind, above=0)


def command_line(module: str, argv: list[str] | None) -> str:
    """``python -m module ARGS`` as a shell reads it: what made a run or a log, for its
    metadata (``argv`` as given to a ``main``, else the process's own arguments)."""
    return shlex.join(["python", "-m", module, *(sys.argv[1:] if argv is None else argv)])

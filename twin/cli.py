"""How every command-line tool meets a user's mistake: one line ``prog: error: …`` on stderr and
exit status 2, as argparse answers a bad option; never a traceback.

A user's mistake is an :class:`InputError` (something the user handed over is wrong: a file
missing, unreadable, malformed, truncated or foreign, an unknown name, a folder that is not a
run, a value out of range), a checkpoint that does not fit (:class:`CheckpointError`), or an
``OSError`` on a file the user named. Anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Iterator

from agents.checkpoint import CheckpointError


class InputError(ValueError):
    """What the user handed over is wrong; the message names what, and what is allowed.

    A ``ValueError``, so that code calling the library catches it as one."""


USER_ERRORS = (InputError, CheckpointError, OSError)


@contextlib.contextmanager
def user_errors_reported(parser: argparse.ArgumentParser) -> Iterator[None]:
    """Run a tool's body; a user's mistake ends it as ``parser.prog: error: …``, status 2."""
    try:
        yield
    except USER_ERRORS as error:
        parser.exit(2, f"{parser.prog}: error: {error}\n")

"""Command-line overrides of a frozen configuration dataclass: ``--option FIELD=VALUE``.

VALUE is parsed to the field's annotated type (bool, int, float, str, ``X | None``,
``tuple[int, ...]``, a ``Literal``'s choices), so that a typo is an error at the command line,
not a wrong-typed field deep in a run. The trainer's ``--agent``, ``--control``, ``--ecd`` and
``--dsp`` use it, and its recipe files (twin.recipes) ``checked``.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import functools
import json
import types
import typing
from collections.abc import Mapping

_WORDS = {"none": None, "null": None, "true": True, "false": False}  # VALUEs in any case


def parse(config: type, option: str, set_by: Mapping[str, str], text: str) -> tuple[str, object]:
    """``FIELD=VALUE`` of ``option`` for the dataclass ``config``, VALUE parsed to FIELD's type.

    VALUE is JSON (numbers, lists) or a word: none/null, true/false (any case), or text (one
    of a ``Literal``'s strings, or a ``str`` field's value). Fields in ``set_by`` are refused
    with what sets them, since the trainer would overwrite them; an unknown field is refused
    with the allowed ones.
    """
    name, sep, raw = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"expected FIELD=VALUE, got {text!r}")
    try:
        return name, checked(config, option, set_by, name, _parsed(raw), shown=repr(raw))
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def checked(
    config: type,
    source: str,
    set_by: Mapping[str, str],
    name: str,
    value: object,
    shown: str | None = None,
) -> object:
    """``value`` (parsed JSON) of the field ``name`` of the dataclass ``config``, given by
    ``source`` (an option, a file), as the field's type; ValueError naming what is wrong and
    what is allowed (``shown``: the value as the user wrote it)."""
    if name in set_by:
        raise ValueError(f"{config.__name__}.{name} is set by {set_by[name]}, not by {source}")
    allowed = [f.name for f in dataclasses.fields(config) if f.name not in set_by]
    if name not in allowed:
        raise ValueError(f"unknown {config.__name__} field {name!r}; allowed: {', '.join(allowed)}")
    hint = typing.get_type_hints(config)[name]
    try:
        return _as_type(hint, value)
    except ValueError:
        expected = hint.__name__ if isinstance(hint, type) else repr(hint).replace("typing.", "")
        got = repr(value) if shown is None else shown
        raise ValueError(f"{config.__name__}.{name} must be {expected}, got {got}") from None


def _parsed(raw: str) -> object:
    """VALUE as a word of ``_WORDS``, as JSON, or else as the text itself (a Literal's choice,
    a str)."""
    if raw.lower() in _WORDS:
        return _WORDS[raw.lower()]
    try:
        return json.loads(raw)
    except json.JSONDecodeError:
        return raw


def _as_type(hint, value: object) -> object:
    """``value`` (parsed JSON) as the type annotation ``hint``, or ValueError if it is not one."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        for option in args:
            with contextlib.suppress(ValueError):
                return _as_type(option, value)
    elif origin is typing.Literal:
        if value in args:
            return value
    elif origin is tuple:
        if isinstance(value, list):
            return tuple(_as_type(args[0], item) for item in value)
    elif hint in (bool, int, str, type(None)):
        if type(value) is hint:  # no bool for an int
            return value
    elif hint is float:
        if type(value) in (int, float):
            return float(value)
    elif hint is str:
        if isinstance(value, str):
            return value
    raise ValueError(f"{value!r} is not {hint}")


def add_option(
    parser: argparse.ArgumentParser,
    option: str,
    config: type,
    set_by: Mapping[str, str],
    example: str,
    needs: str = "",
) -> None:
    """A repeatable ``option FIELD=VALUE`` that overrides a field of the dataclass ``config``."""
    parser.add_argument(
        option,
        type=functools.partial(parse, config, option, set_by),
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help=f"override a field of {config.__name__}, e.g. {example} (repeatable{needs})",
    )

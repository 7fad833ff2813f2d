"""Files written whole, and where the tools put them.

A reader (a person, the viewer, a resumed run) never finds half a file: everything is written
under a temporary name beside its target and renamed into place once complete (``os.replace``
is atomic within a file system); if writing fails, the partial file is removed.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import time
from collections.abc import Iterator
from pathlib import Path

#: Where runs and tools write their outputs, relative to where they are started (as the
#: README's commands do).
LOGS_DIR = Path("logs")
#: Where recordings of the bus go (synthetic ones and those made with the excite mode).
RECORDINGS_DIR = LOGS_DIR / "recordings"


@contextlib.contextmanager
def written_atomically(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary path beside ``path`` to write (a file or a folder); renamed to ``path`` when
    the block ends without error, removed otherwise. The temporary name keeps the suffix, for
    writers that choose their format by it (python-can's loggers, matplotlib)."""
    path = Path(path)
    partial = path.with_name(f".{path.stem}.partial{path.suffix}")
    _remove(partial)  # left by a writer that was killed
    try:
        yield partial
    except BaseException:
        _remove(partial)
        raise
    if partial.is_dir():
        for entry in (partial, *partial.rglob("*")):  # as if made with the process's umask
            os.chmod(entry, 0o755 if entry.is_dir() else 0o644)
        if path.is_dir():  # a folder cannot be replaced in one step
            shutil.rmtree(path)
    os.replace(partial, path)


def write_text_atomically(path: str | os.PathLike, text: str) -> None:
    with written_atomically(path) as partial:
        partial.write_text(text)


def timestamped_output(*name_parts: str, suffix: str = "", under: Path = LOGS_DIR) -> Path:
    """``logs/<name_parts joined by '-'>-<YYYYmmdd-HHMMSS><suffix>``: a tool's default output
    (a folder, or a file with ``suffix``)."""
    return under / ("-".join([*name_parts, time.strftime("%Y%m%d-%H%M%S")]) + suffix)


def _remove(path: Path) -> None:
    if path.is_dir():
        shutil.rmtree(path)
    else:
        path.unlink(missing_ok=True)

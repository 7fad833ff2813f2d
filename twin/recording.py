"""Rerun recordings written atomically, and bulk logging of timeseries into them."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

APPLICATION_ID = "co3620_twin"


@contextlib.contextmanager
def recording(path: str | os.PathLike, blueprint: rrb.Blueprint) -> Iterator[rr.RecordingStream]:
    """A recording stream saved to ``path``: written to a temporary file, renamed when complete."""
    path = Path(path)
    partial = path.with_name(path.name + ".partial")
    stream = rr.RecordingStream(application_id=APPLICATION_ID)
    stream.save(partial, default_blueprint=blueprint)
    try:
        yield stream
    except BaseException:
        stream.disconnect()
        partial.unlink(missing_ok=True)
        raise
    stream.disconnect()  # flushes and writes the footer
    os.replace(partial, path)


def send_series(
    stream: rr.RecordingStream,
    entity: str,
    timeline: str,
    times_s: np.ndarray,
    values: np.ndarray,
) -> None:
    """One scalar series in bulk (one call, not one per sample) on a duration timeline."""
    stream.send_columns(
        entity,
        indexes=[rr.TimeColumn(timeline, duration=np.asarray(times_s, dtype=np.float64))],
        columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)),
    )

"""Rerun recordings written atomically, and bulk logging of timeseries, angles, the rig and
whole trials into them (their views: ``twin.layout``)."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from twin.files import written_atomically
from twin.layout import TRIAL_QUANTITIES
from twin.trial import Trial
from twin.wrap import break_at_wrap

APPLICATION_ID = "co3620_twin"


@contextlib.contextmanager
def recording(path: str | os.PathLike, blueprint: rrb.Blueprint) -> Iterator[rr.RecordingStream]:
    """A recording stream saved to ``path``: written to a temporary file, renamed when complete."""
    with written_atomically(path) as partial:
        stream = rr.RecordingStream(application_id=APPLICATION_ID)
        stream.save(partial, default_blueprint=blueprint)
        try:
            yield stream
        finally:
            stream.disconnect()  # flushes and writes the footer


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


def send_angle(
    stream: rr.RecordingStream,
    entity: str,
    timeline: str,
    times_s: np.ndarray,
    angle_rad: np.ndarray,
) -> None:
    """A wrapped angle in bulk, its line broken at the ±π wrap (``twin.wrap``)."""
    send_series(stream, entity, timeline, *break_at_wrap(times_s, angle_rad))


def send_trial(
    stream: rr.RecordingStream,
    series_root: str,
    rig_root: str,
    timeline: str,
    trial: Trial,
    model: mujoco.MjModel,
) -> None:
    """A ``twin.trial.Trial``: its series under ``series_root`` (θ broken at the wrap) and
    the rig moving under ``rig_root``, as ``twin.layout.trial_view`` shows them."""
    for name in TRIAL_QUANTITIES:
        send = send_angle if name == "theta_rad" else send_series
        send(stream, f"{series_root}/{name}", timeline, trial.t_s, getattr(trial, name))
    log_rig_geometry(stream, rig_root, model)
    send_rig_motion(stream, rig_root, timeline, trial.t_s, trial.x_m, trial.theta_rad)


def log_rig_geometry(stream: rr.RecordingStream, entity: str, model: mujoco.MjModel) -> None:
    """The rig's parts under ``entity``, sized from the MJCF: rail, end stops, cart, rod, weight."""

    def box(name: str) -> tuple[np.ndarray, np.ndarray]:
        geom = model.geom(name)
        return geom.pos, geom.size

    static = [
        ("rail", ("rail",), [150, 150, 160]),
        ("end_stops", ("stop_left", "stop_right"), [200, 50, 50]),
        ("cart/box", ("cart",), [50, 80, 180]),
    ]
    for path, names, color in static:
        centers, half_sizes = zip(*(box(name) for name in names), strict=True)
        stream.log(
            f"{entity}/{path}",
            rr.Boxes3D(centers=centers, half_sizes=half_sizes, colors=color),
            static=True,
        )
    weight = model.geom("bob")
    stream.log(
        f"{entity}/cart/pole/rod",
        rr.LineStrips3D([[[0, 0, 0], weight.pos]], radii=0.004, colors=[220, 220, 220]),
        static=True,
    )
    stream.log(
        f"{entity}/cart/pole/weight",
        rr.Points3D([weight.pos], radii=weight.size[0], colors=[230, 150, 30]),
        static=True,
    )


def send_rig_motion(
    stream: rr.RecordingStream,
    entity: str,
    timeline: str,
    times_s: np.ndarray,
    x_m: np.ndarray,
    theta_rad: np.ndarray,
) -> None:
    """The cart's translation and the pole's rotation (θ about −y, see the MJCF) in bulk."""
    index = [rr.TimeColumn(timeline, duration=np.asarray(times_s, dtype=np.float64))]
    zeros = np.zeros_like(x_m)
    stream.send_columns(
        f"{entity}/cart",
        indexes=index,
        columns=rr.Transform3D.columns(translation=np.c_[x_m, zeros, zeros]),
    )
    half = np.asarray(theta_rad) / 2
    stream.send_columns(
        f"{entity}/cart/pole",
        indexes=index,
        columns=rr.Transform3D.columns(quaternion=np.c_[zeros, -np.sin(half), zeros, np.cos(half)]),
    )

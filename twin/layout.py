"""How the project's rerun recordings are laid out in the viewer (rerun's blueprint API).

Every recording follows the same rules, built here once: one time-series view per unit (two
quantities of different units never share an axis), every series with a fixed colour and a
legend name that carries its unit (set in the blueprint as the view's ``SeriesLines``
override), a time range that opens on what matters (a whole run or trial, or a trailing
window behind the cursor), the timeline the recording is about active, and trials replayed
in a loop beside their 3D rig. ``tests/test_layouts.py`` reads the stored blueprints back and
checks these rules for every recording type.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import rerun as rr
import rerun.blueprint as rrb

Color = tuple[int, int, int]


@dataclass(frozen=True)
class Quantity:
    """What a series measures: its symbol, unit and colour, the same in every recording."""

    label: str
    unit: str
    color: Color

    @property
    def name(self) -> str:
        return f"{self.label} [{self.unit}]"


X = Quantity("x", "m", (31, 119, 180))
X_REF = Quantity("x_ref", "m", (174, 199, 232))
THETA = Quantity("θ", "rad", (214, 39, 40))
THETA_FROM_HANGING = Quantity("θ − π", "rad", (214, 39, 40))
V_HAT = Quantity("v̂", "m/s", (44, 160, 44))
OMEGA_HAT = Quantity("ω̂", "rad/s", (148, 103, 189))
A = Quantity("a", "1", (140, 86, 75))
V_STAR = Quantity("v*", "m/s", (255, 127, 14))
REWARD = Quantity("r", "1", (23, 190, 207))
REGION = Quantity("region", "0 C, 1 B, 2 A", (188, 189, 34))
SAFEGUARD = Quantity("safeguard", "0 none, 1 x, 2 ω", (227, 119, 194))
SAFEGUARD_POSITION = Quantity("x safeguard", "on/off", (227, 119, 194))
SAFEGUARD_ANGULAR_SPEED = Quantity("ω safeguard", "on/off", (127, 127, 127))

#: A trial's series (``twin.trial.Trial`` fields) and what they measure.
TRIAL_QUANTITIES = {
    "x_m": X,
    "theta_rad": THETA,
    "v_hat_m_s": V_HAT,
    "omega_hat_rad_s": OMEGA_HAT,
    "a": A,
    "v_star_applied_m_s": V_STAR,
    "reward": REWARD,
    "region": REGION,
    "safeguard": SAFEGUARD,
    "x_ref_m": X_REF,
}
#: How the trial tab arranges them, a view per group: the state (x beside its reference),
#: then the command and what it earned.
_TRIAL_COLUMNS = (
    (("x_m", "x_ref_m"), ("theta_rad",), ("v_hat_m_s",), ("omega_hat_rad_s",)),
    (("a",), ("v_star_applied_m_s",), ("reward",), ("region",), ("safeguard",)),
)


@dataclass(frozen=True)
class Line:
    """One series in a view: its entity, legend name (with unit), unit and colour."""

    entity: str
    name: str
    unit: str
    color: Color


def line(
    entity: str, quantity: Quantity, *, label: str | None = None, color: Color | None = None
) -> Line:
    """``quantity`` at ``entity`` (an absolute path); ``label`` and ``color`` tell apart two
    series of one quantity in one view (a recording and its replay)."""
    name = quantity.name if label is None else f"{label} [{quantity.unit}]"
    return Line(entity, name, quantity.unit, quantity.color if color is None else color)


def whole(timeline: str) -> rrb.VisibleTimeRange:
    """All of ``timeline``: a whole run or trial, wherever the cursor is."""
    infinite = rrb.TimeRangeBoundary.infinite()
    return rrb.VisibleTimeRange(timeline, start=infinite, end=infinite)


def trailing(timeline: str, seconds: float) -> rrb.VisibleTimeRange:
    """The last ``seconds`` up to the cursor, nothing after it."""
    return rrb.VisibleTimeRange(
        timeline,
        start=rrb.TimeRangeBoundary.cursor_relative(seconds=-seconds),
        end=rrb.TimeRangeBoundary.cursor_relative(),
    )


def series_view(
    title: str, lines: Sequence[Line], time_range: rrb.VisibleTimeRange
) -> rrb.TimeSeriesView:
    """A time-series view "``title`` [unit]" of ``lines`` (all of that one unit), querying and
    showing ``time_range`` (without the x axis's range the viewer shows ±30 s around the
    cursor whatever the query holds)."""
    units = {each.unit for each in lines}
    if len(units) != 1:
        raise ValueError(f"view {title!r}: one unit per view, got {sorted(units)}")
    return rrb.TimeSeriesView(
        name=f"{title} [{units.pop()}]",
        contents=[each.entity for each in lines],
        overrides={
            each.entity: rr.SeriesLines(colors=[each.color], names=[each.name]) for each in lines
        },
        time_ranges=time_range,
        axis_x=rrb.TimeAxis(view_range=time_range.range),  # the query's range is also the zoom
    )


def quantity_view(
    entity: str, quantity: Quantity, time_range: rrb.VisibleTimeRange
) -> rrb.TimeSeriesView:
    """One quantity in a view of its own, named by it."""
    return series_view(quantity.label, [line(entity, quantity)], time_range)


def quantity_views(
    root: str, quantities: Mapping[str, Quantity], time_range: rrb.VisibleTimeRange
) -> list[rrb.TimeSeriesView]:
    """One view per quantity, the series at ``root``/name."""
    return [quantity_view(f"{root}/{n}", q, time_range) for n, q in quantities.items()]


def rig_view(origin: str, name: str) -> rrb.Spatial3DView:
    """The 3D rig (``twin.recording.log_rig_geometry``) seen from the front, rail level,
    near enough that rail, cart and the pole's whole swing fill the view."""
    return rrb.Spatial3DView(
        origin=origin,
        name=name,
        eye_controls=rrb.EyeControls3D(
            kind="Orbital",
            position=(0.0, -1.0, 0.05),
            look_target=(0.0, 0.0, 0.0),
            eye_up=(0, 0, 1),
        ),
    )


def trial_view(series_root: str, rig_root: str, timeline: str, name: str) -> rrb.Horizontal:
    """A trial (``twin.recording.send_trial``): its 3D rig beside one view per series (x and
    x_ref share one), the whole trial shown."""

    def view(names: tuple[str, ...]) -> rrb.TimeSeriesView:
        lines = [line(f"{series_root}/{n}", TRIAL_QUANTITIES[n]) for n in names]
        return series_view(TRIAL_QUANTITIES[names[0]].label, lines, whole(timeline))

    return rrb.Horizontal(
        rig_view(rig_root, "rig"),
        *(rrb.Vertical(*(view(names) for names in column)) for column in _TRIAL_COLUMNS),
        column_shares=[3, 2, 2],
        name=name,
    )


def blueprint(root: rrb.Container, timeline: str, *, replay: bool = False) -> rrb.Blueprint:
    """The blueprint of a recording: ``root`` on ``timeline``; with ``replay`` the time runs
    in a loop (a trial replaying), else it stands at the end. The selection panel and the
    time panel's streams start collapsed: the views need the room more."""
    playing = {"play_state": "playing", "loop_mode": "all"} if replay else {}
    time_panel = rrb.TimePanel(timeline=timeline, state="collapsed", **playing)
    return rrb.Blueprint(root, time_panel, rrb.SelectionPanel(state="collapsed"))

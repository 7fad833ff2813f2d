"""Every recording's stored blueprint, read back with rerun's own reader, keeps the layout
rules of twin.layout: the recording's timeline active, views that open on the whole run or
trial (per-step views on a trailing window), one unit per view, a fixed colour and a
unit-bearing name for every series, every logged entity in some view, trials replaying
beside their rig; and θ's line broken at the ±π wrap in the recordings and the figures."""

from __future__ import annotations

import re
import uuid
from dataclasses import dataclass, field
from types import SimpleNamespace

import matplotlib.pyplot as plt
import numpy as np
import pytest
from rerun.chunk import RrdReader

from agents.config import DDPGConfig
from agents.ddpg import DDPG
from eval import compare, plots, rollout
from eval import recording as eval_recording
from eval.make_recording import SyntheticRig, make_recording, true_parameters
from twin import layout, train, training_log
from twin.can.link import TICK_SERIES
from twin.excitation import Excitation
from twin.recorded_run import Recording, RecordingInfo
from twin.trial import Trial
from twin.wrap import break_at_wrap

# The report's recipe: the nominal rig, so that only "randomized" has a rig-draws tab.
TRAIN = ["--config", "report", "--model", "short_rod", "--seed", "1", "--minutes", "0.05"]
TRAIN += ["--eval-every", "0.025"]
TRAIN += ["--eval-seconds", "3", "--no-progress"]
TRAIN += ["--agent", "actor_hidden=[16,16]", "--agent", "critic_hidden=[32,32]"]
CAN = ["--link", "can", "--ecd", "weight_period_s=1"]
EXCITATION = Excitation(pulse_pause_s=1.0, chirp_s=2.0, decay_s=2.0)
_CONTAINER_KINDS = {1: "Tabs", 2: "Horizontal", 3: "Vertical", 4: "Grid"}
_PLAYING = 2
_UNIT = re.compile(r"\[([^\]]+)\]$")


@dataclass
class View:
    kind: str = ""
    name: str = ""
    origin: str = "/"
    contents: list[str] = field(default_factory=list)
    time_ranges: dict[str, tuple] = field(default_factory=dict)
    axis_range: tuple | None = None
    lines: dict[str, tuple[tuple[int, int, int], str]] = field(default_factory=dict)


@dataclass
class Layout:
    """A recording's stored blueprint: views, containers, the root, the time panel."""

    views: dict[str, View] = field(default_factory=dict)
    containers: dict[str, dict] = field(default_factory=dict)
    root: str = ""
    time_panel: dict = field(default_factory=dict)

    def tabs(self) -> dict[str, list[View]]:
        """Name of each tab of the root (or of the root itself) -> the views in it."""
        root = self.containers[self.root]
        tabs = root["contents"] if root["kind"] == "Tabs" else [f"container/{self.root}"]
        return {self._name(tab): self.views_under(tab) for tab in tabs}

    def active_tab(self) -> str:
        return self._name(self.containers[self.root]["active_tab"])

    def views_under(self, path: str) -> list[View]:
        kind, key = path.split("/")
        if kind == "view":
            return [self.views[key]]
        return [v for child in self.containers[key]["contents"] for v in self.views_under(child)]

    def _name(self, path: str) -> str:
        kind, key = path.split("/")
        return self.views[key].name if kind == "view" else self.containers[key]["name"]


def _boundary(union, i: int) -> tuple[str, int | None]:
    """One end of a stored VisibleTimeRange: (CursorRelative|Absolute|Infinite, ns)."""
    child = list(union.type.type_codes).index(union.type_codes[i].as_py())
    kind = union.type[child].name
    value = union.field(child)[union.offsets[i].as_py()].as_py() if kind != "Infinite" else None
    return kind, value


def read_layout(path) -> Layout:
    reader = RrdReader(path)
    (blueprint,) = reader.blueprints()
    layout = Layout()
    for chunk in reader.stream(store=blueprint):
        batch = chunk.to_record_batch()
        columns = {name: batch.column(name) for name in batch.schema.names if ":" in name}
        last = {name: column.to_pylist()[-1] for name, column in columns.items()}
        parts = str(chunk.entity_path).strip("/").split("/")
        if parts[0] == "view":
            view = layout.views.setdefault(parts[1], View())
            if len(parts) == 2:
                view.kind = last["ViewBlueprint:class_identifier"][0]
                view.name = last["ViewBlueprint:display_name"][0]
                view.origin = last["ViewBlueprint:space_origin"][0]
            elif parts[2:] == ["ViewContents"]:
                view.contents = last["ViewContents:query"]
            elif parts[2:] == ["VisibleTimeRanges"]:
                ranges = columns["VisibleTimeRanges:ranges"][-1].values
                for i, timeline in enumerate(ranges.field("timeline").to_pylist()):
                    bounds = ranges.field("range")
                    view.time_ranges[timeline] = tuple(
                        _boundary(bounds.field(end), i) for end in ("start", "end")
                    )
            elif parts[2:] == ["TimeAxis"]:
                bounds = columns["TimeAxis:view_range"][-1].values
                view.axis_range = tuple(_boundary(bounds.field(end), 0) for end in ("start", "end"))
            elif "SeriesLines:colors" in last:
                entity = "/" + "/".join(parts[4:-2])
                (rgba,) = last["SeriesLines:colors"]
                color = ((rgba >> 24) & 255, (rgba >> 16) & 255, (rgba >> 8) & 255)
                view.lines[entity] = (color, last["SeriesLines:names"][0])
        elif parts[0] == "container":
            layout.containers[parts[1]] = {
                "kind": _CONTAINER_KINDS[last["ContainerBlueprint:container_kind"][0]],
                "name": (last.get("ContainerBlueprint:display_name") or [None])[0],
                "contents": last["ContainerBlueprint:contents"],
                "active_tab": (last.get("ContainerBlueprint:active_tab") or [None])[0],
            }
        elif parts == ["viewport"]:
            (root,) = last["ViewportBlueprint:root_container"]
            layout.root = str(uuid.UUID(bytes=bytes(root)))
        elif parts == ["time_panel"]:
            layout.time_panel |= {k.split(":")[1]: v[0] for k, v in last.items()}
    return layout


def logged_entities(path) -> set[str]:
    """Entities of a recording that hold data (not the recording's own properties)."""
    return {
        str(chunk.entity_path)
        for chunk in RrdReader(path).stream()
        if not str(chunk.entity_path).startswith("/__properties")
    }


WHOLE = (("Infinite", None), ("Infinite", None))
TRAILING = (("CursorRelative", round(-training_log.STEP_WINDOW_S * 1e9)), ("CursorRelative", 0))


@pytest.fixture(scope="module")
def outputs(tmp_path_factory):
    """One recording of each type the project writes: path -> (timeline, tab -> range)."""
    root = tmp_path_factory.mktemp("layouts")
    train.main([*TRAIN, "--out", str(root / "run")])
    train.main([*TRAIN, *CAN, "--out", str(root / "can")])
    train.main([*TRAIN, "--randomize", "default", "--out", str(root / "randomized")])
    actor = root / "actor.safetensors"
    DDPG(DDPGConfig(seed=1, actor_hidden=(16, 16))).save_actor(actor)
    rollout.main(
        ["--policy", str(actor), "--model", "short_rod", "--seconds", "3"]
        + [
            "--out",
            str(root / "rollout"),
        ]
    )
    log = root / "synthetic-layout.asc"
    rig = SyntheticRig(parameters=true_parameters("long_rod"))
    seconds = len(EXCITATION.commands(0.02)) * 0.02
    make_recording(rig, [log], seconds=seconds, excitation=EXCITATION, epoch_s=0.0)
    compare.main([str(log), "--model", "long_rod", "--out", str(root / "compare")])
    per_minute = {"per minute": WHOLE, "training steps": TRAILING}
    return {
        "train": (root / "run/train.rrd", "sim_time", False, "per minute", per_minute),
        "can": (root / "can/train.rrd", "sim_time", False, "per minute", per_minute),
        "randomized": (root / "randomized/train.rrd", "sim_time", False, "per minute", per_minute),
        "trials": (root / "run/trials.rrd", "trial_time", True, "trial at 0.05 min", {}),
        "rollout": (root / "rollout/rollout.rrd", "time", True, None, {}),
        "compare": (root / "compare/compare.rrd", "time", True, "overlaid", {}),
    }


KINDS = ("train", "can", "randomized", "trials", "rollout", "compare")


@pytest.mark.parametrize("kind", KINDS)
def test_the_viewer_opens_on_the_recordings_timeline_and_tab(outputs, kind):
    path, timeline, replay, active, _ = outputs[kind]
    layout = read_layout(path)
    assert layout.time_panel["timeline"] == timeline
    assert (layout.time_panel.get("play_state") == _PLAYING) == replay
    if active is not None:
        assert layout.active_tab() == active


@pytest.mark.parametrize("kind", KINDS)
def test_every_series_view_opens_on_its_range_with_one_unit_fixed_colours_and_names(outputs, kind):
    path, timeline, _, _, ranges = outputs[kind]
    for tab, views in read_layout(path).tabs().items():
        series_views = [view for view in views if view.kind == "TimeSeries"]
        assert series_views, tab
        for view in series_views:
            expected = ranges.get(tab, WHOLE)
            assert view.time_ranges == {timeline: expected}, (tab, view.name)
            assert view.axis_range == expected, (tab, view.name)
            assert sorted(view.lines) == sorted(view.contents), view.name
            units = {_UNIT.search(name).group(1) for _, name in view.lines.values()}
            assert len(units) == 1 and view.name.endswith(f"[{units.pop()}]"), view.name
            colors = [color for color, _ in view.lines.values()]
            assert len(set(colors)) == len(colors), view.name


@pytest.mark.parametrize("kind", KINDS)
def test_every_logged_entity_is_in_a_view(outputs, kind):
    path, *_ = outputs[kind]
    views = read_layout(path).views.values()
    shown = {entity for view in views if view.kind == "TimeSeries" for entity in view.contents}
    rigs = [view.origin for view in views if view.kind == "3D"]
    for entity in logged_entities(path):
        assert entity in shown or any(entity.startswith(f"{rig}/") for rig in rigs), entity


@pytest.mark.parametrize("kind", ("trials", "rollout", "compare"))
def test_a_trial_replays_beside_its_rig(outputs, kind):
    path, *_ = outputs[kind]
    tabs = read_layout(path).tabs()
    for tab, views in tabs.items():
        if tab != "side by side":
            assert [view.kind for view in views].count("3D") == 1, tab
    if kind == "trials":
        assert list(tabs) == ["trial at 0.025 min", "trial at 0.05 min"]


def test_the_can_run_has_its_bus_tab(outputs):
    tabs = read_layout(outputs["can"][0]).tabs()
    assert list(tabs) == ["per minute", "training steps", "CAN bus"]
    shown = {entity for view in tabs["CAN bus"] for entity in view.contents}
    assert {f"/can/{name}" for name in TICK_SERIES} < shown


def _steps_over_pi(values: np.ndarray) -> int:
    with np.errstate(invalid="ignore"):
        return int(np.sum(np.abs(np.diff(values)) > np.pi))


def test_break_at_wrap_leaves_no_jump_and_keeps_every_sample():
    t_s = np.arange(0, 10, 0.02)
    theta = np.remainder(2.5 * t_s + np.pi, 2 * np.pi) - np.pi
    assert _steps_over_pi(theta) > 3
    t_broken, broken = break_at_wrap(t_s, theta)
    assert _steps_over_pi(broken) == 0 and np.all(np.diff(t_broken) > 0)
    np.testing.assert_array_equal(broken[np.isfinite(broken)], theta)
    assert np.isnan(broken).sum() == _steps_over_pi(theta)


def test_recorded_theta_is_broken_at_the_wrap(outputs):
    for path, entity in (
        (outputs["train"][0], "/train/plant/theta_rad"),
        (outputs["rollout"][0], "/series/theta_rad"),
    ):
        values = [
            np.concatenate(chunk.to_record_batch().column("Scalars:scalars").to_numpy(False))
            for chunk in RrdReader(path).stream()
            if str(chunk.entity_path) == entity
        ]
        assert _steps_over_pi(np.concatenate(values)) == 0, path


T_S = np.arange(0, 5, 0.02)
SPINNING = np.remainder(8 * T_S + np.pi, 2 * np.pi) - np.pi  # a pole spinning 8 rad/s


@pytest.mark.parametrize("figure", ("trial", "recording", "compare"))
def test_no_figure_draws_theta_across_the_wrap(tmp_path, monkeypatch, figure):
    """A spinning pole's θ in the trial figure (timeseries.png), a recording's figure and
    compare.png: no drawn line of θ jumps by more than π."""
    figures = []
    save = lambda fig, path: figures.append(fig)  # noqa: E731
    zeros = np.zeros_like(T_S)
    info = RecordingInfo(source="spinning", synthetic=True)
    spinning = Recording.build(info, T_S, x_m=zeros, theta_rad=SPINNING)
    if figure == "trial":
        monkeypatch.setattr(plots, "save_figure", save)
        series = {name: zeros for name in Trial.SERIES} | {"t_s": T_S, "theta_rad": SPINNING}
        plots.plot_trial(Trial(**series, hard_limit_hit=False), tmp_path / "t.png", "spin", None)
        theta_axis = 1
    elif figure == "recording":
        monkeypatch.setattr(eval_recording, "save_figure", save)
        eval_recording.plot_recording(spinning, tmp_path / "r.png")
        theta_axis = 1
    else:
        monkeypatch.setattr(compare, "save_figure", save)
        plant, error = SimpleNamespace(name="twin"), SimpleNamespace(summary=lambda: "")
        compare._plot(tmp_path / "c.png", spinning, spinning, plant, error, "open")
        theta_axis = 0
    (fig,) = figures
    lines = [line for line in fig.axes[theta_axis].get_lines() if len(line.get_xdata()) > 2]
    assert lines and _steps_over_pi(SPINNING) > 3
    for line in lines:
        assert _steps_over_pi(np.asarray(line.get_ydata(), dtype=float)) == 0, line.get_label()
    plt.close(fig)


def test_a_view_refuses_quantities_of_different_units():
    lines = [layout.line("/a/x_m", layout.X), layout.line("/a/theta_rad", layout.THETA)]
    with pytest.raises(ValueError, match=r"one unit per view, got \['m', 'rad'\]"):
        layout.series_view("x and θ", lines, layout.whole("time"))

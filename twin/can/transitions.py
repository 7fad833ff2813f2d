"""Transitions {o_k, a_k, r_{k+1}, o_{k+1}} from the DSP's step frames, never across a gap.

Each control step k the DSP sends its step frames tagged (Boot, Step = k mod 2^16): those of
the state o_k (three; four with the ``integral`` observation, whose DspIntegral carries I_k:
protocol.state_frames), then two for the action a_k and reward r_{k+1}. Transition k is
emitted once the state and command of k and the state of k+1 are in, from the same boot (a
frame the observation does not need, DspIntegral of another, is kept but never waited for).
Whatever is missing — a lost or corrupted frame, or the command a terminal state never has —
leaves its transitions out. A repeated frame is ignored (the DSP sends each twice,
DSPConfig.step_frame_copies); a different frame for the same step and kind spoils that step.
Frames more than ``window_steps`` behind the newest are late and ignored; a new boot number
drops everything of the old one.

o_k is the task's own observation formula (twin.task.SwingUp.features) applied to the
decoded state, I_k included: what the DSP's actor saw, up to the frames' resolution (I_k up
to float32). The ECD does not integrate I_k itself: its sum would go wrong at every step whose
frames were lost.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from twin.can.protocol import (
    COMMAND_FRAMES,
    STEP_MODULO,
    FrameError,
    Mode,
    state_frames,
    unwrap,
)
from twin.config import ControlConfig
from twin.task import SwingUp

_HEADER = ("Crc", "Step", "Boot")


@dataclass(frozen=True)
class Transition:
    boot: int  # the DSP's boot counter
    step: int  # k, unwrapped
    observation: np.ndarray
    action: float
    reward: float
    next_observation: np.ndarray
    mode: Mode  # the DSP's mode when it chose a_k


@dataclass
class _Step:
    frames: dict[str, dict[str, float]] = field(default_factory=dict)
    built: bool = False
    spoiled: bool = False


class TransitionAssembler:
    """Collects step frames (``add``) and returns the transitions each one completes; a
    transition needs the state frames of ``control.observation`` (ValueError if the frames do
    not carry it)."""

    def __init__(self, control: ControlConfig = ControlConfig(), window_steps: int = 16):
        if window_steps < 2:
            raise ValueError("window_steps must be >= 2 (a transition spans two steps)")
        self.window_steps = window_steps
        self._state_frames = state_frames(control.observation)
        self._integral = "DspIntegral" in self._state_frames
        self.counts = dict.fromkeys(
            ("transitions", "duplicates", "conflicts", "late", "incomplete", "boots"), 0
        )
        self._task = SwingUp(control)  # only for its observation formula
        self._boot: int | None = None
        self._newest: int | None = None
        self._steps: dict[int, _Step] = {}

    def add(self, name: str, signals: dict[str, float]) -> list[Transition]:
        """Take one decoded step frame; return the transitions it completes (0, 1 or 2)."""
        if name == "DspAction" and signals["Mode"] not in tuple(Mode):
            raise FrameError(f"DspAction with undefined mode {signals['Mode']}")
        if signals["Boot"] != self._boot:
            self._trim(None)
            self._boot, self._newest = signals["Boot"], None
            self.counts["boots"] += 1
        if self._newest is None:
            self._newest = signals["Step"]
        k = unwrap(signals["Step"], self._newest, STEP_MODULO)
        if k <= self._newest - self.window_steps:
            self.counts["late"] += 1
            return []
        if k > self._newest:
            self._newest = k
            self._trim(k - self.window_steps + 1)
        step = self._steps.setdefault(k, _Step())
        payload = {key: value for key, value in signals.items() if key not in _HEADER}
        if name in step.frames:
            same = step.frames[name] == payload
            self.counts["duplicates" if same else "conflicts"] += 1
            step.spoiled |= not same
            return []
        step.frames[name] = payload
        return [t for t in (self._build(k - 1), self._build(k)) if t is not None]

    def get_state(self) -> dict:
        """Counts, the boot and newest step, and the frames of the steps in the window."""
        steps = [[k, s.frames, s.built, s.spoiled] for k, s in self._steps.items()]
        return {
            "counts": dict(self.counts),
            "boot": self._boot,
            "newest": self._newest,
            "steps": steps,
        }

    def set_state(self, state: dict) -> None:
        self.counts = dict(state["counts"])
        self._boot, self._newest = state["boot"], state["newest"]
        self._steps = {
            k: _Step(frames, built, spoiled) for k, frames, built, spoiled in state["steps"]
        }

    def _build(self, k: int) -> Transition | None:
        step, following = self._steps.get(k), self._steps.get(k + 1)
        if step is None or following is None or step.built or step.spoiled or following.spoiled:
            return None
        frames = step.frames
        if any(n not in frames for n in (*self._state_frames, *COMMAND_FRAMES)):
            return None
        if any(n not in following.frames for n in self._state_frames):
            return None
        step.built = True
        self.counts["transitions"] += 1
        return Transition(
            self._boot,
            k,
            self._observation(frames),
            frames["DspAction"]["A"],
            frames["DspReward"]["R"],
            self._observation(following.frames),
            Mode(frames["DspAction"]["Mode"]),
        )

    def _observation(self, frames: dict[str, dict[str, float]]) -> np.ndarray:
        """o_k of a step's state frames, by the task's formula on the decoded values."""
        task = self._task
        task.x_measured_m = frames["DspMeasured"]["X"]
        task.theta_measured_rad = frames["DspMeasured"]["Theta"]
        task.v_pll.speed = frames["DspEstimated"]["VHat"]
        task.omega_pll.speed = frames["DspEstimated"]["OmegaHat"]
        task.v_star_applied_m_s = frames["DspSetpoints"]["VApplied"]
        task.x_ref_m = frames["DspSetpoints"]["XRef"]
        if self._integral:
            task.x_error_integral_m_s = frames["DspIntegral"]["I"]
        return task.features()

    def _trim(self, oldest: int | None) -> None:
        """Forget the steps before ``oldest`` (all for None), counting unbuilt commands."""
        for k in [k for k in self._steps if oldest is None or k < oldest]:
            step = self._steps.pop(k)
            has_command = any(n in step.frames for n in COMMAND_FRAMES)
            self.counts["incomplete"] += has_command and not step.built

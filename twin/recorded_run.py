"""A recorded run at the control rate: the tidy per-step timeseries that replay, identification
and comparison work on, and where it comes from (``RecordingInfo``: the log, what reading it
skipped, whether the log was cut short).

Row k of a ``Recording`` is control step k: the state the DSP measured and the command it then
applied for T_s. ``twin.can.bus_log`` reads one from a CAN log; ``twin.replay`` makes them too.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Truncation:
    """How a log was cut short (its logger killed mid-write: a power cut, a full disk): what
    shows it, and what is known of what was lost. Everything before the cut was read."""

    evidence: tuple[str, ...]  # what shows the cut, a phrase each
    partial_bytes: int = 0  # an incomplete object or line at the end, read as far as it goes
    missing_bytes: int | None = None  # bytes the file's header announces beyond its end
    missing_frames: int | None = None  # frames the header announces that were not read
    missing_s: float | None = None  # time the header announces after the last frame read

    def describe(self) -> str:
        """What shows the cut and how much was lost, in a line."""
        if self.missing_frames is not None:
            span = f", {self.missing_s:.3f} s," if self.missing_s is not None else ""
            lost = f"about {self.missing_frames} frames{span} lost"
        else:
            lost = "what the logger had not yet written is lost (how much is not known)"
        return f"{'; '.join(self.evidence)}: {lost}"


@dataclass(frozen=True)
class RecordingInfo:
    """Where a recording comes from and what reading it skipped."""

    source: str  # the file, or what made the series (a replay, a simulation)
    synthetic: bool  # made by a simulated rig, not recorded on the real one
    frames: int = 0  # frames in the file
    decoded_frames: int = 0  # frames of the timeseries decoded
    other_frames: int = 0  # frames of the protocol the timeseries does not use
    unknown_ids: dict[str, int] = field(default_factory=dict)  # skipped, by identifier
    rejected_frames: dict[str, int] = field(default_factory=dict)  # bad length or CRC, by name
    counter_jumps: int = 0  # places where step numbers are missing
    time_gaps: int = 0  # places where consecutive steps are more than 1.5 T_s apart
    start_time_s: float = 0.0  # timestamp of row 0 in the log's own time base
    reader_warnings: int = 0  # lines or objects python-can's reader skipped with a warning
    metadata: dict = field(default_factory=dict)  # the JSON beside the file, if any
    truncated: Truncation | None = None  # the log was cut short: read up to the cut

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Recording:
    """One run at the control rate; row k is control step k (arrays of equal length).

    Rows exist for every step number between a boot session's first and last; a step of
    which the log holds no DspMeasured is ``missing`` (x, θ NaN). ``gap`` marks a row whose
    predecessor is missing or more than 1.5 T_s earlier (a counter jump or a time gap);
    ``start`` marks where the plant (re)starts: a log's first row, after a terminal state
    (hard limit, bring-down) and after a DSP reboot. Unknown values are NaN (floats) or −1.
    """

    t_s: np.ndarray  # time since row 0 (from the frames' timestamps)
    step: np.ndarray  # the DSP's step counter k, unwrapped
    boot: np.ndarray  # the DSP's boot counter
    x_m: np.ndarray  # measured cart position x_k
    theta_rad: np.ndarray  # measured pole angle θ_k, wrapped to [-π, π], 0 upright
    v_hat_m_s: np.ndarray  # PLL estimate v̂_k
    omega_hat_rad_s: np.ndarray  # PLL estimate ω̂_k
    a: np.ndarray  # the agent's normalised command a_k (noise included in train mode)
    v_star_agent_m_s: np.ndarray  # a_k·v_max
    v_star_applied_m_s: np.ndarray  # applied for step k: after safeguards, clipped to ±v_max
    x_ref_m: np.ndarray
    x_error_integral_m_s: np.ndarray  # I_k of the integral observation; NaN in other runs' logs
    safeguard: np.ndarray  # twin.safeguard.Safeguard that set the applied command of step k
    mode: np.ndarray  # twin.can.protocol.Mode the action was computed in
    reward: np.ndarray  # r_{k+1}
    region: np.ndarray  # twin.reward.Region of r_{k+1}
    actor_version: np.ndarray  # weight-set version in use (heartbeats and transfers)
    missing: np.ndarray  # bool: no measurement of step k in the log
    gap: np.ndarray  # bool: the row does not follow its predecessor continuously
    start: np.ndarray  # bool: the plant starts (again) at this row
    info: RecordingInfo

    FLOAT_SERIES = ("t_s", "x_m", "theta_rad", "v_hat_m_s", "omega_hat_rad_s", "a")
    FLOAT_SERIES += ("v_star_agent_m_s", "v_star_applied_m_s", "x_ref_m", "reward")
    FLOAT_SERIES += ("x_error_integral_m_s",)
    INT_SERIES = ("step", "boot", "safeguard", "mode", "region", "actor_version")
    BOOL_SERIES = ("missing", "gap", "start")

    @classmethod
    def build(cls, info: RecordingInfo, t_s: np.ndarray, **series: np.ndarray) -> Recording:
        """A recording from the series given; the others unknown (NaN, −1), ``start`` at row 0."""
        n = len(t_s)
        step = np.arange(n)
        columns = {name: np.full(n, np.nan) for name in cls.FLOAT_SERIES}
        columns |= {name: np.full(n, -1, dtype=np.int64) for name in cls.INT_SERIES}
        columns |= {name: np.zeros(n, dtype=bool) for name in cls.BOOL_SERIES}
        columns |= {"t_s": np.asarray(t_s, dtype=np.float64), "step": step}
        columns["start"][:1] = True
        for name, values in series.items():
            if name not in columns:
                raise TypeError(f"Recording has no series {name!r}")
            columns[name] = np.asarray(values, dtype=columns[name].dtype)
            if columns[name].shape != (n,):
                raise ValueError(f"series {name} has shape {columns[name].shape}, want ({n},)")
        return cls(info=info, **columns)

    def __len__(self) -> int:
        return len(self.t_s)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0]) if len(self) else 0.0

    def rows(self, index: slice) -> Recording:
        """The rows ``index`` as a recording of their own (the first row starts the plant)."""
        series = {name: getattr(self, name)[index] for name in self._series()}
        series["start"] = series["start"].copy()
        series["start"][:1] = True
        return Recording(info=self.info, **series)

    def head(self, seconds: float) -> Recording:
        """The rows of the first ``seconds``."""
        return self.rows(slice(0, int(np.searchsorted(self.t_s, self.t_s[0] + seconds)) + 1))

    @classmethod
    def _series(cls) -> tuple[str, ...]:
        return cls.FLOAT_SERIES + cls.INT_SERIES + cls.BOOL_SERIES

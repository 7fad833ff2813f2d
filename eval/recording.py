"""Look at a recorded rig run: what a CAN log holds, as a summary, a CSV and a PNG.

    python -m eval.recording RECORDING [--csv OUT.csv] [--png OUT.png] [--strict]

Reads the log (BLF, ASC, candump ``.log``, TRC, CSV) with ``twin.can.bus_log.read_recording``,
the project's DBC decoding it into the tidy per-step timeseries, and prints what it found:
rows and duration, plant starts, missing steps, counter jumps and time gaps, frames skipped
(unknown identifiers) or rejected (bad length or E2E CRC), whether the log was cut short (its
logger killed mid-write: read up to the cut; ``--strict`` refuses it), modes and actor
versions. ``--csv``
writes the timeseries, one row per control step, for a spreadsheet or pandas; ``--png`` plots
x, θ and the command with the gaps marked.
"""

from __future__ import annotations

import argparse
import io
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from twin.can.bus_log import read_recording
from twin.can.protocol import Mode
from twin.cli import user_errors_reported
from twin.figures import save_figure
from twin.files import write_text_atomically
from twin.recorded_run import Recording
from twin.wrap import break_at_wrap

CSV_COLUMNS = Recording.FLOAT_SERIES + Recording.INT_SERIES + Recording.BOOL_SERIES


def summary(recording: Recording) -> dict:
    """What reading the recording found, in numbers."""
    info = recording.info
    modes = {Mode(m).name.lower(): int(n) for m, n in _counts(recording.mode) if m >= 0}
    versions = [int(v) for v in np.unique(recording.actor_version) if v > 0]
    return {
        "source": info.source,
        "synthetic": info.synthetic,
        "rows": len(recording),
        "duration_s": round(recording.duration_s, 3),
        "plant_starts": int(recording.start.sum()),
        "boots": len(np.unique(recording.boot[recording.boot >= 0])),
        "missing_steps": int(recording.missing.sum()),
        "counter_jumps": info.counter_jumps,
        "time_gaps": info.time_gaps,
        "frames": info.frames,
        "decoded_frames": info.decoded_frames,
        "other_protocol_frames": info.other_frames,
        "unknown_ids": info.unknown_ids,
        "rejected_frames": info.rejected_frames,
        "reader_warnings": info.reader_warnings,
        "truncated": info.truncated.describe() if info.truncated else None,
        "steps_by_mode": modes,
        "actor_versions": versions,
    }


def write_csv(recording: Recording, path: Path) -> None:
    """The timeseries as CSV (atomically), a header line naming the columns."""
    table = np.column_stack([getattr(recording, name).astype(np.float64) for name in CSV_COLUMNS])
    text = io.StringIO()
    np.savetxt(text, table, delimiter=",", header=",".join(CSV_COLUMNS), comments="", fmt="%.9g")
    write_text_atomically(path, text.getvalue())


def plot_recording(recording: Recording, path: Path) -> None:
    """x, θ and the applied command over time; missing steps and gaps shaded."""
    fig, axes = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
    t = recording.t_s
    axes[0].plot(t, 1e3 * recording.x_m, lw=0.8)
    axes[0].set_ylabel("x [mm]")
    axes[1].plot(*break_at_wrap(t, recording.theta_rad), lw=0.8)
    axes[1].set_ylabel("θ [rad] (0 upright)")
    axes[2].step(t, recording.v_star_applied_m_s, where="post", lw=0.8, label="applied v*")
    axes[2].step(t, recording.v_star_agent_m_s, where="post", lw=0.8, alpha=0.6, label="a·v_max")
    axes[2].set_ylabel("v* [m/s]")
    axes[2].set_xlabel("t [s]")
    for ax in axes:
        for k in np.flatnonzero(recording.missing | recording.gap):
            ax.axvline(t[k], color="tab:red", alpha=0.3, lw=0.8)
        ax.grid(alpha=0.3)
    axes[2].legend(loc="upper right", fontsize=8)
    kind = "synthetic" if recording.info.synthetic else "recorded"
    axes[0].set_title(f"{Path(recording.info.source).name} ({kind}); red: missing steps, gaps")
    fig.tight_layout()
    save_figure(fig, path)


def _shown(value) -> str:
    """A value as printed; a long list of versions as its count and range, None as "no"."""
    if value is None:
        return "no"
    if isinstance(value, list) and len(value) > 8:
        return f"{len(value)} ({value[0]} … {value[-1]})"
    return str(value)


def _counts(values: np.ndarray):
    return zip(*np.unique(values, return_counts=True), strict=True)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(
        prog="python -m eval.recording",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("recording", type=Path, help="a CAN log (BLF, ASC, .log, TRC, CSV)")
    parser.add_argument("--csv", type=Path, help="write the timeseries here")
    parser.add_argument("--png", type=Path, help="plot x, θ and the command here")
    parser.add_argument(
        "--strict", action="store_true", help="refuse a log cut short instead of salvaging it"
    )
    args = parser.parse_args(argv)
    with user_errors_reported(parser):
        recording = read_recording(args.recording, strict=args.strict)
        found = summary(recording)
        for name, value in found.items():
            print(f"{name:22s} {_shown(value)}")
        if args.csv:
            write_csv(recording, args.csv)
        if args.png:
            plot_recording(recording, args.png)
    return found


if __name__ == "__main__":
    main()

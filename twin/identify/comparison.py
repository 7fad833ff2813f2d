"""A fit judged on its recordings: the replay error of each before (the model) and after (the
fitted values), and the true values where a synthetic recording names them."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

from twin.config import ControlConfig
from twin.identify.fitting import Fit
from twin.identify.parameters import plant_for
from twin.recorded_run import Recording
from twin.replay import load_plant, replay_error, replay_open_loop


def report(
    recordings: Sequence[Recording],
    model: str | Path,
    result: Fit,
    control: ControlConfig = ControlConfig(),
) -> dict:
    """The fit and, per recording, the replay error before (the model) and after (fitted);
    the true values where a synthetic recording's metadata names them."""
    before_plant = load_plant(model)
    after_plant = plant_for(model, result.values)
    entries = []
    for recording in recordings:
        truncated = recording.info.truncated
        entries.append(
            {
                "source": recording.info.source,
                "synthetic": recording.info.synthetic,
                "truncated": truncated and dataclasses.asdict(truncated),
                "before": replay_error(
                    recording, replay_open_loop(recording, before_plant, control)
                ).to_dict(),
                "after": replay_error(
                    recording, replay_open_loop(recording, after_plant, control)
                ).to_dict(),
            }
        )
    truths = [r.info.metadata.get("true_parameters") for r in recordings if r.info.synthetic]
    truth = truths[0] if truths and truths[0] else None
    return {
        "model": str(model),
        "fit": result.to_dict(),
        "true_parameters": truth,
        "recordings": entries,
    }


def before_after(entry: dict) -> str:
    """One recording's replay error before and after the fit, in a line."""
    before, after = entry["before"], entry["after"]
    return (
        f"{Path(entry['source']).name}: θ RMS {before['theta_rms_rad']:.4f} → "
        f"{after['theta_rms_rad']:.4f} rad, x RMS {1e3 * before['x_rms_m']:.2f} → "
        f"{1e3 * after['x_rms_m']:.2f} mm"
    )

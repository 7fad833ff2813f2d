"""System identification: fit the twin's uncertain parameters to recorded rig runs.

    python -m twin.identify RECORDING... --model long_rod --out NAME [--strict]

Least squares (``twin.identify.fitting``) on the open-loop replay error (``twin.replay``) of
one or more recordings. The parameters (``twin.identify.PARAMETERS``, each with bounds) are the
viscous and Coulomb bearing friction, the speed loop's time constant τ = kv/kp (kp and kv
scaled together so that its damping ratio stays the model's) and force limit, the effective
rod length, the θ encoder offset and the command latency (the servo's delay); the fit grows
its horizon and starts from the model's values and from random guesses around them. A log cut
short is read up to the cut, with a warning (``--strict`` refuses it).

Writes the fitted model ``models/NAME.xml`` (a standalone MJCF through MjSpec; the θ offset
as its custom numeric ``theta_offset_rad``, which the task's encoders apply, so that training
in the fitted model sees the rig's offset), and into the report directory ``identify.json``
(values, uncertainties, correlations, every start, the replay error of each recording before
and after, and the true values where a synthetic recording names them) and ``identify.png``.

Replaying an upright balancing phase open loop diverges: identify from swinging or hanging
runs, e.g. ``twin.excitation.Excitation`` (speed pulses and a chirp with the pole hanging,
then a free decay), which ``python -m twin.can.excite`` plays on the rig through the DSP's
excite mode (and ``python -m eval.make_recording`` on a synthetic rig).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from twin import models
from twin.can.bus_log import read_recording
from twin.cli import user_errors_reported
from twin.files import timestamped_output, write_text_atomically
from twin.identify.comparison import before_after, report
from twin.identify.figure import plot_report
from twin.identify.fitted_model import write_model
from twin.identify.fitting import FitConfig, fit
from twin.identify.parameters import PARAMETERS


def _model_path(out: str) -> Path:
    path = Path(out)
    return path if path.suffix == ".xml" else models.MODELS_DIR / f"{out}.xml"


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(
        prog="python -m twin.identify",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("recordings", nargs="+", type=Path, help="CAN logs (BLF, ASC, .log, TRC)")
    parser.add_argument("--model", default="long_rod", help="model name or MJCF path to start from")
    parser.add_argument(
        "--out", required=True, help="fitted model: a name (models/NAME.xml) or an .xml path"
    )
    parser.add_argument("--report-dir", type=Path, help="default logs/identify-NAME-<time>/")
    parser.add_argument(
        "--params",
        nargs="+",
        choices=list(PARAMETERS),
        default=list(PARAMETERS),
        help="what to fit",
    )
    parser.add_argument(
        "--starts", type=int, default=2, help="starting guesses (first: the model's)"
    )
    parser.add_argument("--seed", type=int, default=0, help="for the random starting guesses")
    parser.add_argument("--force", action="store_true", help="overwrite an existing model file")
    parser.add_argument(
        "--strict", action="store_true", help="refuse a log cut short instead of salvaging it"
    )
    args = parser.parse_args(argv)
    out = _model_path(args.out)
    if out.exists() and not args.force:
        parser.error(f"{out} exists; choose another --out or give --force")
    try:
        config = FitConfig(parameters=tuple(args.params), starts=args.starts, seed=args.seed)
    except ValueError as error:
        parser.error(str(error))
    with user_errors_reported(parser):
        models.find(args.model)
        recordings = [read_recording(path, strict=args.strict) for path in args.recordings]
        started = time.perf_counter()
        result = fit(recordings, args.model, config)
        summary = report(recordings, args.model, result)
        summary["seconds"] = round(time.perf_counter() - started, 1)
        summary["fitted_model"] = str(
            write_model(args.model, result.values, out, [str(p) for p in args.recordings])
        )
        report_dir = args.report_dir or timestamped_output("identify", out.stem)
        report_dir.mkdir(parents=True, exist_ok=True)
        write_text_atomically(report_dir / "identify.json", json.dumps(summary, indent=1))
        plot_report(recordings, args.model, result, summary, report_dir / "identify.png")
    print(f"{out}: fitted in {summary['seconds']} s; report in {report_dir}")
    truth = summary["true_parameters"] or {}
    for name, value in result.values.items():
        true = f"  true {truth[name]:.6g}" if name in truth else ""
        print(
            f"  {name:24s} {value:.6g} ± {result.sigmas[name]:.2g} {PARAMETERS[name].unit}"
            f"  (model {result.nominal[name]:.6g}){true}"
        )
    for entry in summary["recordings"]:
        print(f"  {before_after(entry)}")
    return summary

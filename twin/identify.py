"""System identification: fit the twin's uncertain parameters to recorded rig runs.

    python -m twin.identify RECORDING... --model long_rod --out NAME

Least squares (scipy) on the open-loop replay error (``twin.replay``) of one or more
recordings: θ errors in units of ``theta_weight_rad`` and x errors in units of ``x_weight_m``
on every measured row. The parameters (``PARAMETERS``, each with bounds) are the viscous and
Coulomb bearing friction, the speed loop's time constant τ = kv/kp (kp and kv scaled together
so that its damping ratio stays the model's) and force limit, the effective rod length, the
θ encoder offset and the command latency (the servo's delay). The search works in units of
each parameter's typical size; it grows the fitted horizon (5 s, 10 s, 20 s, all), since a
wrong swing frequency makes the error over a long horizon a comb of local minima; it starts
from the model's values and from ``starts − 1`` random guesses around them, and keeps the
best. The uncertainty is the standard error from the Jacobian at the optimum,
σ² = diag((JᵀJ)⁻¹)·Σr²/(m − n): a lower bound, since replay errors are correlated in time.

Writes the fitted model ``models/NAME.xml`` (a standalone MJCF through MjSpec; the θ offset
as its custom numeric ``theta_offset_rad``, which the task's encoders apply, so that training
in the fitted model sees the rig's offset), and into the report directory ``identify.json``
(values, uncertainties, correlations, every start, the replay error of each recording before
and after, and the true values where a synthetic recording names them) and ``identify.png``.

Replaying an upright balancing phase open loop diverges: identify from swinging or hanging
runs, e.g. ``Excitation`` (speed pulses and a chirp with the pole hanging, then a free
decay), which ``python -m twin.can.excite`` plays on the rig through the DSP's excite mode
(and ``python -m eval.make_recording`` on a synthetic rig).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from scipy import optimize

from twin import models
from twin.can.bus_log import Recording, read_recording
from twin.config import ControlConfig
from twin.figures import save_figure
from twin.files import timestamped_output, write_text_atomically
from twin.replay import (
    Plant,
    load_plant,
    replay_error,
    replay_open_loop,
    wrapped_difference,
)

_BOUND_MARGIN = 0.1  # least distance of a start from the bounds, in typical sizes


@dataclass(frozen=True)
class Excitation:
    """An identification experiment with the pole hanging: rest, speed pulses (each +v, −v,
    +v for w, 2w, w: back to the start), a tapered linear chirp of the speed command, then a
    free decay. The pulses at v_max saturate the drive's force; the chirp crosses the swing's
    resonance; the decay shows the bearing friction; the rest shows the θ offset."""

    rest_s: float = 1.0
    pulses_m_s: tuple[float, ...] = (0.25, 0.5)
    pulse_width_s: float = 0.1
    pulse_pause_s: float = 2.5
    chirp_amplitude_m_s: float = 0.15
    chirp_start_hz: float = 0.4
    chirp_stop_hz: float = 3.0
    chirp_s: float = 12.0
    chirp_taper_s: float = 1.0
    decay_s: float = 20.0

    def commands(self, dt_s: float) -> np.ndarray:
        """The speed command v* of each control step [m/s]."""

        def steps(seconds: float) -> int:
            return int(round(seconds / dt_s))

        parts = [np.zeros(steps(self.rest_s))]
        width = steps(self.pulse_width_s)
        for v_m_s in self.pulses_m_s:
            parts += [np.full(width, v_m_s), np.full(2 * width, -v_m_s), np.full(width, v_m_s)]
            parts.append(np.zeros(steps(self.pulse_pause_s)))
        t_s = np.arange(steps(self.chirp_s)) * dt_s
        sweep_hz_s = (self.chirp_stop_hz - self.chirp_start_hz) / self.chirp_s
        phase = 2 * np.pi * (self.chirp_start_hz * t_s + 0.5 * sweep_hz_s * t_s**2)
        taper = np.clip(np.minimum(t_s, self.chirp_s - t_s) / self.chirp_taper_s, 0.0, 1.0)
        parts.append(self.chirp_amplitude_m_s * taper * np.sin(phase))
        parts.append(np.zeros(steps(self.decay_s)))
        return np.concatenate(parts)


@dataclass(frozen=True)
class Parameter:
    """One fitted parameter: unit, typical size (the search's unit) and bounds."""

    name: str
    unit: str
    scale: float
    lower: float
    upper: float


PARAMETERS = {
    p.name: p
    for p in (
        Parameter("hinge_damping_nms", "N·m·s/rad", 1e-3, 0.0, 0.02),
        Parameter("hinge_friction_nm", "N·m", 1e-3, 0.0, 0.05),
        Parameter("servo_time_constant_s", "s", 0.01, 0.003, 0.2),
        Parameter("servo_force_limit_n", "N", 5.0, 2.0, 100.0),
        Parameter("rod_length_m", "m", 0.02, 0.03, 1.0),
        Parameter("theta_offset_rad", "rad", 0.01, -0.2, 0.2),
        # MuJoCo reads a delayed command from the steps before: a delay in (0, 1 ms) acts as
        # one physics step (1 ms), so the fitted latency starts there.
        Parameter("servo_delay_s", "s", 0.005, 0.001, 0.1),
    )
}


def nominal_values(model: str | Path) -> dict[str, float]:
    """The identified parameters' values in a model."""
    compiled = models.load(model)
    hinge = compiled.joint("pole_hinge").dofadr[0]
    servo = compiled.actuator("cart_servo").id
    kp, kv = _servo_gains_of(model)
    return {
        "hinge_damping_nms": float(compiled.dof_damping[hinge]),
        "hinge_friction_nm": float(compiled.dof_frictionloss[hinge]),
        "servo_time_constant_s": float(kv / kp),
        "servo_force_limit_n": float(compiled.actuator_forcerange[servo, 1]),
        "rod_length_m": float(compiled.geom("bob").pos[2]),
        "theta_offset_rad": models.theta_offset_rad(compiled),
        "servo_delay_s": float(compiled.actuator_delay[servo]),
    }


def model_params(model: str | Path, values: dict[str, float]) -> dict[str, float]:
    """``twin.models.variant`` parameters for identified values: τ scales the model's kp by
    (τ₀/τ)² and kv by τ₀/τ, keeping the loop's damping ratio; the others are the same."""
    params = {k: v for k, v in values.items() if k != "servo_time_constant_s"}
    if "servo_time_constant_s" in values:
        kp, kv = _servo_gains_of(model)
        ratio = (kv / kp) / values["servo_time_constant_s"]
        params |= {"servo_kp": kp * ratio**2, "servo_kv": kv * ratio}
    return params


def _servo_gains_of(model: str | Path) -> tuple[float, float]:
    """The speed loop's kp and kv in a model (read once per file version: the fit asks at
    every step)."""
    path = models.find(model)
    return _servo_gains(path, path.stat().st_mtime_ns)


@functools.lru_cache(maxsize=16)
def _servo_gains(path: Path, mtime_ns: int) -> tuple[float, float]:
    compiled = models.load(path)
    servo = compiled.actuator("cart_servo").id
    return float(compiled.actuator_gainprm[servo, 0]), float(-compiled.actuator_biasprm[servo, 2])


def plant_for(model: str | Path, values: dict[str, float]) -> Plant:
    """The plant with identified values (the others the model's)."""
    return load_plant(model, **model_params(model, values))


@dataclass(frozen=True)
class FitConfig:
    """What to fit and how."""

    parameters: tuple[str, ...] = tuple(PARAMETERS)
    theta_weight_rad: float = 0.01  # a θ error of this size weighs 1
    x_weight_m: float = 1e-3  # an x error of this size weighs 1
    horizons_s: tuple[float, ...] = (5.0, 10.0, 20.0)  # then the whole recordings
    starts: int = 2  # the model's values, then random guesses around them
    seed: int = 0
    max_nfev: int = 40  # per stage
    diff_step: float = 1e-2  # finite-difference step, in units of each parameter's scale

    def __post_init__(self) -> None:
        unknown = set(self.parameters) - set(PARAMETERS)
        if unknown or not self.parameters:
            raise ValueError(
                f"unknown or no parameters {sorted(unknown)}; known: {', '.join(PARAMETERS)}"
            )
        if self.starts < 1:
            raise ValueError(f"FitConfig.starts must be >= 1, got {self.starts}")
        if not (self.theta_weight_rad > 0 and self.x_weight_m > 0):
            raise ValueError("FitConfig weights must be > 0")


@dataclass(frozen=True)
class Fit:
    """The best fit over the starts, with standard errors and the correlation matrix."""

    values: dict[str, float]
    sigmas: dict[str, float]
    nominal: dict[str, float]
    correlation: list[list[float]]
    cost: float  # ½ Σ r² at the optimum
    residuals: int
    starts: list[dict]  # per start: initial and final values, cost, evaluations

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def fit(
    recordings: Sequence[Recording],
    model: str | Path,
    config: FitConfig = FitConfig(),
    control: ControlConfig = ControlConfig(),
) -> Fit:
    """Least squares on the replay error of ``recordings`` in ``model`` (see module doc)."""
    nominal = nominal_values(model)
    names = config.parameters
    specs = [PARAMETERS[n] for n in names]
    # The search runs in z = (value − the model's value) / typical size: every z is O(1), so
    # that one finite-difference step and one bound margin suit them all.
    origin = np.array([nominal[n] for n in names])
    scale = np.array([p.scale for p in specs])
    lower = (np.array([p.lower for p in specs]) - origin) / scale
    upper = (np.array([p.upper for p in specs]) - origin) / scale
    duration_s = max(r.duration_s for r in recordings)
    horizons = [h for h in config.horizons_s if h < duration_s] + [math.inf]
    rng = np.random.default_rng(config.seed)

    def values_of(z: np.ndarray) -> dict[str, float]:
        return {name: float(v) for name, v in zip(names, origin + z * scale, strict=True)}

    def residuals(z: np.ndarray, cropped: list[Recording]) -> np.ndarray:
        plant = plant_for(model, values_of(z))
        return np.concatenate([_residuals(r, plant, config, control) for r in cropped])

    objective = _Objective(residuals, config.diff_step, upper)
    results = []
    for start in range(config.starts):
        z0 = (_guess(names, nominal, rng) - origin) / scale if start else np.zeros(len(names))
        # Off the bounds: 'trf' scales a step by the distance to them, so a start on one
        # (a latency of 0) would never leave it.
        z = z0 = np.clip(z0, lower + _BOUND_MARGIN, upper - _BOUND_MARGIN)
        evaluations = 0
        for horizon_s in horizons:
            cropped = [r if math.isinf(horizon_s) else r.head(horizon_s) for r in recordings]
            result = optimize.least_squares(
                objective,
                z,
                jac=objective.jacobian,
                args=(cropped,),
                bounds=(lower, upper),
                x_scale=1.0,
                max_nfev=config.max_nfev,
                xtol=1e-6,
            )
            z = result.x
            evaluations += result.nfev + result.njev * len(names)
        results.append((result, values_of(z0), evaluations))
    best, _, _ = min(results, key=lambda entry: entry[0].cost)
    sigma_z, correlation = _uncertainty(best.jac, best.fun, len(names))
    values = values_of(best.x)
    return Fit(
        values=values,
        sigmas={n: float(s) for n, s in zip(names, sigma_z * scale, strict=True)},
        nominal={n: nominal[n] for n in names},
        correlation=correlation.round(4).tolist(),
        cost=float(best.cost),
        residuals=len(best.fun),
        starts=[
            {
                "initial": initial,
                "final": values_of(result.x),
                "cost": float(result.cost),
                "evaluations": evaluations,
                "status": result.message,
            }
            for result, initial, evaluations in results
        ],
    )


class _Objective:
    """Residuals of z, remembered for the Jacobian at the same z: forward differences with
    an absolute step in z (scipy's relative step vanishes at z = 0), backward at the upper
    bound."""

    def __init__(self, residuals, step: float, upper: np.ndarray):
        self.residuals, self.step, self.upper = residuals, step, upper
        self._last: tuple[bytes, int, np.ndarray] | None = None

    def __call__(self, z: np.ndarray, cropped: list[Recording]) -> np.ndarray:
        key = (z.tobytes(), id(cropped))
        if self._last is None or self._last[:2] != key:
            self._last = (*key, self.residuals(z, cropped))
        return self._last[2]

    def jacobian(self, z: np.ndarray, cropped: list[Recording]) -> np.ndarray:
        f0 = self(z, cropped)
        columns = []
        for i in range(len(z)):
            h = self.step if z[i] + self.step <= self.upper[i] else -self.step
            shifted = z.copy()
            shifted[i] += h
            columns.append((self.residuals(shifted, cropped) - f0) / h)
        return np.stack(columns, axis=1)


def _residuals(
    recording: Recording, plant: Plant, config: FitConfig, control: ControlConfig
) -> np.ndarray:
    """Weighted θ and x replay errors of every row; 0 where a row is not measured, large
    where the replay failed (so that the vector keeps its length)."""
    replay = replay_open_loop(recording, plant, control)
    theta = wrapped_difference(replay.theta_rad, recording.theta_rad)
    errors = np.r_[
        theta / config.theta_weight_rad, (replay.x_m - recording.x_m) / config.x_weight_m
    ]
    measured = np.r_[~recording.missing, ~recording.missing]
    return np.where(measured, np.nan_to_num(errors, nan=1e3), 0.0)


def _guess(names: Sequence[str], nominal: dict[str, float], rng) -> np.ndarray:
    """A random start around the model's values: ×/÷ up to 2 for friction and the servo,
    ±15 % for the rod length, an offset within ±0.05 rad, a latency up to 20 ms."""
    guess = []
    for name in names:
        value = nominal[name]
        if name == "rod_length_m":
            value *= rng.uniform(0.85, 1.15)
        elif name == "theta_offset_rad":
            value += rng.uniform(-0.05, 0.05)
        elif name == "servo_delay_s":
            value += rng.uniform(0.0, 0.02)
        else:
            value = max(value, PARAMETERS[name].scale * 0.1) * math.exp(
                rng.uniform(-1, 1) * math.log(2)
            )
        guess.append(value)
    return np.array(guess)


def _uncertainty(jac: np.ndarray, residuals: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Standard errors and correlations of the parameters from the Jacobian at the optimum."""
    dof = max(len(residuals) - n, 1)
    variance = float(residuals @ residuals) / dof
    covariance = variance * np.linalg.pinv(jac.T @ jac)
    sigma = np.sqrt(np.clip(np.diag(covariance), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        correlation = covariance / np.outer(sigma, sigma)
    return sigma, np.nan_to_num(correlation)


def write_model(
    model: str | Path, values: dict[str, float], out: Path, sources: Sequence[str]
) -> Path:
    """The fitted model as a standalone MJCF at ``out`` (through MjSpec), loadable by
    ``twin.models.load``: the fitted values (the θ offset as the model's custom numeric, see
    ``twin.models``), where they came from as a custom text."""
    model_spec = models.spec(model, **model_params(model, values))
    model_spec.modelname = out.stem
    note = model_spec.text("identification") or model_spec.add_text()
    note.name = "identification"
    note.data = (
        f"fitted by twin.identify on {time.strftime('%Y-%m-%d')} from {Path(str(model)).stem} "
        f"and {', '.join(Path(s).name for s in sources)}"
    )
    model_spec.compile()  # a model that does not compile is not written
    out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomically(out, model_spec.to_xml())
    models.load(out)  # and it loads like any rig model
    return out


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
        entries.append(
            {
                "source": recording.info.source,
                "synthetic": recording.info.synthetic,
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


def plot_report(
    recordings: Sequence[Recording],
    model: str | Path,
    result: Fit,
    summary: dict,
    path: Path,
    control: ControlConfig = ControlConfig(),
) -> None:
    """θ and x of the first recording against its replay before and after the fit; every
    parameter relative to the model's value, ±σ, with the true value where known."""
    recording = recordings[0]
    before = replay_open_loop(recording, load_plant(model), control)
    after = replay_open_loop(recording, plant_for(model, result.values), control)
    fig, axes = plt.subplots(4, 1, figsize=(10, 11), gridspec_kw={"height_ratios": [2, 1, 2, 2]})
    t = recording.t_s
    phi = {
        name: wrapped_difference(series.theta_rad, np.pi)
        for name, series in (("recorded", recording), ("before", before), ("after", after))
    }
    axes[0].plot(t, phi["recorded"], "k", lw=1.2, label="recorded")
    axes[0].plot(
        t, phi["before"], "tab:red", lw=0.8, alpha=0.8, label=f"{Path(str(model)).stem} (before)"
    )
    axes[0].plot(t, phi["after"], "tab:green", lw=0.8, alpha=0.9, label="fitted (after)")
    axes[0].set_ylabel("θ − π [rad]")
    for name, color in (("before", "tab:red"), ("after", "tab:green")):
        error = wrapped_difference(phi[name], phi["recorded"])
        axes[1].plot(t, error, color, lw=0.8, label=f"θ error {name}")
    axes[1].set_ylabel("θ error [rad]")
    axes[2].plot(t, 1e3 * recording.x_m, "k", lw=1.2, label="recorded")
    axes[2].plot(t, 1e3 * before.x_m, "tab:red", lw=0.8, label="before")
    axes[2].plot(t, 1e3 * after.x_m, "tab:green", lw=0.8, label="after")
    axes[2].set_ylabel("x [mm]")
    axes[2].set_xlabel("t [s]")
    names = list(result.values)
    ratio = [result.values[n] / result.nominal[n] if result.nominal[n] else np.nan for n in names]
    offsets = [n for n in names if not result.nominal[n]]
    positions = np.arange(len(names))
    shown = [
        r if math.isfinite(r) else result.values[n] / PARAMETERS[n].scale
        for r, n in zip(ratio, names, strict=True)
    ]
    errors = [
        result.sigmas[n] / (result.nominal[n] if result.nominal[n] else PARAMETERS[n].scale)
        for n in names
    ]
    axes[3].errorbar(
        positions, shown, yerr=errors, fmt="o", color="tab:green", capsize=4, label="fitted ±σ"
    )
    truth = summary.get("true_parameters")
    if truth:
        true_shown = [
            truth[n] / (result.nominal[n] if result.nominal[n] else PARAMETERS[n].scale)
            for n in names
            if n in truth
        ]
        axes[3].plot(
            [i for i, n in enumerate(names) if n in truth], true_shown, "kx", ms=9, label="true"
        )
    axes[3].axhline(1.0, color="gray", lw=0.8, ls=":")
    axes[3].set_xticks(positions)
    axes[3].set_xticklabels(
        [f"{n}\n(÷{PARAMETERS[n].scale:g})" if n in offsets else n for n in names], fontsize=7
    )
    axes[3].set_ylabel("value / model's value")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[0].set_title(before_after(summary["recordings"][0]))
    fig.tight_layout()
    save_figure(fig, path)


def before_after(entry: dict) -> str:
    """One recording's replay error before and after the fit, in a line."""
    before, after = entry["before"], entry["after"]
    return (
        f"{Path(entry['source']).name}: θ RMS {before['theta_rms_rad']:.4f} → "
        f"{after['theta_rms_rad']:.4f} rad, x RMS {1e3 * before['x_rms_m']:.2f} → "
        f"{1e3 * after['x_rms_m']:.2f} mm"
    )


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
    args = parser.parse_args(argv)
    out = _model_path(args.out)
    if out.exists() and not args.force:
        parser.error(f"{out} exists; choose another --out or give --force")
    config = FitConfig(parameters=tuple(args.params), starts=args.starts, seed=args.seed)
    recordings = [read_recording(path) for path in args.recordings]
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


if __name__ == "__main__":
    main()

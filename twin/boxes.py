"""Uncertainty boxes: how far a real CO3620 may lie from a model, as ranges over its parameters.

No rig is the nominal model: the weight is moved by hand, bearings wear, the drive's speed loop
and force limit differ from unit to unit, the bus adds latency, the θ encoder's zero is off. A
``Box`` holds one ``Range`` per parameter; ``sample(box, model, rng)`` draws one rig from it
as ``twin.models.variant`` parameters (seeded: the same generator state, the same rig).

Named boxes (``box(name)``): ``default`` (an unidentified CO3620), ``wide`` (a stress test),
``any_rod`` (the default box with the weight anywhere between its two positions: one policy
for both rods), and ``fitted:PATH`` around a model fitted by ``twin.identify``: PATH is that
tool's report, ``identify.json`` or the report folder holding it; each fitted parameter then
ranges over its value ±3σ (the fit's standard errors, clipped to identify's bounds), the rest as in
``default``. Sample such a box on the fitted model (``--model NAME`` of identify's ``--out``).

The speed loop's time constant τ is the intvelocity servo's kv/kp (its mean delay, see
``eval.reference.PlantParameters``); a drawn τ sets kv = τ·kp at the model's kp, as the
measurements of ``notes/transfer-anchors.md`` did (kv 120…324 N·s/m at kp = 8000).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twin import models
from twin.cli import InputError
from twin.identify.parameters import PARAMETERS, nominal_values

#: How a range's bounds apply to the model's value v: ``factor`` draws v·u, ``shift`` v + u,
#: ``absolute`` u itself.
KINDS = ("factor", "shift", "absolute")
#: The σ multiple of a fitted box's ranges.
FITTED_SIGMAS = 3.0


@dataclass(frozen=True)
class Range:
    """One parameter's range: u uniform in [low, high] (log-uniform with ``log``), applied to
    the model's value as ``kind`` says; ``why`` is where the range comes from."""

    parameter: str
    low: float
    high: float
    kind: str = "factor"
    log: bool = False
    why: str = ""

    def __post_init__(self) -> None:
        if self.parameter not in BOX_PARAMETERS:
            raise ValueError(
                f"unknown box parameter {self.parameter!r}; known: {', '.join(BOX_PARAMETERS)}"
            )
        if self.kind not in KINDS:
            raise ValueError(f"range kind must be one of {KINDS}, got {self.kind!r}")
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low <= self.high):
            raise ValueError(f"range of {self.parameter}: need finite low <= high")
        if self.log and not self.low > 0:
            raise ValueError(f"log-uniform range of {self.parameter}: need low > 0")

    def draw(self, value: float, rng: np.random.Generator) -> float:
        """A value of the parameter for a model where it is ``value``."""
        if self.log:
            u = math.exp(rng.uniform(math.log(self.low), math.log(self.high)))
        else:
            u = rng.uniform(self.low, self.high)
        return self.at(value, u)

    def at(self, value: float, u: float) -> float:
        """The parameter's value for ``u`` (one of the range's numbers, e.g. an end) on a
        model where it is ``value``."""
        return {"factor": value * u, "shift": value + u, "absolute": u}[self.kind]


@dataclass(frozen=True)
class Box:
    """A named set of ranges, one per parameter (the others stay the model's)."""

    name: str
    ranges: tuple[Range, ...]

    def __post_init__(self) -> None:
        names = [r.parameter for r in self.ranges]
        if len(set(names)) != len(names):
            raise ValueError(f"box {self.name!r}: a parameter ranged twice in {names}")

    @property
    def parameters(self) -> tuple[str, ...]:
        return tuple(r.parameter for r in self.ranges)

    def to_dict(self) -> dict:
        return {"name": self.name, "ranges": [vars(r) for r in self.ranges]}


#: The parameters a box may range over.
BOX_PARAMETERS = (
    "rod_length_m",
    "bob_mass_kg",
    "cart_mass_kg",
    "hinge_damping_nms",
    "hinge_friction_nm",
    "servo_time_constant_s",
    "servo_force_limit_n",
    "servo_delay_s",
    "theta_offset_rad",
)


#: The unit of each box parameter.
UNITS = {name: p.unit for name, p in PARAMETERS.items()} | {
    "bob_mass_kg": "kg",
    "cart_mass_kg": "kg",
}


def model_values(model: str | Path) -> dict[str, float]:
    """The box parameters' values in ``model``: identify's, and the bob's and cart's masses."""
    model_spec = models.spec(model)
    masses = {f"{part}_mass_kg": float(model_spec.geom(part).mass) for part in ("bob", "cart")}
    return nominal_values(model) | masses


DEFAULT = Box(
    "default",
    (
        Range(
            "rod_length_m",
            0.95,
            1.05,
            why="the weight is clamped on the rod by hand: ±5 % of l is ±1.5 cm on the long rod",
        ),
        Range(
            "bob_mass_kg",
            0.9,
            1.1,
            why="weight and its clamp are not weighed per unit: ±10 % (SimuRLacra: σ 20 %)",
        ),
        Range(
            "cart_mass_kg",
            0.9,
            1.1,
            why="cart, belt and motor inertia seen at the cart, not measured: ±10 %",
        ),
        Range(
            "hinge_damping_nms",
            0.5,
            3.0,
            log=True,
            why="bearings wear and are greased or not: half to three times the model's "
            "(SimuRLacra: dampings ±25 %, frictions ±50 %; wear only grows them)",
        ),
        Range(
            "hinge_friction_nm",
            0.5,
            3.0,
            log=True,
            why="Coulomb friction of the bearing, as the damping",
        ),
        Range(
            "servo_time_constant_s",
            0.015,
            0.040,
            kind="absolute",
            why="the drive's speed loop is tuned per unit: 15…40 ms around the model's 22.5 ms",
        ),
        Range(
            "servo_force_limit_n",
            15.0,
            25.0,
            kind="absolute",
            why="the drive's current limit, and the belt's slip, give 15 N up to the model's 25 N",
        ),
        Range(
            "servo_delay_s",
            0.0,
            0.015,
            kind="absolute",
            why="the bus and the drive add latency: up to 15 ms, under one control step "
            "(SimuRLacra randomises an action delay of several steps)",
        ),
        Range(
            "theta_offset_rad",
            -0.01,
            0.01,
            kind="shift",
            why="the θ encoder's zero is set by eye with the pole hanging: ±0.01 rad (0.6°)",
        ),
    ),
)

WIDE = Box(
    "wide",
    (
        Range("rod_length_m", 0.9, 1.1, why="twice the default: the weight misplaced"),
        Range("bob_mass_kg", 0.8, 1.2, why="SimuRLacra's σ = 20 % for masses, as bounds"),
        Range("cart_mass_kg", 0.8, 1.2, why="SimuRLacra's σ = 20 % for masses, as bounds"),
        Range("hinge_damping_nms", 0.25, 5.0, log=True, why="a bearing far gone or brand new"),
        Range("hinge_friction_nm", 0.25, 5.0, log=True, why="as the damping"),
        Range(
            "servo_time_constant_s",
            0.010,
            0.060,
            kind="absolute",
            why="a drive tuned far off: 10…60 ms",
        ),
        Range("servo_force_limit_n", 10.0, 25.0, kind="absolute", why="a weak drive: down to 10 N"),
        Range(
            "servo_delay_s",
            0.0,
            0.030,
            kind="absolute",
            why="a loaded bus: up to 1.5 control steps (SimuRLacra: several steps)",
        ),
        Range("theta_offset_rad", -0.03, 0.03, kind="shift", why="a zero set carelessly: ±1.7°"),
    ),
)

_DEFAULT_ROD = next(r for r in DEFAULT.ranges if r.parameter == "rod_length_m")
#: From the short rod's default box to the long rod's [m].
ANY_ROD_LENGTH_M = (
    _DEFAULT_ROD.low * models.ROD_POSITIONS_M[0],
    _DEFAULT_ROD.high * models.ROD_POSITIONS_M[1],
)

ANY_ROD = Box(
    "any_rod",
    (
        Range(
            "rod_length_m",
            *ANY_ROD_LENGTH_M,
            kind="absolute",
            why="one policy for the weight anywhere on the rod: from the short rod's default box "
            "(0.135 m - 5 %) to the long rod's (0.29 m + 5 %)",
        ),
        *(r for r in DEFAULT.ranges if r is not _DEFAULT_ROD),
    ),
)

BOXES = {b.name: b for b in (DEFAULT, WIDE, ANY_ROD)}
FITTED_PREFIX = "fitted:"


def box(name: str) -> Box:
    """A box by name: ``default``, ``wide`` or ``fitted:PATH`` (see the module's doc)."""
    if name.startswith(FITTED_PREFIX):
        return fitted_box(Path(name.removeprefix(FITTED_PREFIX)))
    if name not in BOXES:
        raise InputError(
            f"unknown box {name!r}; known: {', '.join(BOXES)}, or {FITTED_PREFIX}PATH of a "
            "twin.identify report (identify.json or its folder)"
        )
    return BOXES[name]


def fitted_box(report: Path, sigmas: float = FITTED_SIGMAS) -> Box:
    """The box around a fitted model: each parameter ``twin.identify`` fitted within its value
    ±``sigmas``·σ (clipped to identify's bounds), the others as in ``DEFAULT``."""
    path = report / "identify.json" if report.is_dir() else report
    try:
        fit = json.loads(path.read_text())["fit"]
        values, errors = fit["values"], fit["sigmas"]
        fitted = {
            name: Range(
                name,
                max(values[name] - sigmas * errors[name], PARAMETERS[name].lower),
                min(values[name] + sigmas * errors[name], PARAMETERS[name].upper),
                kind="absolute",
                why=f"twin.identify's fit {values[name]:.6g} ± {sigmas:g}σ, σ = {errors[name]:.2g}",
            )
            for name in values
        }
    except (KeyError, TypeError, ValueError) as error:
        raise InputError(
            f"{path} is not a twin.identify report (identify.json with fit values and "
            f"sigmas): {type(error).__name__}: {error}"
        ) from None
    ranges = tuple(fitted.get(r.parameter, r) for r in DEFAULT.ranges)
    return Box(f"{FITTED_PREFIX}{report}", ranges)


def draw(box: Box, model: str | Path, rng: np.random.Generator) -> dict[str, float]:
    """One rig from ``box`` around ``model``: a value per ranged parameter (the box's names)."""
    values = model_values(model)
    return {r.parameter: r.draw(values[r.parameter], rng) for r in box.ranges}


def corner(box: Box, model: str | Path, **ends: str) -> dict[str, float]:
    """The rig at ends of ``box``'s ranges, ``ends`` naming per parameter ``"low"`` or
    ``"high"``; every other parameter the model's (as box values, like ``draw``)."""
    values, ranges = model_values(model), {r.parameter: r for r in box.ranges}
    unknown = set(ends) - set(ranges) or {e for e in ends.values() if e not in ("low", "high")}
    if unknown:
        raise ValueError(f"corner of box {box.name!r}: unknown {sorted(unknown)}")
    return {
        name: ranges[name].at(values[name], getattr(ranges[name], end))
        for name, end in ends.items()
    }


def variant_params(model: str | Path, values: dict[str, float]) -> dict[str, float]:
    """``twin.models.variant`` parameters for a box's values: τ becomes kv = τ·kp."""
    params = {k: v for k, v in values.items() if k != "servo_time_constant_s"}
    if "servo_time_constant_s" in values:
        servo = models.load(model).actuator("cart_servo")
        params["servo_kv"] = values["servo_time_constant_s"] * float(servo.gainprm[0])
    return params


def sample(box: Box, model: str | Path, rng: np.random.Generator) -> dict[str, float]:
    """One rig from ``box`` as ``twin.models.variant`` parameters."""
    return variant_params(model, draw(box, model, rng))

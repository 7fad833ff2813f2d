"""Find, load and vary the rig's MJCF models.

A model is named by the stem of a file in ``models/`` (``long_rod``, ``short_rod``, or one written
by system identification) or given as a path. ``variant`` changes physical parameters through
``mujoco.MjSpec``: the hook for domain randomisation and system identification.
"""

from __future__ import annotations

import math
from pathlib import Path

import mujoco

from twin.cli import InputError
from twin.files import write_text_atomically

MODELS_DIR = Path(__file__).resolve().parent.parent / "models"
#: The model's custom numeric holding the θ encoder's offset [rad]: the encoder reads
#: θ_true + offset. Not a physical property MuJoCo knows; the task's encoders apply it.
THETA_OFFSET_NUMERIC = "theta_offset_rad"
#: The rod's length at the two positions of the weight (models/short_rod.xml, long_rod.xml) [m].
ROD_POSITIONS_M = (0.135, 0.29)
#: Files in ``models/`` that are parts of a model, not models.
_INCLUDED_FILES = {"co3620_rig"}
#: Names every rig model must define: the task, the estimators, the parameters of ``spec``, the
#: reference controller and the recordings' 3D view rely on them (``models/co3620_rig.xml``).
REQUIRED_NAMES = {
    "joint": ("cart_slide", "pole_hinge"),
    "actuator": ("cart_servo",),
    "body": ("cart", "pole"),
    "geom": ("cart", "rod", "bob", "rail", "stop_left", "stop_right"),
}


def known_models() -> list[str]:
    """The model names that ``load`` finds in ``models/``."""
    return sorted(p.stem for p in MODELS_DIR.glob("*.xml") if p.stem not in _INCLUDED_FILES)


def find(model: str | Path) -> Path:
    """The MJCF file of a model given by name or path; a clear error lists the known names."""
    path = Path(model)
    if path.suffix == ".xml" or path.parent != Path("."):
        if not path.exists():
            raise FileNotFoundError(f"model file {str(model)!r} does not exist")
        if path.is_dir() or path.suffix != ".xml":
            raise InputError(f"{str(model)!r} is not an MJCF model: a model is an .xml file")
        return path.resolve()
    if not MODELS_DIR.is_dir():
        raise FileNotFoundError(
            f"the rig models are not at {MODELS_DIR}: install the project from its checkout "
            "with `pip install -e .`, or give the path of an MJCF file"
        )
    candidate = MODELS_DIR / f"{model}.xml"
    if str(model) in _INCLUDED_FILES or not candidate.is_file():
        raise InputError(
            f"unknown model {str(model)!r}; known models: {', '.join(known_models())} "
            "(or give the path of an MJCF file)"
        )
    return candidate


def spec(model: str | Path, **params: float) -> mujoco.MjSpec:
    """The editable ``MjSpec`` of a model, with the physical parameters ``params`` changed.

    Parameters (all optional, SI units): ``rod_length_m`` (effective length l),
    ``bob_mass_kg`` (m_rod), ``cart_mass_kg`` (m_cart), ``hinge_damping_nms`` (viscous bearing
    friction, N·m·s/rad), ``hinge_friction_nm`` (Coulomb bearing friction, N·m),
    ``servo_kp`` (speed-loop integral gain, N/m), ``servo_kv`` (speed-loop damping, N·s/m),
    ``servo_force_limit_n`` (drive force limit, N), ``servo_delay_s`` (latency from the speed
    command to the drive, s: MuJoCo's actuator delay, linearly interpolated between steps),
    ``theta_offset_rad`` (the θ encoder's offset, rad, of either sign: a custom numeric).
    """
    path = find(model)
    path.open("rb").close()  # unreadable: an OSError naming the file, not "malformed"
    try:
        model_spec = mujoco.MjSpec.from_file(str(path))
    except ValueError as error:
        raise InputError(f"malformed MJCF in {path}: {error}") from None
    _check_names(model_spec, path)
    unknown = set(params) - set(_SETTERS)
    if unknown:
        raise InputError(
            f"unknown model parameter(s) {sorted(unknown)}; allowed: {', '.join(_SETTERS)}"
        )
    for name, value in params.items():
        signed = name in _SIGNED_PARAMS
        if not (math.isfinite(value) if signed else value >= 0.0):
            allowed = "a finite number" if signed else "a number >= 0"
            raise InputError(f"model parameter {name} must be {allowed}, got {value!r}")
        _SETTERS[name](model_spec, float(value))
    return model_spec


def variant(model: str | Path, **params: float) -> mujoco.MjModel:
    """The compiled model with the physical parameters ``params`` changed (see ``spec``)."""
    model_spec = spec(model, **params)
    try:
        return model_spec.compile()
    except ValueError as error:
        raise InputError(f"model {str(model)!r} does not compile: {error}") from None


def write_variant(model: str | Path, params: dict[str, float], out: Path, note: str) -> Path:
    """The model with ``params`` changed (see ``spec``) as a standalone MJCF at ``out``, loadable
    like any rig model; ``note`` (where the values came from) goes in as its custom text
    ``origin``. Written atomically, only if it compiles, and checked by loading it back."""
    model_spec = spec(model, **params)
    model_spec.modelname = out.stem
    origin = model_spec.text("origin") or model_spec.add_text()
    origin.name = "origin"
    origin.data = note
    model_spec.compile()
    out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomically(out, model_spec.to_xml())
    load(out)
    return out


def load(model: str | Path) -> mujoco.MjModel:
    """The compiled model, by name or path."""
    return variant(model)


def rod_length_m(model: mujoco.MjModel) -> float:
    """l, the hinge-to-bob length of a compiled model (the bob sits at the rod's end)."""
    return float(model.geom("bob").pos[2])


def theta_offset_rad(model: mujoco.MjModel) -> float:
    """The θ encoder offset a compiled model records (``THETA_OFFSET_NUMERIC``), or 0."""
    index = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, THETA_OFFSET_NUMERIC)
    return float(model.numeric_data[model.numeric_adr[index]]) if index >= 0 else 0.0


def _check_names(model_spec: mujoco.MjSpec, path: Path) -> None:
    missing = {
        kind: [name for name in names if getattr(model_spec, kind)(name) is None]
        for kind, names in REQUIRED_NAMES.items()
    }
    if any(missing.values()):
        lacks = "; ".join(
            f"no {kind} {', '.join(map(repr, names))}" for kind, names in missing.items() if names
        )
        needed = "; ".join(f"{kind} {', '.join(names)}" for kind, names in REQUIRED_NAMES.items())
        raise InputError(
            f"{path} is not a rig model: it has {lacks} (a rig model names the parts of "
            f"models/co3620_rig.xml: {needed})"
        )


def _set_rod_length(model_spec: mujoco.MjSpec, length_m: float) -> None:
    """The rod from the hinge up to ``length_m`` and the bob at its end. A model written
    through MjSpec (``write_variant``) holds the rod as pos and quat, which MuJoCo refuses
    beside a fromto: they are reset, fromto alone places the rod."""
    rod = model_spec.geom("rod")
    rod.fromto = [0.0, 0.0, 0.0, 0.0, 0.0, length_m]
    rod.pos, rod.quat = [0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]
    model_spec.geom("bob").pos = [0.0, 0.0, length_m]


def _set_servo_kp(model_spec: mujoco.MjSpec, kp: float) -> None:
    servo = model_spec.actuator("cart_servo")
    servo.gainprm[0] = kp
    servo.biasprm[1] = -kp


def _set_servo_kv(model_spec: mujoco.MjSpec, kv: float) -> None:
    model_spec.actuator("cart_servo").biasprm[2] = -kv


def _set_hinge_damping(model_spec: mujoco.MjSpec, damping: float) -> None:
    model_spec.joint("pole_hinge").damping[0] = damping


def _set_servo_delay(model_spec: mujoco.MjSpec, delay_s: float) -> None:
    """The command reaches the drive ``delay_s`` late; linear interpolation between the
    buffered samples makes the delay act in proportion also between physics steps. MuJoCo
    reads a delayed command from the steps before: a delay below one physics step acts as one."""
    servo = model_spec.actuator("cart_servo")
    servo.delay = delay_s
    servo.nsample = math.ceil(delay_s / model_spec.option.timestep) + 2 if delay_s > 0 else 0
    servo.interp = 1


def _set_theta_offset(model_spec: mujoco.MjSpec, offset_rad: float) -> None:
    numeric = model_spec.numeric(THETA_OFFSET_NUMERIC) or model_spec.add_numeric()
    numeric.name, numeric.size, numeric.data = THETA_OFFSET_NUMERIC, 1, [offset_rad]


_SETTERS = {
    "rod_length_m": _set_rod_length,
    "bob_mass_kg": lambda s, v: setattr(s.geom("bob"), "mass", v),
    "cart_mass_kg": lambda s, v: setattr(s.geom("cart"), "mass", v),
    "hinge_damping_nms": _set_hinge_damping,
    "hinge_friction_nm": lambda s, v: setattr(s.joint("pole_hinge"), "frictionloss", v),
    "servo_kp": _set_servo_kp,
    "servo_kv": _set_servo_kv,
    "servo_force_limit_n": lambda s, v: setattr(s.actuator("cart_servo"), "forcerange", [-v, v]),
    "servo_delay_s": _set_servo_delay,
    "theta_offset_rad": _set_theta_offset,
}
_SIGNED_PARAMS = {"theta_offset_rad"}

"""CO3620 Twin: a MuJoCo digital twin of the Lucas-Nülle CO3620 inverted-pendulum rig.

``twin.make_env``, ``twin.make_physics``, ``twin.ControlConfig``, ``twin.SwingUp`` and
``twin.RigPhysics`` are loaded when first used: importing a part of the twin that needs no
simulator (the CAN protocol, the excitation that runs beside a real DSP) loads neither MuJoCo
nor dm_control's suite (which brings scipy).
"""

from __future__ import annotations

import importlib
import os

os.environ.setdefault("MUJOCO_GL", "disable")  # viewer-free: no display is needed or looked for

#: Where each name of the package's interface is defined.
_INTERFACE = {
    "ControlConfig": "twin.config",
    "SwingUp": "twin.task",
    "RigPhysics": "twin.physics",
    "make_env": "twin.environment",
    "make_physics": "twin.environment",
}

__all__ = list(_INTERFACE)


def __getattr__(name: str):
    if name in _INTERFACE:
        return getattr(importlib.import_module(_INTERFACE[name]), name)
    raise AttributeError(f"module 'twin' has no attribute {name!r}")

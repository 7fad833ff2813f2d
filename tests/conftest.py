"""Tests run viewer-free: no display is needed or looked for."""

import os

os.environ.setdefault("MUJOCO_GL", "disable")

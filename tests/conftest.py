"""Tests run viewer-free: no display is needed or looked for."""

import os

import pytest

os.environ.setdefault("MUJOCO_GL", "disable")


@pytest.fixture(scope="session")
def local_ray():
    """Ray on this machine for the tests that scale out: two CPUs, no dashboard (the tune
    extra is part of the test install: its absence fails these tests)."""
    import ray

    ray.init(num_cpus=2, include_dashboard=False)
    yield ray
    ray.shutdown()

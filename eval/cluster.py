"""Ray for the tools that scale out (``eval.study --backend ray``, ``eval.tune``).

Without an address Ray starts on this machine with one worker per core; ``--address auto``
joins the cluster this machine is part of (``ray start --head`` on one machine, ``ray start
--address HEAD:6379`` on the others), ``--address HOST:PORT`` a cluster's head. Every machine
needs the project installed (``pip install -e ".[tune]"``). Ray is the ``tune`` extra: without
it these options are a one-line error saying how to install it.
"""

from __future__ import annotations

import contextlib
import importlib
import sys
from collections.abc import Callable, Iterator, Sequence
from types import ModuleType

from tqdm import tqdm

from twin.cli import InputError

INSTALL = 'pip install -e ".[tune]"'


def ray_module() -> ModuleType:
    """The ``ray`` package; InputError saying how to install it if it is not."""
    try:
        import ray
    except ImportError:
        raise InputError(f"Ray is not installed; it comes with the tune extra: {INSTALL}") from None
    return ray


@contextlib.contextmanager
def connected(address: str | None) -> Iterator[ModuleType]:
    """Ray, connected to the cluster at ``address`` or started on this machine (None); a
    connection made before (by a test, a notebook) is used as it stands. What this connects
    it disconnects at the end."""
    ray = ray_module()
    if ray.is_initialized():
        yield ray
        return
    try:
        if address is None:
            ray.init(include_dashboard=False)
        else:
            ray.init(address=address)
    except ConnectionError as error:
        raise InputError(f"no Ray cluster at --address {address}: {error}") from None
    try:
        yield ray
    finally:
        ray.shutdown()


def cores(ray: ModuleType) -> int:
    """The CPUs of the cluster Ray is connected to: how many one-core tasks run at once."""
    return max(1, int(ray.cluster_resources().get("CPU", 1)))


def importable(obj):
    """``obj`` (a function, a class) as an attribute of its module by name even when that
    module runs as ``python -m`` (``__main__``): Ray then ships it by name, not by value."""
    spec = getattr(sys.modules["__main__"], "__spec__", None)
    if obj.__module__ != "__main__" or spec is None:
        return obj
    return getattr(importlib.import_module(spec.name), obj.__qualname__)


def run_all(ray: ModuleType, function: Callable, jobs: Sequence[tuple], unit: str = "job") -> list:
    """``function(*job)`` for every job as a Ray task of one core, with a progress bar; the
    results in the jobs' order (a job's error is raised here)."""
    remote = ray.remote(num_cpus=1)(importable(function))
    results = [remote.remote(*job) for job in jobs]
    pending = list(results)
    with tqdm(total=len(results), unit=unit) as bar:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            ray.get(done)
            bar.update(len(done))
    return ray.get(results)

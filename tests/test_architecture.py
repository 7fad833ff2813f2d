"""The project's data flow: model → physics → task → environment → agent; eval reads them.

No module of ``twin`` imports ``eval``; ``agents`` imports neither ``twin``, ``eval`` nor
MuJoCo (agents are independent of the simulator). Module by module: ``twin.can`` does not
import the training CLI ``twin.train`` (it builds on the loop, ``twin.trainer``).
"""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FORBIDDEN = {"twin": {"eval"}, "agents": {"twin", "eval", "mujoco", "dm_control"}}
#: A module, or every module of a package, and the modules it must not import (nor theirs).
FORBIDDEN_MODULES = {"twin.can": {"twin.train"}}


def imported_modules(path: Path) -> set[str]:
    """The dotted modules a file imports (absolute imports, anywhere in the file); ``from a
    import b`` counts as ``a`` and ``a.b``, for b may be a module."""
    modules = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            modules |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            modules |= {node.module, *(f"{node.module}.{alias.name}" for alias in node.names)}
    return modules


def imported_packages(path: Path) -> set[str]:
    """The top-level packages a module imports."""
    return {module.partition(".")[0] for module in imported_modules(path)}


def within(module: str, package: str) -> bool:
    return module == package or module.startswith(f"{package}.")


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_imports_flow_one_way(package):
    modules = sorted((ROOT / package).rglob("*.py"))
    assert modules
    wrong = {
        str(path.relative_to(ROOT)): sorted(imported_packages(path) & FORBIDDEN[package])
        for path in modules
    }
    assert {path: names for path, names in wrong.items() if names} == {}


@pytest.mark.parametrize("owner", sorted(FORBIDDEN_MODULES))
def test_modules_do_not_import_what_they_must_not(owner):
    files = {
        ".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__"): path
        for path in sorted(ROOT.joinpath(*owner.split(".")).rglob("*.py"))
    }
    assert files
    wrong = {
        module: sorted(
            imported
            for imported in imported_modules(path)
            if any(within(imported, forbidden) for forbidden in FORBIDDEN_MODULES[owner])
        )
        for module, path in files.items()
        if within(module, owner)
    }
    assert {module: names for module, names in wrong.items() if names} == {}


def test_the_check_sees_imports(tmp_path):
    module = tmp_path / "m.py"
    module.write_text("import os\nfrom eval.replay import x\ndef f():\n    import mujoco.viewer\n")
    assert imported_packages(module) == {"os", "eval", "mujoco"}
    module.write_text("def f():\n    from twin import train\n")
    assert any(within(m, "twin.train") for m in imported_modules(module))
    assert not within("twin.trainer", "twin.train")


#: What runs beside a real DSP, and what it must not load, directly or through what it imports.
LIGHT = {"twin.can.excite": ("scipy", "matplotlib", "twin.identify", "torch", "mujoco", "rerun")}


@pytest.mark.parametrize("module", sorted(LIGHT))
def test_what_runs_beside_a_real_dsp_stays_light(module):
    heavy = set(LIGHT[module])
    code = f"import sys, {module}; print(*sorted(set(sys.modules) & {heavy!r}))"
    loaded = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True
    )
    assert loaded.stdout.split() == []

"""The project's data flow: model → physics → task → environment → agent; eval reads them.

No module of ``twin`` imports ``eval``; ``agents`` imports neither ``twin``, ``eval`` nor
MuJoCo (agents are independent of the simulator).
"""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FORBIDDEN = {"twin": {"eval"}, "agents": {"twin", "eval", "mujoco", "dm_control"}}


def imported_packages(path: Path) -> set[str]:
    """The top-level packages a module imports (absolute imports, anywhere in the file)."""
    packages = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            packages |= {alias.name.partition(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            packages.add(node.module.partition(".")[0])
    return packages


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_imports_flow_one_way(package):
    modules = sorted((ROOT / package).rglob("*.py"))
    assert modules
    wrong = {
        str(path.relative_to(ROOT)): sorted(imported_packages(path) & FORBIDDEN[package])
        for path in modules
    }
    assert {path: names for path, names in wrong.items() if names} == {}


def test_the_check_sees_imports(tmp_path):
    module = tmp_path / "m.py"
    module.write_text("import os\nfrom eval.replay import x\ndef f():\n    import mujoco.viewer\n")
    assert imported_packages(module) == {"os", "eval", "mujoco"}


#: What runs beside a real DSP, and what it must not load, directly or through what it imports.
LIGHT = {"twin.can.excite": ("scipy", "matplotlib", "twin.identify")}


@pytest.mark.parametrize("module", sorted(LIGHT))
def test_what_runs_beside_a_real_dsp_stays_light(module):
    heavy = set(LIGHT[module])
    code = f"import sys, {module}; print(*sorted(set(sys.modules) & {heavy!r}))"
    loaded = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True
    )
    assert loaded.stdout.split() == []

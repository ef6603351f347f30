"""The co-simulation package knows no vehicle.

Every module of :mod:`cosim` is imported in a fresh interpreter in which the
vehicle's packages cannot be imported (a meta-path finder refuses them), and
a two-FMU system -- two instances of the fault test double, no vehicle
FMU -- is written as an SSP file and run through :class:`cosim.master.Master`
there, against the closed form of its chained integrators.  The code of
``cosim`` (its docstrings aside) names none of the vehicle's instances or
FMUs.
"""

from __future__ import annotations

import ast
import json
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest

import cosim
from fmu_build.packaging import build_fmu
from track_cosim.vehicle import SYSTEMS

ROOT = Path(__file__).resolve().parents[1]
VEHICLE_PACKAGES = ("track_fmu", "vehicle_fmus", "track_cosim")
STEP = 0.01

IN_A_CLEAN_PROCESS = r'''
import importlib, json, pkgutil, sys

BLOCKED = ("track_fmu", "vehicle_fmus", "track_cosim")


class Refuse:
    """Refuse to import the vehicle's packages (and say who asked)."""

    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] in BLOCKED:
            raise ImportError(f"{name} imported in the co-simulation layer")
        return None


sys.meta_path.insert(0, Refuse())
import cosim

modules = [f"cosim.{m.name}" for m in pkgutil.iter_modules(cosim.__path__)]
for name in modules:
    importlib.import_module(name)

from pathlib import Path

from cosim.master import CosimulationError, Master
from cosim.ssp import write_ssp
from cosim.system import Connection, System

fmu, work, step = Path(sys.argv[1]), Path(sys.argv[2]), float(sys.argv[3])
ssp = write_ssp(work / "Chain.ssp", {"FaultInjector": fmu}, "Chain",
                System({"first": "FaultInjector", "second": "FaultInjector"},
                       [Connection("first", "y", "second", "u")]))
never = {"first.fail_time": 1e9, "second.fail_time": 1e9}
with Master(ssp, start_values={**never, "first.u": 1.0}) as master:
    result = master.run(0.5, step)
try:
    with Master(ssp, start_values={**never, "second.fail_time": 0.2}, inputs={"first.u": lambda t: 1.0}) as master:
        master.run(0.5, step)
    failure = None
except CosimulationError as error:
    failure = {"message": str(error), "rows": len(error.result.rows)}
print(json.dumps({"modules": modules, "columns": result.columns, "rows": result.rows.tolist(),
                  "failure": failure,
                  "vehicle": sorted(m for m in sys.modules if m.partition(".")[0] in BLOCKED)}))
'''


@pytest.fixture(scope="module")
def fault_fmu(tmp_path_factory):
    return build_fmu("fault_fmu.slave:FaultInjectorSlave", "FaultInjector",
                     [ROOT / "tests" / "fault_fmu", ROOT / "fmu_kit"], tmp_path_factory.mktemp("fault"))


def test_every_cosim_module_imports_and_runs_a_system_without_the_vehicle_packages(fault_fmu, tmp_path):
    done = subprocess.run([sys.executable, "-c", IN_A_CLEAN_PROCESS, str(fault_fmu), str(tmp_path), str(STEP)],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout.splitlines()[-1])
    assert set(report["modules"]) == {f"cosim.{m.name}" for m in pkgutil.iter_modules(cosim.__path__)}
    assert {"cosim.master", "cosim.schedule", "cosim.results", "cosim.host", "cosim.ssp"} <= set(report["modules"])
    assert report["vehicle"] == []
    # first integrates u = 1: y = t; second integrates first.y held over each step: y(t_n) = h^2 n (n - 1) / 2
    columns, rows = report["columns"], report["rows"]
    assert len(rows) == 51
    for row in rows:
        t = row[0]
        n = round(t / STEP)
        assert row[columns.index("first.y")] == pytest.approx(t, abs=1e-12)
        assert row[columns.index("second.y")] == pytest.approx(STEP ** 2 * n * (n - 1) / 2, abs=1e-12)
        assert row[columns.index("second.t")] == pytest.approx(t, abs=1e-12)
    failure = report["failure"]
    assert failure is not None and "instance second: fmi2DoStep failed at t = 0.2 s" in failure["message"]
    assert failure["rows"] == 21  # t = 0 to 0.2 s, recorded before the failing step


def _code_names(tree: ast.AST) -> set[str]:
    """Identifiers, imported modules and string constants of ``tree``, docstrings (bare strings) aside."""
    bare = {id(node.value) for node in ast.walk(tree) if isinstance(node, ast.Expr)
            and isinstance(node.value, ast.Constant) and isinstance(node.value.value, str)}
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Name):
            found.add(node.id)
        elif isinstance(node, ast.Attribute):
            found.add(node.attr)
        elif isinstance(node, (ast.FunctionDef, ast.ClassDef, ast.arg)):
            found.add(node.name if not isinstance(node, ast.arg) else node.arg)
        elif isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            found.add(node.module or "")
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in bare:
            found.add(node.value)
    return found


def test_no_cosim_module_names_a_vehicle_instance_fmu_or_package_in_its_code():
    instances = {name for system in SYSTEMS.values() for name in system.instances}
    identifiers = {identifier for system in SYSTEMS.values() for identifier in system.instances.values()}
    forbidden = instances | identifiers | set(VEHICLE_PACKAGES)
    assert {"chassis", "track_left", "track_right", "TrackModule"} <= forbidden
    for path in sorted(Path(cosim.__file__).parent.glob("*.py")):
        names = _code_names(ast.parse(path.read_text(), str(path)))
        mentioned = {word for word in forbidden for name in names if word in name}
        assert not mentioned, f"{path.name} names {sorted(mentioned)}"

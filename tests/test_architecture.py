"""Each package imports only the layers below it (docs/architecture.md).

Every import statement of every module is read with ``ast`` (module level
and inside functions alike), resolved to the project package it names, and
checked against the layer order.  Third-party and standard-library imports
are free, except where a layer must stay light: the physics modules import
the standard library only when they run (an import under ``if TYPE_CHECKING:``
names a type for mypy and mypyc and never runs), and the runtime kit nothing
of the build tools.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest
from sources import installed_packages

ROOT = Path(__file__).resolve().parents[1]

MAY_IMPORT = {
    "fmu_kit": set(),
    "fmu_build": {"fmu_kit"},
    "track_fmu": {"fmu_kit"},
    "vehicle_fmus": {"fmu_kit"},
    "cosim": set(),
    "track_cosim": {"fmu_kit", "fmu_build", "track_fmu", "vehicle_fmus", "cosim"},
    "cosim_bench": {"fmu_kit", "fmu_build", "track_fmu", "vehicle_fmus", "cosim", "track_cosim"},
}
"""Package -> the project packages it may import (besides itself)."""

PHYSICS = ("track_fmu/track.py", "track_fmu/friction.py", "track_fmu/load_distribution.py", "track_fmu/drive.py",
           "vehicle_fmus/chassis.py", "vehicle_fmus/cletrac.py", "vehicle_fmus/driver.py")
"""The physics modules: the standard library only (they run compiled inside the FMUs and in the solver)."""


def imported_modules(source: str, module: tuple[str, ...], run_time: bool = False) -> set[str]:
    """Absolute names of every module the source of ``module`` (its dotted parts) imports.

    A package's ``__init__`` counts as a module of the package (its last part
    ``__init__``), so ``from .x import`` resolves the same way in both.  With
    ``run_time`` the imports under ``if TYPE_CHECKING:`` are left out.
    """
    names = set()
    pending: list[ast.AST] = [ast.parse(source)]
    while pending:
        node = pending.pop()
        if run_time and isinstance(node, ast.If) and _is_type_checking(node.test):
            pending.extend(node.orelse)
            continue
        pending.extend(ast.iter_child_nodes(node))
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module[:len(module) - node.level]
                names.add(".".join(base + ((node.module,) if node.module else ())))
            else:
                names.add(node.module)
    return names


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING"
            or isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _modules(package: str) -> list[Path]:
    return sorted(p for p in (ROOT / package).rglob("*.py") if "__pycache__" not in p.parts)


def _imports(path: Path, run_time: bool = False) -> set[str]:
    return imported_modules(path.read_text(), path.relative_to(ROOT).with_suffix("").parts, run_time)


def test_every_package_has_a_layer():
    assert set(installed_packages()) | {"cosim_bench"} == set(MAY_IMPORT)


@pytest.mark.parametrize("package", sorted(MAY_IMPORT))
def test_a_package_imports_only_the_layers_below_it(package):
    project = set(MAY_IMPORT)
    wrong = []
    for path in _modules(package):
        for name in _imports(path):
            top = name.partition(".")[0]
            if top in project and top != package and top not in MAY_IMPORT[package]:
                wrong.append(f"{path.relative_to(ROOT)} imports {name}")
    assert not wrong, "\n".join(wrong)


@pytest.mark.parametrize("module", PHYSICS)
def test_the_physics_imports_the_standard_library_only(module):
    package = module.partition("/")[0]
    outside = {name for name in _imports(ROOT / module, run_time=True)
               if name.partition(".")[0] != package and name.partition(".")[0] not in sys.stdlib_module_names}
    assert not outside, f"{module} imports {sorted(outside)}"


def test_the_layer_check_sees_relative_and_late_imports():
    """The reader resolves relative imports and sees imports inside functions (else the check could not fail)."""
    source = ("from .system import Connection\n"
              "def f():\n    from ..track_cosim import vehicle\n    import vehicle_fmus.chassis\n")
    assert imported_modules(source, ("cosim", "master")) == {"cosim.system", "track_cosim", "vehicle_fmus.chassis"}
    assert imported_modules("from . import ssp\n", ("cosim", "__init__")) == {"cosim"}


def test_imports_under_type_checking_do_not_run():
    """Left out of what a module imports when it runs, and only there (else the physics check could not fail)."""
    source = ("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from mypy_extensions import i64\n"
              "else:\n    import json\nif typing.TYPE_CHECKING:\n    import numpy\n")
    assert imported_modules(source, ("m",), run_time=True) == {"typing", "json"}
    assert imported_modules(source, ("m",)) == {"typing", "json", "mypy_extensions", "numpy"}

"""The compiled physics (mypyc, ``setup.py``) is the interpreted physics, only faster.

mypyc compiles the physics modules from their unchanged Python source; the
installed project imports the compiled modules, and the FMUs bundle them.
These tests check that this install really runs compiled code, that no
compiled module is older than its source (an edited module that was not
recompiled would silently run the old code), that the FMUs carry the
physics they bundle compiled under their private module names
(:mod:`fmu_build.compiling`) and really run it, and that compiled and
interpreted code give bit-identical results on the force law, the belt step
and a whole vehicle run.
"""

from __future__ import annotations

import importlib
import importlib.machinery
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from sources import copy_sources

import build
from fmu_build.packaging import plan_bundle
from physics_trace import PHYSICS_MODULES

ROOT = Path(__file__).resolve().parents[1]
SUFFIX = importlib.machinery.EXTENSION_SUFFIXES[0]
PURE_PYTHON = os.environ.get("TRACKED_VEHICLE_PURE_PYTHON") == "1"
needs_compiled = pytest.mark.skipif(PURE_PYTHON, reason="TRACKED_VEHICLE_PURE_PYTHON=1: installed uncompiled")


def _source(module: str) -> Path:
    return ROOT / (module.replace(".", "/") + ".py")


@needs_compiled
@pytest.mark.parametrize("module", PHYSICS_MODULES)
def test_the_physics_modules_are_imported_compiled(module):
    imported = importlib.import_module(module)
    assert str(imported.__file__).endswith(SUFFIX), (
        f"{module} was imported from {imported.__file__}, not compiled: install the project with "
        "scripts/setup.sh (pip install -e .), which compiles it")


@pytest.mark.parametrize("module", PHYSICS_MODULES)
def test_no_compiled_module_is_older_than_its_source(module):
    source = _source(module)
    compiled = source.with_name(source.stem + SUFFIX)
    if compiled.exists():
        assert compiled.stat().st_mtime >= source.stat().st_mtime, (
            f"{source.relative_to(ROOT)} changed after it was compiled: Python would run the old compiled "
            "code; run scripts/setup.sh (pip install -e .) to recompile")


def test_every_compiled_module_is_listed_here():
    import setup  # the project's setup.py (tests/conftest.py puts the root on sys.path)

    listed = {path.removesuffix(".py").replace("/", ".") for paths in setup.COMPILED.values()
              for path in paths}
    assert listed == set(PHYSICS_MODULES)


def _plans():
    return {identifier: plan_bundle(shell, identifier, [ROOT / p for p in packages], build.COMPILED)
            for identifier, shell, packages in build.FMUS}


@needs_compiled
def test_the_fmus_bundle_their_physics_compiled_under_private_names_with_their_library(built_fmus):
    for identifier, plan in _plans().items():
        bundled = [module for module in PHYSICS_MODULES if module in plan.modules]
        assert bundled, f"{identifier} bundles no physics module"
        assert set(plan.compiled) == set(bundled)
        with zipfile.ZipFile(built_fmus[identifier]) as fmu:
            names = set(fmu.namelist())
        for module in bundled:
            source = f"resources/{plan.resource(module)}"
            assert source.removesuffix(".py") + SUFFIX in names, f"{identifier} lacks compiled {module}"
            assert source in names, f"{identifier} lacks the source of {module}"
        libraries = {f"resources/{plan.renames[module.partition('.')[0]]}__mypyc{SUFFIX}" for module in bundled}
        assert libraries <= names, f"{identifier} lacks its native library"


@needs_compiled
def test_the_fmus_run_their_compiled_physics(built_fmus):
    plans = _plans()
    done = subprocess.run([sys.executable, str(ROOT / "tests" / "fmu_probe.py"),
                           *(str(built_fmus[identifier]) for identifier in plans)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    for (identifier, plan), run in zip(plans.items(), json.loads(done.stdout)):
        assert "error" not in run, run
        assert set(run["extensions"]) >= {plan.private(module) for module in plan.compiled}, identifier


def _trace(root: Path, ssp: Path) -> dict:
    done = subprocess.run([sys.executable, str(ROOT / "tests" / "physics_trace.py"), str(root), str(ssp)],
                          cwd=root, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


@needs_compiled
def test_compiled_and_interpreted_physics_give_identical_results(built_fmus, tmp_path):
    interpreted = tmp_path / "interpreted"
    copy_sources(interpreted, extra=("cosim_bench",))
    ssp = built_fmus["TrackedVehicle"]

    fast, slow = _trace(ROOT, ssp), _trace(interpreted, ssp)

    assert all(fast["compiled"].values()), fast["compiled"]
    assert not any(slow["compiled"].values()), slow["compiled"]
    assert len(fast["trace"]) == len(slow["trace"]) > 1000
    differing = [(k, a, b) for k, (a, b) in enumerate(zip(fast["trace"], slow["trace"])) if a != b]
    assert not differing, f"{len(differing)} values differ, the first: {differing[:3]}"

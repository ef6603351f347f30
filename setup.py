"""Compile the physics modules with mypyc (the same Python source, typed by its annotations).

Everything else is in pyproject.toml.  The modules listed in
:data:`COMPILED` are plain Python; mypyc turns each into a C extension that
Python imports in its place, and the FMU packaging bundles those extensions
(:mod:`fmu_kit.packaging`).  The source stays the one implementation: without
a compiler, or with ``TRACKED_VEHICLE_PURE_PYTHON=1``, the package installs
and runs as plain Python, and ``tests/test_compiled.py`` checks that both
give bit-identical results.
"""

import os

from setuptools import setup

COMPILED = {
    # group (native library <group>__mypyc): its modules, one package per group so
    # that each FMU bundles only the library of the package it ships
    "track_fmu": ["track_fmu/load_distribution.py", "track_fmu/friction.py", "track_fmu/track.py",
                  "track_fmu/drive.py"],
    "vehicle_fmus": ["vehicle_fmus/chassis.py", "vehicle_fmus/cletrac.py", "vehicle_fmus/driver.py"],
}


def compiled_extensions():
    if os.environ.get("TRACKED_VEHICLE_PURE_PYTHON") == "1":
        return []
    from mypyc.build import mypycify

    return mypycify([path for paths in COMPILED.values() for path in paths], opt_level="3",
                    separate=[(paths, group) for group, paths in COMPILED.items()])


if __name__ == "__main__":  # setuptools runs this file as __main__; tests import COMPILED
    # force: recompile on every install, so no compiled module is ever older than its source
    # (tests/test_compiled.py checks that), even where the generated C did not change
    setup(ext_modules=compiled_extensions(), options={"build_ext": {"force": True}})

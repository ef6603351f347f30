"""Compile the physics modules with mypyc (the same Python source, typed by its annotations).

Everything else is in pyproject.toml.  The modules listed in
:data:`COMPILED` (``track_cosim.building.COMPILED_SOURCES``, the one list)
are plain Python; mypyc turns each into a C extension that Python imports
in its place, and every FMU bundles them compiled under its own names
(:mod:`fmu_build.compiling`).  The source stays the one implementation: without
a compiler, or with ``TRACKED_VEHICLE_PURE_PYTHON=1``, the package installs
and runs as plain Python, and ``tests/test_compiled.py`` checks that both
give bit-identical results.
"""

import os
import sys

from setuptools import setup

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
# the one list, which the FMU build uses too; track_cosim.building imports only the standard library
from track_cosim.building import COMPILED_SOURCES as COMPILED  # noqa: E402
# the switch and the optimisation level the FMU build uses too (standard library only at import)
from fmu_build.compiling import OPT_LEVEL, pure_python  # noqa: E402


def compiled_extensions():
    if pure_python():
        return []
    from mypyc.build import mypycify

    return mypycify([path for paths in COMPILED.values() for path in paths], opt_level=OPT_LEVEL,
                    separate=[(paths, group) for group, paths in COMPILED.items()])


if __name__ == "__main__":  # setuptools runs this file as __main__; tests import COMPILED
    # force: recompile on every install, so no compiled module is ever older than its source
    # (tests/test_compiled.py checks that), even where the generated C did not change
    setup(ext_modules=compiled_extensions(), options={"build_ext": {"force": True}})

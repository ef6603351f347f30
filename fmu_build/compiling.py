"""Compile an FMU's staged physics modules with mypyc, cached by their source.

mypyc bakes each module's full name into the extension it writes (its
``PyInit_`` symbol, and the group library ``<group>__mypyc`` the extension
calls into), so the extensions the installed project carries (``setup.py``)
cannot be imported under the private names an FMU gives its packages
(:mod:`fmu_build.renaming`).  :func:`compile_staged` therefore compiles the
renamed sources of an FMU: ``mypycify`` and setuptools' ``build_ext
--inplace`` in a child Python, in a temporary folder, one mypyc group (one
native library) per package as in ``setup.py``.

The compiled files are cached under
``$XDG_CACHE_HOME/fmu_kit/mypyc/<key>`` (``~/.cache`` without
``XDG_CACHE_HOME``), the key a hash of every staged source, the groups, the
Python (version, ABI suffix), the mypy version, the optimisation level and
the linker arguments (:data:`LINK_ARGS`), so rebuilding from
identical sources only copies them.  A cache entry is written in a temporary
folder beside it and renamed into place, so concurrent builds never see half
of one.
"""

from __future__ import annotations

import hashlib
import importlib.machinery
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Mapping, Sequence

__all__ = ["LINK_ARGS", "OPT_LEVEL", "PURE_PYTHON_VARIABLE", "pure_python", "compile_staged"]

OPT_LEVEL = "3"
"""mypyc's optimisation level, here and in ``setup.py``."""

LINK_ARGS = ["-s"]
"""Extra linker arguments of every FMU extension: ``-s`` leaves out the symbol table and the debugging
information (the dynamic symbols Python imports stay), which would double the size of the group library."""

PURE_PYTHON_VARIABLE = "TRACKED_VEHICLE_PURE_PYTHON"
"""Set to ``1``, the project installs and the FMUs are built without compiled modules."""

_BUILD_SCRIPT = """\
import json, sys
from mypyc.build import mypycify
from setuptools import setup
groups = json.loads(sys.argv[1])
extensions = mypycify([p for paths in groups.values() for p in paths], opt_level=sys.argv[2],
                      separate=[(paths, group) for group, paths in groups.items()])
for extension in extensions:
    extension.extra_link_args += json.loads(sys.argv[3])
setup(name="fmu_kit_compiled", script_args=["build_ext", "--inplace"], ext_modules=extensions)
"""


def pure_python() -> bool:
    """True if :data:`PURE_PYTHON_VARIABLE` is ``1``: no module is compiled."""
    return os.environ.get(PURE_PYTHON_VARIABLE) == "1"


def _cache_root() -> Path:
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "fmu_kit" / "mypyc"


def _cache_key(staging: Path, groups: Mapping[str, Sequence[str]]) -> str:
    import mypy.version

    digest = hashlib.sha256(json.dumps({
        "groups": {group: list(paths) for group, paths in sorted(groups.items())},
        "python": sys.version, "suffix": importlib.machinery.EXTENSION_SUFFIXES[0],
        "mypy": mypy.version.__version__, "opt_level": OPT_LEVEL, "link": LINK_ARGS}, sort_keys=True).encode())
    for source in sorted(staging.rglob("*.py")):
        digest.update(b"\0" + source.relative_to(staging).as_posix().encode() + b"\0" + source.read_bytes())
    return digest.hexdigest()[:32]


def compile_staged(staging: Path, groups: Mapping[str, Sequence[str]]) -> list[Path]:
    """Compile the staged modules of ``groups`` in place; returns the files added to ``staging``.

    ``groups`` maps each mypyc group name (its native library becomes the
    top-level module ``<group>__mypyc``) to the paths, relative to
    ``staging``, of the ``.py`` files it compiles.  Each module's extension
    lands beside its source and each group's library at the top of
    ``staging``, as Python imports them with ``staging`` on ``sys.path``.

    Raises:
        RuntimeError: mypyc or the C compiler failed; the message holds
            their output.
    """
    cached = _cache_root() / _cache_key(staging, groups)
    if not cached.is_dir():
        _compile_into_cache(staging, groups, cached)
    added = []
    for compiled in sorted(p for p in cached.rglob("*") if p.is_file()):
        target = staging / compiled.relative_to(cached)
        shutil.copy2(compiled, target)
        added.append(target)
    return added


def _compile_into_cache(staging: Path, groups: Mapping[str, Sequence[str]], cached: Path) -> None:
    """Run mypyc on a copy of ``staging`` and store the extensions it writes as the cache entry ``cached``."""
    suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
    cached.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="fmu_kit_mypyc_") as tmp:
        work = Path(tmp) / "src"
        shutil.copytree(staging, work, ignore=shutil.ignore_patterns("__pycache__", f"*{suffix}"))
        done = subprocess.run([sys.executable, "-c", _BUILD_SCRIPT, json.dumps(dict(groups)), OPT_LEVEL,
                               json.dumps(LINK_ARGS)],
                              cwd=work, capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"mypyc failed (exit code {done.returncode}) compiling "
                               f"{', '.join(p for paths in groups.values() for p in paths)}:\n"
                               f"{done.stdout[-4000:]}\n{done.stderr[-4000:]}")
        entry = Path(tempfile.mkdtemp(prefix=f".{cached.name}-", dir=cached.parent))
        try:
            for compiled in work.rglob(f"*{suffix}"):
                relative = compiled.relative_to(work)
                if relative.parts[0] != "build":
                    (entry / relative).parent.mkdir(parents=True, exist_ok=True)
                    shutil.copy2(compiled, entry / relative)
            expected = [f"{group}__mypyc{suffix}" for group in groups] + [
                path.removesuffix(".py") + suffix for paths in groups.values() for path in paths]
            missing = [name for name in expected if not (entry / name).is_file()]
            if missing:
                raise RuntimeError(f"mypyc wrote no {', '.join(missing)}:\n{done.stdout[-4000:]}")
            try:
                entry.rename(cached)
            except OSError:
                if not cached.is_dir():  # not a concurrent build that stored the same entry first
                    raise
        finally:
            shutil.rmtree(entry, ignore_errors=True)

"""A copy of the project's sources, for the tests that build or install from a clean tree."""

from __future__ import annotations

import shutil
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = ("pyproject.toml", "setup.py", "build.py", "README.md")


def installed_packages() -> tuple[str, ...]:
    """The top-level packages ``pip install`` installs, as pyproject.toml lists them."""
    listed = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]
    return tuple(dict.fromkeys(name.partition(".")[0] for name in listed))


def copy_sources(destination: Path, extra: tuple[str, ...] = ()) -> Path:
    """Copy the installed packages, ``extra`` packages of the clone and the build scripts to ``destination``.

    Compiled modules and caches are left behind: the copy holds sources only.
    """
    for package in installed_packages() + extra:
        shutil.copytree(ROOT / package, destination / package,
                        ignore=shutil.ignore_patterns("__pycache__", "*.so", "*.pyc"))
    for script in SCRIPTS:
        shutil.copy2(ROOT / script, destination / script)
    return destination

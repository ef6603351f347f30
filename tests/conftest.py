"""Shared fixtures: the project's FMUs, built once per test session from the current sources."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import build  # noqa: E402  (the project's build.py)

from fmu_build import shim  # noqa: E402
from cosim.host import FmuFile  # noqa: E402


@pytest.fixture(scope="session")
def built_fmus(tmp_path_factory) -> dict[str, Path]:
    """Every FMU of build.py, built into a temporary folder: {model identifier: path}."""
    dest = tmp_path_factory.mktemp("dist")
    return {path.stem: path for path in build.build_all(dest)}


@pytest.fixture(scope="session")
def fmu_files(built_fmus):
    """Every built FMU, extracted once: {model identifier: FmuFile}."""
    files = {name: FmuFile(path) for name, path in built_fmus.items() if path.suffix == ".fmu"}
    yield files
    for fmu in files.values():
        fmu.close()


@pytest.fixture(scope="session")
def track_fmu(fmu_files):
    """The extracted TrackModule FMU."""
    return fmu_files["TrackModule"]


class _Made(dict):
    """A dict that makes the value of a key on its first look-up: ``make(key)``."""

    def __init__(self, make):
        super().__init__()
        self._make = make

    def __missing__(self, key):
        value = self[key] = self._make(key)
        return value


@pytest.fixture(scope="session")
def extracted(built_fmus, tmp_path_factory) -> dict[str, tuple[Path, str]]:
    """``extracted[identifier]``: that built FMU extracted into a folder of its own, once: (folder, guid)."""
    def extract(identifier: str) -> tuple[Path, str]:
        with FmuFile(built_fmus[identifier]) as fmu:
            folder = tmp_path_factory.mktemp(identifier) / identifier
            shutil.copytree(fmu.unzip_dir, folder)
            return folder, fmu.model_description.guid

    return _Made(extract)


@pytest.fixture(scope="session")
def hosts(compile_c_host) -> dict[str, Path]:
    """``hosts[name]``: the C host ``tests/c_host_fmus/<name>_host.c`` (``fmu``, ``threads``, ``process``, ...),
    compiled once (with libpthread)."""
    return _Made(lambda name: compile_c_host(ROOT / "tests" / "c_host_fmus" / f"{name}_host.c", "-lpthread"))


@pytest.fixture
def instantiate():
    """``instantiate(fmu, name, **start_values)``: an instance of an FmuFile, freed after the test."""
    created = []

    def make(fmu, name, **start_values):
        instance = fmu.instantiate(name, start_values)
        created.append(instance)
        return instance

    yield make
    for instance in created:
        instance.free()


@pytest.fixture(scope="session")
def compile_c_host(tmp_path_factory):
    """``compile_c_host(source, *flags)``: a C host compiled warning-free with the machine's ``cc``.

    The FMI headers come from the shim's folder; ``flags`` (include folders,
    libraries) go after the source, then libdl.  Returns the executable.
    """
    def compile_host(source: Path, *flags: str) -> Path:
        exe = tmp_path_factory.mktemp(source.stem) / source.stem
        subprocess.run(["cc", "-O2", "-Wall", "-Wextra", "-Werror", f"-I{shim.SHIM_DIR}", str(source), "-o",
                        str(exe), *flags, "-ldl"], check=True)
        return exe

    return compile_host


@pytest.fixture(scope="session")
def other_python():
    """``other_python(minor)``: ``.venv-<minor>/bin/python``, pyenv's shared-library CPython <minor> with fmpy,
    numpy and scipy (``scripts/setup.sh test`` makes it), or a skip that says why it is not there."""
    def find(minor: str) -> Path:
        python = ROOT / f".venv-{minor}" / "bin" / "python"
        if python.is_file():
            return python
        pyenv = shutil.which("pyenv")
        root = subprocess.run([pyenv, "root"], capture_output=True, text=True).stdout.strip() if pyenv else ""
        if not root or not list(Path(root, "versions").glob(f"{minor}.*")):
            pytest.skip(f"no CPython {minor} here (pyenv has none): nothing to compare with 3.11")
        pytest.skip(f"pyenv has CPython {minor} but there is no {python.parent.parent.name}: run scripts/setup.sh test")

    return find

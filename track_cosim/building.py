"""Build every FMU of the project, the SSP systems and the cross-check files, from the installed package.

    track-cosim build [--dest DIR]          (default: ./dist)
    python build.py [--dest DIR]            (in a clone; default: the clone's dist/)

Writes ``DIR/TrackModule.fmu`` (the track module, instantiated once per
track), ``DIR/Chassis.fmu``, ``DIR/CletracTransmission.fmu``,
``DIR/Driver.fmu``, the systems that wire them (SSP 1.0):
``DIR/TrackedVehicle.ssp`` (engine torque as an input) and
``DIR/TrackedVehicleWithDriver.ssp`` (speed held by the driver), their
physical twins ``DIR/TrackedVehiclePhysical.ssp`` and
``DIR/TrackedVehicleWithDriverPhysical.ssp`` (the physical signals only, for
Model Exchange: :func:`track_cosim.vehicle.physical_system`), and beside
each FMU its FMI Cross-Check files (:mod:`track_cosim.crosscheck`).

The FMUs bundle the sources of the packages *as imported* (the folders of
``track_fmu``, ``vehicle_fmus``, ``fmu_kit`` and ``pythonfmu`` that this
Python imports: the clone's with an editable install or ``build.py``, the
installed ones after ``pip install .``), the C shim's sources installed as
package data of ``fmu_build.shim``, and the physics compiled by mypyc under
each FMU's private names (:mod:`fmu_build.compiling`; mypy and setuptools are
runtime dependencies for that, and a C compiler is needed).

Where the commands find the FMUs (:func:`default_dist`): the commands that
run the systems (``run``, ``report``, ``sweep``) take ``--dist DIR`` if
given; without it ``./dist`` if it holds every FMU and system file, else the
per-user build of this version and these sources,
``$XDG_CACHE_HOME/tracked-vehicle-fmu/<version>-<hash12>/dist``
(``~/.cache`` without ``XDG_CACHE_HOME``), built there on first use with a
one-line message on stderr.  (``steady`` solves the equations in Python and
needs no FMU.)

At import this module needs only the standard library: ``setup.py`` reads
:data:`COMPILED_SOURCES` from it in the bare build environment.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib
import importlib.metadata
import os
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Callable

DISTRIBUTION = "tracked-vehicle-fmu"
"""The project's distribution name (``pyproject.toml``), for its version and its cache folder."""

COMPILED_SOURCES = {
    # group (native library <group>__mypyc): its modules, one package per group so
    # that each FMU bundles only the library of the package it ships
    "track_fmu": ["track_fmu/load_distribution.py", "track_fmu/friction.py", "track_fmu/track.py",
                  "track_fmu/drive.py"],
    "vehicle_fmus": ["vehicle_fmus/chassis.py", "vehicle_fmus/cletrac.py", "vehicle_fmus/driver.py"],
    # the stationary solver's balance, on both packages' physics: in the installed package only
    "track_cosim": ["track_cosim/balance.py"],
}
"""The modules mypyc compiles, by group: in the installed package (``setup.py``) and in every FMU that
bundles them (the physics)."""

COMPILED = tuple(path.removesuffix(".py").replace("/", ".") for paths in COMPILED_SOURCES.values()
                 for path in paths)
"""The modules of :data:`COMPILED_SOURCES` by module name: compiled in every FMU that bundles them."""

FMUS = (
    # (model identifier, shell class, project packages it bundles: of these and pythonfmu,
    # the FMU carries the modules its shell imports, fmu_build.packaging.plan_bundle)
    ("TrackModule", "track_fmu.track_module_fmu:TrackModuleSlave", ("track_fmu", "fmu_kit")),
    ("Chassis", "vehicle_fmus.chassis_fmu:ChassisSlave", ("vehicle_fmus", "fmu_kit")),
    ("Driver", "vehicle_fmus.driver_fmu:DriverSlave", ("vehicle_fmus", "fmu_kit")),
    ("CletracTransmission", "vehicle_fmus.cletrac_fmu:CletracTransmissionSlave", ("vehicle_fmus", "fmu_kit")),
)

PACKAGES = ("track_fmu", "vehicle_fmus", "fmu_kit")
"""The project's packages, whose sources the FMUs bundle."""


def package_folder(name: str) -> Path:
    """The folder of the package ``name`` as this Python imports it (the clone's or the installed one)."""
    return Path(importlib.import_module(name).__file__).resolve().parent


def version() -> str:
    """The installed project's version (``importlib.metadata``); ``0+unknown`` when not installed."""
    try:
        return importlib.metadata.version(DISTRIBUTION)
    except importlib.metadata.PackageNotFoundError:
        return "0+unknown"


def system_names() -> tuple[str, ...]:
    """The names of the SSP systems a build writes (``<name>.ssp``)."""
    from .vehicle import SYSTEMS

    return tuple(SYSTEMS)


def build_all(dest_dir: Path) -> list[Path]:
    """Build every FMU in :data:`FMUS`, its cross-check files and the SSP systems into ``dest_dir``.

    Returns the paths of the FMUs and of the SSP files.
    """
    from fmu_build.packaging import build_fmu

    from cosim.ssp import write_ssp

    from .crosscheck import write_all as write_cross_check_files
    from .vehicle import SYSTEMS

    dest_dir = Path(dest_dir)
    fmus = {identifier: build_fmu(shell, identifier, [package_folder(p) for p in packages], dest_dir, COMPILED)
            for identifier, shell, packages in FMUS}
    write_cross_check_files(fmus.values())  # <model>_ref.csv, _in.csv, _ref.opt beside each FMU, and in me/
    return list(fmus.values()) + [write_ssp(dest_dir / f"{name}.ssp", fmus, name, system)
                                  for name, system in SYSTEMS.items()]


def is_built(folder: Path) -> bool:
    """True if ``folder`` holds every FMU of :data:`FMUS` and every system file."""
    names = [f"{identifier}.fmu" for identifier, _, _ in FMUS] + [f"{name}.ssp" for name in system_names()]
    return all((Path(folder) / name).is_file() for name in names)


def build_key() -> str:
    """``<version>-<hash12>``: the version and a hash of everything a build depends on.

    The hash covers every ``.py`` source and the shim's C sources of the
    project's packages as imported, the pythonfmu and mypy versions, the
    Python (version, ABI), the C compiler command and the pure-Python switch,
    so that an edited or upgraded install never runs FMUs built from other
    sources.
    """
    import importlib.machinery

    from fmu_build.compiling import pure_python

    digest = hashlib.sha256()
    for name in PACKAGES + ("fmu_build", "pythonfmu"):
        folder = package_folder(name)
        for source in sorted(p for p in folder.rglob("*") if p.suffix in (".py", ".c", ".h")
                             and "__pycache__" not in p.parts):
            digest.update(f"\0{name}/{source.relative_to(folder).as_posix()}\0".encode() + source.read_bytes())
    for distribution in ("pythonfmu", "mypy"):
        try:
            digest.update(f"\0{distribution} {importlib.metadata.version(distribution)}".encode())
        except importlib.metadata.PackageNotFoundError:
            digest.update(f"\0{distribution} missing".encode())
    digest.update(f"\0{sys.version}\0{importlib.machinery.EXTENSION_SUFFIXES[0]}\0{os.environ.get('CC', '')}"
                  f"\0{pure_python()}".encode())
    return f"{version()}-{digest.hexdigest()[:12]}"


def cache_dist() -> Path:
    """The per-user build of this version and these sources: ``$XDG_CACHE_HOME/tracked-vehicle-fmu/<key>/dist``."""
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return cache / DISTRIBUTION / build_key() / "dist"


def default_dist(say: Callable[[str], None] | None = None) -> Path:
    """Where the commands find the FMUs without ``--dist``: ``./dist`` if built, else :func:`cache_dist`.

    The per-user build is made on first use (``say`` gets a one-line message
    first, default: stderr), into a temporary folder beside it that is then
    renamed into place, so a concurrent command never sees half of it.
    """
    local = Path("dist")
    if is_built(local):
        return local
    cached = cache_dist()
    if is_built(cached):
        return cached
    (say or (lambda line: print(line, file=sys.stderr, flush=True)))(
        f"no FMUs in ./dist: building them once for this version into {cached} (up to a minute)")
    cached.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=".dist-", dir=cached.parent))
    try:
        build_all(work)
        work.chmod(0o777 & ~_umask())  # mkdtemp's folder is 0700; the build is a plain folder
        try:
            work.rename(cached)
        except OSError:
            if not is_built(cached):  # not a concurrent command that stored the same build first
                raise
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return cached


def _umask() -> int:
    """The process's umask (read by setting it, and set back at once)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def add_arguments(parser: argparse.ArgumentParser, default_dest: Path = Path("dist")) -> argparse.ArgumentParser:
    """The arguments of ``track-cosim build`` (and of ``build.py``)."""
    parser.add_argument("--dest", type=Path, default=default_dest,
                        help=f"output folder (default: {default_dest})")
    return parser


def command(args) -> int:
    """Build into ``args.dest`` and print every file written (exit 2, one line, if it cannot be written)."""
    from .usage import output_folder_problem

    problem = output_folder_problem(Path(args.dest), "--dest")
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    for path in build_all(args.dest):
        print(f"built {path}")
    return 0


def main(argv=None, default_dest: Path = Path("dist")) -> int:
    """``python -m track_cosim.building``: the same as ``track-cosim build``."""
    parser = add_arguments(argparse.ArgumentParser(description=__doc__.splitlines()[0]), default_dest)
    return command(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())

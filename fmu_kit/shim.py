"""Put the fmu_kit C shim in front of a pythonfmu 0.7.0 FMU.

pythonfmu's Linux binary turns every Python exception into ``fmi2Fatal``, can
never return ``fmi2Error``, and only runs inside a process that already has
Python.  The shim (``fmu_kit/shim/fmi2_shim.c``) becomes the FMU's binary and
forwards the fmi2 calls to the original pythonfmu library stored beside it,
raising each call's status to the worst status the slave logged during the
call (``self.log(msg, Fmi2Status.error)`` -> ``fmi2Error``), guarding the FMI
2.0 co-simulation calling sequence, and loading the build machine's Python
itself when the importer is a plain C program.  The five calls of every
step (fmi2Get/SetReal, fmi2Get/SetInteger, fmi2DoStep) of an fmu_kit slave
it makes itself, straight to the slave's Python methods (the C file's
"Direct calls").

Typical use::

    fmu = FmuBuilder.build_FMU("my_slave.py", dest=out_dir)
    install_shim(fmu)

Only ``binaries/linux64`` gets the shim.  The ``binaries/win64`` pythonfmu DLL
is left as it is: a Windows shim cannot be compiled here, so on Windows the
FMU keeps pythonfmu's own behaviour.
"""
from __future__ import annotations

import hashlib
import os
import shlex
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import time
import zipfile
from pathlib import Path
from typing import List
from xml.etree import ElementTree

SHIM_DIR = Path(__file__).resolve().parent / "shim"
SHIM_SOURCES = ("fmi2_shim.c", "fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
CFLAGS = ["-O2", "-Wall", "-Wextra", "-fPIC", "-shared"]
LDLIBS = ["-ldl"]

#: Name of the original pythonfmu library inside the FMU (the shim loads it).
INNER_LIBRARY_NAME = "pythonfmu-export.so"
#: Resource file describing the Python the FMU was built with.
RUNTIME_FILE_NAME = "python_runtime.txt"


def _compiler() -> List[str]:
    """The C compiler command: ``$CC`` (may contain arguments) or ``cc``."""
    return shlex.split(os.environ.get("CC", "")) or ["cc"]


def _sources_hash(compiler: List[str]) -> str:
    """Hash of the shim sources, compiler command and flags (the cache key)."""
    digest = hashlib.sha256()
    for name in SHIM_SOURCES:
        digest.update(name.encode())
        digest.update((SHIM_DIR / name).read_bytes())
    digest.update(" ".join(compiler + CFLAGS + LDLIBS).encode())
    return digest.hexdigest()[:16]


def compile_shim(build_dir: Path) -> Path:
    """Compile the shim into ``build_dir`` and return the path of the ``.so``.

    The result is cached: the file name contains a hash of the C sources,
    headers, compiler command and flags, so an unchanged shim is compiled only
    once per ``build_dir``.

    Args:
        build_dir: Directory for the compiled library (created if missing).

    Returns:
        Path of the compiled shared library.

    Raises:
        RuntimeError: The compiler cannot be run or fails; the message names
            the full compiler command and includes its stderr.
    """
    build_dir = Path(build_dir)
    build_dir.mkdir(parents=True, exist_ok=True)
    compiler = _compiler()
    target = build_dir / f"fmi2_shim-{_sources_hash(compiler)}.so"
    if target.is_file():
        return target

    # Compile to a temporary name and rename: concurrent builds never see a
    # half-written library.
    fd, tmp_name = tempfile.mkstemp(prefix=".fmi2_shim-", suffix=".so", dir=build_dir)
    os.close(fd)
    command = compiler + CFLAGS + [str(SHIM_DIR / "fmi2_shim.c"), "-o", tmp_name] + LDLIBS
    try:
        try:
            result = subprocess.run(command, capture_output=True, text=True)
        except OSError as exc:
            raise RuntimeError(
                f"cannot run the C compiler for the FMU shim: {shlex.join(command)}: {exc}"
            ) from exc
        if result.returncode != 0:
            raise RuntimeError(
                f"compiling the FMU shim failed (exit code {result.returncode}):\n"
                f"  {shlex.join(command)}\n{result.stderr.strip()}"
            )
        os.replace(tmp_name, target)
    finally:
        if os.path.exists(tmp_name):
            os.unlink(tmp_name)
    return target


def _libpython() -> str:
    """Absolute path of the shared libpython of the running interpreter.

    Raises:
        RuntimeError: This Python has no shared libpython (built without
            ``--enable-shared``), so a C host could not load it.
    """
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    for name in (sysconfig.get_config_var("INSTSONAME"), sysconfig.get_config_var("LDLIBRARY")):
        # LDLIBRARY is libpythonX.Y.a for a static build: only take .so files.
        if name and ".so" in name and (Path(libdir) / name).is_file():
            return str(Path(libdir) / name)
    raise RuntimeError(
        f"{sys.executable} has no shared libpython (looked for INSTSONAME/LDLIBRARY in "
        f"{libdir!r}); build the FMU with a Python configured with --enable-shared"
    )


def _inside_an_fmu(entry: str) -> bool:
    """True for an extracted FMU's folder or its resources folder.

    pythonfmu puts ``<fmu>/resources`` on ``sys.path`` whenever an FMU is
    instantiated in this process; such temporary entries must not end up in
    another FMU's PYTHONPATH.
    """
    path = Path(entry)
    return (path / "modelDescription.xml").is_file() or (
        path.name == "resources" and (path.parent / "modelDescription.xml").is_file()
    )


def python_runtime_text() -> str:
    """Contents of ``resources/python_runtime.txt`` for the running Python.

    One ``key=value`` per line: ``libpython=`` (the shared libpython of
    ``sys.executable``, from sysconfig LIBDIR + INSTSONAME/LDLIBRARY),
    ``home=`` (``sys.base_prefix``; becomes PYTHONHOME) and one ``path=`` per
    folder of the interpreter and its environment on ``sys.path``: the
    standard library, lib-dynload and the (virtual) environment's
    site-packages; they become PYTHONPATH.  Other entries -- the build's
    working folder, a source checkout, an extracted FMU -- stay out: the FMU
    carries its own packages in its resources.  The shim reads this only in a
    process without Python; edit the file in the FMU to point it at another,
    matching Python.
    """
    own = {os.path.normpath(path) for key, path in sysconfig.get_paths().items()
           if key in ("stdlib", "platstdlib", "purelib", "platlib")}
    lines = [f"libpython={_libpython()}", f"home={sys.base_prefix}"]
    seen = set()
    for entry in sys.path:
        if not entry or not os.path.isabs(entry) or not os.path.isdir(entry):
            continue
        entry = os.path.normpath(entry)
        interpreter = entry in own or os.path.basename(entry) == "lib-dynload"
        if interpreter and entry not in seen and not _inside_an_fmu(entry):
            seen.add(entry)
            lines.append(f"path={entry}")
    return "\n".join(lines) + "\n"


def _model_identifier(model_description: bytes) -> str:
    """``modelIdentifier`` of the CoSimulation element of modelDescription.xml."""
    root = ElementTree.fromstring(model_description)
    cosim = root.find("CoSimulation")
    if cosim is None or not cosim.get("modelIdentifier"):
        raise ValueError("modelDescription.xml has no CoSimulation modelIdentifier")
    return cosim.get("modelIdentifier")


def install_shim(fmu_path: Path) -> None:
    """Rewrite a pythonfmu-built FMU in place so that it runs through the shim.

    In the zip, ``binaries/linux64/<modelIdentifier>.so`` becomes the compiled
    shim, the original pythonfmu Linux library moves to
    ``binaries/linux64/pythonfmu-export.so``, and
    ``resources/python_runtime.txt`` describes the Python running this build
    (see :func:`python_runtime_text`), which the shim loads when the importer
    is not a Python process.  Everything else, including the
    ``binaries/win64`` pythonfmu DLL (no Windows shim can be built here), is
    copied unchanged.  Installing twice is harmless: the pythonfmu library
    already moved aside is kept and the shim is replaced.

    Args:
        fmu_path: The ``.fmu`` file written by ``FmuBuilder.build_FMU``.

    Raises:
        ValueError: The FMU has no CoSimulation modelIdentifier or no Linux
            pythonfmu library.
        RuntimeError: The shim cannot be compiled, or this Python has no
            shared libpython.
    """
    fmu_path = Path(fmu_path)
    with zipfile.ZipFile(fmu_path) as zin:
        names = zin.namelist()
        identifier = _model_identifier(zin.read("modelDescription.xml"))
        shim_name = f"binaries/linux64/{identifier}.so"
        inner_name = f"binaries/linux64/{INNER_LIBRARY_NAME}"
        runtime_name = f"resources/{RUNTIME_FILE_NAME}"
        if inner_name in names:
            inner_bytes = zin.read(inner_name)  # already shimmed: keep the original
        elif shim_name in names:
            inner_bytes = zin.read(shim_name)
        else:
            raise ValueError(f"{fmu_path} has no {shim_name} (not a pythonfmu Linux FMU?)")

        cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "fmu_kit"
        shim_bytes = compile_shim(cache).read_bytes()
        runtime_text = python_runtime_text()

        fd, tmp_name = tempfile.mkstemp(suffix=".fmu", dir=fmu_path.parent)
        os.close(fd)
        try:
            with zipfile.ZipFile(tmp_name, "w", zipfile.ZIP_DEFLATED) as zout:
                for info in zin.infolist():
                    if info.filename in (shim_name, inner_name, runtime_name):
                        continue
                    zout.writestr(info, zin.read(info.filename))
                _write_executable(zout, shim_name, shim_bytes)
                _write_executable(zout, inner_name, inner_bytes)
                zout.writestr(runtime_name, runtime_text)
            shutil.move(tmp_name, fmu_path)
        finally:
            if os.path.exists(tmp_name):
                os.unlink(tmp_name)


def _write_executable(zout: zipfile.ZipFile, name: str, data: bytes) -> None:
    """Store a shared library with rwxr-xr-x permissions."""
    info = zipfile.ZipInfo(name, date_time=time.localtime()[:6])
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = 0o100755 << 16
    zout.writestr(info, data)

"""Put the fmu_kit C shim in front of a pythonfmu 0.7.0 FMU.

pythonfmu's Linux binary turns every Python exception into ``fmi2Fatal``, can
never return ``fmi2Error``, and only runs inside a process that already has
Python.  The shim (``fmu_build/shim/fmi2_shim.c``) becomes the FMU's binary and
forwards the fmi2 calls to the original pythonfmu library stored beside it,
raising each call's status to the worst status the slave logged during the
call (``self.log(msg, Fmi2Status.error)`` -> ``fmi2Error``), guarding the FMI
2.0 calling sequences, adding Model Exchange (which pythonfmu lacks) as
direct calls of the slave's methods, and starting an isolated CPython itself
(the build's, or a compatible one of the machine) when the importer is a
plain C program.  The five calls of every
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
import tempfile
import time
import zipfile
from pathlib import Path
from typing import List
from xml.etree import ElementTree

SHIM_DIR = Path(__file__).resolve().parent / "shim"
SHIM_SOURCES = ("fmi2_shim.c", "fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h",
                "fmukit_python.c", "fmukit_python.h")
CFLAGS = ["-O2", "-Wall", "-Wextra", "-fPIC", "-shared", "-s"]  # -s: no symbol table (dlsym uses the dynamic one)
LDLIBS = ["-ldl", "-lpthread"]

#: The process-wide Python start-up library beside the shim (fmukit_python.h).
START_LIBRARY_NAME = "libfmukit-python.so.1"
#: The script that describes a CPython (the build's, and at run time each candidate).
PROBE_PATH = SHIM_DIR / "python_probe.py"

#: Name of the original pythonfmu library inside the FMU (the shim loads it).
INNER_LIBRARY_NAME = "pythonfmu-export.so"
#: Resource file describing the Python the FMU was built with.
RUNTIME_FILE_NAME = "python_runtime.txt"
#: Resource file holding the FMU's GUID (the shim refuses another FMU's resources).
GUID_FILE_NAME = "fmu_guid.txt"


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


def _run_tool(command: List[str], what: str = "compiling the FMU shim") -> None:
    """Run one build command (the compiler, strip); a failure names what it did, the command and its stderr."""
    try:
        result = subprocess.run(command, capture_output=True, text=True)
    except OSError as exc:
        raise RuntimeError(f"{what}: cannot run {shlex.join(command)}: {exc}") from exc
    if result.returncode != 0:
        raise RuntimeError(f"{what} failed (exit code {result.returncode}):\n"
                           f"  {shlex.join(command)}\n{result.stderr.strip()}")


def compile_shim(build_dir: Path) -> tuple[Path, Path]:
    """Compile the shim and its Python start-up library into ``build_dir``.

    The start-up library (``fmukit_python.c``) gets the fixed soname
    :data:`START_LIBRARY_NAME`; the shim does not link it but loads it at
    fmi2Instantiate, the copy already loaded in the process or else its own
    by the absolute path of its folder (no search path can substitute it),
    so one copy per process serves every FMU.  The result is cached in a folder named by a hash
    of the C sources, headers, compiler command and flags, so an unchanged
    shim is compiled only once per ``build_dir``.

    Args:
        build_dir: Directory for the compiled libraries (created if missing).

    Returns:
        The paths of the shim and of the start-up library.

    Raises:
        RuntimeError: The compiler cannot be run or fails; the message names
            the full compiler command and includes its stderr.
    """
    build_dir = Path(build_dir)
    build_dir.mkdir(parents=True, exist_ok=True)
    compiler = _compiler()
    target = build_dir / f"fmi2_shim-{_sources_hash(compiler)}"
    shim, start_library = target / "fmi2_shim.so", target / START_LIBRARY_NAME
    if shim.is_file() and start_library.is_file():
        return shim, start_library

    # Compile into a temporary folder and rename it: concurrent builds never
    # see a half-written library.
    tmp = Path(tempfile.mkdtemp(prefix=".fmi2_shim-", dir=build_dir))
    try:
        _run_tool(compiler + CFLAGS + [f"-Wl,-soname,{START_LIBRARY_NAME}",
                                       str(SHIM_DIR / "fmukit_python.c"), "-o",
                                       str(tmp / START_LIBRARY_NAME)] + LDLIBS)
        _run_tool(compiler + CFLAGS + [str(SHIM_DIR / "fmi2_shim.c"), "-o", str(tmp / shim.name)] + LDLIBS)
        try:
            os.rename(tmp, target)
        except OSError:  # another build got there first
            if not (shim.is_file() and start_library.is_file()):
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return shim, start_library


def python_runtime_text() -> str:
    """Contents of ``resources/python_runtime.txt``: the CPython running this build.

    What ``python_probe.py`` says of it, run isolated (``-I -S``) as the shim's
    start-up runs it on each candidate at run time: the interpreter itself
    (a virtual environment's link resolved), its version, ABI flags, shared
    libpython and home.  No folder of the build (a virtual environment, a
    source checkout, a temporary folder) is recorded: the FMU needs only the
    interpreter's standard library and carries its own packages.

    Raises:
        RuntimeError: This Python cannot host the FMU in a C host (no shared
            libpython: built without ``--enable-shared``).
    """
    text = subprocess.run([sys.executable, "-I", "-S", str(PROBE_PATH)], capture_output=True, text=True,
                          check=True).stdout
    fields = dict(line.split("=", 1) for line in text.splitlines())
    if not fields["libpython"]:
        raise RuntimeError(f"{fields['executable']} has no shared libpython; build the FMU with a Python "
                           "configured with --enable-shared")
    return text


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
    ``binaries/linux64/pythonfmu-export.so`` (without its symbol table:
    :func:`_stripped`), the shim's Python start-up library goes beside them (``binaries/linux64/libfmukit-python.so.1``),
    ``resources/python_runtime.txt`` records the CPython running this build
    (see :func:`python_runtime_text`), which the shim starts when the importer
    is not a Python process, and ``resources/python_probe.py`` describes
    another CPython when that one is missing, and ``resources/fmu_guid.txt``
    holds the GUID of modelDescription.xml, which the shim compares with the
    host's fmuGUID at fmi2Instantiate (so that a library pointed at another
    FMU's resources refuses).  Everything else, including the
    ``binaries/win64`` pythonfmu DLL (no Windows shim can be built here), is
    copied unchanged.  Installing twice is harmless: the pythonfmu library
    already moved aside is kept and the shim is replaced.

    Args:
        fmu_path: The ``.fmu`` file written by ``FmuBuilder.build_FMU``.

    Raises:
        ValueError: The FMU has no CoSimulation modelIdentifier or no Linux
            pythonfmu library.
        RuntimeError: The shim cannot be compiled, pythonfmu's library
            cannot be stripped, or this Python has no shared libpython.
    """
    fmu_path = Path(fmu_path)
    with zipfile.ZipFile(fmu_path) as zin:
        names = zin.namelist()
        identifier = _model_identifier(zin.read("modelDescription.xml"))
        guid = ElementTree.fromstring(zin.read("modelDescription.xml")).get("guid") or ""
        shim_name = f"binaries/linux64/{identifier}.so"
        inner_name = f"binaries/linux64/{INNER_LIBRARY_NAME}"
        start_name = f"binaries/linux64/{START_LIBRARY_NAME}"
        runtime_name = f"resources/{RUNTIME_FILE_NAME}"
        probe_name = f"resources/{PROBE_PATH.name}"
        guid_name = f"resources/{GUID_FILE_NAME}"
        if inner_name in names:
            inner_bytes = zin.read(inner_name)  # already shimmed: keep the original
        elif shim_name in names:
            inner_bytes = _stripped(zin.read(shim_name))
        else:
            raise ValueError(f"{fmu_path} has no {shim_name} (not a pythonfmu Linux FMU?)")

        cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "fmu_kit"
        shim_path, start_path = compile_shim(cache)
        runtime_text = python_runtime_text()

        fd, tmp_name = tempfile.mkstemp(suffix=".fmu", dir=fmu_path.parent)
        os.close(fd)
        try:
            with zipfile.ZipFile(tmp_name, "w", zipfile.ZIP_DEFLATED) as zout:
                for info in zin.infolist():
                    if info.filename in (shim_name, inner_name, start_name, runtime_name, probe_name,
                                         guid_name):
                        continue
                    zout.writestr(info, zin.read(info.filename))
                _write_executable(zout, shim_name, shim_path.read_bytes())
                _write_executable(zout, inner_name, inner_bytes)
                _write_executable(zout, start_name, start_path.read_bytes())
                zout.writestr(runtime_name, runtime_text)
                zout.writestr(probe_name, PROBE_PATH.read_bytes())
                zout.writestr(guid_name, guid + "\n")
            # mkstemp creates the file 0600; give it the mode of a plain file write (0666 less the umask)
            os.chmod(tmp_name, 0o666 & ~_umask())
            shutil.move(tmp_name, fmu_path)
        finally:
            if os.path.exists(tmp_name):
                os.unlink(tmp_name)


def _stripped(library: bytes) -> bytes:
    """The shared library ``library`` without the symbols and sections no loader needs.

    ``strip --strip-unneeded`` (binutils, which Debian's C compilers depend
    on) keeps the dynamic symbols the shim finds with dlsym, and leaves out
    the symbol table: pythonfmu's library loses a fifth of its size.
    """
    with tempfile.TemporaryDirectory(prefix="fmu_kit_strip_") as tmp:
        path = Path(tmp, INNER_LIBRARY_NAME)
        path.write_bytes(library)
        _run_tool(["strip", "--strip-unneeded", str(path)], "stripping pythonfmu's library")
        return path.read_bytes()


def _umask() -> int:
    """The process's umask (read by setting it, and set back at once)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _write_executable(zout: zipfile.ZipFile, name: str, data: bytes) -> None:
    """Store a shared library with rwxr-xr-x permissions."""
    info = zipfile.ZipInfo(name, date_time=time.localtime()[:6])
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = 0o100755 << 16
    zout.writestr(info, data)

"""Tests of the fmi2 C shim (fmu_build/shim/fmi2_shim.c, fmu_build/shim.py).

Test FMUs are built from the slaves in tests/shim_host/ with pythonfmu and
then run through fmpy's FMU2Slave (a real importer in this Python process) and
through tests/shim_host/host.c (a C importer, run with an empty environment).
"""
from __future__ import annotations

import ctypes
import math
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import pytest

import fmpy
import pythonfmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2LastSuccessfulTime
from fmpy.validation import validate_fmu
from pythonfmu.builder import FmuBuilder

from fmu_build import shim
from cosim.host import FmuFile, FmuInstance

HERE = Path(__file__).resolve().parent
HOST_DIR = HERE / "shim_host"
PROBE = HOST_DIR / "shimtest_slave_probe.py"
RAISER = HOST_DIR / "shimtest_slave_raiser.py"

VR_U, VR_Y, VR_FAIL_MODE = 0, 1, 2
OK, WARNING, DISCARD, ERROR, FATAL = range(5)


# --------------------------------------------------------------------------
# Fixtures and helpers
# --------------------------------------------------------------------------


@pytest.fixture(scope="session", autouse=True)
def _shim_cache(tmp_path_factory):
    """Keep install_shim's compile cache inside the test's temporary folder."""
    old = os.environ.get("XDG_CACHE_HOME")
    os.environ["XDG_CACHE_HOME"] = str(tmp_path_factory.mktemp("cache"))
    yield
    if old is None:
        os.environ.pop("XDG_CACHE_HOME", None)
    else:
        os.environ["XDG_CACHE_HOME"] = old


def _build(script: Path, dest: Path) -> Path:
    fmu = FmuBuilder.build_FMU(script, dest=dest)
    shim.install_shim(fmu)
    return Path(fmu)


@pytest.fixture(scope="session")
def probe_fmu(tmp_path_factory) -> Path:
    return _build(PROBE, tmp_path_factory.mktemp("probe"))


@pytest.fixture(scope="session")
def probe_file(probe_fmu):
    with FmuFile(probe_fmu) as fmu:
        yield fmu


@pytest.fixture(scope="session")
def probe_dir(probe_file) -> Path:
    return Path(probe_file.unzip_dir)


@pytest.fixture(scope="session")
def raiser_fmu(tmp_path_factory) -> Path:
    return _build(RAISER, tmp_path_factory.mktemp("raiser"))


class Instance(FmuInstance):
    """fmu_kit's fmpy instance of the probe FMU, with the probe's own helpers."""

    def __init__(self, fmu: FmuFile, name: str = "inst", logging_on: bool = False):
        super().__init__(fmu, name, logging_on)

    def init(self, u: float = 1.0, fail_mode: int = 0) -> None:
        self.slave.setupExperiment(startTime=0.0)
        self.slave.enterInitializationMode()
        self.slave.setReal([VR_U], [u])
        self.slave.setInteger([VR_FAIL_MODE], [fail_mode])
        self.slave.exitInitializationMode()

    def y(self) -> float:
        return self.slave.getReal([VR_Y])[0]

    def status_of(self, call, *args) -> int:
        """Status of a failing call (FMICallException.status)."""
        with pytest.raises(FMICallException) as info:
            call(*args)
        return info.value.status

    def texts(self, status=None) -> list[str]:
        return [m for s, _, m in self.messages if status is None or s == status]

    def free(self) -> None:
        """Free without terminating: some tests leave the instance in the error state."""
        self.slave.fmi2FreeInstance(self.slave.component)


@pytest.fixture
def make(probe_file):
    created = []

    def factory(**kwargs) -> Instance:
        inst = Instance(probe_file, **kwargs)
        created.append(inst)
        return inst

    yield factory
    for inst in created:
        inst.free()


# --------------------------------------------------------------------------
# shim.py
# --------------------------------------------------------------------------


def _sections(library: Path) -> set[str]:
    """The section names of the ELF file ``library`` (readelf)."""
    listing = subprocess.run(["readelf", "-S", "-W", str(library)], capture_output=True, text=True,
                             check=True).stdout
    return {line.split("]", 1)[1].split()[0] for line in listing.splitlines()
            if line.strip().startswith("[") and "]" in line and line.split("]", 1)[1].split()}


def _dynamic_symbols(library: Path) -> str:
    """The dynamic symbol table of ``library`` (nm -D)."""
    return subprocess.run(["nm", "-D", str(library)], capture_output=True, text=True, check=True).stdout


def test_compile_shim_is_cached_and_warning_free(tmp_path):
    first, start_library = shim.compile_shim(tmp_path)
    mtime = first.stat().st_mtime_ns
    assert shim.compile_shim(tmp_path) == (first, start_library)
    assert first.stat().st_mtime_ns == mtime
    # The same flags plus -Werror: the C code compiles without warnings.
    for source in ("fmi2_shim.c", "fmukit_python.c"):
        subprocess.run(["cc", *shim.CFLAGS, "-Werror", "-c", str(shim.SHIM_DIR / source),
                        "-o", str(tmp_path / "werror.o")], check=True)
    # One start-up library per process, with a fixed soname; the shim loads it by its own folder's
    # path at fmi2Instantiate: no dependency on it and no search path to find it on.
    dynamic = subprocess.run(["readelf", "-d", str(first)], capture_output=True, text=True).stdout
    assert shim.START_LIBRARY_NAME not in dynamic
    assert "RUNPATH" not in dynamic and "RPATH" not in dynamic
    own = subprocess.run(["readelf", "-d", str(start_library)], capture_output=True, text=True).stdout
    assert f"Library soname: [{shim.START_LIBRARY_NAME}]" in own
    exported = subprocess.run(["nm", "-D", "--defined-only", str(first)],
                              capture_output=True, text=True).stdout
    assert ".symtab" not in _sections(first) and ".symtab" not in _sections(start_library)  # linked with -s
    for name in ("fmi2Instantiate", "fmi2DoStep", "fmi2GetTypesPlatform", "fmi2GetVersion",
                 "fmi2SetTime", "fmi2GetNominalsOfContinuousStates", "fmi2GetStringStatus",
                 "fmi2DeSerializeFMUstate"):
        assert name in exported


def test_compile_shim_reports_compiler_failure(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "cc -include /nonexistent/missing_header.h")
    with pytest.raises(RuntimeError) as info:
        shim.compile_shim(tmp_path)
    text = str(info.value)
    assert "cc -include /nonexistent/missing_header.h" in text
    assert "missing_header.h" in text.split("\n", 2)[-1]  # the compiler's stderr
    monkeypatch.setenv("CC", "/nonexistent/compiler")
    with pytest.raises(RuntimeError, match="/nonexistent/compiler"):
        shim.compile_shim(tmp_path)


def test_install_shim_layout(probe_fmu, tmp_path):
    original = FmuBuilder.build_FMU(PROBE, dest=tmp_path)
    with zipfile.ZipFile(original) as z:
        before = {n: z.read(n) for n in z.namelist()}
    shim.install_shim(original)
    with zipfile.ZipFile(original) as z:
        after = {n: z.read(n) for n in z.namelist()}

    lib = "binaries/linux64/ShimtestSlaveProbe.so"
    export = Path(pythonfmu.__file__).parent / "resources/binaries/linux64/libpythonfmu-export.so"
    inner = tmp_path / shim.INNER_LIBRARY_NAME
    inner.write_bytes(after["binaries/linux64/pythonfmu-export.so"])
    # pythonfmu's library without its symbol table: every dynamic symbol the shim finds by dlsym stays
    assert inner.stat().st_size < export.stat().st_size
    assert ".symtab" in _sections(export) and ".symtab" not in _sections(inner)
    assert _sections(inner) == _sections(export) - {".symtab", ".strtab"}
    assert _dynamic_symbols(inner) == _dynamic_symbols(export)
    compiled, start_library = shim.compile_shim(Path(os.environ["XDG_CACHE_HOME"]) / "fmu_kit")
    assert after[lib] == compiled.read_bytes()
    assert after[f"binaries/linux64/{shim.START_LIBRARY_NAME}"] == start_library.read_bytes()
    assert after["resources/python_probe.py"] == shim.PROBE_PATH.read_bytes()
    assert after["binaries/win64/ShimtestSlaveProbe.dll"] == before["binaries/win64/ShimtestSlaveProbe.dll"]
    for name, data in before.items():
        if name != lib:
            assert after[name] == data, name
    # The interpreter only: no folder of the build (the venv, this checkout, a temporary folder).
    runtime = dict(line.split("=", 1) for line in after["resources/python_runtime.txt"].decode().splitlines())
    assert sorted(runtime) == ["abiflags", "executable", "home", "libpython", "version"]
    assert runtime["executable"] == os.path.realpath(sys.executable) != sys.executable
    assert Path(runtime["libpython"]).is_file()
    assert runtime["home"] == sys.base_prefix != sys.prefix
    assert runtime["version"] == f"{sys.version_info[0]}.{sys.version_info[1]}"
    guid = ElementTree.fromstring(after["modelDescription.xml"]).get("guid")
    assert after["resources/fmu_guid.txt"].decode() == guid + "\n"

    # Installing twice keeps pythonfmu's library as the first installation left it.
    shim.install_shim(original)
    with zipfile.ZipFile(original) as z:
        assert z.read("binaries/linux64/pythonfmu-export.so") == inner.read_bytes()


def test_validate_fmu_reports_nothing_about_binaries(probe_fmu):
    problems = validate_fmu(str(probe_fmu))
    # (pythonfmu's own modelDescription has an InitialUnknowns remark.)
    assert not [p for p in problems if any(w in p.lower() for w in ("binar", ".so", "librar", "platform"))]
    assert "linux64" in fmpy.supported_platforms(str(probe_fmu))


# --------------------------------------------------------------------------
# Through fmpy
# --------------------------------------------------------------------------


def test_normal_run(make):
    inst = make()
    inst.init(u=1.5)
    assert inst.y() == 3.0
    t = 0.0
    for k in range(1, 4):
        inst.slave.setReal([VR_U], [0.5 * k])
        inst.slave.doStep(t, 0.1)
        t += 0.1
        assert inst.y() == pytest.approx(1.0 * k)
    inst.slave.terminate()
    assert inst.y() == pytest.approx(3.0)  # getReal is allowed after terminate
    assert not inst.texts()  # nothing logged: loggingOn off and no problems


def test_a_plain_pythonfmu_slave_is_forwarded(make):
    """Direct calls (the shim's "Direct calls") are for fmu_kit slaves only; tests/test_direct_calls.py."""
    from track_fmu.track_module_fmu import TrackModuleSlave

    stale = TrackModuleSlave(instance_name="stale")  # an fmu_kit slave of this thread, never claimed
    inst = make(logging_on=True)
    inst.init(u=1.5)
    inst.slave.doStep(0.0, 0.1)
    assert inst.y() == 3.0
    assert not any("directly" in text for text in inst.texts())
    assert stale.values  # still alive: the instance could have taken it


def test_simulate_fmu(probe_fmu):
    result = fmpy.simulate_fmu(str(probe_fmu), stop_time=1.0, output_interval=0.25,
                               start_values={"u": 2.0})
    assert list(result["y"]) == [4.0] * len(result)


def test_error_logged_in_exit_initialization_mode(make):
    inst = make()
    inst.slave.setupExperiment(startTime=0.0)
    inst.slave.enterInitializationMode()
    inst.slave.setInteger([VR_FAIL_MODE], [1])
    assert inst.status_of(inst.slave.exitInitializationMode) == ERROR
    assert (ERROR, "logStatusError",
            "parameter fail_mode = 1 out of range (must be 0)") in inst.messages
    # Error state: outputs can still be read, stepping is refused.
    assert inst.y() == 0.0
    assert inst.status_of(inst.slave.doStep, 0.0, 0.1) == ERROR


def test_nan_in_set_real_is_an_error_and_keeps_the_value(make):
    inst = make()
    inst.init(u=2.0)
    assert inst.status_of(inst.slave.setReal, [VR_U], [math.nan]) == ERROR
    assert inst.y() == 4.0
    # The '%' in the Python message arrives literally.
    assert inst.texts(ERROR) == ["u = nan is not finite (100% invalid); keeping u = 2.0"]


def test_do_step_error_versus_discard(make):
    bad = make(name="bad")
    bad.init(u=200.0)
    assert bad.status_of(bad.slave.doStep, 0.0, 0.1) == ERROR  # pythonfmu alone: discard
    assert "cannot step" in bad.texts(ERROR)[0]

    discarded = make(name="discarded")
    discarded.init(u=-200.0)
    assert discarded.status_of(discarded.slave.doStep, 0.0, 0.1) == DISCARD
    assert "step discarded" in discarded.texts(DISCARD)[0]
    # stepFailed: status inquiry and terminate are allowed, another step is not.
    value = ctypes.c_double()
    assert discarded.slave.fmi2GetRealStatus(discarded.slave.component,
                                             fmi2LastSuccessfulTime, ctypes.byref(value)) == OK
    assert value.value == 0.0
    assert discarded.status_of(discarded.slave.doStep, 0.0, 0.1) == ERROR
    discarded.slave.terminate()


def test_call_sequence_guard(make):
    inst = make()
    s = inst.slave
    assert inst.status_of(s.doStep, 0.0, 0.1) == ERROR           # before initialization
    assert "fmi2DoStep: not allowed in state 'instantiated'" in inst.texts(ERROR)[-1]
    assert inst.status_of(s.exitInitializationMode) == ERROR     # not in initialization
    assert inst.status_of(s.getReal, [VR_Y]) == ERROR            # get before init mode
    s.setReal([VR_U], [1.0])                                     # set is fine here
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    assert inst.status_of(s.doStep, 0.0, 0.1) == ERROR
    assert "state 'initializationMode'" in inst.texts(ERROR)[-1]
    s.exitInitializationMode()
    assert inst.status_of(s.exitInitializationMode) == ERROR     # twice
    assert "fmi2ExitInitializationMode: not allowed in state 'stepComplete'" in inst.texts(ERROR)[-1]
    s.doStep(0.0, 0.1)                                           # refusals changed nothing
    s.terminate()
    assert inst.status_of(s.doStep, 0.1, 0.1) == ERROR           # after terminate
    assert "state 'terminated'" in inst.texts(ERROR)[-1]
    assert inst.status_of(s.setReal, [VR_U], [1.0]) == ERROR
    assert inst.status_of(s.terminate) == ERROR
    assert inst.y() == 2.0


def test_null_arguments_give_error(make):
    inst = make()
    inst.init()
    s = inst.slave
    lib = ctypes.CDLL(str(Path(s.unzipDirectory, "binaries/linux64/ShimtestSlaveProbe.so")))

    def raw(name, *args):
        function = getattr(lib, name)
        function.restype = ctypes.c_int
        return function(*args)

    c = ctypes.c_void_p(s.component)
    vr = (ctypes.c_uint * 1)(VR_Y)
    assert raw("fmi2GetReal", c, vr, ctypes.c_size_t(1), None) == ERROR
    assert raw("fmi2SetReal", c, None, ctypes.c_size_t(1), None) == ERROR
    assert raw("fmi2GetReal", c, None, ctypes.c_size_t(0), None) == OK    # nvr = 0 is fine
    assert raw("fmi2DoStep", None, ctypes.c_double(0), ctypes.c_double(0.1), 1) == ERROR
    assert raw("fmi2GetReal", None, vr, ctypes.c_size_t(1), None) == ERROR
    assert raw("fmi2FreeFMUstate", c, None) == OK
    assert raw("fmi2SetTime", c, ctypes.c_double(0.0)) == ERROR          # Model Exchange only
    assert "Model Exchange function" in inst.texts(ERROR)[-1]
    assert inst.texts(ERROR)[0] == "fmi2GetReal: argument value is NULL"
    s.doStep(0.0, 0.1)                                                    # still usable


def test_reset_then_new_run(make):
    inst = make()
    inst.init(u=200.0)
    assert inst.status_of(inst.slave.doStep, 0.0, 0.1) == ERROR
    inst.slave.reset()
    assert inst.status_of(inst.slave.getReal, [VR_Y]) == ERROR   # instantiated again
    inst.slave.setupExperiment(startTime=0.0)
    inst.slave.enterInitializationMode()
    assert inst.y() == 0.0                                       # start value of u again
    inst.slave.exitInitializationMode()
    inst.slave.setReal([VR_U], [5.0])
    inst.slave.doStep(0.0, 0.1)
    assert inst.y() == 10.0


def test_two_instances_are_independent(make):
    a, b = make(name="a"), make(name="b")
    a.init(u=1.0)
    b.init(u=200.0)
    assert b.status_of(b.slave.doStep, 0.0, 0.1) == ERROR
    a.slave.doStep(0.0, 0.1)                 # a is not affected by b's error
    a.slave.setReal([VR_U], [7.0])
    assert (a.y(), b.y()) == (14.0, 400.0)
    assert not a.texts(ERROR) and b.texts(ERROR)


def test_logging_filter_and_debug_logging(make):
    quiet = make(name="quiet")
    quiet.init()
    quiet.slave.doStep(0.0, 0.1)
    assert quiet.texts(OK) == []              # loggingOn false: no OK messages

    chatty = make(name="chatty", logging_on=True)
    chatty.init()
    chatty.slave.doStep(0.0, 0.1)
    assert chatty.texts(OK) == ["step t = 0.0 ok"]

    chatty.slave.setDebugLogging(True, ["logStatusError"])
    chatty.slave.doStep(0.1, 0.1)
    assert chatty.texts(OK) == ["step t = 0.0 ok"]   # logAll not enabled now
    # ... but errors still reach the host and still set the status.
    assert chatty.status_of(chatty.slave.setReal, [VR_U], [math.inf]) == ERROR
    assert len(chatty.texts(ERROR)) == 1

    chatty.slave.setDebugLogging(True, [])
    chatty.slave.reset()
    chatty.init()
    chatty.slave.doStep(0.0, 0.1)
    assert chatty.texts(OK)[-1] == "step t = 0.0 ok"


def test_fmu_state_roundtrip(make):
    inst = make()
    inst.init(u=3.0)
    s = inst.slave
    state = s.getFMUstate()
    s.setReal([VR_U], [4.0])
    assert inst.y() == 8.0
    s.setFMUstate(state)
    assert inst.y() == 6.0
    data = s.serializeFMUstate(state)
    s.freeFMUstate(state)
    s.setReal([VR_U], [5.0])
    restored = s.deSerializeFMUstate(data)
    s.setFMUstate(restored)
    assert inst.y() == 6.0
    # A state taken in stepComplete revives an instance in the error state.
    assert inst.status_of(s.setReal, [VR_U], [math.nan]) == ERROR
    assert inst.status_of(s.doStep, 0.0, 0.1) == ERROR
    s.setFMUstate(restored)
    s.doStep(0.0, 0.1)
    s.freeFMUstate(restored)


def test_fatal_instance_is_dead_but_freeing_it_is_safe(raiser_fmu, probe_file):
    """Two different FMUs in one process; after fmi2Fatal nothing is forwarded.

    Without the shim, pythonfmu's fmi2FreeInstance after a Python exception
    releases the Python objects a second time, which crashes within a few
    repetitions; the shim leaks the dead inner instance instead.
    """
    raiser = FmuFile(raiser_fmu)
    probe = Instance(probe_file, name="probe")
    probe.init(u=1.0)
    for i in range(10):
        dead = Instance(raiser, name=f"raiser{i}")
        dead.slave.setupExperiment(startTime=0.0)
        dead.slave.enterInitializationMode()
        dead.slave.exitInitializationMode()
        assert dead.status_of(dead.slave.doStep, 0.0, 0.1) == FATAL
        assert any("boom: 50% of the time it fails %s" in m for m in dead.texts(FATAL))
        assert dead.status_of(dead.slave.getReal, [VR_U]) == FATAL
        assert dead.status_of(dead.slave.reset) == FATAL
        dead.free()
        probe.slave.doStep(0.1 * i, 0.1)     # the other FMU keeps working
    assert probe.y() == 2.0
    probe.free()
    raiser.close()


# --------------------------------------------------------------------------
# Through a C host without Python
# --------------------------------------------------------------------------


@pytest.fixture(scope="session")
def host_exe(compile_c_host) -> Path:
    return compile_c_host(HOST_DIR / "host.c")


def _run_host(host_exe: Path, fmu_dir: Path, guid: str) -> subprocess.CompletedProcess:
    return subprocess.run(["env", "-i", str(host_exe), str(fmu_dir), "ShimtestSlaveProbe", guid],
                          capture_output=True, text=True, timeout=120)


def test_c_host_without_python_environment(host_exe, probe_dir, probe_file):
    result = _run_host(host_exe, probe_dir, probe_file.model_description.guid)
    assert result.returncode == 0, result.stdout + result.stderr
    lines = result.stdout.splitlines()
    assert [line for line in lines if line.startswith("t=")] == [
        "t=0.5 u=1.5 y=3", "t=1 u=3 y=6", "t=1.5 u=4.5 y=9"]
    assert any("fmi2DoStep: not allowed in state 'instantiated'" in line for line in lines)
    assert any("fmi2DoStep: not allowed in state 'terminated'" in line for line in lines)
    assert lines[-1] == "host done"


def test_c_host_with_missing_libpython(host_exe, probe_dir, probe_file, tmp_path):
    """The recorded libpython gone: another CPython of the machine runs the FMU, with a warning."""
    broken = tmp_path / "broken"
    shutil.copytree(probe_dir, broken)
    runtime = broken / "resources" / "python_runtime.txt"
    text = [line if not line.startswith("libpython=") else "libpython=/nonexistent/libpython3.99-missing.so"
            for line in runtime.read_text().splitlines()]
    runtime.write_text("\n".join(text) + "\n")
    result = _run_host(host_exe, broken, probe_file.model_description.guid)
    assert result.returncode == 0, result.stdout + result.stderr
    assert [line for line in result.stdout.splitlines() if line.startswith("t=")] == [
        "t=0.5 u=1.5 y=3", "t=1 u=3 y=6", "t=1.5 u=4.5 y=9"]
    assert "fmi2Instantiate: the recorded interpreter" in result.stdout
    assert "is missing; using /" in result.stdout

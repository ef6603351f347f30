"""What the FMUs do in a host's process: their own start-up library, fork, memory, callbacks, messages.

Each test runs TrackModule (or the FMU named) in a C host under ``env -i``
(``tests/c_host_fmus``), or under fmpy where the host is Python:

- a copy of ``libfmukit-python.so.1`` on ``LD_LIBRARY_PATH`` is never loaded:
  the FMU loads its own by the absolute path of its folder;
- instances come and go without growing the process: 5000
  fmi2Instantiate/fmi2FreeInstance cycles grow the resident set by less than
  0.5 kB a cycle (C host), and leave no class object and no ``sys.path``
  entry behind (fmpy);
- a host may fork while another of its threads is inside an FMU call: the
  child's next call answers (it hung before, on a GIL held by a thread the
  child does not have);
- the host's allocateMemory and freeMemory are never called: NULL ones
  (or every callback NULL) give a working instance, on purpose;
- ``FMU_KIT_PYTHON`` naming another CPython than the recorded one gives an
  fmi2Warning that names it;
- under an address-space limit too tight to start (setrlimit RLIMIT_AS before
  fmi2Instantiate), fmi2Instantiate returns NULL with one message that names
  the call, the FMU and the instance and says that memory ran out; never a
  crash; so does a second FMU instantiated under a limit once Python runs.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from fmpy import read_model_description

from fmu_build import shim

pytestmark = pytest.mark.slow  # subprocesses and C hosts: not in the quick run

STEPS = 5


def _variables(folder: Path) -> dict:
    return {v.name: v for v in read_model_description(str(folder)).modelVariables}


def _run_track(hosts, folder: Path, guid: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    """TrackModule in fmu_host under ``env -i``: a driven track at 4 m/s under 20 kN, its outputs after each step."""
    sets = {"v_x": 4.0, "G": 20000.0, "tau_drive": 800.0}
    variables = _variables(folder)
    arguments = [f"s:{variables[n].valueReference}={v!r}" for n, v in sets.items()]
    arguments += [f"g:{v.valueReference}" for v in variables.values() if v.causality == "output" and v.type == "Real"]
    assignments = [f"{k}={v}" for k, v in (env or {}).items()]
    return subprocess.run(["env", "-i", *assignments, str(hosts["fmu"]), str(folder), "TrackModule", guid, "1e-3",
                           str(STEPS), *arguments], capture_output=True, text=True, timeout=180)


def _rows(result: subprocess.CompletedProcess) -> list[str]:
    assert result.returncode == 0, result.stdout + result.stderr
    rows = [line for line in result.stdout.splitlines() if line.startswith("t=")]
    assert len(rows) == STEPS + 1
    return rows


_PLANTED = r"""
#include <stddef.h>
#include <stdio.h>
__attribute__((constructor)) static void planted(void)
{
    FILE *marker = fopen(MARKER, "w");
    if (marker != NULL) {
        fputs("the planted libfmukit-python.so.1 was loaded\n", marker);
        fclose(marker);
    }
}
int fmukit_python_ensure_v1(const char *resources, char *message, size_t size)
{
    (void)resources;
    snprintf(message, size, "the planted libfmukit-python.so.1 answered");
    return 0;
}
"""


def test_a_start_up_library_on_ld_library_path_is_never_loaded(hosts, extracted, tmp_path):
    """A copy of libfmukit-python.so.1 on LD_LIBRARY_PATH: its constructor never runs, the run is as without it."""
    folder, guid = extracted["TrackModule"]
    planted, marker = tmp_path / "planted", tmp_path / "marker"
    planted.mkdir()
    source = tmp_path / "planted.c"
    source.write_text(_PLANTED)
    subprocess.run(["cc", "-O2", "-fPIC", "-shared", f"-DMARKER=\"{marker}\"",
                    f"-Wl,-soname,{shim.START_LIBRARY_NAME}", str(source), "-o",
                    str(planted / shim.START_LIBRARY_NAME)], check=True)
    original = _rows(_run_track(hosts, folder, guid))
    result = _run_track(hosts, folder, guid, env={"LD_LIBRARY_PATH": str(planted)})
    assert not marker.exists(), marker.read_text() + result.stdout
    assert "planted" not in result.stdout + result.stderr
    assert _rows(result) == original


def test_instances_come_and_go_without_growing_the_process(hosts, extracted):
    """5000 fmi2Instantiate/fmi2FreeInstance cycles in a C host: the resident set grows < 0.5 kB a cycle."""
    folder, guid = extracted["TrackModule"]
    result = subprocess.run(["env", "-i", str(hosts["process"]), "cycles", str(folder), "TrackModule", guid,
                             "200", "5000"], capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    growth = float(result.stdout.split("rss_growth_per_cycle=")[1].split()[0])
    assert growth < 500.0, f"{growth} bytes a cycle"


_FMPY_CYCLES = """
import gc, sys
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
folder = sys.argv[1]
md = read_model_description(folder)
slave = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier="TrackModule", instanceName="cycle")
def shells():
    gc.collect()
    return sum(1 for o in gc.get_objects() if isinstance(o, type) and o.__name__ == "TrackModule")
slave.instantiate()
slave.fmi2FreeInstance(slave.component)
first = shells(), len(sys.path)
for _ in range(200):
    slave.instantiate()
    slave.fmi2FreeInstance(slave.component)
print(first, (shells(), len(sys.path)))
"""


def test_instances_come_and_go_without_leaving_a_class_or_a_path_in_fmpy(extracted):
    """200 more cycles under fmpy: still one TrackModule class object, sys.path as long as after the first."""
    folder, _ = extracted["TrackModule"]
    result = subprocess.run([sys.executable, "-c", _FMPY_CYCLES, str(folder)], capture_output=True, text=True,
                            timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    first, last = result.stdout.split(") (")
    assert first.strip("( )") == last.strip("( )\n"), result.stdout


@pytest.mark.parametrize("minor", ["recorded", "3.12", "3.13"])
def test_a_child_forked_while_another_thread_steps_goes_on(hosts, extracted, other_python, minor):
    """fork() while a thread is inside fmi2DoStep: the child's fmi2GetReal answers at once, 10 runs in 10.

    On the recorded interpreter (3.11) and on pyenv's CPython 3.12 and 3.13,
    chosen with ``FMU_KIT_PYTHON`` (each has its own PyOS_AfterFork_Child).
    """
    folder, guid = extracted["TrackModule"]
    vr = str(_variables(folder)["F_L"].valueReference)
    chosen = [] if minor == "recorded" else [f"FMU_KIT_PYTHON={other_python(minor).resolve()}"]
    for run in range(10):
        result = subprocess.run(["env", "-i", *chosen, str(hosts["process"]), "fork", str(folder), "TrackModule",
                                 guid, vr], capture_output=True, text=True, timeout=120)
        assert result.returncode == 0, result.stdout + result.stderr
        assert chosen == [] or f"(CPython {minor})" in result.stdout, result.stdout
        lines = result.stdout.splitlines()
        assert "child: exit status 0" in lines, (run, result.stdout, result.stderr)
        assert any(line.startswith("child: status 0 value ") for line in lines), (run, result.stdout)


@pytest.mark.parametrize("which", ["no-allocate", "no-free", "all-null", "null-struct", "trapping"])
def test_the_memory_callbacks_are_never_needed(hosts, extracted, which):
    """allocateMemory or freeMemory NULL, every callback NULL, no struct, or both aborting: a working instance.

    The FMUs declare canNotUseMemoryManagementFunctions="true" (FMI 2.0: the
    FMU then allocates its own memory, and the host may pass NULL for
    allocateMemory and freeMemory); they never call them.
    """
    folder, guid = extracted["TrackModule"]
    result = subprocess.run(["env", "-i", str(hosts["process"]), "callbacks", str(folder), "TrackModule", guid,
                             which], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    assert result.stdout.splitlines()[-1] == "instance created", result.stdout


def test_fmu_kit_python_names_the_interpreter_it_chose(hosts, extracted):
    """FMU_KIT_PYTHON set to another CPython than the recorded one: an fmi2Warning names it, and the run is the same."""
    folder, guid = extracted["TrackModule"]
    system = Path("/usr/bin/python3.11")
    if not system.is_file():
        pytest.skip("no /usr/bin/python3.11: scripts/setup.sh installs Debian's python3.11 and libpython3.11")
    recorded = dict(line.split("=", 1) for line in
                    (folder / "resources" / "python_runtime.txt").read_text().splitlines() if "=" in line)
    assert Path(recorded["executable"]).resolve() != system.resolve()
    chosen = _run_track(hosts, folder, guid, env={"FMU_KIT_PYTHON": str(system)})
    warnings = [line for line in chosen.stdout.splitlines() if line.startswith("[log 1 ")]
    assert len(warnings) == 1, chosen.stdout
    assert (f"fmi2Instantiate: FMU_KIT_PYTHON={system}: using {system} (CPython 3.11)" in warnings[0]
            and f"instead of the recorded {recorded['executable']}" in warnings[0]), warnings[0]
    assert _rows(chosen) == _rows(_run_track(hosts, folder, guid))
    same = _run_track(hosts, folder, guid, env={"FMU_KIT_PYTHON": recorded["executable"]})
    assert not [line for line in same.stdout.splitlines() if line.startswith("[log")], same.stdout


def test_too_little_memory_to_start_is_one_message_never_a_crash(hosts, extracted):
    """Address-space limits from 4 to 48 MiB set before fmi2Instantiate: a working instance, or NULL and a message.

    The message of a refused start names the call, the FMU and the instance
    and says that memory ran out (pythonfmu alone said "Resource temporarily
    unavailable" without a category, or "[ctor] findClass"; CPython's start
    aborted the host at 10 MiB).
    """
    folder, guid = extracted["TrackModule"]
    outcomes = {}
    for mib in range(4, 50, 2):
        result = subprocess.run(["env", "-i", str(hosts["process"]), "memory", str(folder), "TrackModule", guid,
                                 str(mib)], capture_output=True, text=True, timeout=120)
        assert result.returncode == 0, (mib, result.returncode, result.stdout + result.stderr)
        lines = result.stdout.splitlines()
        logged = [line for line in lines if line.startswith("[log ")]
        if "instance created" in lines:
            assert lines[-1] == "steps 0" and not logged, (mib, result.stdout)
            outcomes[mib] = "created"
            continue
        assert lines[-1] == "instance NULL", (mib, result.stdout)
        assert len(logged) == 1, (mib, result.stdout)
        assert logged[0].startswith("[log 3 memory logStatusError] fmi2Instantiate: TrackModule 'memory': out of "
                                    "memory "), (mib, logged[0])
        outcomes[mib] = "refused"
    assert outcomes[4] == "refused" and outcomes[48] == "created", outcomes


def test_too_little_memory_for_a_second_fmu_is_one_message_never_a_crash(hosts, extracted):
    """Python started by TrackModule, then a limit 1 to 32 MiB above what the host maps: Chassis's
    fmi2Instantiate gives an instance or NULL with one message that names the call, the FMU and the
    instance and says that memory ran out (pythonfmu alone logged "Resource temporarily unavailable",
    no category, no call named: its thread's stack could not be mapped)."""
    folder, guid = extracted["TrackModule"]
    other, other_guid = extracted["Chassis"]
    outcomes = {}
    for mib in (1, 2, 4, 8, 16, 32):
        result = subprocess.run(["env", "-i", str(hosts["process"]), "memory-next", str(folder), "TrackModule", guid,
                                 str(mib), str(other), "Chassis", other_guid], capture_output=True, text=True,
                                timeout=120)
        assert result.returncode == 0, (mib, result.returncode, result.stdout + result.stderr)
        lines = result.stdout.splitlines()
        assert lines[0] == "instance created", (mib, result.stdout)
        logged = [line for line in lines if line.startswith("[log ")]
        if lines[-1] == "instance created":
            assert not logged, (mib, result.stdout)
            outcomes[mib] = "created"
            continue
        assert lines[-1] == "instance NULL" and len(logged) == 1, (mib, result.stdout)
        assert logged[0].startswith("[log 3 memory logStatusError] fmi2Instantiate: Chassis 'memory': out of memory "
                                    "creating the instance (pythonfmu: "), (mib, logged[0])
        outcomes[mib] = "refused"
    assert outcomes[1] == "refused" and outcomes[32] == "created", outcomes

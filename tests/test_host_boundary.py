"""The FMUs as guests of a hostile C host: threads, planted files, another machine's Python.

Every test runs the project's real FMUs in C hosts compiled here
(tests/c_host_fmus/) and started with an empty environment (``env -i``), so
the FMU's shim has to find and start a CPython by itself
(fmu_build/shim/fmukit_python.c):

- two different FMUs cold-instantiated from two threads at once start one
  interpreter, 20 times in a row, with the outputs of a serial run;
- a ``pyvenv.cfg`` with a ``.pth`` in the working folder and its parent, a
  ``sitecustomize`` on ``PYTHONPATH``, a ``usercustomize`` in the user site,
  ``PYTHONSTARTUP`` and a ``json.py`` in the working folder: none of them runs;
- the FMU copied away with its recorded interpreter gone finds the machine's
  ``python3.X`` and gives bit-identical outputs; with no CPython at all one
  message lists what was tried; ``FMU_KIT_PYTHON`` picks the interpreter;
- a resource folder with spaces and non-ASCII characters works in the C locale;
- in fmpy, two FMUs instantiated from two threads at once;
- a host that started Python itself runs the FMU in its own interpreter.
"""

from __future__ import annotations

import shutil
import sys
import sysconfig
import subprocess
from pathlib import Path

import pytest

from fmpy import read_model_description

from fmu_build import shim

pytestmark = pytest.mark.slow  # long runs, subprocesses or third-party tools: not in the quick run

HOSTS = Path(__file__).resolve().parent / "c_host_fmus"
STEPS = 5


def _variables(folder: Path) -> dict:
    """The extracted FMU's variables by name."""
    return {v.name: v for v in read_model_description(str(folder)).modelVariables}


def _run_track(hosts, folder: Path, guid: str, env: dict[str, str] | None = None, cwd: Path | None = None,
               prefix: tuple[str, ...] = (), env_program: str = "env") -> subprocess.CompletedProcess:
    """TrackModule in fmu_host: a driven track at 4 m/s under 20 kN, every output after each step."""
    sets = {"v_x": 4.0, "G": 20000.0, "tau_drive": 800.0}
    variables = _variables(folder)
    arguments = [f"s:{variables[n].valueReference}={v!r}" for n, v in sets.items()]
    arguments += [f"g:{v.valueReference}" for v in variables.values() if v.causality == "output" and v.type == "Real"]
    assignments = [f"{k}={v}" for k, v in (env or {}).items()]
    return subprocess.run([*prefix, env_program, "-i", *assignments, str(hosts["fmu"]), str(folder), "TrackModule", guid,
                           "1e-3", str(STEPS), *arguments], capture_output=True, text=True, timeout=180, cwd=cwd)


def _rows(result: subprocess.CompletedProcess) -> list[str]:
    assert result.returncode == 0, result.stdout + result.stderr
    rows = [line for line in result.stdout.splitlines() if line.startswith("t=")]
    assert len(rows) == STEPS + 1
    return rows


def test_two_fmus_cold_instantiated_from_two_threads_start_one_interpreter(hosts, extracted):
    """TrackModule and Chassis instantiated at the same instant: 20 runs, each as the serial run."""
    arguments = []
    for identifier, output in (("TrackModule", "F_L"), ("Chassis", "v_x_left")):
        folder, guid = extracted[identifier]
        arguments += [str(folder), identifier, guid, str(_variables(folder)[output].valueReference)]
    serial = subprocess.run(["env", "-i", str(hosts["threads"]), "serial", *arguments], capture_output=True,
                            text=True, timeout=120)
    assert serial.returncode == 0, serial.stdout + serial.stderr
    assert serial.stdout.count("\n") == 3
    for run in range(20):
        threaded = subprocess.run(["env", "-i", str(hosts["threads"]), "threads", *arguments],
                                  capture_output=True, text=True, timeout=120)
        assert (threaded.returncode, threaded.stdout) == (0, serial.stdout), (run, threaded.stderr)


def _plant(folder: Path, markers: Path) -> dict[str, str]:
    """Files a careless or hostile working folder holds; each writes a marker file if Python runs it."""
    def payload(name: str) -> str:
        return f"open({str(markers / name)!r}, 'w').close()\n"

    for level, venv in (("cwd", folder), ("parent", folder.parent)):
        (venv / "pyvenv.cfg").write_text(f"home = {Path(shutil.which('python3') or '/usr/bin').parent}\n"
                                         "include-system-site-packages = false\nversion = 3.11.7\n")
        site = venv / "lib" / "python3.11" / "site-packages"
        site.mkdir(parents=True, exist_ok=True)
        (site / "planted.pth").write_text(f"import os; {payload('pth-' + level).strip()}\n")
    (folder / "json.py").write_text(payload("json-in-cwd"))
    pythonpath = folder / "pythonpath"
    pythonpath.mkdir()
    (pythonpath / "sitecustomize.py").write_text(payload("sitecustomize"))
    home = folder / "home"
    user_site = home / ".local" / "lib" / "python3.11" / "site-packages"
    user_site.mkdir(parents=True)
    (user_site / "usercustomize.py").write_text(payload("usercustomize"))
    startup = folder / "startup.py"
    startup.write_text(payload("pythonstartup"))
    return {"PYTHONPATH": str(pythonpath), "HOME": str(home), "PYTHONSTARTUP": str(startup),
            "PYTHONHOME": "/nonexistent", "PYTHONINSPECT": "1", "PYTHONVERBOSE": "1"}


def test_planted_venv_pth_and_customize_files_never_run(hosts, extracted, tmp_path):
    """No planted file runs, the PYTHON* variables change nothing, the outputs are the clean run's."""
    folder, guid = extracted["TrackModule"]
    clean = _rows(_run_track(hosts, folder, guid))
    markers = tmp_path / "markers"
    markers.mkdir()
    work = tmp_path / "project" / "work"
    work.mkdir(parents=True)
    env = _plant(work, markers)
    result = _run_track(hosts, folder, guid, env=env, cwd=work)
    assert sorted(p.name for p in markers.iterdir()) == []
    assert _rows(result) == clean


def _without_recorded_interpreter(folder: Path, target: Path) -> Path:
    """A copy of the extracted FMU whose python_runtime.txt names an interpreter that does not exist."""
    shutil.copytree(folder, target)
    runtime = target / "resources" / shim.RUNTIME_FILE_NAME
    lines = runtime.read_text().splitlines()
    moved = [f"{k}=/nonexistent{v}" if k in ("executable", "libpython", "home") else f"{k}={v}"
             for k, v in (line.split("=", 1) for line in lines)]
    runtime.write_text("\n".join(moved) + "\n")
    return target


def _system_python() -> Path:
    """The CPython the search must find under ``env -i``: python3.11 in the system's default path."""
    for folder in ("/bin", "/usr/bin"):
        candidate = Path(folder) / "python3.11"
        if candidate.exists():
            return candidate.resolve()
    pytest.fail("no system python3.11: scripts/setup.sh installs Debian's python3 and libpython3-dev")


def test_fmu_without_its_recorded_interpreter_finds_the_system_cpython(hosts, extracted, tmp_path):
    """The recorded interpreter gone: the FMU starts the system's python3.11, outputs bit-identical."""
    folder, guid = extracted["TrackModule"]
    original = _rows(_run_track(hosts, folder, guid))
    moved = _without_recorded_interpreter(folder, tmp_path / "elsewhere" / "TrackModule")
    result = _run_track(hosts, moved, guid)
    assert _rows(result) == original
    assert f"using {_system_python()} (CPython 3.11)" in result.stdout
    assert "the recorded interpreter /nonexistent" in result.stdout


def test_fmu_kit_python_chooses_the_interpreter(hosts, extracted, tmp_path):
    """FMU_KIT_PYTHON names the interpreter; one that does not exist is refused with its name."""
    folder, guid = extracted["TrackModule"]
    moved = _without_recorded_interpreter(folder, tmp_path / "TrackModule")
    chosen = _run_track(hosts, moved, guid, env={"FMU_KIT_PYTHON": str(_system_python())})
    assert _rows(chosen) == _rows(_run_track(hosts, folder, guid))
    refused = _run_track(hosts, folder, guid, env={"FMU_KIT_PYTHON": "/nonexistent/python3.11"})
    assert refused.returncode == 2, refused.stdout + refused.stderr
    assert "FMU_KIT_PYTHON=/nonexistent/python3.11 cannot run this FMU: cannot be started" in refused.stdout


def test_no_cpython_at_all_is_one_message_listing_what_was_tried(hosts, extracted, tmp_path):
    """With /usr/bin and /usr/local/bin empty (a private mount namespace), instantiation names every try."""
    folder, guid = extracted["TrackModule"]
    moved = _without_recorded_interpreter(folder, tmp_path / "TrackModule")
    empty = tmp_path / "empty"
    empty.mkdir()
    env_program = shutil.copy(shutil.which("env"), tmp_path / "env")  # /usr/bin/env is hidden too
    hide = f"/usr/bin/mount --bind {empty} /usr/local/bin && /usr/bin/mount --bind {empty} /usr/bin && exec \"$@\""
    result = _run_track(hosts, moved, guid, prefix=("unshare", "--mount", "/bin/sh", "-c", hide, "hide"),
                        env_program=str(env_program))
    assert result.returncode == 2, result.stdout + result.stderr
    failure = [line for line in result.stdout.splitlines() if "no CPython >= 3.11" in line]
    assert len(failure) == 1, result.stdout
    assert "FMU_KIT_PYTHON unset; the recorded /nonexistent" in failure[0]
    assert "python3.20..3.11 and python3 in /bin:/usr/bin:/usr/local/bin:/usr/bin:/bin" in failure[0]


def test_resource_folder_with_spaces_and_non_ascii_characters_in_the_c_locale(hosts, extracted, tmp_path):
    """An FMU extracted under 'Fahrzeug Lenkung/Kettenfahrzeug ÄÖÜ ß 履帯' runs, LC_ALL=C, as elsewhere."""
    folder, guid = extracted["TrackModule"]
    moved = tmp_path / "Fahrzeug Lenkung" / "Kettenfahrzeug ÄÖÜ ß 履帯"
    shutil.copytree(folder, moved)
    assert _rows(_run_track(hosts, moved, guid, env={"LC_ALL": "C"})) == _rows(_run_track(hosts, folder, guid))


_FMPY_THREADS = '''
import sys, threading
from cosim.host import FmuFile
files = {name: FmuFile(path) for name, path in zip(("TrackModule", "Chassis"), sys.argv[1:3])}
barrier, results = threading.Barrier(2), {}

def run(name, output):
    barrier.wait()
    instance = files[name].instantiate(name)
    instance.initialize()
    for k in range(3):
        instance.step(k * 1e-3, 1e-3)
    results[name] = instance.get(output)[0].hex()
    instance.free()

threads = [threading.Thread(target=run, args=item) for item in (("TrackModule", "F_L"), ("Chassis", "v_x_left"))]
for thread in threads:
    thread.start()
for thread in threads:
    thread.join()
print(sorted(results.items()))
for fmu in files.values():
    fmu.close()
'''


def test_two_fmus_instantiated_from_two_threads_in_fmpy(built_fmus):
    """The same in a fresh Python process through fmpy: 5 runs, each the same outputs."""
    paths = [str(built_fmus[name]) for name in ("TrackModule", "Chassis")]
    outputs = set()
    for _ in range(5):
        result = subprocess.run([sys.executable, "-c", _FMPY_THREADS, *paths], capture_output=True, text=True,
                                timeout=120, cwd=Path(__file__).resolve().parents[1])
        assert result.returncode == 0, result.stderr
        outputs.add(result.stdout)
    assert len(outputs) == 1 and "TrackModule" in outputs.pop()


def test_host_that_started_python_itself_runs_the_fmu_in_its_interpreter(extracted, compile_c_host):
    """A C host embedding Python (started on its main thread) runs TrackModule from another thread in it."""
    libdir = sysconfig.get_config_var("LIBDIR")
    exe = compile_c_host(HOSTS / "python_host.c", f"-I{sysconfig.get_paths()['include']}", f"-L{libdir}",
                         f"-Wl,-rpath,{libdir}", f"-lpython{sysconfig.get_python_version()}", "-lpthread")
    folder, guid = extracted["TrackModule"]
    vr = _variables(folder)["F_L"].valueReference
    result = subprocess.run(["env", "-i", str(exe), str(folder), "TrackModule", guid, str(vr), sys.base_prefix],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    assert result.stdout.splitlines()[1:] == ["same interpreter", "host done"]

"""The project's real FMUs in a C host with an empty environment.

tests/c_host_fmus/fmu_host.c is a plain FMI 2.0 importer compiled here with
the machine's C compiler; it loads an FMU's shared library with dlopen and
calls fmi2Instantiate, fmi2SetReal, initialisation, a few fmi2DoStep and
fmi2GetReal, fmi2Terminate and fmi2FreeInstance.  It runs under ``env -i``:
no PATH, PYTHONHOME, PYTHONPATH or LD_LIBRARY_PATH, so the FMU has to find
and start the Python it was built with (and that environment's
site-packages) by itself.  Its outputs must equal those that fmpy reads from
the same FMU, with the same calls, in this Python process.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

import build
from cosim.host import FmuFile
from track_cosim.crosscheck import EXPERIMENTS, experiment_for

HOST_SOURCE = Path(__file__).resolve().parent / "c_host_fmus" / "fmu_host.c"
STEPS = 5


@pytest.fixture(scope="module")
def fmu_host(compile_c_host) -> Path:
    """The C host, compiled with the machine's compiler (``cc``) and nothing but libdl."""
    return compile_c_host(HOST_SOURCE)


def _run_in_c_host(fmu_host: Path, unzip_dir: Path, identifier: str, guid: str, step: float,
                   sets: dict[int, float], gets: list[int]) -> subprocess.CompletedProcess:
    arguments = [f"s:{vr}={value!r}" for vr, value in sets.items()] + [f"g:{vr}" for vr in gets]
    return subprocess.run(["env", "-i", str(fmu_host), str(unzip_dir), identifier, guid, repr(step), str(STEPS),
                           *arguments], capture_output=True, text=True, timeout=120)


def _parse(stdout: str) -> list[tuple[float, dict[int, float]]]:
    rows = []
    for line in stdout.splitlines():
        if line.startswith("t="):
            time, *pairs = line.split()
            rows.append((float(time[2:]), {int(k): float(v) for k, v in (p.split("=") for p in pairs)}))
    return rows


@pytest.mark.parametrize("identifier", [identifier for identifier, _, _ in build.FMUS])
def test_real_fmu_in_c_host_under_env_i_matches_fmpy(identifier, built_fmus, fmu_host):
    """Every FMU of the build runs in the C host without any environment, with fmpy's results."""
    with FmuFile(built_fmus[identifier]) as fmu:
        experiment, _, _, step = experiment_for(fmu)
        # Inputs held at the values they reach at the end of the cross-check run
        # (track_cosim.crosscheck), so the FMU is driven away from its start state.
        inputs = {name: table[-1][1] for name, table in experiment.inputs.items()}
        variables = fmu.variables
        sets = {variables[name].valueReference: value for name, value in inputs.items()}
        outputs = [v.name for v in fmu.model_description.modelVariables
                   if v.causality == "output" and v.type == "Real"]
        gets = [variables[name].valueReference for name in outputs]

        result = _run_in_c_host(fmu_host, Path(fmu.unzip_dir), identifier, fmu.model_description.guid, step,
                                sets, gets)
        assert result.returncode == 0, result.stdout + result.stderr
        assert result.stdout.splitlines()[-1] == "host done"
        c_rows = _parse(result.stdout)
        assert len(c_rows) == STEPS + 1

        # The same calls through fmpy in this (Python) process.
        instance = fmu.instantiate("fmpy", start_values=inputs)
        try:
            instance.initialize()
            expected = [(0.0, instance.get(*outputs))]
            for k in range(STEPS):
                instance.step(k * step, step)
                expected.append(((k + 1) * step, instance.get(*outputs)))
        finally:
            instance.free()

    moved = False
    for (c_time, c_values), (time, values) in zip(c_rows, expected):
        assert c_time == pytest.approx(time, rel=1e-15, abs=1e-15)
        for name, vr, value in zip(outputs, gets, values):
            assert c_values[vr] == pytest.approx(value, rel=1e-13, abs=1e-300), (identifier, name, time)
        moved = moved or any(c_values[vr] != c_rows[0][1][vr] for vr in gets)
    if identifier in EXPERIMENTS:  # (a model without a cross-check experiment may rest)
        assert moved, f"{identifier}: no output changed over {STEPS} steps; the run shows nothing"


def test_c_host_under_env_i_gets_fmi2error_naming_an_input_outside_its_range(built_fmus, fmu_host):
    """fmi2SetReal of v_x = 1e300 (beyond its declared range) returns fmi2Error with the reason in the log."""
    with FmuFile(built_fmus["TrackModule"]) as fmu:
        v_x = fmu.variables["v_x"]
        assert float(v_x.max) < 1e300
        result = _run_in_c_host(fmu_host, Path(fmu.unzip_dir), "TrackModule", fmu.model_description.guid, 1e-3,
                                {v_x.valueReference: 1e300}, [])
    assert result.returncode == 1, result.stdout + result.stderr
    assert "SetReal(c, set_vr, n_set, set_value) returned 3" in result.stderr  # fmi2Error, not fmi2Fatal
    assert any(line.startswith("[log 3 c_host") and "input v_x = 1e+300 is refused" in line
               for line in result.stdout.splitlines()), result.stdout

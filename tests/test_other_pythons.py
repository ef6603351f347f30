"""The FMUs and the stationary analysis give the same bits on CPython 3.12 and 3.13 as on 3.11.

The other interpreters are pyenv's shared-library CPythons
(``$(pyenv root)/versions/3.X.*``), each in ``.venv-3.X`` with fmpy, numpy and
scipy of ``.venv``'s versions (``scripts/setup.sh`` makes it where pyenv has
that CPython); the tests of an interpreter that is not there are skipped,
saying why.  The FMUs run their bundled sources on those (their compiled
modules are 3.11's), the project's code its sources; both must give 3.11's
results bit for bit:

- every FMU under fmpy over its cross-check experiment (``_in.csv``,
  ``_ref.opt``), every output at every communication point;
- the brake-steer scenario's stationary torques (``brake_steer_torques``),
  which start every brake-steer run; Python 3.12's ``sum()`` of floats
  rounds differently from 3.11's, so the stationary analysis adds in a fixed
  order instead.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow  # subprocesses in other interpreters: not in the quick run

ROOT = Path(__file__).resolve().parents[1]
OTHER_MINORS = ("3.12", "3.13")


_SIMULATE = """
import sys
import numpy as np
import fmpy
from fmpy.util import read_csv, read_ref_opt_file
folder, out = sys.argv[1], sys.argv[2]
for identifier in sys.argv[3:]:
    opt = read_ref_opt_file(f"{folder}/{identifier}_ref.opt")
    result = fmpy.simulate_fmu(f"{folder}/{identifier}.fmu", stop_time=opt["StopTime"], step_size=opt["StepSize"],
                               output_interval=opt["StepSize"], input=read_csv(f"{folder}/{identifier}_in.csv"))
    np.save(f"{out}/{identifier}.npy", result)
print(sys.version_info[:2])
"""

_TORQUES = """
import sys
sys.path.insert(0, sys.argv[1])
from track_cosim.stationary import brake_steer_torques
torques = brake_steer_torques(4.0, 2.0)  # scenarios/brake-steer.toml: u = 4 m/s, k_b = 2
print(torques.engine.hex(), torques.brake.hex())
"""


def _run(python: Path | str, script: str, *arguments: str) -> str:
    result = subprocess.run([str(python), "-c", script, *arguments], capture_output=True, text=True, timeout=900,
                            cwd=ROOT)
    assert result.returncode == 0, result.stdout + result.stderr
    return result.stdout


@pytest.fixture(scope="module")
def fmus_on_311(built_fmus, tmp_path_factory) -> tuple[Path, list[str], Path]:
    """Every FMU run under fmpy on this (3.11) Python: (their folder, identifiers, the results' folder)."""
    folder = next(iter(built_fmus.values())).parent
    identifiers = sorted(path.stem for path in built_fmus.values()
                         if path.suffix == ".fmu" and (folder / f"{path.stem}_in.csv").is_file())
    out = tmp_path_factory.mktemp("fmpy-3.11")
    _run(sys.executable, _SIMULATE, str(folder), str(out), *identifiers)
    return folder, identifiers, out


@pytest.mark.parametrize("minor", OTHER_MINORS)
def test_fmus_under_fmpy_give_the_bits_of_311(minor, fmus_on_311, tmp_path, other_python):
    """Each FMU under fmpy on CPython 3.X: every output at every point bit-identical to 3.11."""
    python = other_python(minor)
    folder, identifiers, reference = fmus_on_311
    assert identifiers, "no FMU with cross-check files"
    assert _run(python, _SIMULATE, str(folder), str(tmp_path), *identifiers).strip() == str(
        tuple(int(part) for part in minor.split(".")))
    for identifier in identifiers:
        ours, theirs = np.load(reference / f"{identifier}.npy"), np.load(tmp_path / f"{identifier}.npy")
        assert ours.dtype == theirs.dtype and ours.shape == theirs.shape, identifier
        assert ours.tobytes() == theirs.tobytes(), f"{identifier}: CPython {minor} differs from 3.11"


@pytest.mark.parametrize("minor", OTHER_MINORS)
def test_brake_steer_torques_give_the_bits_of_311(minor, other_python):
    """The stationary torques of the brake-steer scenario: the same bits on 3.X as on 3.11."""
    python = other_python(minor)
    assert _run(python, _TORQUES, str(ROOT)) == _run(sys.executable, _TORQUES, str(ROOT))

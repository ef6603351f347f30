"""Each FMU runs its own bundled Python code, whatever else the process has imported.

pythonfmu imports an FMU's packages by name into the one ``sys.modules`` of
the process; the FMUs of this project bundle theirs under names private to
the FMU and its sources (:mod:`fmu_build.packaging`).  These tests run, through
fmpy, in fresh processes (so that every load is the first): a third-party
pythonfmu FMU bundling a package named ``fmu_kit`` beside the TrackModule in
both load orders, two TrackModule builds whose sources differ in one
constant, and the TrackModule in a process that has the project's own
``fmu_kit`` and ``track_fmu`` imported.  Each must give the outputs it gives
alone, and run the modules it carries.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from sources import copy_sources

pytestmark = pytest.mark.slow  # long runs, subprocesses or third-party tools: not in the quick run

ROOT = Path(__file__).resolve().parents[1]
PROBE = ROOT / "tests" / "fmu_probe.py"

PLAIN_VALUE = 7.25
"""The output of the third-party FMU, from its own ``fmu_kit`` package."""

# a turning, sliding track, where every friction parameter shows in the forces
TRACK_INPUTS = ":v_x=4.0,v_y=0.1,omega_z=0.3,tau_drive=1000.0"


def probe(*arguments: str) -> list[dict]:
    done = subprocess.run([sys.executable, str(PROBE), *arguments], capture_output=True, text=True,
                          timeout=300, cwd=ROOT)
    assert done.returncode == 0, done.stderr[-4000:]
    return json.loads(done.stdout)


def assert_runs_its_own_code(run: dict) -> None:
    """Every module along the run's slave class comes from its FMU, none under a plain project name."""
    assert "error" not in run, run
    modules = dict(run["slave_modules"])
    for name, file in modules.items():
        assert file.startswith(run["unzip_dir"] + "/resources/"), f"{name} ran from {file}"


@pytest.fixture(scope="module")
def plain_fmu(tmp_path_factory) -> Path:
    """A plain pythonfmu FMU whose script imports its output from a bundled package named ``fmu_kit``."""
    src = tmp_path_factory.mktemp("plain")
    (src / "fmu_kit").mkdir()
    (src / "fmu_kit" / "__init__.py").write_text("")
    (src / "fmu_kit" / "answer.py").write_text(f"VALUE = {PLAIN_VALUE!r}\n")
    (src / "plainanswer.py").write_text(textwrap.dedent("""
        from pythonfmu import Fmi2Causality, Fmi2Slave, Real

        from fmu_kit.answer import VALUE


        class PlainAnswer(Fmi2Slave):
            def __init__(self, **kwargs):
                super().__init__(**kwargs)
                self.value = VALUE
                self.register_variable(Real("value", causality=Fmi2Causality.output))

            def do_step(self, current_time, step_size):
                return True
    """))
    build = ("from pythonfmu import FmuBuilder; "
             "FmuBuilder.build_FMU('plainanswer.py', dest='out', project_files=['fmu_kit'])")
    # run in src, so that the script's fmu_kit (not the project's) is the one importable
    done = subprocess.run([sys.executable, "-c", build], cwd=src, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-4000:]
    return src / "out" / "PlainAnswer.fmu"


@pytest.mark.parametrize("track_first", [True, False], ids=["TrackModule first", "plain FMU first"])
def test_a_third_party_fmu_with_its_own_fmu_kit_and_the_track_module_run_side_by_side(
        built_fmus, plain_fmu, track_first):
    track, plain = str(built_fmus["TrackModule"]) + TRACK_INPUTS, str(plain_fmu)
    track_alone, = probe(track)
    plain_alone, = probe(plain)
    together = probe(track, plain) if track_first else probe(plain, track)[::-1]
    for run in together:
        assert_runs_its_own_code(run)
    assert plain_alone["outputs"] == together[1]["outputs"] == {"value": PLAIN_VALUE}
    assert together[0]["outputs"] == track_alone["outputs"]


@pytest.fixture(scope="module")
def changed_track_fmu(tmp_path_factory) -> Path:
    """The TrackModule built from a copy of the sources whose default mu_L is half the project's."""
    copy = tmp_path_factory.mktemp("changed")
    copy_sources(copy)
    track = copy / "track_fmu" / "track.py"
    source = track.read_text()
    default = "    mu_L: float = 0.7\n"
    assert source.count(default) == 1
    track.write_text(source.replace(default, "    mu_L: float = 0.35\n"))
    done = subprocess.run([sys.executable, str(copy / "build.py"), "--dest", str(copy / "dist")], cwd=copy,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-4000:]
    return copy / "dist" / "TrackModule.fmu"


def test_two_track_module_builds_from_different_sources_each_run_their_own_code(built_fmus, changed_track_fmu):
    original, changed = str(built_fmus["TrackModule"]) + TRACK_INPUTS, str(changed_track_fmu) + TRACK_INPUTS
    original_alone, = probe(original)
    changed_alone, = probe(changed)
    assert original_alone["outputs"]["F_L"] != changed_alone["outputs"]["F_L"]  # the constant shows
    for pair in ((original, changed), (changed, original)):
        first, second = probe(*pair)
        assert_runs_its_own_code(first)
        assert_runs_its_own_code(second)
        alone = {original: original_alone, changed: changed_alone}
        assert first["outputs"] == alone[pair[0]]["outputs"]
        assert second["outputs"] == alone[pair[1]]["outputs"]


def test_the_track_module_runs_its_bundled_code_beside_the_projects_own_imports(built_fmus):
    track = str(built_fmus["TrackModule"]) + TRACK_INPUTS
    alone, = probe(track)
    beside, = probe("--import-project", str(ROOT), track)
    assert beside["outputs"] == alone["outputs"]
    assert_runs_its_own_code(beside)
    modules = dict(beside["slave_modules"])
    assert len(modules) >= 4  # entry, shell, fmu_kit's FmuSlave, pythonfmu's Fmi2Slave
    for name in modules:
        assert name.split(".")[0] not in ("fmu_kit", "track_fmu", "pythonfmu"), name

"""An FMU that fails by itself mid-run stops the master cleanly.

The test double ``tests/fault_fmu`` (FaultInjector) is built with
:func:`fmu_build.packaging.build_fmu` like the real FMUs (same shim, same
pythonfmu) and added as instance ``faulty`` to the vehicle system
(TrackedVehicle.ssp as built), fed by ``track_left.F_L``.  At
``faulty.fail_time`` its step fails.  Through :class:`cosim.master.Master`
and through the ``track-cosim`` CLI: the run stops with the instance and the
time in the message, every row up to the failure is kept (in the CSV for the
CLI, exit status 1), and every extraction of the SSP and of each FMU is
handed back to the process (:mod:`cosim.files`, which keeps them in its own
temporary folder for the next run and removes it at exit): none is held
afterwards, and the tests give ``tempfile`` a private folder and find nothing
in it but the process's folder.
"""

from __future__ import annotations

import sys
import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the test double's package

from fmu_build.packaging import build_fmu  # noqa: E402
from track_cosim import cli  # noqa: E402
from cosim import files  # noqa: E402
from cosim.master import CosimulationError, Master  # noqa: E402
from cosim.ssp import SSC, SSD  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
STEP = 0.01
FAIL_TIME = 0.3


@pytest.fixture(scope="module")
def fault_fmu(tmp_path_factory):
    return build_fmu("fault_fmu.slave:FaultInjectorSlave", "FaultInjector",
                     [ROOT / "tests" / "fault_fmu", ROOT / "fmu_kit"], tmp_path_factory.mktemp("fault"))


@pytest.fixture(scope="module")
def faulty_ssp(built_fmus, fault_fmu, tmp_path_factory):
    """The vehicle system with the FaultInjector as instance ``faulty``, fed by track_left.F_L."""
    source = built_fmus["TrackedVehicle"]
    path = tmp_path_factory.mktemp("ssp") / "Faulty.ssp"
    with zipfile.ZipFile(source) as package:
        root = ET.fromstring(package.read("SystemStructure.ssd"))
        members = {name: package.read(name) for name in package.namelist() if name != "SystemStructure.ssd"}
    system = root.find(f"{{{SSD}}}System")
    component = ET.SubElement(system.find(f"{{{SSD}}}Elements"), f"{{{SSD}}}Component", {
        "name": "faulty", "type": "application/x-fmu-sharedlibrary", "source": "resources/FaultInjector.fmu"})
    connectors = ET.SubElement(component, f"{{{SSD}}}Connectors")
    for name, kind, unit in (("u", "input", "1"), ("t", "output", "s"), ("y", "output", "s")):
        connector = ET.SubElement(connectors, f"{{{SSD}}}Connector", {"name": name, "kind": kind})
        ET.SubElement(connector, f"{{{SSC}}}Real", {"unit": unit})
    ET.SubElement(system.find(f"{{{SSD}}}Connections"), f"{{{SSD}}}Connection", {
        "startElement": "track_left", "startConnector": "F_L", "endElement": "faulty", "endConnector": "u"})
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as package:
        package.writestr("SystemStructure.ssd", ET.tostring(root, xml_declaration=True, encoding="UTF-8"))
        for name, data in members.items():
            package.writestr(name, data)
        package.write(fault_fmu, "resources/FaultInjector.fmu")
    return path


class PrivateTmp:
    """tempfile's folder for one test, and the extractions held before it (by other tests' fixtures)."""

    def __init__(self, folder: Path):
        self.folder = folder
        self.held = set(files.in_use())

    def held_now(self) -> set[str]:
        """The extractions held now that were not held before the test."""
        return set(files.in_use()) - self.held

    def left_behind(self) -> list[str]:
        """What the folder holds besides the process's folder of extractions, and the test's extractions
        still held."""
        others = [p.name for p in self.folder.iterdir() if not p.name.startswith(files.PREFIX)]
        return others + sorted(self.held_now())


@pytest.fixture
def private_tmp(tmp_path, monkeypatch) -> PrivateTmp:
    """tempfile's folder for this test only: whatever fmpy or the master leave there is theirs."""
    folder = tmp_path / "tmp"
    folder.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(folder))
    return PrivateTmp(folder)


def straight_running(master: Master) -> dict:
    """Start values of straight running at 4 m/s (no slip), so the run before the fault is quiet."""
    speed = 4.0
    start = {name: float(master.instances[instance].fmu.variables[variable].start)
             for name, (instance, variable) in {"D": ("track_left", "D_drive"),
                                                "U_t": ("transmission", "U_t")}.items()}
    return {"chassis.u_start": speed, "track_left.v_belt_start": speed, "track_right.v_belt_start": speed,
            "track_left.jacobian_step": STEP, "track_right.jacobian_step": STEP,
            "transmission.omega_carrier_start": speed / (0.5 * start["D"]) * start["U_t"]}


@pytest.mark.parametrize("mode,what", [(0, "injected fault at t = 0.3 s"), (1, "integral = nan"),
                                       (2, "output y = inf is not finite")])
def test_the_master_stops_at_the_failing_step_keeping_every_row_before(faulty_ssp, private_tmp, mode, what):
    with pytest.raises(CosimulationError) as failure:
        with Master(faulty_ssp) as master:
            assert len(private_tmp.held_now()) == 1 + 4  # the SSP and its four FMUs, extracted
            master.set_start_values({**straight_running(master), "faulty.fail_time": FAIL_TIME,
                                     "faulty.fail_mode": mode})
            master.run(1.0, STEP)
    message = str(failure.value)
    print(message)
    assert "instance faulty" in message and what in message, message
    rows = failure.value.result.rows
    time = failure.value.result.column("time")
    if mode == 2:  # the step succeeds; the output read after it is refused: t = 0.31 s is not recorded
        assert "fmi2GetReal failed at t = 0.31 s" in message
        last = FAIL_TIME
    else:
        assert "fmi2DoStep failed at t = 0.3 s" in message
        last = FAIL_TIME  # the row at t = 0.3 s is recorded before the failing step from it
    expected = np.arange(0, round(last / STEP) + 1) * STEP
    assert len(rows) == len(expected) and np.allclose(time, expected, rtol=0, atol=1e-12)
    # the fault FMU's own clock is in the record: every row is a real, completed communication point
    assert np.allclose(failure.value.result.column("faulty.t"), expected, rtol=0, atol=1e-9)
    assert np.all(np.isfinite(rows))
    assert private_tmp.left_behind() == []  # the SSP's and every FMU's extraction are handed back


def test_the_cli_writes_the_rows_before_the_failure_and_exits_non_zero(faulty_ssp, private_tmp, tmp_path,
                                                                       capsys):
    scenario = tmp_path / "faulty.toml"
    scenario.write_text('description = "a component fails at 0.3 s"\nstop_time = 1.0\n'
                        f'step = {STEP}\nspeed = 4.0\n[parameters]\n"faulty.fail_time" = {FAIL_TIME}\n'
                        '[inputs]\n"transmission.M_engine" = 0.0\n')
    out = tmp_path / "out"
    code = cli.main(["run", str(scenario), "--ssp", str(faulty_ssp), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 1, err
    assert "instance faulty" in err and "t = 0.3 s" in err and "injected fault" in err, err
    csv = out / "faulty.csv"
    header = csv.read_text().splitlines()[0].split(",")
    rows = np.loadtxt(csv, delimiter=",", skiprows=2)  # after the names and the units
    assert header[0] == "time" and "faulty.t" in header
    assert len(rows) == round(FAIL_TIME / STEP) + 1
    assert rows[-1, 0] == pytest.approx(FAIL_TIME, abs=1e-12)
    assert np.allclose(rows[:, header.index("faulty.t")], rows[:, 0], atol=1e-9)
    assert not (out / "faulty.png").exists()  # a failed run is not plotted as if it were complete
    assert private_tmp.left_behind() == []


def test_a_failed_run_leaves_the_process_able_to_run_again(faulty_ssp, private_tmp):
    """After a failure and clean-up, the same system runs again and fails at the same row."""
    lengths = []
    for _ in range(2):
        with pytest.raises(CosimulationError) as failure:
            with Master(faulty_ssp) as master:
                master.set_start_values({**straight_running(master), "faulty.fail_time": FAIL_TIME})
                master.run(1.0, STEP)
        lengths.append(len(failure.value.result.rows))
    assert lengths == [round(FAIL_TIME / STEP) + 1] * 2
    assert private_tmp.left_behind() == []

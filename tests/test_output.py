"""What ``track-cosim run`` records and writes: --output-interval, --output-variables, --output-file,
the units row of the CSV, the units of the Parquet results, the progress bar and --quiet.

Every run here is real (the master on the built FMUs, the command in a subprocess); the
units are compared with the FMUs' model descriptions, read by fmpy.
"""

from __future__ import annotations

import fnmatch
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.dataset
import pyarrow.parquet as pq
import pytest
from fmpy import read_model_description

from cosim.master import Master
from cosim.results import read_csv
from cosim.ssp import read_system

pytestmark = pytest.mark.slow  # long runs, subprocesses or third-party tools: not in the quick run

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def dist(built_fmus) -> Path:
    return built_fmus["TrackedVehicle"].parent


def cli(*args, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "track_cosim", *map(str, args)], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


def declared_units(dist: Path) -> dict[str, str]:
    """``instance.variable`` -> unit of every output, from the model descriptions of the system's FMUs."""
    system = read_system(dist / "TrackedVehicle.ssp")
    units = {}
    for instance, source in system.components.items():
        description = read_model_description(str(dist / Path(source).name))
        units.update({f"{instance}.{v.name}": v.unit or "" for v in description.modelVariables
                      if v.causality == "output"})
    return units


def test_interval_and_a_glob_selection_give_exactly_the_rows_and_columns_asked(dist, tmp_path):
    target = tmp_path / "variants" / "slow.csv"
    done = cli("run", "brake-steer", "--dist", dist, "--stop", "1", "--step", "0.01", "--output-interval", "0.1",
               "--output-variables", "chassis.r", "track_*.F_L", "--output-file", target)
    assert done.returncode == 0, done.stderr
    result = read_csv(target)
    assert result.columns == ["time", "chassis.r", "track_left.F_L", "track_right.F_L"]
    assert result.column("time") == pytest.approx(np.arange(11) * 0.1)
    assert target.with_suffix(".png").stat().st_size > 10_000  # the plot's signals are recorded besides
    assert not (tmp_path / "brake-steer.csv").exists() and not (ROOT / "results" / "slow.csv").exists()


def test_a_pattern_selects_every_output_it_matches_in_record_order(dist):
    with Master(dist / "TrackedVehicle.ssp") as master:
        every = master.outputs
        result = master.run(0.05, 0.01, outputs=["chassis.*", "transmission.omega_brake_?eft"])
    expected = [n for n in every if fnmatch.fnmatchcase(n, "chassis.*")] + ["transmission.omega_brake_left"]
    assert result.columns == ["time"] + sorted(expected, key=every.index)
    assert result.rows.shape == (6, len(expected) + 1)


def test_the_units_row_is_the_model_descriptions_units(dist, tmp_path):
    done = cli("run", "straight", "--dist", dist, "--stop", "0.1", "--out", tmp_path)
    assert done.returncode == 0, done.stderr
    names, units = (tmp_path / "straight.csv").read_text().splitlines()[:2]
    declared = {"time": "s", **declared_units(dist)}
    assert names.split(",")[0] == "time" and len(names.split(",")) == len(declared)
    assert dict(zip(names.split(","), units.split(","))) == {name: declared[name] for name in names.split(",")}
    assert units.startswith("s,") and "N.m" in units.split(",") and "m/s" in units.split(",")


def test_the_parquet_fields_carry_the_units(dist, tmp_path):
    from track_cosim.sweep import FIGURE_UNITS, parse_axis, read_table, run_sweep

    report = run_sweep("straight", [parse_axis("chassis.m=12000,14000")], dist / "TrackedVehicle.ssp", tmp_path,
                       fixed={"stop_time": 0.2}, workers=1, progress=False, pictures=False)
    assert report.ran == 2 and report.failed == 0
    declared = declared_units(dist)
    row = read_table(tmp_path)[0]
    series = pq.read_schema(tmp_path / row["series"])
    assert series.field("time").metadata == {b"unit": b"s"}
    for name in series.names[1:]:
        assert series.field(name).metadata[b"unit"].decode() == declared[name], name
    table = pyarrow.dataset.dataset(tmp_path / "points").schema  # the points' files as one table
    assert table.field("chassis.m").metadata == {b"unit": b"kg"}  # the swept parameter's, from the FMU
    assert table.field("settled_yaw_rate").metadata == {b"unit": FIGURE_UNITS["settled_yaw_rate"].encode()}


def test_output_interval_writes_100_times_fewer_rows(dist, tmp_path):
    every = cli("run", "straight", "--dist", dist, "--step", "1e-3", "--stop", "2", "--output-file",
                tmp_path / "every.csv")
    sparse = cli("run", "straight", "--dist", dist, "--step", "1e-3", "--stop", "2", "--output-interval", "0.1",
                 "--output-file", tmp_path / "sparse.csv")
    assert every.returncode == sparse.returncode == 0, every.stderr + sparse.stderr
    full, few = read_csv(tmp_path / "every.csv"), read_csv(tmp_path / "sparse.csv")
    assert (len(full.rows), len(few.rows)) == (2001, 21)  # every 1e-3 s, every 0.1 s, both with t = 0
    assert np.array_equal(few.rows, full.rows[::100])  # the same values at the same points
    data = {name: sum(map(len, (tmp_path / name).read_text().splitlines(True)[2:])) for name in ("every.csv",
                                                                                           "sparse.csv")}
    assert data["every.csv"] > 90 * data["sparse.csv"]  # the bytes of the rows, the two header lines aside


@pytest.mark.parametrize("arguments, words", [
    (("--output-interval", "0.015"), ("--output-interval 0.015 s", "step 0.01 s")),
    (("--output-interval", "0.005"), ("--output-interval 0.005 s", "step 0.01 s")),
    (("--output-interval", "-0.1"), ("--output-interval", "-0.1 is not positive")),
    (("--output-variables", "chassis.spede"), ("chassis.spede", "did you mean chassis.speed")),
    (("--output-variables", "track_lft.*"), ("track_lft.*", "did you mean track_left.")),
])
def test_a_bad_output_option_is_one_line_and_exit_2(dist, tmp_path, arguments, words):
    done = cli("run", "straight", "--dist", dist, "--stop", "0.1", "--out", tmp_path, *arguments)
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert done.returncode == 2 and len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    assert all(word in lines[0] for word in words), lines[0]
    assert not (tmp_path / "straight.csv").exists()


def test_a_long_run_into_a_log_file_gets_no_progress_updates(dist, tmp_path):
    done = cli("run", "straight", "--dist", dist, "--step", "1e-4", "--stop", "0.5", "--out", tmp_path)
    # several seconds (5000 steps): a terminal would show the bar
    assert done.returncode == 0, done.stderr
    assert "\r" not in done.stderr and "%" not in done.stderr and done.stderr == ""
    assert done.stdout.startswith(f"wrote {tmp_path / 'straight.csv'}")


def test_quiet_prints_nothing_on_success(dist, tmp_path):
    run = cli("run", "brake-steer", "--dist", dist, "--stop", "0.2", "--out", tmp_path, "--quiet")
    assert run.returncode == 0 and (run.stdout, run.stderr) == ("", "")
    assert len(read_csv(tmp_path / "brake-steer.csv").rows) == 21
    sweep = cli("sweep", "straight", "--dist", dist, "--grid", "speed=1,2", "--stop", "0.2", "--workers", "1",
                "--out", tmp_path / "sweep", "--quiet")
    assert sweep.returncode == 0 and (sweep.stdout, sweep.stderr) == ("", "")
    assert len(list((tmp_path / "sweep" / "points").glob("*.parquet"))) == 2


def test_the_progress_bar_shows_on_a_terminal_only():
    import io

    from track_cosim.usage import progress_bar

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    shown, piped = Terminal(), io.StringIO()
    for stream in (shown, piped):
        with progress_bar(4, "sweep", "point", stream=stream, delay=0.0, initial=1) as bar:
            bar.set_postfix(failed=1)
            bar.update(3)
    assert piped.getvalue() == ""
    last = shown.getvalue().split("\r")[-1]
    assert "4/4" in last and "failed=1" in last and "100%" in last

"""The ``track-cosim`` command line in a subprocess: one grammar for --set, one line per error, exit codes.

Exit codes (README, ``track-cosim --help``): 0 done, 1 the run failed,
2 a usage error, 130 interrupted.  A user error is one line on stderr and
never a traceback.
"""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # long runs, subprocesses or third-party tools: not in the quick run

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def dist(built_fmus) -> Path:
    return built_fmus["TrackedVehicle"].parent


def cli(*args: str, cwd: Path = ROOT, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "track_cosim", *map(str, args)], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout)


def one_error(done: subprocess.CompletedProcess, code: int, *words: str) -> str:
    """The single stderr line of a refused command, checked for the exit code and ``words``."""
    lines = [line for line in done.stderr.replace("\r", "\n").splitlines() if line.strip()]
    assert "Traceback" not in done.stderr
    assert done.returncode == code, done.stderr
    assert len(lines) == 1, done.stderr
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


def first_row(path: Path) -> dict[str, float]:
    with open(path) as handle:
        reader = csv.reader(handle)
        names, _units = next(reader), next(reader)
        return dict(zip(names, map(float, next(reader))))


# ---- 1. steady applies every setting or refuses it ------------------------------------------------
def test_steady_applies_a_setting_of_both_tracks():
    default = cli("steady", "--speed", "2")
    slippery = cli("steady", "--speed", "2", "--set", "tracks.mu_T=0.4")
    assert default.returncode == slippery.returncode == 0
    assert slippery.stdout != default.stdout  # mu_T of both tracks reaches the stationary solver


@pytest.mark.parametrize("setting, words", [
    ("chassis.mass=1", ("error: instance chassis has no settable variable 'mass'", "did you mean chassis.m")),
    ("foo.bar=1", ("error: unknown name 'foo.bar'", "track-cosim variables")),
    ("track_left.alpha=0", ("equal tracks", "tracks.alpha")),
    ("chassis.u_start=2", ("the stationary solver does not use it",)),
    ("transmission.U_p=1.5", ("outside its range [0.001, 0.999]",)),
])
def test_steady_refuses_a_setting_it_cannot_use(setting, words):
    one_error(cli("steady", "--speed", "4", "--set", setting), 2, *words)


def test_steady_applies_a_setting_on_both_tracks_one_by_one():
    both = cli("steady", "--speed", "2", "--set", "tracks.alpha=0")
    each = cli("steady", "--speed", "2", "--set", "track_left.alpha=0", "--set", "track_right.alpha=0")
    assert both.returncode == each.returncode == 0 and both.stdout == each.stdout
    assert both.stdout != cli("steady", "--speed", "2").stdout


# ---- 2. run takes the same names as sweep ---------------------------------------------------------
def test_run_takes_scenario_fields_and_both_tracks(dist, tmp_path):
    done = cli("run", "brake-steer", "--dist", dist, "--out", tmp_path, "--set", "speed=3", "--set", "k_b=1.5",
               "--set", "tracks.mu_L=0.65", "--set", "stop=0.2", "--set", "step=0.05")
    assert done.returncode == 0, done.stderr
    row = first_row(tmp_path / "brake-steer.csv")
    assert row["chassis.u"] == pytest.approx(3.0)
    with open(tmp_path / "brake-steer.csv") as handle:
        times = [line.split(",")[0] for line in handle][2:]  # after the names and the units
    assert [float(t) for t in times] == pytest.approx([0.0, 0.05, 0.1, 0.15, 0.2])


def test_run_holds_a_set_input_instead_of_the_scenario_signal(dist, tmp_path):
    done = cli("run", "straight", "--dist", dist, "--out", tmp_path, "--stop", "0.5", "--set",
               "transmission.M_engine=400")
    assert done.returncode == 0, done.stderr
    with open(tmp_path / "straight.csv") as handle:
        rows = list(csv.DictReader(handle))[1:]  # the first is the units
    assert float(rows[-1]["chassis.u"]) > float(rows[0]["chassis.u"]) + 1e-3  # the engine torque drives it


# ---- 3. user errors: no traceback, one line, exit 2 ------------------------------------------------
@pytest.mark.parametrize("arguments, words", [
    (("run", "brake-steer", "--set", "track_left.n=2.5"), ("track_left.n = 2.5", "whole number")),
    (("run", "straight", "--set", "track_left.n=2.5"), ("track_left.n = 2.5", "whole number")),
    (("run", "straight", "--stop", "nan"), ("--stop", "not a finite number")),
    (("run", "straight", "--step", "nan"), ("--step", "not a finite number")),
    (("run", "straight", "--step", "0"), ("--step", "outside its range")),
    (("run", "brake-steer", "--set", "chassis.m=nan"), ("chassis.m", "not a finite number")),
    (("run", "straight", "--set", "chassis.F_L_left=1"), ("connected to track_left.F_L",)),
    (("run", "straight", "--set", "k_b=2"), ("no brake-steer manoeuvre",)),
    (("run", "straight", "--set", "chassis.m"), ("--set takes NAME=VALUE",)),
    (("sweep", "brake-steer", "--grid", "speed=-1,0"), ("forward speed > 0",)),
    (("sweep", "brake-steer", "--grid", "chassis.mass=1,2"), ("did you mean chassis.m",)),
    (("sweep", "brake-steer"), ("--grid",)),
    (("sweep",), ("a scenario is needed",)),
    (("steady", "--speed", "nan"), ("--speed",)),
])
def test_a_usage_error_is_one_line_and_exit_2(dist, tmp_path, arguments, words):
    line = one_error(cli(*arguments, *(("--dist", dist, "--out", tmp_path / "out") if arguments[0] in
                                       ("run", "sweep") else ())), 2, *words)
    assert "stationary" not in line or "sweep" in arguments or "steady" in arguments


def test_a_typo_is_quoted_once_with_suggestions(dist, tmp_path):
    line = one_error(cli("run", "straight", "--dist", dist, "--out", tmp_path, "--set", "chassis.mass=1"), 2)
    assert line.startswith("error: instance chassis") and '"' not in line
    assert "did you mean chassis.m" in line


def test_out_naming_a_file_and_ssp_naming_a_non_zip_are_refused(dist, tmp_path):
    existing = tmp_path / "taken"
    existing.write_text("a file\n")
    one_error(cli("run", "straight", "--dist", dist, "--out", existing), 2, "a file of that name exists")
    one_error(cli("run", "straight", "--ssp", existing, "--out", tmp_path), 2, "not an SSP system file")
    one_error(cli("sweep", "straight", "--ssp", existing, "--grid", "speed=1,2", "--out", tmp_path), 2,
              "not an SSP system file")


def test_a_broken_scenario_file_is_named(dist, tmp_path):
    broken = tmp_path / "broken.toml"
    broken.write_text('description = "no closing quote\nstop_time = 1\n')
    one_error(cli("run", broken, "--dist", dist, "--out", tmp_path), 2, str(broken), "not valid TOML")


def test_output_into_a_closed_pipe_is_no_traceback():
    """As ``track-cosim steady --speed 4 | head -3``, with the reader gone before the first line is written."""
    process = subprocess.Popen([sys.executable, "-m", "track_cosim", "steady", "--speed", "4"], cwd=ROOT,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    process.stdout.close()  # the reader goes away (head has its lines)
    stderr = process.stderr.read()
    assert process.wait(timeout=120) == 141
    assert "Traceback" not in stderr and stderr.strip() == ""


def test_variables_lists_every_name_with_unit_start_and_range():
    done = cli("variables", "brake-steer")
    assert done.returncode == 0 and "Traceback" not in done.stderr
    lines = {line.split()[0]: line for line in done.stdout.splitlines()[2:]}
    assert {"speed", "brake_steer.k_b", "step", "stop_time", "tracks.mu_T", "chassis.m", "track_left.n",
            "transmission.U_p", "transmission.M_brake_left"} <= set(lines)
    assert lines["chassis.m"].split()[1:4] == ["kg", "12000", "[1,"]
    assert "whole [2, 20]" in lines["tracks.n"] and "steady" in lines["tracks.n"]
    assert lines["speed"].split()[2] == "4"  # the scenario's start speed
    assert "chassis.F_L_left" not in lines  # a connected input is not settable
    driver = cli("variables", "speed-hold").stdout
    assert "driver.K_p" in driver and "transmission.M_engine " not in driver  # the driver sets it


def test_help_states_the_exit_codes():
    done = cli("--help")
    assert done.returncode == 0
    assert all(code in done.stdout for code in ("130", "usage error", "the run failed"))


# ---- 4. Ctrl-C ------------------------------------------------------------------------------------
def _interrupt_when(process: subprocess.Popen, ready, group: bool = False, limit: float = 120.0) -> tuple[str, str]:
    deadline = time.monotonic() + limit
    while not ready():
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline, "never got ready"
        time.sleep(0.1)
    (os.killpg if group else os.kill)(process.pid, signal.SIGINT)
    return process.communicate(timeout=120)


def _stepping(pid: int, models: tuple[str, ...], work: float = 1.0):
    """A readiness test for :func:`_interrupt_when`: true once process ``pid`` has loaded the binary of
    every FMU of ``models`` (it is co-simulating) and has since used ``work`` seconds of CPU (it has
    stepped), states of the process rather than times, so a loaded machine only makes it wait longer."""
    mark = []

    def cpu_seconds() -> float:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime + stime

    def ready() -> bool:
        try:
            if not mark:
                maps = Path(f"/proc/{pid}/maps").read_text()
                if all(f"/binaries/linux64/{model}.so" in maps for model in models):
                    mark.append(cpu_seconds())
                return False
            return cpu_seconds() - mark[0] >= work
        except FileNotFoundError:  # the process has ended: _interrupt_when reports it
            return False

    return ready


@pytest.mark.skipif(not Path("/proc/self/maps").is_file(), reason="reads the process's state from /proc")
def test_ctrl_c_stops_a_run_and_keeps_what_it_computed(dist, tmp_path):
    process = subprocess.Popen([sys.executable, "-m", "track_cosim", "run", "brake-steer", "--dist", str(dist),
                                "--out", str(tmp_path), "--step", "0.001", "--stop", "500"], cwd=ROOT,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    models = ("Chassis", "CletracTransmission", "TrackModule")
    _, stderr = _interrupt_when(process, _stepping(process.pid, models))
    assert process.returncode == 130 and "Traceback" not in stderr
    last = [line for line in stderr.replace("\r", "\n").splitlines() if line.strip()][-1]
    assert last.startswith("interrupted at t = ") and "of 500 s" in last
    stopped_at = float(last.split("t = ")[1].split()[0])
    assert 0.0 < stopped_at < 500.0
    with open(tmp_path / "brake-steer.csv") as handle:
        rows = list(csv.reader(handle))
    assert float(rows[-1][0]) == pytest.approx(stopped_at, abs=1e-6)
    assert (tmp_path / "brake-steer.png").stat().st_size > 0


@pytest.mark.parametrize("group", [False, True], ids=["the client", "the process group (a terminal's Ctrl-C)"])
def test_ctrl_c_stops_a_sweep_says_what_is_saved_and_a_rerun_resumes(dist, tmp_path, group):
    from track_cosim.sweep import read_table

    command = [sys.executable, "-m", "track_cosim", "sweep", "brake-steer", "--dist", str(dist), "--workers", "2",
               "--grid", "speed=3:5:30", "--set", "step=0.002", "--set", "stop=4", "--out", str(tmp_path)]
    process = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               start_new_session=True)
    _, stderr = _interrupt_when(process, lambda: any((tmp_path / "points").glob("*.parquet")), group)
    assert process.returncode == 130 and "Traceback" not in stderr
    last = [line for line in stderr.replace("\r", "\n").splitlines() if line.strip()][-1]
    saved = len(read_table(tmp_path))
    assert 1 <= saved < 30
    assert last.startswith(f"interrupted: {saved} point{'' if saved == 1 else 's'} saved in ")
    assert "again to resume" in last
    assert all(row["status"] == "ok" for row in read_table(tmp_path))
    resumed = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert resumed.returncode == 0, resumed.stderr
    assert f"30 points: {saved} already done, {30 - saved} run now" in resumed.stdout


# ---- 5. output paths are checked before any work ---------------------------------------------------
UNWRITABLE = Path("/sys")
"""A folder that exists and takes no file, for root too (sysfs)."""


@pytest.fixture
def taken(tmp_path) -> Path:
    """A file where a folder is asked for."""
    path = tmp_path / "taken"
    path.write_text("a file\n")
    return path


@pytest.mark.skipif(not UNWRITABLE.is_dir(), reason="needs sysfs, a folder no one can write into")
@pytest.mark.parametrize("command, option, where, words", [
    (("run", "brake-steer"), "--output-file", "unwritable/x.csv", ("cannot write into the folder",)),
    (("run", "brake-steer"), "--out", "uncreatable", ("cannot create the folder",)),
    (("report", "--quick"), "--out", "taken", ("a file of that name exists",)),
    (("report", "--quick"), "--out", "uncreatable", ("cannot create the folder",)),
    (("report", "--quick"), "--out", "unwritable", ("cannot write into the folder",)),
    (("build",), "--dest", "taken", ("a file of that name exists",)),
    (("build",), "--dest", "uncreatable", ("cannot create the folder",)),
    (("sweep", "brake-steer", "--grid", "speed=3,4", "--stop", "0.1"), "--out", "uncreatable",
     ("cannot create the folder",)),
    (("sweep", "brake-steer", "--grid", "speed=3,4", "--stop", "0.1"), "--out", "unwritable",
     ("cannot write into the folder",)),
])
def test_an_output_path_that_cannot_be_written_is_refused_before_any_work(dist, taken, command, option, where,
                                                                          words):
    """One line naming the option and the path, exit 2, and nothing run: not a traceback after the whole
    run (run, report), not a raw [Errno 2] after the cluster started (sweep)."""
    path = {"taken": taken, "uncreatable": taken / "sub", "unwritable": UNWRITABLE,
            "unwritable/x.csv": UNWRITABLE / "x.csv"}[where]
    folder = path.parent if option == "--output-file" else path
    extra = ("--dist", dist) if command[0] in ("run", "report", "sweep") else ()
    line = one_error(cli(*command, *extra, option, path, timeout=120), 2, f"{option} {folder}", *words)
    assert line.startswith("error: ")


# ---- 6. no silent conflicts ---------------------------------------------------------------------
@pytest.mark.parametrize("arguments, words", [
    (("--grid", "speed=3,4", "--set", "speed=5"), ("--set speed = 5", "--grid speed", "not both")),
    (("--grid", "tracks.mu_T=0.5,0.6", "--set", "track_left.mu_T=0.4"),
     ("--set track_left.mu_T", "--grid tracks.mu_T")),
    (("--grid", "step=0.01,0.02", "--step", "0.05"), ("--step 0.05", "--grid step")),
    (("--grid", "stop=1,2", "--stop", "3"), ("--stop 3", "--grid stop_time")),
    (("--grid", "speed=3,4", "--workers", "0"), ("--workers", "at least 1")),
])
def test_a_sweep_refuses_a_value_it_would_ignore(dist, tmp_path, arguments, words):
    one_error(cli("sweep", "brake-steer", "--dist", dist, "--out", tmp_path, *arguments), 2, *words)
    assert not (tmp_path / "points").exists()


def test_run_refuses_an_output_file_that_names_a_folder(dist, tmp_path):
    one_error(cli("run", "straight", "--dist", dist, "--stop", "0.1", "--output-file", f"{tmp_path / 'somedir'}/"),
              2, "--output-file", "somedir/", "folder")
    assert not (tmp_path / "somedir").exists()


# ---- 7. what can be recorded --------------------------------------------------------------------
def test_variables_outputs_lists_what_run_records_and_the_no_output_message_points_to_it(dist, tmp_path):
    listed = cli("variables", "--outputs", "brake-steer")
    assert listed.returncode == 0, listed.stderr
    names = [line.split()[0] for line in listed.stdout.splitlines()[2:]]
    units = {line.split()[0]: line.split()[1] for line in listed.stdout.splitlines()[2:]}
    done = cli("run", "brake-steer", "--dist", dist, "--out", tmp_path, "--stop", "0.1")
    assert done.returncode == 0, done.stderr
    with open(tmp_path / "brake-steer.csv") as handle:
        header, unit_row = next(csv.reader(handle)), next(csv.reader(handle))
    assert names == header[1:]  # every column the run records, in its order, and nothing else
    recorded_units = dict(zip(header, unit_row))
    assert all(units[name] == (recorded_units[name] or "-") for name in ("chassis.u", "track_left.F_L"))
    line = one_error(cli("run", "brake-steer", "--dist", dist, "--out", tmp_path, "--output-variables", "foo*"),
                     2, "no output 'foo*'")
    assert "track-cosim variables --outputs brake-steer" in line
    driver = cli("variables", "--outputs", "speed-hold").stdout
    assert "driver.M_engine" in driver


# ---- 8. messages that name the cause ------------------------------------------------------------
def test_a_field_option_out_of_range_names_the_field(dist, tmp_path):
    line = one_error(cli("run", "straight", "--dist", dist, "--out", tmp_path, "--step", "-0.01"), 2)
    assert "argument --step: step = -0.01 s is outside its range" in line


def test_steady_names_the_friction_limit_of_a_radius_too_tight():
    done = cli("steady", "--speed", "4", "--radius", "1")
    line = one_error(done, 2)
    assert "the tightest stationary turn at this speed has a CG path radius of 3.4305 m" in line
    from track_fmu.track import TrackParameters
    from vehicle_fmus.chassis import ChassisParameters

    limit = max(TrackParameters().mu_L, TrackParameters().mu_T) * ChassisParameters().g  # 6.867 m/s2
    assert f"u^2/R = {4.0 ** 2 / 1.0:.4g} m/s2" in done.stderr
    assert f"max(mu_L, mu_T) g = {limit:.4g} m/s2" in done.stderr
    assert "not making good progress" not in done.stderr


def test_steady_names_the_tightest_radius_where_the_yaw_moment_cannot_balance():
    """4 m/s on 3 m: within the friction's u^2/R <= mu g, but no stationary turn at 4 m/s is that tight."""
    line = one_error(cli("steady", "--speed", "4", "--radius", "3"), 2)
    assert "no solution that tight at this speed" in line and "not making good progress" not in line
    assert line.endswith("the tightest stationary turn at this speed has a CG path radius of 3.4305 m")
    assert cli("steady", "--speed", "4", "--radius", "3.4305").returncode == 0


def test_steady_says_which_system_has_the_instance_it_lacks():
    line = one_error(cli("steady", "--speed", "4", "--set", "driver.K_p=1"), 2, "driver.K_p",
                     "no instance 'driver'", "TrackedVehicleWithDriver")
    assert "transmission.U_p" not in line


def test_a_grid_name_typo_gets_a_suggestion(dist, tmp_path):
    one_error(cli("sweep", "brake-steer", "--dist", dist, "--out", tmp_path, "--grid", "spede=3,4"), 2,
              "'spede'", "did you mean speed?")


def test_a_one_point_sweep_counts_one_point_and_says_why_it_draws_nothing(dist, tmp_path):
    done = cli("sweep", "brake-steer", "--dist", dist, "--out", tmp_path, "--grid", "speed=3", "--stop", "0.2",
               "--workers", "1")
    assert done.returncode == 0, done.stderr
    assert "1 point: 0 already done, 1 run now" in done.stdout and "1 points" not in done.stdout
    assert "no pictures" in done.stdout and "more than one value" in done.stdout
    assert not list(tmp_path.glob("*.png"))


def test_a_run_shorter_than_the_settling_window_says_so_and_a_large_step_is_noted(dist, tmp_path):
    done = cli("run", "brake-steer", "--dist", dist, "--out", tmp_path, "--step", "0.3", "--stop", "1")
    assert done.returncode == 0, done.stderr
    assert "shorter than the 2-s window" in done.stdout and "finite" not in done.stdout
    assert "step = 0.3 s is above 0.1 s" in done.stderr and "Traceback" not in done.stderr


def test_a_run_at_rest_states_no_radius_rather_than_nan(dist, tmp_path):
    done = cli("run", "straight", "--dist", dist, "--out", tmp_path, "--set", "speed=0", "--stop", "3")
    assert done.returncode == 0, done.stderr
    assert "nan" not in done.stdout and "no CG path radius" in done.stdout


# ---- 9. a damaged series file ---------------------------------------------------------------------
def test_a_damaged_series_file_is_warned_about_and_its_point_runs_again(dist, tmp_path):
    command = ("sweep", "brake-steer", "--dist", dist, "--out", tmp_path, "--grid", "speed=3,4", "--stop", "0.2",
               "--workers", "1")
    assert cli(*command).returncode == 0
    damaged = sorted((tmp_path / "series").glob("*.parquet"))[0]
    damaged.write_bytes(b"not a Parquet file\n")
    again = cli(*command)
    assert again.returncode == 0, again.stderr
    assert "Traceback" not in again.stderr
    assert f"{damaged} is not a whole series file" in again.stderr and "runs again" in again.stderr
    assert "2 points: 1 already done, 1 run now (0 failed)" in again.stdout
    assert (tmp_path / "families.png").stat().st_size > 0
    assert damaged.read_bytes()[:4] == b"PAR1"  # written anew


# ---- 10. Ctrl-C before and after the run --------------------------------------------------------
def _mapped(pid: int, fragment: str):
    """A readiness test: process ``pid`` has mapped a library whose path holds ``fragment``."""
    def ready() -> bool:
        try:
            return fragment in Path(f"/proc/{pid}/maps").read_text()
        except FileNotFoundError:
            return False
    return ready


@pytest.mark.skipif(not Path("/proc/self/maps").is_file(), reason="reads the process's state from /proc")
def test_ctrl_c_while_the_tool_starts_is_one_line_not_a_traceback(dist, tmp_path):
    """SIGINT once numpy's library is loaded: the tool is importing its modules (about a second)."""
    process = subprocess.Popen([sys.executable, "-m", "track_cosim", "run", "straight", "--dist", str(dist),
                                "--out", str(tmp_path), "--stop", "0.2"], cwd=ROOT, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    _, stderr = _interrupt_when(process, _mapped(process.pid, "numpy"))
    assert process.returncode == 130 and "Traceback" not in stderr, stderr
    last = [line for line in stderr.splitlines() if line.strip()][-1]
    assert last.startswith(("interrupted while starting", "interrupted at t = ")), last


def test_ctrl_c_after_the_run_says_what_is_written_and_what_is_not(dist, tmp_path):
    """SIGINT once the CSV exists: the run is over, the plot is being drawn (or the CSV written)."""
    csv_path = tmp_path / "straight.csv"
    process = subprocess.Popen([sys.executable, "-m", "track_cosim", "run", "straight", "--dist", str(dist),
                                "--out", str(tmp_path), "--stop", "0.2"], cwd=ROOT, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    _, stderr = _interrupt_when(process, csv_path.exists)
    assert process.returncode == 130 and "Traceback" not in stderr, stderr
    last = [line for line in stderr.splitlines() if line.strip()][-1]
    assert last.startswith("interrupted after the run had finished, while "), last
    wrote = last.split(": wrote ")[1]
    if wrote != "nothing":
        assert all(Path(path).is_file() for path in wrote.split(" and "))


# ---- 11. one sweep per folder -------------------------------------------------------------------
def test_a_second_sweep_into_a_folder_in_use_is_refused(dist, tmp_path):
    """While a process holds the folder's lock (as a running sweep does), a sweep into it is refused
    in one line before its cluster starts; once the lock is free the same command runs."""
    import fcntl

    from track_cosim.sweep.store import LOCK

    command = ("sweep", "brake-steer", "--dist", dist, "--out", tmp_path, "--grid", "speed=3,4", "--stop", "0.2",
               "--workers", "1")
    with open(tmp_path / LOCK, "w") as held:
        fcntl.flock(held.fileno(), fcntl.LOCK_EX)
        held.write(f"{os.getpid()}\n")
        held.flush()
        one_error(cli(*command), 2, f"--out {tmp_path}", f"another sweep (process {os.getpid()})")
        assert not (tmp_path / "points").exists()
    done = cli(*command)
    assert done.returncode == 0, done.stderr
    assert "2 points: 0 already done, 2 run now" in done.stdout

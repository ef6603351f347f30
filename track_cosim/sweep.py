"""Design sweeps: one scenario over a parameter grid, each point one co-simulation, on Dask.

    track-cosim sweep SCENARIO --grid NAME=START:STOP:N --grid NAME=V1,V2,... [--set NAME=VALUE ...]
                     [--step H] [--stop T] [--scheduler tcp://HOST:PORT | --workers N]
                     [--above-critical clamp|skip] --out DIR
    python -m track_cosim.sweep --bench          # sweep throughput on 1 and 2 workers

**Grid.** ``NAME=START:STOP:N`` is ``N`` evenly spaced values from ``START`` to
``STOP`` (both included), ``NAME=V1,V2,...`` a list; several ``--grid`` give the
cartesian product.  A name is one of :mod:`track_cosim.settings`, the grammar of
every command's ``--set`` (``track-cosim variables`` lists them; each value
is checked against the variable's declared range before any point runs):

- an FMU parameter or input ``instance.variable`` (``chassis.m``,
  ``track_left.mu_T``, ``transmission.U_p``): set before initialisation; a
  scenario input of that name is replaced by the constant;
- ``tracks.variable``: the same value on both tracks (``tracks.mu_T``,
  ``tracks.L``; with ``chassis.B`` this is the track geometry L/B);
- a scenario field: ``speed`` [m/s], ``brake_steer.k_b`` (or ``k_b``),
  ``step`` [s], ``stop_time`` (or ``stop``) [s].

**Where it runs.** By default on a local Dask cluster on 127.0.0.1 (every
port, the HTTP endpoints too, on loopback): one worker *process* per core
with one thread each, because the pythonfmu FMUs of one process share its GIL.  With ``--scheduler ADDRESS`` the
same sweep runs on an existing ``distributed`` cluster; its workers need this
project installed and the SSP file at the same path.  Each point is one
:func:`track_cosim.scenario.run_scenario` in a worker, which extracts its own
copy of the FMUs from the SSP file (FMU instances cannot cross processes).

**Results are never lost.** The client writes every point as it arrives:
``DIR/sweep.parquet`` holds one row per point (rewritten atomically after each
arrival: the file on disk always holds every point finished so far) and
``DIR/series/<point_id>.parquet`` its time series (every output as
``track-cosim run`` records them, less the coupling's step derivatives).
Every Parquet field has its unit as field metadata ``unit``: a series' the
FMUs' model descriptions declare, the table's the swept names' (the same
source, :func:`track_cosim.settings.catalogue`) and :data:`FIGURE_UNITS`.  A
point is identified by a hash of the scenario and its values, so re-running the same command skips the points in
the table and an interrupted sweep resumes.  A worker that dies is replaced by
its nanny and Dask runs its point again elsewhere; a point that fails -- an
FMU error (its rows up to the failure are kept), a bad value, a point that
kills its worker again and again -- is recorded with ``status = "failed"`` and
its ``error`` and does not stop the sweep (nor is it re-run on resume).

**Above the critical speed** (brake-steer scenarios) the stationary solver
has no full-brake turn to take the engine and brake torques from.  With
``--above-critical clamp`` (the default) the point takes the torques of the
highest speed that has a stationary turn (found by bisection to 1 mm/s with
the same solver) and still starts at its own speed: the map then shows what
the vehicle does when driven into the turn too fast.  The row says so:
``stationary_turn = False`` and ``torque_speed`` the speed the torques come
from.  With ``--above-critical skip`` the point is not simulated and is
recorded with ``status = "no_stationary_turn"``.

**Summary figures** of each point (one row of the table, SI units), all from
:mod:`track_cosim.metrics` -- the same definitions as the report's:
``settled`` (:class:`track_cosim.metrics.SettleCriterion`: over the last 2 s
the yaw rate and the CG speed each change by at most 0.5 % of their mean plus
1e-3 rad/s and 1e-2 m/s respectively; a run shorter than 2 s is not settled),
``settle_time`` [s] (from when on it held to the end; empty if not settled),
``yaw_rate_change``, ``speed_change`` (those changes over the last 2 s),
``settled_yaw_rate`` [rad/s], ``settled_speed`` (CG speed),
``settled_forward_speed``, ``settled_lateral_speed`` [m/s] (means over the
last 2 s), ``cg_path_radius`` [m] (:func:`track_cosim.metrics.cg_path_radius`
of those means, sqrt(u^2 + v^2)/|r|: the CG's circle),
``max_lateral_acceleration`` [m/s^2] (largest ``|chassis.a_y|``),
``drum_stop_time`` [s] (:func:`track_cosim.metrics.drum_stop_time`: first
time the left brake drum turns slower than the brake's regularisation speed
``transmission.omega_brake_s`` of the point, i.e. is held; empty if never),
``engine_torque``, ``brake_torque`` [N m] (brake-steer), ``wall_time`` and
``cpu_time`` [s] (of the worker process: below the wall time when other
processes compete for the cores), ``worker``.

**Progress**: on a terminal, a tqdm bar of the points done (those of an
earlier run included) and failed, with tqdm's time left; none into a file or
a pipe; ``--quiet`` prints nothing on success.

**Pictures** (after the sweep, from the table and the series):
``DIR/stability_map.png`` -- the first two grid parameters with more than one
value (speed on the x axis when it is swept), each point coloured settled or
not, with the stationary solver's critical speed of the full-brake turn
(:func:`track_cosim.stationary.critical_speed`) drawn over it -- and
``DIR/families.png``: the trajectories, yaw rates and speeds of each family
(one panel per value of the second parameter, coloured by the first).
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import itertools
import json
import math
import os
import re
import signal
import socket
import sys
import tempfile
import threading
import time
import uuid
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from . import metrics, settings, stationary
from cosim.master import CosimulationError
from .metrics import SettleCriterion
from .scenario import Scenario, load, run_scenario
from .usage import Parser, assignment, field_option, progress_bar, system_problem

DEFAULT_DIST = None
"""``--dist`` not given: ./dist if built, else the per-user build (:func:`track_cosim.building.default_dist`)."""
TRACKS = settings.TRACKS
SCENARIO_FIELDS = settings.FIELD_NAMES
ALIASES = settings.ALIASES
POLICIES = ("clamp", "skip")
BRAKE_STEER_INPUTS = settings.BRAKE_STEER_INPUTS
TABLE = "sweep.parquet"
SERIES = "series"
MAP = "stability_map.png"
FAMILIES = "families.png"
FIGURE_UNITS = {"settle_time": "s", "yaw_rate_change": "rad/s", "speed_change": "m/s", "settled_yaw_rate": "rad/s",
                "settled_speed": "m/s", "settled_forward_speed": "m/s", "settled_lateral_speed": "m/s",
                "cg_path_radius": "m", "max_lateral_acceleration": "m/s2", "drum_stop_time": "s",
                "engine_torque": "N.m", "brake_torque": "N.m", "torque_speed": "m/s", "wall_time": "s",
                "cpu_time": "s", "finished_at": "s"}
"""The units of the table's summary columns (the swept names' come from the FMUs, settings.catalogue)."""
_LABELS = {"speed": "initial speed u0 [m/s]", "brake_steer.k_b": "brake factor k_b [-]",
           "step": "communication step [s]", "stop_time": "stop time [s]"}


# ---- the grid ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Axis:
    """One swept name and its values."""

    name: str
    values: tuple[float, ...]


_number = settings.number


def _canonical(value: float) -> float:
    """12 significant digits: the same point gets the same id whatever the float noise."""
    return float(f"{float(value):.12g}")


def canonical_name(name: str) -> str:
    """The grid name with its alias resolved (``k_b`` -> ``brake_steer.k_b``); checks its form."""
    name = settings.canonical(name)
    if name in SCENARIO_FIELDS:
        return name
    instance, dot, variable = name.partition(".")
    if not dot or not instance or not variable:
        raise ValueError(f"grid name {name!r}: use instance.variable, tracks.variable or one of "
                         f"{', '.join(SCENARIO_FIELDS + tuple(ALIASES))}")
    return name


def parse_axis(text: str) -> Axis:
    """``NAME=START:STOP:N`` (N values, both ends included) or ``NAME=V1,V2,...`` as an :class:`Axis`."""
    name, sep, spec = text.partition("=")
    if not sep or not spec.strip():
        raise ValueError(f"--grid takes NAME=START:STOP:N or NAME=V1,V2,..., not {text!r}")
    name = canonical_name(name)
    if ":" in spec:
        parts = spec.split(":")
        if len(parts) != 3:
            raise ValueError(f"--grid {name}: a range is START:STOP:N, not {spec!r}")
        start, stop = (_number(p, f"--grid {name}") for p in parts[:2])
        try:
            count = int(parts[2])
        except ValueError:
            raise ValueError(f"--grid {name}: N = {parts[2]!r} is not a whole number") from None
        if count < 1:
            raise ValueError(f"--grid {name}: N = {count} must be at least 1")
        values = np.linspace(start, stop, count) if count > 1 else np.array([start])
    else:
        values = [_number(p, f"--grid {name}") for p in spec.split(",") if p.strip()]
    values = tuple(dict.fromkeys(_canonical(v) for v in values))  # ordered, no duplicates
    if not values:
        raise ValueError(f"--grid {name}: no values in {spec!r}")
    return Axis(name, values)


def grid_points(axes: Iterable[Axis], fixed: dict[str, float] | None = None) -> list[dict[str, float]]:
    """The cartesian product of ``axes`` (the last varies fastest), each with the ``fixed`` values."""
    axes = list(axes)
    names = [a.name for a in axes]
    if len(set(names)) != len(names):
        raise ValueError(f"a name is swept twice: {names}")
    fixed = {canonical_name(k): _canonical(v) for k, v in (fixed or {}).items()}
    return [{**fixed, **dict(zip(names, combination))}
            for combination in itertools.product(*(a.values for a in axes))]


expand = settings.expand


def point_id(scenario: Scenario, point: dict[str, float], policy: str) -> str:
    """A stable id of a point: a hash of the scenario, the point's values and the policy."""
    text = json.dumps({"scenario": asdict(scenario), "point": point, "policy": policy}, sort_keys=True,
                      default=str)
    return hashlib.sha1(text.encode()).hexdigest()[:16]


def configure(scenario: Scenario, point: dict[str, float]) -> tuple[Scenario, dict[str, float]]:
    """The scenario of one point and its ``instance.variable`` overrides.

    :func:`track_cosim.settings.apply`: scenario fields replace the
    scenario's; an input (or a name that is one of the scenario's inputs)
    replaces that signal by the constant; any other name is an FMU parameter
    override.  Whole numbers are passed as ``int`` so that Integer variables
    (``track_left.n``) can be swept too.
    """
    return settings.apply(scenario, point, settings.catalogue(scenario.system))


# ---- the stationary limit ----------------------------------------------------------------------
@functools.lru_cache(maxsize=256)
def _highest_torque_speed(parameters: tuple) -> float:
    """The highest speed at which :func:`stationary.brake_steer_torques` finds a turn (to 1 mm/s)."""
    overrides = dict(parameters)

    def turns(speed: float) -> bool:
        try:
            stationary.brake_steer_torques(speed, 1.0, overrides)
            return True
        except stationary.NoStationaryTurn:
            return False

    low = 0.5
    if not turns(low):
        raise stationary.NoStationaryTurn(f"no stationary full-brake turn even at {low} m/s")
    high = 2.0 * low
    while turns(high):
        low, high = high, 2.0 * high
        if high > 1e3:
            return math.inf
    while high - low > 1e-3:
        middle = 0.5 * (low + high)
        low, high = (middle, high) if turns(middle) else (low, middle)
    return low


def critical_speed(overrides: dict[str, float] | None = None) -> float:
    """The stationary solver's critical speed of the full-brake Cletrac turn of this vehicle [m/s].

    ``overrides`` are ``instance.variable`` values (as in a scenario); the ratio
    is the full-brake ratio ``(1 + U_p)/(1 - U_p)`` (eq. A.20).  Uses
    :func:`track_cosim.stationary.critical_speed`.
    """
    chassis, track, cletrac = stationary.reference_parameters(overrides or {})
    ratio = (1.0 + cletrac.U_p) / (1.0 - cletrac.U_p)
    return stationary.critical_speed(ratio, chassis, track)


def _brake_steer_inputs(scenario: Scenario, overrides: dict, policy: str) -> tuple[dict, dict] | None:
    """The brake-steer torques as constant inputs and what the row says about them (None: skip)."""
    parameters = {**scenario.parameters, **overrides}
    k_b = float(scenario.brake_steer["k_b"])
    facts = {"stationary_turn": True, "torque_speed": scenario.speed}
    try:
        torques = stationary.brake_steer_torques(scenario.speed, k_b, parameters)
    except stationary.NoStationaryTurn:
        if policy == "skip":
            return None
        limit = _highest_torque_speed(tuple(sorted(parameters.items())))
        if not limit < scenario.speed:
            raise  # no turn here but one above: a solver failure, not the critical speed
        facts = {"stationary_turn": False, "torque_speed": limit}
        torques = stationary.brake_steer_torques(limit, k_b, parameters)
    facts.update(engine_torque=torques.engine, brake_torque=torques.brake)
    inputs = {"transmission.M_engine": torques.engine, "transmission.M_brake_left": torques.brake,
              "transmission.M_brake_right": 0.0}
    return inputs, facts


# ---- one point ---------------------------------------------------------------------------------
def summarise(columns: list[str], rows: np.ndarray, criterion: SettleCriterion,
              parameters: dict | None = None) -> dict[str, object]:
    """The summary figures of one run (see the module docstring) from its record, by
    :func:`track_cosim.metrics.run_figures`; ``parameters`` are the run's ``instance.variable`` values."""
    figures = metrics.run_figures(lambda name: rows[:, columns.index(name)], columns, parameters, criterion)
    s = figures.settling
    return {"settled": s.settled, "settle_time": s.settle_time, "yaw_rate_change": s.yaw_rate_change,
            "speed_change": s.speed_change, "settled_yaw_rate": s.yaw_rate, "settled_speed": s.speed,
            "settled_forward_speed": s.forward_speed, "settled_lateral_speed": s.lateral_speed,
            "cg_path_radius": s.radius, "max_lateral_acceleration": figures.max_lateral_acceleration,
            "drum_stop_time": figures.drum_stop_time}


_STEP_DERIVATIVE = re.compile(r"^[^.]+\.d\w+_d\w+$")  # dF_L_dv_x, domega_drive_dtau_drive, ...


def _series(result) -> tuple[list[str], np.ndarray, list[str]]:
    """The record to keep: every output except the coupling's step derivatives, with their units."""
    keep = [k for k, name in enumerate(result.columns) if not _STEP_DERIVATIVE.match(name)]
    return [result.columns[k] for k in keep], result.rows[:, keep], [result.unit(result.columns[k]) for k in keep]


def run_point(scenario: Scenario, point: dict[str, float], ssp: str, policy: str = "clamp",
              criterion: SettleCriterion = SettleCriterion()) -> dict:
    """One co-simulation of the sweep (runs in a Dask worker): ``{"record": row, "series": data}``.

    ``series`` is ``(columns, rows, units)`` of the run (the rows up to the failure
    for an FMU error) or None.  Every exception of the point is caught and
    recorded as ``status = "failed"`` with its ``error``.
    """
    started, cpu_started = time.perf_counter(), time.process_time()
    record: dict[str, object] = {"status": "ok", "error": None, "worker": f"{socket.gethostname()}:{os.getpid()}"}
    series = None
    try:
        point_scenario, overrides = configure(scenario, point)
        if point_scenario.brake_steer:
            inputs = _brake_steer_inputs(point_scenario, overrides, policy)
            if inputs is None:
                record.update(status="no_stationary_turn", stationary_turn=False,
                              error=f"no stationary full-brake turn at u = {point_scenario.speed} m/s")
                return {"record": record, "series": None}
            signals, facts = inputs
            record.update(facts)
            swept = {key for name in point for key in expand(name)}  # a swept input wins
            point_scenario = replace(point_scenario, brake_steer={}, inputs={
                **{k: v for k, v in signals.items() if k not in swept}, **point_scenario.inputs})
        parameters = {**point_scenario.parameters, **overrides}
        try:
            result = run_scenario(point_scenario, Path(ssp), overrides=overrides)
        except CosimulationError as failure:
            if len(failure.result.rows):
                series = _series(failure.result)
            raise
        series = _series(result)
        record.update(summarise(result.columns, result.rows, criterion, parameters))
    except Exception as failure:  # noqa: BLE001 -- every failure of a point is data, not a crash
        record.update(status="failed", error=f"{type(failure).__name__}: {failure}")
    finally:
        record["wall_time"] = time.perf_counter() - started
        record["cpu_time"] = time.process_time() - cpu_started
    return {"record": record, "series": series}


# ---- the client side: results table, progress, Dask ----------------------------------------------
class ResultsTable:
    """``DIR/sweep.parquet``: one row per finished point, rewritten atomically after each addition."""

    def __init__(self, out: Path, units: dict[str, str] | None = None):
        self.out = Path(out)
        self.path = self.out / TABLE
        self.series_dir = self.out / SERIES
        self.units = {**FIGURE_UNITS, **(units or {})}
        """Column -> unit, written as each Parquet field's ``unit`` metadata."""
        self.rows: dict[str, dict] = {}
        if self.path.is_file():
            import pyarrow.parquet as pq

            self.rows = {row["point_id"]: row for row in pq.read_table(self.path).to_pylist()}

    def __contains__(self, pid: str) -> bool:
        return pid in self.rows

    def add(self, record: dict, series) -> None:
        """Write the point's series (if any), then the table with its row."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        pid = record["point_id"]
        if series is not None:
            columns, rows, units = series
            self.series_dir.mkdir(parents=True, exist_ok=True)
            table = pa.table({name: np.ascontiguousarray(rows[:, k]) for k, name in enumerate(columns)},
                             schema=pa.schema([pa.field(name, pa.float64(), metadata={"unit": unit})
                                               for name, unit in zip(columns, units)]))
            record["series"] = f"{SERIES}/{pid}.parquet"
            _atomic(self.out / record["series"], lambda path: pq.write_table(  # float-friendly encoding
                table, path, compression="zstd", use_dictionary=False, use_byte_stream_split=True))
        else:
            record["series"] = None
        self.rows[pid] = record
        self.flush()

    def flush(self) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        names = list(dict.fromkeys(name for row in self.rows.values() for name in row))
        table = pa.Table.from_pylist([{name: row.get(name) for name in names} for row in self.rows.values()])
        schema = table.schema
        for k, name in enumerate(schema.names):
            if self.units.get(name):
                schema = schema.set(k, schema.field(k).with_metadata({"unit": self.units[name]}))
        table = table.cast(schema)
        self.out.mkdir(parents=True, exist_ok=True)
        _atomic(self.path, lambda path: pq.write_table(table, path))


def _atomic(path: Path, write: Callable[[str], None]) -> None:
    """Write through a temporary file in the same folder and rename: the file is whole or old."""
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(handle)
    try:
        write(temporary)
        os.chmod(temporary, 0o644)
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def read_table(out: Path) -> list[dict]:
    """The rows of ``DIR/sweep.parquet`` as dictionaries."""
    import pyarrow.parquet as pq

    return pq.read_table(Path(out) / TABLE).to_pylist()


@dataclass
class SweepReport:
    """What :func:`run_sweep` did."""

    out: Path
    total: int
    """Points in the grid."""
    skipped: int
    """Points already in the table (finished by an earlier run)."""
    ran: int
    """Points finished by this run (ok, failed or no stationary turn)."""
    failed: int
    """Points of this run recorded as failed."""
    unfinished: int
    """Points this run could not finish (the cluster went away); a re-run does them."""
    elapsed: float
    """Seconds from the first submission to the last arrival (cluster start-up excluded)."""
    pictures: list[Path] = field(default_factory=list)

    @property
    def table(self) -> Path:
        return self.out / TABLE

    @property
    def throughput(self) -> float:
        """Points per second of this run."""
        return self.ran / self.elapsed if self.elapsed > 0 else math.nan


def local_cluster(workers: int | None = None):
    """A Dask LocalCluster on 127.0.0.1: ``workers`` processes (default: one per core), one thread each."""
    from distributed import LocalCluster

    # the worker processes start with Ctrl-C ignored: a terminal's Ctrl-C reaches the whole process
    # group, and the client alone stops the sweep (the workers would print a traceback each)
    ignoring = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if ignoring else None
    try:
        return LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                            host="127.0.0.1", dashboard_address="127.0.0.1:0",
                            worker_dashboard_address="127.0.0.1:0", silence_logs=40)
    finally:
        if ignoring:
            signal.signal(signal.SIGINT, previous)


def check_names(ssp: Path, scenario: Scenario, points: list[dict]) -> None:
    """Refuse a name or value no point can use before any point runs (a typo would otherwise give a
    table of failed points, each skipped on re-run): :func:`track_cosim.settings.validate`, the
    same check as every command's ``--set``."""
    for point in points:
        settings.validate(point, scenario=scenario, what="sweep")


def run_sweep(scenario: Scenario | str, axes: list[Axis], ssp: Path, out: Path, *,
              fixed: dict[str, float] | None = None, client=None, scheduler: str | None = None,
              workers: int | None = None, policy: str = "clamp",
              criterion: SettleCriterion = SettleCriterion(), progress: bool = True,
              on_point: Callable[[dict], None] | None = None, pictures: bool = True) -> SweepReport:
    """Run every point of the grid not yet in ``out/sweep.parquet``; write rows, series and pictures.

    The cluster: ``client`` (a ``distributed.Client``) if given, else the
    scheduler at ``scheduler``, else a :func:`local_cluster` of ``workers``
    processes started and stopped here.  ``fixed`` are values set on every
    point (``--set``, ``--step``, ``--stop``).  ``on_point(record)`` is called
    after each point is written.  ``progress``: a progress bar (points done,
    failed, tqdm's time left) on stderr if it is a terminal.
    """
    if policy not in POLICIES:
        raise ValueError(f"policy {policy!r}: one of {', '.join(POLICIES)}")
    if not isinstance(scenario, Scenario):
        scenario = load(scenario)
    ssp = Path(ssp).resolve()
    if not ssp.is_file():
        raise FileNotFoundError(f"no system file {ssp}; build it with 'track-cosim build --dest DIR'")
    points = grid_points(axes, fixed)
    check_names(ssp, scenario, points)
    known = settings.catalogue(scenario.system, scenario)
    table = ResultsTable(out, {name: known[name].unit for name in points[0] if name in known} if points else {})
    ids = [point_id(scenario, point, policy) for point in points]
    todo = [(pid, point) for pid, point in zip(ids, points) if pid not in table]
    todo = list(dict((pid, point) for pid, point in todo).items())
    report = SweepReport(Path(out), len(points), len(points) - len(todo), 0, 0, 0, 0.0)
    bar = progress_bar(len(points), "sweep", "point", enabled=None if progress else False, initial=report.skipped)
    bar.set_postfix(failed=0)
    started = time.perf_counter()
    if todo:
        from distributed import Client, as_completed
        from distributed.scheduler import KilledWorker

        cluster = None
        own_client = client is None
        if own_client:
            if scheduler:
                client = Client(scheduler)
            else:
                cluster = local_cluster(workers)
                client = Client(cluster)
        try:
            token = uuid.uuid4().hex[:8]
            started = time.perf_counter()
            futures = {client.submit(run_point, scenario, point, str(ssp), policy, criterion,
                                     key=f"sweep-point-{pid}-{token}"): (pid, point) for pid, point in todo}
            for future in as_completed(list(futures)):
                pid, point = futures.pop(future)
                try:
                    outcome = future.result()
                except KilledWorker as failure:  # the point killed a worker again and again
                    outcome = {"record": {"status": "failed", "error": f"KilledWorker: {failure}"},
                               "series": None}
                except Exception:  # noqa: BLE001 -- cancelled, cluster lost: the point stays to do
                    report.unfinished += 1
                    continue
                finally:
                    future.release()
                record = {"point_id": pid, "scenario": scenario.name, **point, **outcome["record"],
                          "finished_at": time.time()}
                table.add(record, outcome["series"])
                report.ran += 1
                report.failed += record["status"] == "failed"
                bar.set_postfix(failed=report.failed, refresh=False)
                bar.update()
                if on_point is not None:
                    on_point(record)
        finally:
            report.elapsed = time.perf_counter() - started
            bar.close()
            if own_client:
                client.close()
                if cluster is not None:
                    cluster.close()
    else:
        bar.close()
    if pictures:
        report.pictures = draw(table, axes, points, scenario, ids)
    return report


# ---- pictures ----------------------------------------------------------------------------------
def _plot_axes(axes: list[Axis]) -> tuple[str | None, str | None]:
    """(x, y): the first two swept names with more than one value, speed first when swept."""
    names = [a.name for a in axes if len(a.values) > 1]
    if "speed" in names:
        names.remove("speed")
        names.insert(0, "speed")
    return (names + [None, None])[0], (names + [None, None])[1]


def _label(name: str) -> str:
    if name in _LABELS:
        return _LABELS[name]
    instance, _, variable = name.partition(".")
    return f"{variable} of {'both tracks' if instance == 'tracks' else instance}"


def _short(name: str | None) -> str:
    """A short name for a title: ``brake_steer.k_b`` -> ``k_b``, ``speed`` -> ``u0``."""
    return {"speed": "u0", "brake_steer.k_b": "k_b"}.get(name, name or "")


def draw(table: ResultsTable, axes: list[Axis], points: list[dict], scenario: Scenario,
         ids: list[str]) -> list[Path]:
    """The stability map and the family overlays of the grid's points (those in the table)."""
    rows = [table.rows[pid] for pid in ids if pid in table.rows]
    x, y = _plot_axes(axes)
    if x is None or not rows:
        return []
    return [stability_map(rows, x, y, scenario, table.out / MAP, names=list(points[0])),
            family_overlays(rows, x, y, table.out, table.out / FAMILIES)]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _vehicle_overrides(scenario: Scenario, point: dict) -> dict:
    """The ``instance.variable`` values of a point's vehicle (for the stationary solver)."""
    _, overrides = configure(replace(scenario, brake_steer={}),
                             {k: v for k, v in point.items() if k not in SCENARIO_FIELDS})
    return {**scenario.parameters, **overrides}


def stability_map(rows: list[dict], x: str, y: str | None, scenario: Scenario, path: Path,
                  names: list[str] | None = None) -> Path:
    """Each point at (x, y) coloured settled or not, with the critical speed when x is the speed.

    ``names`` are the point's values in each row (default ``x`` and ``y``): the
    vehicle parameters among them give the critical speed of each row of the map.
    """
    names = names or [n for n in (x, y) if n]
    plt = _pyplot()
    figure, ax = plt.subplots(figsize=(8, 6.5))
    ys = (lambda row: row[y]) if y else (lambda row: 0.0)
    styles = {"settled": dict(marker="o", color="tab:green", label="settled (stationary turn reached)"),
              "unsettled": dict(marker="x", color="tab:red", label="not settled within the stop time"),
              "no_stationary_turn": dict(marker="s", color="black", label="no stationary turn (skipped)"),
              "failed": dict(marker="^", color="tab:grey", label="co-simulation failed")}

    def kind(row):
        if row["status"] == "ok":
            return "settled" if row.get("settled") else "unsettled"
        return row["status"]

    for name, style in styles.items():
        chosen = [row for row in rows if kind(row) == name]
        if chosen:
            ax.scatter([row[x] for row in chosen], [ys(row) for row in chosen], s=60, **style)
    if x == "speed" and scenario.brake_steer:
        levels = sorted({ys(row) for row in rows})
        limits = []
        for level in levels:
            row = next(r for r in rows if ys(r) == level)
            try:
                limits.append(critical_speed(_vehicle_overrides(scenario, {k: row[k] for k in names})))
            except (stationary.NoStationaryTurn, ValueError):
                limits.append(math.nan)
        label = "critical speed of the stationary full-brake turn (stationary solver)"
        if any(row.get("stationary_turn") is False and row["status"] == "ok" for row in rows):
            label += ";\nbeyond it the points take the torques of the critical speed"
        if len(levels) == 1:
            ax.axvline(limits[0], color="tab:blue", lw=2, label=label)
        else:
            ax.plot(limits, levels, color="tab:blue", lw=2, label=label)
    ax.set(xlabel=_label(x), ylabel=_label(y) if y else "",
           title=f"Stability map: {scenario.name}, {len(rows)} co-simulations")
    if y is None:
        ax.set_yticks([])
    ax.grid(alpha=0.3)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2, fontsize=8)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=100)
    plt.close(figure)
    return path


def _path_frame(settled, reach: float = 1.0):
    """The box (x0, y0, x1, y1) a family's path panel is scaled to: the settled paths' box grown
    by ``reach`` times its span on each side, or None (every path) when nothing settled.  The
    unsettled paths inside it count for the limits, the others are drawn clipped: runs that
    escape straight would otherwise shrink the settled circles to dots."""
    if not settled:
        return None
    x0 = min(X.min() for X, _ in settled)
    x1 = max(X.max() for X, _ in settled)
    y0 = min(Y.min() for _, Y in settled)
    y1 = max(Y.max() for _, Y in settled)
    margin = reach * max(x1 - x0, y1 - y0, 1.0)
    return (x0 - margin, y0 - margin, x1 + margin, y1 + margin)


def _inside(frame, X, Y) -> bool:
    x0, y0, x1, y1 = frame
    return bool(X.min() >= x0 and X.max() <= x1 and Y.min() >= y0 and Y.max() <= y1)


def family_overlays(rows: list[dict], x: str, y: str | None, out: Path, path: Path,
                    max_families: int = 4) -> Path:
    """Trajectory, yaw rate and speed of every point: one column per family (value of ``y``),
    coloured by ``x``; dashed where the point did not settle."""
    import pyarrow.parquet as pq

    from matplotlib.lines import Line2D

    plt = _pyplot()
    levels = sorted({row[y] for row in rows}) if y else [None]
    if len(levels) > max_families:
        levels = [levels[i] for i in np.linspace(0, len(levels) - 1, max_families).round().astype(int)]
    xs = sorted({row[x] for row in rows})
    colours = plt.get_cmap("viridis")
    figure, panels = plt.subplots(3, len(levels), figsize=(3.4 * len(levels) + 1.5, 8.5), squeeze=False,
                                  layout="constrained")
    for column, level in enumerate(levels):
        family = sorted((row for row in rows if (y is None or row[y] == level) and row.get("series")),
                        key=lambda row: row[x])
        path_ax, yaw_ax, speed_ax = panels[:, column]
        series = []
        for row in family:
            data = pq.read_table(Path(out) / row["series"],
                                 columns=["time", "chassis.X", "chassis.Y", "chassis.r", "chassis.speed"])
            series.append((row, *(data.column(k).to_numpy() for k in data.column_names)))
        framed = _path_frame([(X, Y) for row, _, X, Y, _, _ in series if row.get("settled")])
        left = 0
        for row, t, X, Y, r, u in series:
            style = dict(color=colours(xs.index(row[x]) / max(1, len(xs) - 1)), lw=1.0,
                         ls="-" if row.get("settled") else "--")
            inside = framed is None or _inside(framed, X, Y)
            left += not inside
            if inside:
                path_ax.plot(X, Y, **style)
            else:  # drawn, clipped, but left out of the data limits
                path_ax.add_artist(Line2D(X, Y, **style))
            yaw_ax.plot(t, r, **style)
            speed_ax.plot(t, u, **style)
        title = f"{_short(y)} = {level:g}" if y else ""
        if left:
            title += f"\n({left} run{'s' if left > 1 else ''} leave{'' if left > 1 else 's'} the panel)"
        path_ax.set(title=title, xlabel="X [m]")
        path_ax.set_aspect("equal", adjustable="datalim")
        yaw_ax.set(xlabel="time [s]")
        speed_ax.set(xlabel="time [s]")
        if column == 0:
            path_ax.set_ylabel("CG path Y [m]")
            yaw_ax.set_ylabel("yaw rate r [rad/s]")
            speed_ax.set_ylabel("speed [m/s]")
    mappable = plt.cm.ScalarMappable(cmap=colours, norm=plt.Normalize(min(xs), max(xs)))
    figure.colorbar(mappable, ax=panels.ravel().tolist(), label=_label(x) + " (dashed: not settled)")
    figure.suptitle(f"Families of the sweep ({len(rows)} points): one column per {_short(y)}" if y else
                    f"The sweep's {len(rows)} points", fontsize=11)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=90)
    plt.close(figure)
    return path


# ---- throughput ---------------------------------------------------------------------------------
def benchmark(ssp: Path, points: int = 16, workers: Iterable[int] = (1, 2), scenario: str = "brake-steer",
              stop_time: float = 10.0, step: float = 0.01, repeats: int = 3) -> dict[int, float]:
    """Sweep throughput [points/s] on local clusters of each number of ``workers``.

    The same ``points`` brake-steer points (speeds 3 to 5 m/s, k_b = 2) on a
    fresh cluster per worker count; each worker runs one short point first
    (imports, first FMU load), then the timed sweep runs into a temporary
    folder with its table and series (no pictures): the time from the first
    submission to the last arrival.  The best of ``repeats`` sweeps counts
    (other processes on the machine only ever slow a sweep down).
    """
    from distributed import Client

    axes = [Axis("speed", tuple(_canonical(v) for v in np.linspace(3.0, 5.0, points)))]
    fixed = {"stop_time": stop_time, "step": step}
    chosen = load(scenario)
    throughput = {}
    for count in workers:
        with local_cluster(count) as cluster, Client(cluster) as client:
            client.wait_for_workers(count)
            client.run(run_point, chosen, {"speed": 4.0, "stop_time": 0.1, "step": step}, str(Path(ssp).resolve()))
            for _ in range(max(1, repeats)):
                with tempfile.TemporaryDirectory() as folder:
                    report = run_sweep(chosen, axes, ssp, Path(folder), fixed=fixed, client=client,
                                       progress=False, pictures=False)
                throughput[count] = max(throughput.get(count, 0.0), report.throughput)
    return throughput


# ---- the command -------------------------------------------------------------------------------
def _axis(text: str) -> Axis:
    try:
        return parse_axis(text)
    except ValueError as problem:
        raise argparse.ArgumentTypeError(str(problem)) from None


def add_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The options of ``track-cosim sweep`` (and ``python -m track_cosim.sweep``)."""
    parser.add_argument("scenario", nargs="?", help="a scenario name (track-cosim list) or a scenario file")
    parser.add_argument("--grid", type=_axis, action="append", default=[], metavar="NAME=START:STOP:N",
                        help="a swept name: N values from START to STOP, or NAME=V1,V2,... (repeatable: the "
                        "cartesian product); NAME is instance.variable, tracks.variable (both tracks), speed, "
                        "k_b, step or stop")
    parser.add_argument("--set", type=assignment, action="append", default=[], metavar="NAME=VALUE",
                        help="a value for every point (repeatable), the same names as --grid ('track-cosim "
                        "variables' lists them)")
    parser.add_argument("--step", type=field_option("step"), help="communication step [s] (default: the scenario's)")
    parser.add_argument("--stop", type=field_option("stop_time"), help="stop time [s] (default: the scenario's)")
    parser.add_argument("--scheduler", metavar="ADDRESS", help="run on an existing Dask cluster, e.g. "
                        "tcp://host:8786 (default: a local cluster of --workers processes)")
    parser.add_argument("--workers", type=int, help="processes of the local cluster (default: one per core)")
    parser.add_argument("--above-critical", choices=POLICIES, default="clamp",
                        help="brake-steer above the critical speed: take the torques of the highest speed "
                        "with a stationary turn (clamp, default) or record the point as no_stationary_turn (skip)")
    parser.add_argument("--out", type=Path, default=Path("results/sweep"),
                        help="output folder: sweep.parquet, series/, the PNGs (default: results/sweep)")
    parser.add_argument("--ssp", type=Path, help="system file (default: DIST/<the scenario's system>.ssp)")
    parser.add_argument("--dist", type=Path, default=DEFAULT_DIST, help="built systems (default: ./dist if it holds "
                        "them, else the per-user build of this version, made on first use)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar and no summary lines: errors only")
    parser.add_argument("--bench", action="store_true", help="measure the sweep throughput on 1 and 2 local "
                        "workers (16 brake-steer points) and print points/s and the ratio")
    parser.add_argument("--bench-points", type=int, default=16, help="points of the benchmark (default: 16)")
    parser.add_argument("--bench-repeats", type=int, default=3, help="sweeps per worker count, the best counts "
                        "(default: 3)")
    return parser


def command(args) -> int:
    """``track-cosim sweep``: run the sweep (or the benchmark) described by ``args``."""
    try:
        chosen = load(args.scenario or "brake-steer") if (args.scenario or args.bench) else None
    except (FileNotFoundError, ValueError) as problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    if chosen is None:
        print("error: a scenario is needed (track-cosim list)", file=sys.stderr)
        return 2
    if args.ssp is None and args.dist is None:
        from .building import default_dist

        args.dist = default_dist()
    ssp = args.ssp or args.dist / f"{getattr(chosen, 'system', 'TrackedVehicle')}.ssp"
    if not ssp.is_file():
        print(f"error: no system file {ssp}; build it with 'track-cosim build --dest DIR'", file=sys.stderr)
        return 2
    problem = system_problem(ssp)
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    if args.bench:
        load_before = os.getloadavg()[0]
        rates = benchmark(ssp, points=args.bench_points, scenario=chosen.name, repeats=args.bench_repeats)
        print(f"{os.cpu_count()} cores; 1-minute load average {load_before:.2f} before, "
              f"{os.getloadavg()[0]:.2f} after (other processes on the machine slow the figures)")
        for count, rate in rates.items():
            print(f"{count} worker{'s' if count > 1 else ''}: {rate:.3f} points/s, best of {args.bench_repeats} "
                  f"({args.bench_points / rate:.1f} s for {args.bench_points} points)")
        if 1 in rates and 2 in rates:
            print(f"speed-up 2 vs 1 workers: {rates[2] / rates[1]:.2f}x")
        return 0
    if not args.grid:
        print("error: give at least one --grid NAME=START:STOP:N", file=sys.stderr)
        return 2
    fixed = dict(args.set)
    if args.step is not None:
        fixed["step"] = args.step
    if args.stop is not None:
        fixed["stop_time"] = args.stop
    try:  # every name and value, as every command checks them, before the cluster starts
        settings.validate(fixed, scenario=chosen)
        for axis in args.grid:
            settings.validate([(axis.name, value) for value in axis.values], scenario=chosen, what="--grid")
    except ValueError as problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    if args.out.exists() and not args.out.is_dir():
        print(f"error: --out {args.out}: a file of that name exists; give a folder", file=sys.stderr)
        return 2
    try:
        report = run_sweep(chosen, args.grid, ssp, args.out, fixed=fixed, scheduler=args.scheduler,
                           workers=args.workers, policy=args.above_critical, progress=not args.quiet)
    except KeyboardInterrupt:
        saved = len(ResultsTable(args.out).rows) if (args.out / TABLE).is_file() else 0
        print(f"interrupted: {saved} points saved in {args.out / TABLE}; run the same command again to resume "
              "(the saved points are not run again)", file=sys.stderr)
        return 130
    except (ValueError, OSError) as problem:  # a bad grid name, no SSP file, no scheduler at the address
        print(f"error: {problem}", file=sys.stderr)
        return 2
    if not args.quiet:
        print(f"{report.total} points: {report.skipped} already done, {report.ran} run now "
              f"({report.failed} failed) in {report.elapsed:.1f} s; table {report.table}")
        for picture in report.pictures:
            print(f"wrote {picture}")
    if report.unfinished:
        print(f"{report.unfinished} points unfinished (the cluster went away): run the command again",
              file=sys.stderr)
        return 1
    return 0


def main(argv=None) -> int:
    """``python -m track_cosim.sweep``: the same as ``track-cosim sweep``."""
    parser = add_arguments(Parser(prog="python -m track_cosim.sweep",
                                                   description=__doc__.splitlines()[0]))
    return command(parser.parse_args(argv))


if __name__ == "__main__":
    # run the functions of the importable module, not of __main__: Dask workers import them by name
    from track_cosim.sweep import main as _main

    sys.exit(_main())

"""Running a sweep: the points not yet stored, on a Dask cluster, each stored as it arrives.

**Where it runs.** By default on a local Dask cluster on 127.0.0.1 (every
port, the HTTP endpoints too, on loopback): one worker *process* per core
with one thread each, because the pythonfmu FMUs of one process share its
GIL.  With a scheduler address the same sweep runs on an existing
``distributed`` cluster; its workers need this project installed and the SSP
file at the same path.  Each point is one :func:`track_cosim.sweep.point.run_point`
in a worker.

**Results are never lost.** The client stores every point as it arrives
(:mod:`track_cosim.sweep.store`); re-running the same sweep skips the points
stored, so an interrupted sweep resumes.  A worker that dies is replaced by
its nanny and Dask runs its point again elsewhere; a point that fails -- an
FMU error (its rows up to the failure are kept), a bad value, a point that
kills its worker again and again -- is recorded with ``status = "failed"`` and
its ``error`` and does not stop the sweep (nor is it re-run on resume).

**Progress**: on a terminal, the tqdm bar of :func:`track_cosim.usage.progress_bar`
of the points done (those of an earlier run included) and failed, with tqdm's
time left; none into a file or a pipe.
"""

from __future__ import annotations

import logging
import math
import os
import signal
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from .. import settings
from ..metrics import SettleCriterion
from ..scenario import CO_SIMULATION, Interface, Scenario, load
from ..usage import progress_bar
from .grid import Axis, grid_points, point_id
from .pictures import critical_speed_or_nan, draw, limit_levels
from .point import POLICIES, run_point
from .store import POINTS, PointStore, folder_lock


@dataclass
class SweepReport:
    """What :func:`run_sweep` did."""

    out: Path
    total: int
    """Points in the grid."""
    skipped: int
    """Points already stored (finished by an earlier run)."""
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
        """The folder of the stored points, one file each (:mod:`track_cosim.sweep.store`)."""
        return self.out / POINTS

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
                            worker_dashboard_address="127.0.0.1:0", silence_logs=logging.CRITICAL)
    finally:
        if ignoring:
            signal.signal(signal.SIGINT, previous)


def check_names(scenario: Scenario, points: list[dict]) -> None:
    """Refuse a name or value no point can use before any point runs (a typo would otherwise give a
    table of failed points, each skipped on re-run): :func:`track_cosim.settings.validate`, the
    same check as every command's ``--set``."""
    for point in points:
        settings.validate(point, scenario=scenario, what="sweep")


def run_sweep(scenario: Scenario | str, axes: list[Axis], ssp: Path, out: Path, **options) -> SweepReport:
    """Run every point of the grid not yet stored in ``out``; write rows, series and pictures.

    The options (keywords): ``fixed``, ``client``, ``scheduler``, ``workers``,
    ``policy``, ``criterion``, ``progress``, ``on_point``, ``pictures``,
    ``interface``.  The cluster: ``client`` (a ``distributed.Client``) if given, else the
    scheduler at ``scheduler``, else a :func:`local_cluster` of ``workers``
    processes started and stopped here.  ``fixed`` are values set on every
    point (``--set``, ``--step``, ``--stop``); ``interface`` is the one the FMUs run in (``ssp`` the
    file of its system).  ``on_point(record)`` is called
    after each point is written.  ``progress``: a progress bar (points done,
    failed, tqdm's time left) on stderr if it is a terminal.  The folder is
    held for the sweep (:func:`~track_cosim.sweep.store.folder_lock`): a second
    sweep into it meanwhile is refused (:class:`~track_cosim.sweep.store.FolderBusy`).
    """
    with folder_lock(out):
        return _run_sweep(scenario, axes, ssp, out, **options)


def _run_sweep(scenario: Scenario | str, axes: list[Axis], ssp: Path, out: Path, *,
               fixed: dict[str, float] | None = None, client=None, scheduler: str | None = None,
               workers: int | None = None, policy: str = "clamp",
               criterion: SettleCriterion = SettleCriterion(), progress: bool = True,
               on_point: Callable[[dict], None] | None = None, pictures: bool = True,
               interface: Interface = CO_SIMULATION) -> SweepReport:
    """:func:`run_sweep` in a folder it holds."""
    if policy not in POLICIES:
        raise ValueError(f"policy {policy!r}: one of {', '.join(POLICIES)}")
    if not isinstance(scenario, Scenario):
        scenario = load(scenario)
    ssp = Path(ssp).resolve()
    if not ssp.is_file():
        raise FileNotFoundError(f"no system file {ssp}; build it with 'track-cosim build --dest DIR'")
    points = grid_points(axes, fixed)
    check_names(scenario, points)
    known = settings.catalogue(scenario.system, scenario)
    store = PointStore(out, {name: known[name].unit for name in points[0] if name in known} if points else {})
    ids = [point_id(scenario, point, policy, interface) for point in points]
    todo = [(pid, point) for pid, point in zip(ids, points) if pid not in store]
    todo = list(dict((pid, point) for pid, point in todo).items())
    report = SweepReport(Path(out), len(points), len(points) - len(todo), 0, 0, 0, 0.0)
    bar = progress_bar(len(points), "sweep", "point", enabled=None if progress else False, initial=report.skipped)
    bar.set_postfix(failed=0)
    started = time.perf_counter()
    known: dict[float, float] = {}
    closing = None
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
        finished = False
        try:
            token = uuid.uuid4().hex[:8]
            started = time.perf_counter()
            # the critical speeds the stability map draws, first (priority), beside the first points: they
            # are ready when the last point arrives instead of being computed after it
            levels = limit_levels(points, axes, scenario) if pictures else {}
            limit_futures = {level: client.submit(critical_speed_or_nan, overrides, priority=1,
                                                  key=f"sweep-limit-{index}-{token}")
                             for index, (level, overrides) in enumerate(levels.items())}
            futures = {client.submit(run_point, scenario, point, str(ssp), policy, criterion, interface,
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
                record = {"point_id": pid, "scenario": scenario.name, **point, **outcome["record"]}
                store.add(record, outcome["series"])
                report.ran += 1
                report.failed += record["status"] == "failed"
                bar.set_postfix(failed=report.failed, refresh=False)
                bar.update()
                if on_point is not None:
                    on_point(record)
            for level, future in limit_futures.items():
                try:
                    known[level] = future.result()
                except Exception:  # noqa: BLE001 -- cancelled, cluster lost: the pictures compute it
                    pass
            finished = True
        finally:
            report.elapsed = time.perf_counter() - started
            bar.close()
            if own_client:
                client.close()
                if cluster is not None:  # after the last point it stops while the pictures are drawn
                    closing = threading.Thread(target=cluster.close, name="closing the sweep's cluster")
                    closing.start()
                    if not finished:  # interrupted, or failed: the cluster is down before the message
                        closing.join()
    else:
        bar.close()
    try:
        if pictures:
            rows = [store.rows[pid] for pid in ids if pid in store.rows]
            report.pictures = draw(rows, axes, list(points[0]) if points else [], scenario, Path(out), known)
    finally:
        if closing is not None:
            closing.join()
    return report

"""Design sweeps on a real Dask LocalCluster (loopback), through the real master and FMUs."""

from __future__ import annotations

import math
import os
import signal

import warnings

import dask
import numpy as np
import psutil
import pyarrow.dataset
import pyarrow.parquet as pq
import pytest
from distributed import Client, get_task_stream

from track_cosim import cli
from track_cosim.scenario import load
from track_cosim.stationary import steady_turn
from track_cosim.sweep import (Axis, benchmark, configure, critical_speed,
                                grid_points, local_cluster, parse_axis, point_id, read_table, run_point, run_sweep)
from track_cosim.sweep.point import RECORD
from track_cosim.sweep.store import DamagedPoint, PointStore

pytestmark = pytest.mark.slow  # long runs, subprocesses or third-party tools: not in the quick run


@pytest.fixture(scope="module")
def ssp(built_fmus):
    return built_fmus["TrackedVehicle"]


@pytest.fixture(scope="module")
def cluster():
    """Two worker processes on 127.0.0.1, no dashboard: (cluster, client)."""
    with local_cluster(2) as cluster, Client(cluster) as client:
        client.wait_for_workers(2)
        yield cluster, client


def test_the_local_cluster_listens_on_loopback_only(cluster):
    _, client = cluster
    processes = {os.getpid(), *client.run(os.getpid).values()}
    processes |= {child.pid for child in psutil.Process().children(recursive=True)}
    listening = [c.laddr for c in psutil.net_connections("inet") if c.status == psutil.CONN_LISTEN
                 and c.pid in processes]
    assert listening and all(address.ip == "127.0.0.1" for address in listening)


# ---- the grid ----------------------------------------------------------------------------------
def test_grid_ranges_lists_aliases_and_the_cartesian_product():
    assert parse_axis("speed=3:6.5:8") == Axis("speed", (3.0, 3.5, 4.0, 4.5, 5.0, 5.5, 6.0, 6.5))
    assert parse_axis("k_b=1,2.5") == Axis("brake_steer.k_b", (1.0, 2.5))
    assert parse_axis("stop=4") == Axis("stop_time", (4.0,))
    assert parse_axis("tracks.mu_T=0.4:0.6:3").values == (0.4, 0.5, 0.6)
    for bad in ("speed", "speed=1:2", "speed=1:2:0", "speed=a,b", "mass=1", "speed=1:inf:3"):
        with pytest.raises(ValueError):
            parse_axis(bad)
    points = grid_points([parse_axis("speed=3,4"), parse_axis("k_b=1,2,3")], {"step": 0.05})
    assert len(points) == 6
    assert points[0] == {"step": 0.05, "speed": 3.0, "brake_steer.k_b": 1.0}
    assert points[-1] == {"step": 0.05, "speed": 4.0, "brake_steer.k_b": 3.0}


def test_a_point_sets_scenario_fields_both_tracks_and_replaces_inputs():
    scenario, overrides = configure(load("brake-steer"), {"speed": 5.0, "brake_steer.k_b": 3.0, "step": 0.05,
                                                          "tracks.mu_T": 0.5, "track_left.n": 7.0})
    assert (scenario.speed, scenario.brake_steer["k_b"], scenario.step) == (5.0, 3.0, 0.05)
    assert overrides == {"track_left.mu_T": 0.5, "track_right.mu_T": 0.5, "track_left.n": 7}
    assert isinstance(overrides["track_left.n"], int)  # an Integer variable can be swept
    straight, overrides = configure(load("straight"), {"transmission.M_engine": 100.0})
    assert straight.inputs["transmission.M_engine"] == 100.0 and overrides == {}
    with pytest.raises(ValueError, match="no brake-steer"):
        configure(load("straight"), {"brake_steer.k_b": 2.0})


# ---- one point ---------------------------------------------------------------------------------
def test_above_the_critical_speed_a_point_is_skipped_or_takes_the_limit_torques(ssp):
    limit = critical_speed()
    assert 5.0 < limit < 6.0
    steady_turn(limit - 2e-3, 1.5)  # a stationary full-brake turn just below, none above
    point = {"speed": 6.0, "brake_steer.k_b": 2.0, "stop_time": 0.2, "step": 0.05}
    skipped = run_point(load("brake-steer"), point, str(ssp), policy="skip")
    assert skipped["record"]["status"] == "no_stationary_turn" and skipped["series"] is None
    clamped = run_point(load("brake-steer"), point, str(ssp), policy="clamp")["record"]
    assert clamped["status"] == "ok" and clamped["stationary_turn"] is False
    assert clamped["torque_speed"] == pytest.approx(limit, abs=1e-2) and clamped["torque_speed"] < 6.0


# ---- the store ---------------------------------------------------------------------------------
def _records(count: int, seed: int = 1):
    """``count`` records of the brake-steer grid shaped as the sweep stores them, with series or None:
    ok points with every figure (some not settled, no drum stop), failed and skipped ones with few."""
    rng = np.random.default_rng(seed)
    scenario = load("brake-steer")
    points = grid_points([Axis("speed", tuple(float(v) for v in np.linspace(3.0, 6.5, count // 2))),
                          Axis("brake_steer.k_b", (1.0, 2.5))], {"stop_time": 15.0})
    records = []
    for k, point in enumerate(points):
        record = {"point_id": point_id(scenario, point, "clamp"), "scenario": scenario.name, **point}
        if k % 7 == 3:
            record.update(status="failed", error="KilledWorker: the worker died")
            series = None
        elif k % 7 == 5:
            record.update(status="no_stationary_turn", error="no stationary full-brake turn", stationary_turn=False,
                          wall_time=0.01, cpu_time=0.01, worker="host:1")
            series = None
        else:
            value = {float: lambda: float(rng.uniform(0.1, 10.0)), bool: lambda: True, str: lambda: f"host:{k}"}
            figures = {name: value[kind]() for name, (kind, _) in RECORD.items() if name not in ("status", "error")}
            settled = bool(k % 3)
            figures.update(settled=settled, settle_time=figures["settle_time"] if settled else None,
                           drum_stop_time=figures["drum_stop_time"] if k % 4 else math.nan)
            record.update(status="ok", error=None, **figures)
            time = np.linspace(0.0, 1.0, 11)
            series = (["time", "chassis.r"], np.column_stack((time, rng.normal(size=11))), ["s", "rad/s"])
        records.append((record, series))
    return records


def _same(a, b) -> bool:
    return a == b or (isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b))


def test_the_store_reads_back_every_point_it_stored_and_a_reopened_store_holds_them(tmp_path):
    records = _records(40)
    store = PointStore(tmp_path, {"speed": "m/s", "brake_steer.k_b": "1", "stop_time": "s"})
    for record, series in records:
        store.add(record, series)
    (tmp_path / "points" / ".0123.parquet.a1b2.tmp").write_bytes(b"PAR1 cut")  # a write a crash cut short
    with warnings.catch_warnings():
        warnings.simplefilter("error", DamagedPoint)
        rows = read_table(tmp_path)
        reopened = PointStore(tmp_path)
    assert [row["point_id"] for row in rows] == [record["point_id"] for record, _ in records]  # stored order
    for row, (record, series) in zip(rows, records):
        assert set(record) <= set(row) and all(_same(row[name], record[name]) for name in record), record
        assert all(row[name] is None for name in set(row) - set(record))  # a failed point has no figures
        kept = store.rows[row["point_id"]]  # what the sweep draws from: the same as read back
        assert set(kept) == set(row) and all(_same(row[name], kept[name]) for name in row)
        if series is None:
            assert row["series"] is None
        else:
            data = pq.read_table(tmp_path / row["series"])
            assert np.array_equal(np.column_stack([data.column(n).to_numpy() for n in series[0]]), series[1])
            assert data.schema.field("chassis.r").metadata == {b"unit": b"rad/s"}
    assert set(reopened.rows) == {record["point_id"] for record, _ in records}  # resume: the stored keys
    assert all(record["point_id"] in reopened for record, _ in records)
    assert point_id(load("brake-steer"), {"speed": 3.0}, "clamp") not in reopened
    # every point of the sweep has the same columns, so the folder is one table, with its units
    files = sorted((tmp_path / "points").glob("*.parquet"))
    assert len(files) == 40 and len({pq.read_schema(path) for path in files}) == 1
    dataset = pyarrow.dataset.dataset(tmp_path / "points")
    assert dataset.count_rows() == 40
    assert dataset.schema.field("speed").metadata == {b"unit": b"m/s"}
    assert dataset.schema.field("settled_yaw_rate").metadata == {b"unit": b"rad/s"}
    assert dataset.schema.field("finished_at").metadata == {b"unit": b"s"}


def test_a_damaged_point_file_is_found_and_left_out_with_a_warning(tmp_path):
    records = _records(6)
    store = PointStore(tmp_path)
    for record, series in records:
        store.add(record, series)
    cut, changed, foreign = (tmp_path / "points" / f"{records[k][0]['point_id']}.parquet" for k in (0, 1, 2))
    cut.write_bytes(cut.read_bytes()[: cut.stat().st_size // 2])
    column = pq.read_metadata(changed).row_group(0).column(pq.read_schema(changed).names.index("settled_yaw_rate"))
    data = bytearray(changed.read_bytes())
    data[column.data_page_offset + column.total_compressed_size - 1] ^= 0x01  # one bit of the value's page
    changed.write_bytes(bytes(data))
    foreign.write_bytes((tmp_path / "points" / f"{records[4][0]['point_id']}.parquet").read_bytes())
    with pytest.warns(DamagedPoint) as caught:
        rows = read_table(tmp_path)
    assert sorted(str(w.message).split(" is not a whole point file")[0] for w in caught) == \
        sorted(str(path) for path in (cut, changed, foreign))
    assert "checksum" in next(str(w.message) for w in caught if str(changed) in str(w.message))
    assert [row["point_id"] for row in rows] == [records[k][0]["point_id"] for k in (3, 4, 5)]
    with pytest.warns(DamagedPoint):
        assert records[0][0]["point_id"] not in PointStore(tmp_path)  # not stored: a sweep runs it again


# ---- the sweep on Dask -------------------------------------------------------------------------
def test_a_sweep_loses_no_point_when_a_worker_is_killed_and_resumes_with_nothing_left(ssp, cluster, tmp_path):
    _, client = cluster
    out = tmp_path / "sweep"
    axes = [parse_axis("speed=4,6"), parse_axis("k_b=0.5,2,3")]
    fixed = {"stop_time": 6.0, "step": 0.02}
    pids = client.run(os.getpid)  # worker address -> worker process id
    killed, before_kill, arrivals = {}, {}, []

    def on_point(record):
        on_disk = {row["point_id"]: row for row in read_table(out)}
        arrivals.append(record["point_id"])
        assert set(arrivals) == set(on_disk)  # every point is in the Parquet file as soon as it arrives
        if not killed:
            busy = [address for address, keys in client.processing().items() if keys]
            assert busy, "no worker busy: the kill would not be in the middle of the sweep"
            killed["address"], killed["pid"] = busy[0], pids[busy[0]]
            before_kill.update(on_disk)
            os.kill(killed["pid"], signal.SIGKILL)

    report = run_sweep("brake-steer", axes, ssp, out, fixed=fixed, client=client, on_point=on_point,
                       progress=False)
    assert killed and killed["pid"] not in client.run(os.getpid).values()  # the worker really died
    assert (report.total, report.ran, report.failed, report.unfinished) == (6, 6, 0, 0)
    rows = {row["point_id"]: row for row in read_table(out)}
    assert len(rows) == 6 and sorted(arrivals) == sorted(rows)
    assert {(row["speed"], row["brake_steer.k_b"]) for row in rows.values()} == \
        {(s, k) for s in (4.0, 6.0) for k in (0.5, 2.0, 3.0)}
    for pid, row in before_kill.items():  # no point finished before the kill is lost or redone
        assert rows[pid]["finished_at"] == row["finished_at"]
    for row in rows.values():
        assert row["status"] == "ok" and row["error"] is None
        series = pq.read_table(out / row["series"], columns=["time", "chassis.r"])
        assert series.column("time").to_numpy()[-1] == pytest.approx(6.0)
    by_point = {(row["speed"], row["brake_steer.k_b"]): row for row in rows.values()}
    for k_b in (2.0, 3.0):  # below the critical speed a held drum settles on the stationary circle
        turn = by_point[4.0, k_b]
        assert turn["settled"] and turn["stationary_turn"] and 0.0 < turn["drum_stop_time"] < 1.0
        stationary = steady_turn(turn["settled_forward_speed"], 1.5)
        assert turn["settled_yaw_rate"] == pytest.approx(stationary.yaw_rate, rel=0.01)
        assert turn["cg_path_radius"] == pytest.approx(stationary.radius, rel=0.01)
        assert 2.0 < turn["settle_time"] < 6.0
        assert turn["max_lateral_acceleration"] > 1.5
    weak = by_point[4.0, 0.5]  # a brake below its stationary torque never holds the drum
    assert not weak["settled"] and math.isnan(weak["drum_stop_time"]) and weak["settled_speed"] > 4.5
    for k_b in (0.5, 2.0, 3.0):  # above it: the limit's torques, no stationary motion within 6 s
        fast = by_point[6.0, k_b]
        assert fast["stationary_turn"] is False and not fast["settled"]
    for picture in ("stability_map.png", "families.png"):
        assert (out / picture).stat().st_size > 10_000

    again = run_sweep("brake-steer", axes, ssp, out, fixed=fixed, client=client, progress=False)
    assert (again.skipped, again.ran) == (6, 0)
    assert {row["point_id"]: row["finished_at"] for row in read_table(out)} == \
        {pid: row["finished_at"] for pid, row in rows.items()}


def test_a_failing_point_is_recorded_with_its_error_and_the_sweep_goes_on(ssp, cluster, tmp_path):
    _, client = cluster
    axes = [parse_axis("chassis.h=0.9,1000")]  # in the declared range; a CG 1 km high tips the vehicle over
    fixed = {"chassis.m": 1e7, "tracks.v_s": 1000.0, "stop_time": 3.5}
    report = run_sweep("velocity-steer", axes, ssp, tmp_path, fixed=fixed, client=client, progress=False)
    assert (report.ran, report.failed) == (2, 1)
    rows = {row["chassis.h"]: row for row in read_table(tmp_path)}
    assert rows[0.9]["status"] == "ok" and rows[0.9]["series"] is not None
    assert rows[1000.0]["status"] == "failed" and rows[1000.0]["series"] is not None  # the rows up to it
    assert "CosimulationError: instance track_" in rows[1000.0]["error"]
    assert run_sweep("velocity-steer", axes, ssp, tmp_path, fixed=fixed, client=client,
                     progress=False).ran == 0  # a failure is a result: not redone
    for axis, refused in (("tracks.mu_X=1,2", "tracks have no settable variable 'mu_X'; did you mean tracks.mu_T"),
                          ("tracks.mu_T=0.6,-1", "outside its range")):  # refused before any point runs
        with pytest.raises(ValueError, match=refused):
            run_sweep("straight", [parse_axis(axis)], ssp, tmp_path, client=client, progress=False)


def test_the_critical_speed_of_the_map_is_computed_on_the_cluster_beside_the_points(ssp, cluster, tmp_path):
    """The stability map's critical speed is a task of the cluster that starts before the last point ends,
    not a computation after the last point (which made a small sweep wait seconds to exit)."""
    _, client = cluster
    with get_task_stream(client) as stream:
        report = run_sweep("brake-steer", [parse_axis("speed=3,4")], ssp, tmp_path, fixed={"stop_time": 1.0},
                           client=client, progress=False)
    assert report.ran == 2 and (tmp_path / "stability_map.png").is_file()
    computed = {task["key"]: [part for part in task["startstops"] if part["action"] == "compute"][0]
                for task in stream.data}
    limits = [times for key, times in computed.items() if str(key).startswith("sweep-limit-")]
    points = [times for key, times in computed.items() if str(key).startswith("sweep-point-")]
    assert len(limits) == 1 and len(points) == 2, sorted(map(str, computed))
    assert limits[0]["start"] < max(times["stop"] for times in points)


def test_an_interrupted_sweep_resumes_with_the_points_left(ssp, cluster, tmp_path):
    _, client = cluster
    axes = [parse_axis("speed=1:4:4")]

    def interrupt(record):
        raise KeyboardInterrupt  # as Ctrl-C after the first point is written

    with pytest.raises(KeyboardInterrupt):
        run_sweep("straight", axes, ssp, tmp_path, fixed={"stop_time": 0.3}, client=client, on_point=interrupt,
                  progress=False)
    first = read_table(tmp_path)
    assert len(first) == 1
    resumed = run_sweep("straight", axes, ssp, tmp_path, fixed={"stop_time": 0.3}, client=client, progress=False)
    assert (resumed.skipped, resumed.ran) == (1, 3)
    assert sorted(row["speed"] for row in read_table(tmp_path)) == [1.0, 2.0, 3.0, 4.0]


def test_a_sweep_runs_again_the_points_whose_files_are_damaged(ssp, cluster, tmp_path, capsys):
    cluster_, client = cluster
    axes, fixed = [parse_axis("speed=1,2,3")], {"stop_time": 0.3}
    run_sweep("straight", axes, ssp, tmp_path, fixed=fixed, client=client, progress=False, pictures=False)
    first = {row["speed"]: row for row in read_table(tmp_path)}
    damaged = tmp_path / "points" / f"{first[2.0]['point_id']}.parquet"
    damaged.write_bytes(damaged.read_bytes()[:100])  # as a crash of the machine may leave it
    code = cli.main(["sweep", "straight", "--grid", "speed=1,2,3", "--stop", "0.3", "--scheduler",
                     cluster_.scheduler_address, "--ssp", str(ssp), "--out", str(tmp_path)])
    out, err = capsys.readouterr()
    assert code == 0 and "3 points: 2 already done, 1 run now (0 failed)" in out
    assert err.startswith(f"warning: {damaged} is not a whole point file (") and len(err.splitlines()) == 1
    with warnings.catch_warnings():
        warnings.simplefilter("error", DamagedPoint)
        again = {row["speed"]: row for row in read_table(tmp_path)}
    assert sorted(again) == [1.0, 2.0, 3.0] and again[2.0]["status"] == "ok"
    assert again[2.0]["finished_at"] > first[2.0]["finished_at"]  # run again, the others kept
    assert all(again[speed]["finished_at"] == first[speed]["finished_at"] for speed in (1.0, 3.0))


def test_a_point_that_keeps_killing_its_worker_is_recorded_as_failed(ssp, tmp_path):
    # allowed-failures = 0: the first death of a worker running a point is Dask's KilledWorker
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}), local_cluster(1) as one, \
            Client(one) as client:
        pid = next(iter(client.run(os.getpid).values()))

        def kill_the_worker(record):
            if record["stop_time"] == 0.5:  # the first point is in: the second runs now
                assert any(client.processing().values()), "the second point is not running"
                os.kill(pid, signal.SIGKILL)

        # a short point, then a long one (run in that order by the one worker) that is killed
        report = run_sweep("brake-steer", [parse_axis("stop=0.5,30")], ssp, tmp_path, fixed={"step": 0.01},
                           client=client, on_point=kill_the_worker, progress=False, pictures=False)
    assert (report.ran, report.failed, report.unfinished) == (2, 1, 0)
    rows = {row["stop_time"]: row for row in read_table(tmp_path)}
    assert rows[0.5]["status"] == "ok"
    assert rows[30.0]["status"] == "failed" and rows[30.0]["error"].startswith("KilledWorker")


def test_the_command_runs_a_sweep_on_an_existing_scheduler(ssp, cluster, tmp_path, capsys):
    cluster_, _ = cluster
    code = cli.main(["sweep", "straight", "--grid", "speed=2,3", "--stop", "0.3", "--step", "0.05",
                     "--scheduler", cluster_.scheduler_address, "--ssp", str(ssp), "--out", str(tmp_path)])
    assert code == 0
    assert "2 points: 0 already done, 2 run now (0 failed)" in capsys.readouterr().out
    assert sorted(row["speed"] for row in read_table(tmp_path)) == [2.0, 3.0]
    assert (tmp_path / "stability_map.png").is_file()
    assert cli.main(["sweep", "straight", "--grid", "speed=2", "--ssp", str(tmp_path / "none.ssp")]) == 2


def test_the_benchmark_measures_points_per_second(ssp):
    rates = benchmark(ssp, points=2, workers=(1,), stop_time=0.2, step=0.05, repeats=1)
    assert set(rates) == {1} and rates[1] > 0.0

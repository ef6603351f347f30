"""A sweep's bookkeeping against its number of points: one file per point against one table rewritten.

    python -m cosim_bench.sweep_store [--points 2000] [--window 200]

Stores ``--points`` synthetic points through the real store
(:class:`track_cosim.sweep.store.PointStore`, into a temporary folder): no
FMU runs, but the records of real points -- the points of the README's
brake-steer grid (speed x k_b, 15 s), their real ids, every field a point's
record has (:data:`track_cosim.sweep.point.RECORD`) with random figures.
Then it reads them back once, as a sweep does when it resumes, and writes
the same rows the other way, the one the store avoids: after each point the
table of every point so far as one Parquet file (through a temporary file
and a rename, as the store writes).  It prints the time per point of each
way over the first and the last ``--window`` points (median, which a busy
moment of a shared machine moves less, and mean) and the ratio of the
medians: about 1 for the store (its cost does not grow with the points),
growing with the table's length for the table (and a sweep's total with the
square of its points).  The series files (one per point, the same cost at
any count either way) are left out.
"""

from __future__ import annotations

import argparse
import math
import os
import socket
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from track_cosim.scenario import load
from track_cosim.sweep.grid import Axis, canonical_value, grid_points, point_id
from track_cosim.sweep.point import RECORD
from track_cosim.sweep.store import PointStore, read_table


def synthetic_records(count: int, seed: int = 1) -> list[dict]:
    """``count`` records shaped as a sweep's: brake-steer points (speed from 3 to 6.5 m/s, k_b from
    0.5 to 4, 15 s), their ids, status ok and every field of :data:`RECORD` with a random value."""
    rng = np.random.default_rng(seed)
    scenario = load("brake-steer")
    brake_factors = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0)
    speeds = tuple(canonical_value(v) for v in np.linspace(3.0, 6.5, math.ceil(count / len(brake_factors))))
    points = grid_points([Axis("speed", speeds), Axis("brake_steer.k_b", brake_factors)],
                         {"stop_time": 15.0})[:count]
    worker = f"{socket.gethostname()}:{os.getpid()}"
    values = {float: lambda: float(rng.uniform(0.1, 10.0)), bool: lambda: bool(rng.integers(2)),
              str: lambda: worker}
    records = []
    for point in points:
        record = {"point_id": point_id(scenario, point, "clamp"), "scenario": scenario.name, **point}
        record.update({name: values[kind]() for name, (kind, _) in RECORD.items()}, status="ok", error=None)
        records.append(record)
    return records


def _write_whole(rows: list[dict], schema: pa.Schema, path: Path) -> None:
    """Every row so far as one Parquet file, written to a temporary file and renamed."""
    temporary = path.with_name(f".{path.name}.tmp")
    pq.write_table(pa.Table.from_pylist(rows, schema=schema), temporary)
    os.replace(temporary, path)


def measure(count: int) -> dict[str, list[float]]:
    """Seconds per point of storing each of ``count`` points (``store``), of rewriting the table of
    every point so far after each (``table``), and of reading the stored points back once (``read``)."""
    records = synthetic_records(count)
    times: dict[str, list[float]] = {"store": [], "table": [], "read": []}
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder)
        store = PointStore(out, {"speed": "m/s", "brake_steer.k_b": "1", "stop_time": "s"})
        for record in records:
            started = time.perf_counter()
            store.add(record, None)
            times["store"].append(time.perf_counter() - started)
        started = time.perf_counter()
        stored = read_table(out)
        times["read"].append(time.perf_counter() - started)
        if len(stored) != count:
            raise RuntimeError(f"{len(stored)} points read back of {count} stored")
        schema = store.row_schema(records[0])
        for k in range(1, count + 1):
            started = time.perf_counter()
            _write_whole(stored[:k], schema, out / "table.parquet")
            times["table"].append(time.perf_counter() - started)
    return times


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cosim_bench.sweep_store", description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=2000, help="points to store (default: 2000)")
    parser.add_argument("--window", type=int, default=200, help="points of the first and the last window "
                        "(default: 200)")
    args = parser.parse_args(argv)
    if not 0 < args.window <= args.points:
        parser.error(f"--window {args.window} must lie in [1, --points {args.points}]")
    load_before = os.getloadavg()[0]
    times = measure(args.points)
    print(f"{os.cpu_count()} cores; 1-minute load average {load_before:.2f} before, {os.getloadavg()[0]:.2f} after")
    print(f"bookkeeping per point [ms] of a sweep of {args.points} points, over {args.window} points "
          "(median / mean):")
    print(f"{'':30}{'first':>16}{'last':>16}{'last/first':>12}")
    for key, label in (("store", "one file per point (store)"), ("table", "one table rewritten")):
        first, last = times[key][:args.window], times[key][-args.window:]
        print(f"{label:30}{1e3 * statistics.median(first):8.2f} / {1e3 * statistics.mean(first):5.2f}"
              f"{1e3 * statistics.median(last):8.2f} / {1e3 * statistics.mean(last):5.2f}"
              f"{statistics.median(last) / statistics.median(first):11.2f}x")
    total = {key: sum(times[key]) for key in ("store", "table")}
    print(f"all {args.points} points: {total['store']:.1f} s stored one file each, {total['table']:.1f} s "
          f"rewriting the table ({total['table'] / total['store']:.1f}x)")
    print(f"reading the {args.points} stored points back (a resume): {times['read'][0]:.2f} s, "
          f"{1e3 * times['read'][0] / args.points:.2f} ms per point")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The sweep's throughput on local clusters of 1 and 2 workers (``track-cosim sweep --bench``)."""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Iterable

import numpy as np

from ..scenario import load
from .grid import Axis, canonical_value
from .point import run_point
from .runner import local_cluster, run_sweep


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

    axes = [Axis("speed", tuple(canonical_value(v) for v in np.linspace(3.0, 5.0, points)))]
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

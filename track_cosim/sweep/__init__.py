"""Design sweeps: one scenario over a parameter grid, each point one co-simulation, on Dask.

    track-cosim sweep SCENARIO --grid NAME=START:STOP:N --grid NAME=V1,V2,... [--set NAME=VALUE ...]
                     [--step H] [--stop T] [--scheduler tcp://HOST:PORT | --workers N]
                     [--above-critical clamp|skip] --out DIR
    python -m track_cosim.sweep --bench          # sweep throughput on 1 and 2 workers

One module per part:

- :mod:`~track_cosim.sweep.grid`: the grid (``--grid``), its points and their ids;
- :mod:`~track_cosim.sweep.point`: one point in a worker -- its scenario, its
  torques from the stationary limit, its co-simulation and its summary figures;
- :mod:`~track_cosim.sweep.store`: the results on disk, resumable;
- :mod:`~track_cosim.sweep.runner`: the points not yet stored, on a local or
  remote Dask cluster, with the progress bar;
- :mod:`~track_cosim.sweep.pictures`: the stability map and the families
  (drawn by :mod:`track_cosim.plots`);
- :mod:`~track_cosim.sweep.throughput`: points per second on 1 and 2 workers;
- :mod:`~track_cosim.sweep.command`: ``track-cosim sweep``.
"""

from .command import add_arguments, command, main
from .grid import Axis, canonical_name, grid_points, parse_axis, point_id
from .point import FIGURE_UNITS, POLICIES, configure, critical_speed, run_point, summarise
from .runner import SweepReport, local_cluster, run_sweep
from .store import read_table
from .throughput import benchmark

__all__ = ["FIGURE_UNITS", "POLICIES", "Axis", "SweepReport", "add_arguments", "benchmark", "canonical_name",
           "command", "configure", "critical_speed", "grid_points", "local_cluster", "main", "parse_axis",
           "point_id", "read_table", "run_point", "run_sweep", "summarise"]

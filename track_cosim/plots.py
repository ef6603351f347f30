"""Figures of a co-simulation record (matplotlib, written to PNG)."""

from __future__ import annotations

import textwrap
from pathlib import Path

from cosim.results import Result


def equal_path_axes(ax, min_span: float = 10.0) -> None:
    """Equal aspect for a path panel without shrinking the panel: the data limits give way
    (``adjustable="datalim"``), and a path with no extent in X or Y (a straight run) still
    gets ``min_span`` metres about its centre in that direction."""
    (x0, y0), (x1, y1) = ax.dataLim.get_points()
    cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    half_x, half_y = 0.5 * max(x1 - x0, min_span), 0.5 * max(y1 - y0, min_span)
    ax.update_datalim([(cx - half_x, cy - half_y), (cx + half_x, cy + half_y)])
    ax.autoscale_view()
    ax.set_aspect("equal", adjustable="datalim")


def plot_run(result: Result, path: Path, title: str) -> Path:
    """Trajectory, yaw rate, speed, and the track forces and moments of one run, each on its own axes."""
    import matplotlib.pyplot as plt

    figure = run_figure(result, title)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=100)
    plt.close(figure)
    return path


def run_figure(result: Result, title: str):
    """The figure :func:`plot_run` writes (a matplotlib Figure, Agg backend; close it when done)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    time = result.column("time")
    figure, axes = plt.subplots(2, 3, figsize=(15, 8))
    (ax_path, ax_yaw, ax_speed), (ax_long, ax_lat, ax_moment) = axes
    ax_path.plot(result.column("chassis.X"), result.column("chassis.Y"))
    ax_path.set(xlabel="X [m]", ylabel="Y [m]", title="Trajectory of the CG")
    equal_path_axes(ax_path)
    ax_yaw.plot(time, result.column("chassis.r"))
    ax_yaw.set(xlabel="time [s]", ylabel="yaw rate r [rad/s]", title="Yaw rate")
    ax_speed.plot(time, result.column("chassis.speed"), color="tab:red")
    ax_speed.set(xlabel="time [s]", ylabel="speed [m/s]", title="Speed of the CG")
    for side, style in (("left", "-"), ("right", "--")):
        ax_long.plot(time, result.column(f"track_{side}.F_L") / 1e3, style, label=f"F_L {side}")
        ax_lat.plot(time, result.column(f"track_{side}.F_T") / 1e3, style, label=f"F_T {side}")
        ax_moment.plot(time, result.column(f"track_{side}.M_z") / 1e3, style, label=f"M_z {side}")
    ax_long.set(xlabel="time [s]", ylabel="force [kN]", title="Longitudinal track forces")
    ax_lat.set(xlabel="time [s]", ylabel="force [kN]", title="Transverse track forces")
    ax_moment.set(xlabel="time [s]", ylabel="moment [kN m]", title="Track turning moments")
    for ax in (ax_long, ax_lat, ax_moment):
        ax.legend(fontsize=8, loc="best")
    figure.suptitle(textwrap.fill(title, 140), fontsize=10)
    figure.tight_layout()
    return figure

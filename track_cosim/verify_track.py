"""Verify the TrackModule FMU against the report's closed forms, through fmpy.

    python -m track_cosim.verify_track --fmu dist/TrackModule.fmu --out results

Three checks, each run on the built FMU (not on the library) and written as
CSV (:func:`cosim.results.write_csv`: names, units, rows) beside one figure
``track_verification.png``:

1. ``track_spin.csv``: pure spin about C (velocity-driven, no slip along the
   track, equal wheel loads, alpha = 0): the turning moment against the yaw
   rate; it saturates at ``mu_T G L (n+1)/(4n)`` (odd n), which tends to
   Wong's ``mu G L / 4`` for many wheels.
2. ``track_sliding.csv``: pure sliding in every direction: the force follows
   Micklethwait's anisotropic law (eq. 3.3), ``F = -(mu_L G cos, mu_T G sin)``.
3. ``track_torque_step.csv``: a drive-torque step on a track moving at 4 m/s:
   the belt speeds up until the ground force balances the torque,
   ``tau_drive = F_L D_drive / 2`` (eq. 3.17).

It prints one line per check with the largest deviation found.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from cosim.host import FmuFile
from cosim.results import write_csv

LOAD = 58860.0  # N, one track of the reference vehicle


def _instance(fmu: FmuFile, name: str, **start_values):
    instance = fmu.instantiate(name, start_values)
    instance.initialize()
    return instance


def spin_sweep(fmu: FmuFile, n: int = 5):
    """M_z against omega_z for pure spin about C, with the closed-form plateau."""
    track = _instance(fmu, "spin", n=n, alpha=0.0, drive_mode=1)
    mu_T, length = track.get("mu_T", "L")
    omegas = np.linspace(-1.0, 1.0, 201)
    moments = []
    for omega in omegas:
        track.set(v_x=3.0, v_belt_cmd=3.0, v_y=0.0, omega_z=float(omega), G=LOAD, M_pitch=0.0)
        moments.append(track.get("M_z")[0])
    track.free()
    plateau = mu_T * LOAD * length * (n + 1) / (4 * n)
    return omegas, np.array(moments), plateau


def sliding_sweep(fmu: FmuFile):
    """(F_L, F_T) for pure sliding at 0.5 m/s in every direction, and the anisotropic law."""
    track = _instance(fmu, "sliding", drive_mode=1)
    mu_L, mu_T = track.get("mu_L", "mu_T")
    angles = np.linspace(-math.pi, math.pi, 73)
    forces = []
    for angle in angles:
        track.set(v_x=2.0 + 0.5 * math.cos(angle), v_belt_cmd=2.0, v_y=0.5 * math.sin(angle),
                  omega_z=0.0, G=LOAD, M_pitch=0.0)
        forces.append(track.get("F_L", "F_T"))
    track.free()
    expected = np.column_stack((-mu_L * LOAD * np.cos(angles), -mu_T * LOAD * np.sin(angles)))
    return angles, np.array(forces), expected


def torque_step(fmu: FmuFile, torque: float = 1200.0, step: float = 1e-3):
    """Belt speed and ground force after a drive-torque step at t = 0.05 s (track at 4 m/s)."""
    track = _instance(fmu, "torque", v_belt_start=4.0)
    diameter = track.get("D_drive")[0]
    track.set(v_x=4.0, G=LOAD, tau_drive=0.0)
    rows = []
    time = 0.0
    while time < 0.3 - 1e-12:
        applied = torque if time >= 0.05 - 1e-12 else 0.0
        track.set(tau_drive=applied)
        rows.append((time, applied, *track.get("v_belt", "F_L", "tau_reaction")))
        track.step(time, step)
        time += step
    track.free()
    return np.array(rows), diameter


def verification_figure(omegas, moments, plateau, forces, expected, history, diameter):
    """The figure of the three checks (a matplotlib Figure, Agg backend): the spin and friction
    panels, and the torque step with the belt speed in its own panel below it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MultipleLocator

    figure = plt.figure(figsize=(15, 6))
    grid = figure.add_gridspec(2, 3)
    ax_spin, ax_slide = figure.add_subplot(grid[:, 0]), figure.add_subplot(grid[:, 1])
    ax_step = figure.add_subplot(grid[0, 2])
    ax_belt = figure.add_subplot(grid[1, 2], sharex=ax_step)
    ax_spin.plot(omegas, moments / 1e3, label="TrackModule FMU")
    ax_spin.axhline(-plateau / 1e3, color="k", ls="--", lw=0.8, label=r"$\mp\mu_T G L (n+1)/(4n)$")
    ax_spin.axhline(plateau / 1e3, color="k", ls="--", lw=0.8)
    ax_spin.set(xlabel=r"yaw rate $\omega_z$ [rad/s]", ylabel=r"$M_z$ [kN m]", title="Pure spin about C")
    ax_spin.xaxis.set_major_locator(MultipleLocator(0.5))
    ax_spin.legend(loc="center right")
    ax_slide.plot(-forces[:, 0] / LOAD, -forces[:, 1] / LOAD, "o", ms=3, label="TrackModule FMU")
    ax_slide.plot(-expected[:, 0] / LOAD, -expected[:, 1] / LOAD, "k-", lw=0.8,
                  label=r"$(\mu_L\cos\theta, \mu_T\sin\theta)$")
    ax_slide.set(xlabel=r"$-F_L/G$ [-]", ylabel=r"$-F_T/G$ [-]", title="Anisotropic friction (eq. 3.3)",
                 aspect="equal")
    ax_slide.legend(loc="center")  # inside the ellipse, where there are no points
    ax_step.plot(history[:, 0], history[:, 3] * diameter / 2, label=r"$F_L D/2$")
    ax_step.plot(history[:, 0], history[:, 1], "k--", lw=0.8, label=r"$\tau_{drive}$")
    ax_step.set(ylabel="torque [N m]", title="Torque step at 4 m/s (eq. 3.17)")
    ax_step.tick_params(labelbottom=False)
    ax_step.legend(loc="center right")
    ax_belt.plot(history[:, 0], (history[:, 2] - history[0, 2]) * 1e3, color="tab:red",
                 label="belt speed")
    ax_belt.set(xlabel="time [s]", ylabel=f"belt speed - {history[0, 2]:g} m/s [mm/s]")
    ax_belt.legend(loc="center right")
    figure.tight_layout()
    return figure


def run(fmu_path: Path, out_dir: Path) -> list[str]:
    """Run the three checks, write CSVs and the figure; return the summary lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    with FmuFile(fmu_path) as fmu:
        omegas, moments, plateau = spin_sweep(fmu)
        angles, forces, expected = sliding_sweep(fmu)
        history, diameter = torque_step(fmu)

    write_csv(out_dir / "track_spin.csv", ["omega_z", "M_z"], np.column_stack((omegas, moments)), ["rad/s", "N.m"])
    write_csv(out_dir / "track_sliding.csv", ["slip angle", "F_L", "F_T", "F_L closed form", "F_T closed form"],
              np.column_stack((angles, forces, expected)), ["rad", "N", "N", "N", "N"])
    write_csv(out_dir / "track_torque_step.csv", ["time", "tau_drive", "v_belt", "F_L", "tau_reaction"], history,
              ["s", "N.m", "m/s", "N", "N.m"])

    saturated = np.abs(omegas) >= 0.2
    spin_error = np.max(np.abs(np.abs(moments[saturated]) - plateau)) / plateau
    sliding_error = np.max(np.abs(forces - expected)) / LOAD
    final_torque = history[-1, 3] * diameter / 2
    step_error = abs(final_torque - history[-1, 1]) / history[-1, 1]
    summary = [
        f"pure spin: |M_z| plateau {plateau:.1f} N m = mu_T G L (n+1)/(4n); "
        f"largest deviation {spin_error:.2e} (relative)",
        f"pure sliding: F = -(mu_L G cos, mu_T G sin) (eq. 3.3); largest deviation "
        f"{sliding_error:.2e} G",
        f"torque step: F_L D/2 = {final_torque:.3f} N m for tau_drive = {history[-1, 1]:.1f} N m "
        f"(eq. 3.17); deviation {step_error:.2e} (relative)",
    ]

    figure = verification_figure(omegas, moments, plateau, forces, expected, history, diameter)
    figure.savefig(out_dir / "track_verification.png", dpi=110)
    plt.close(figure)
    return summary


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="Verify the TrackModule FMU against closed forms.")
    parser.add_argument("--fmu", type=Path, default=Path("dist/TrackModule.fmu"))
    parser.add_argument("--out", type=Path, default=Path("results"))
    args = parser.parse_args(argv)
    if not args.fmu.is_file():
        print(f"error: no FMU at {args.fmu}; build it with 'track-cosim build' (or 'python build.py' in a clone)", file=sys.stderr)
        return 2
    for line in run(args.fmu, args.out):
        print(line)
    print(f"wrote {args.out}/track_verification.png and track_*.csv")
    return 0


if __name__ == "__main__":
    sys.exit(main())

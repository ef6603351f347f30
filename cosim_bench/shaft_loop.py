"""The drive-shaft loop's amplification factor under Gauss-Seidel and Jacobi exchange (docs/coupling.md).

    python -m cosim_bench.shaft_loop [--dist DIR]

The loop is the transmission and the two tracks' belts with the chassis held
in the settled brake-steer turn: the chassis's velocities and loads of a
10-s brake-steer run of the own master at 0.01 s, the scenario's engine
torque and brake capacity.  One communication step of it is made with the
physics the FMUs run -- :func:`vehicle_fmus.cletrac.coupling` and
:func:`vehicle_fmus.cletrac.advance` for the transmission,
:func:`track_fmu.drive.drive_torque`,
:func:`track_fmu.drive.step_torque_driven` and
:func:`track_fmu.drive.step_derivatives` for each belt -- in the order the
shells and a master make it:

- Gauss-Seidel: the transmission's torques are made with the sprocket speeds
  and admittances of this communication point, then all step;
- Jacobi: they are those of the inputs it was given at the last point (the
  sprocket speeds one step old); its own step then runs with those of this
  point.

Each track takes the torque it holds over the step again at the sprocket
speeds of the step's start with the slopes the transmission hands over
(:func:`track_fmu.drive.drive_torque`): with both slopes (the own sprocket
and the other one), with the own one only, or with none (the torque held as
handed over, the coupling before the slopes).  The state of the step map is
the transmission's states, the sprocket speeds and, for Jacobi, the sprocket
speeds of the last point; its Jacobian at the loop's fixed point (the
settled turn, the same for every step) comes from central differences, and
the amplification factor is its spectral radius: above 1 a disturbance
grows from step to step.  The brake holds its drum (one linear piece of the
brake law), so the map is smooth there.  Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from track_cosim.building import default_dist
from track_cosim.scenario import load, run_scenario
from track_cosim.stationary import brake_steer_torques
from track_fmu.drive import drive_torque, step_derivatives, step_torque_driven
from track_fmu.track import Track, TrackParameters
from vehicle_fmus.cletrac import CletracParameters, DriveLine, Inputs, advance, coupling

STEPS = (1e-3, 2e-3, 5e-3, 1e-2, 1.5e-2, 2e-2, 5e-2, 0.1)
"""The communication steps analysed [s]."""
SIDES = ("left", "right")
_HELD = ("v_x", "v_y", "omega_z", "G", "M_pitch")


@dataclass(frozen=True)
class Loop:
    """The shaft-belt loop with the chassis held: what one communication step needs."""

    transmission: CletracParameters
    track: Track
    held: tuple[tuple[float, ...], tuple[float, ...]]
    """Per side, the track inputs (v_x, v_y, omega_z, G, M_pitch) from the chassis [SI]."""
    engine: float
    """M_engine [N m]."""
    brake: float
    """M_brake_left, the capacity [N m]."""

    def admittance(self, side: int, omega: float, h: float) -> float:
        """domega_drive_dtau_drive of a track at sprocket speed ``omega`` for the step ``h``."""
        held, radius = self.held[side], 0.5 * self.track.parameters.D_drive
        loads = self.track.respond(*held, omega * radius).wheel_loads
        return step_derivatives(self.track, loads, *held[:3], omega * radius, h, True)[1]

    def inputs(self, omega: tuple[float, float], h: float) -> Inputs:
        return Inputs(self.engine, self.brake, 0.0, omega[0], omega[1],
                      self.admittance(0, omega[0], h), self.admittance(1, omega[1], h))

    def step(self, x: np.ndarray, h: float, jacobi: bool, slopes: tuple[bool, bool]) -> np.ndarray:
        """The state after one communication step of ``h`` (module docstring).

        ``x`` is the transmission's six states (DriveLine without last_step),
        the two sprocket speeds and, for Jacobi, the two of the last point;
        ``slopes`` says which of the own and the other sprocket's slopes the
        tracks apply.
        """
        drive_line = DriveLine(*x[:6], h)
        now = (float(x[6]), float(x[7]))
        seen = (float(x[8]), float(x[9])) if jacobi else now  # what the transmission's outputs were made with
        handed = coupling(self.transmission, drive_line, self.inputs(seen, h))
        after = advance(self.transmission, drive_line, self.inputs(now, h), h)
        own, other = slopes
        speeds = []
        for side, (tau, slope, slope_other) in enumerate(
                ((handed.tau_left, handed.dtau_left_domega_left, handed.dtau_left_domega_right),
                 (handed.tau_right, handed.dtau_right_domega_right, handed.dtau_right_domega_left))):
            held = drive_torque(tau, slope if own else 0.0, slope_other if other else 0.0, now[side], seen[side],
                                now[1 - side], seen[1 - side])
            speeds.append(step_torque_driven(self.track, *self.held[side], now[side], held, h))
        return np.array([*after[:6], *speeds] + (list(now) if jacobi else []))


def settled_loop(dist: Path) -> tuple[Loop, np.ndarray]:
    """The loop in the settled brake-steer turn and its fixed point (transmission states, sprocket speeds)."""
    scenario = load("brake-steer")
    run = run_scenario(scenario, dist / "TrackedVehicle.ssp", step=0.01, stop_time=10.0)
    last = {name: run.column(name)[-1] for name in run.columns}
    held = tuple(tuple(last[f"chassis.{name}_{side}"] for name in _HELD) for side in SIDES)
    torques = brake_steer_torques(scenario.speed, scenario.brake_steer["k_b"])
    loop = Loop(CletracParameters(), Track(TrackParameters()), held, torques.engine, torques.brake)
    omega_c = last["transmission.omega_carrier"]
    tau = (last["track_left.tau_reaction"], last["track_right.tau_reaction"])
    x = np.array([omega_c, last["transmission.omega_brake_left"] - omega_c, tau[0] / loop.transmission.K_shaft,
                  tau[1] / loop.transmission.K_shaft, *tau, last["track_left.omega_drive"],
                  last["track_right.omega_drive"]])
    for _ in range(3000):  # 30 s at 0.01 s in Gauss-Seidel: on to the loop's own fixed point
        x = loop.step(x, 0.01, jacobi=False, slopes=(True, True))
    return loop, x


def amplification(loop: Loop, fixed: np.ndarray, h: float, jacobi: bool, slopes: tuple[bool, bool]) -> float:
    """Spectral radius of the step map's Jacobian at the fixed point."""
    x0 = np.concatenate([fixed, fixed[6:8]]) if jacobi else fixed
    scale = np.maximum(np.abs(x0), 1.0) * 1e-7
    columns = []
    for j in range(len(x0)):
        up, down = x0.copy(), x0.copy()
        up[j] += scale[j]
        down[j] -= scale[j]
        columns.append((loop.step(up, h, jacobi, slopes) - loop.step(down, h, jacobi, slopes)) / (2 * scale[j]))
    return float(np.max(np.abs(np.linalg.eigvals(np.array(columns).T))))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cosim_bench.shaft_loop", description=__doc__.split("\n")[0])
    parser.add_argument("--dist", type=Path, default=None, help="folder of the built FMUs and SSP files")
    args = parser.parse_args(argv)
    dist = args.dist or (Path("dist") if Path("dist/TrackedVehicle.ssp").is_file() else default_dist())
    loop, fixed = settled_loop(dist)
    variants = {"Gauss-Seidel": (False, (True, True)), "Jacobi, torque held": (True, (False, False)),
                "Jacobi, own slope": (True, (True, False)), "Jacobi, both slopes": (True, (True, True))}
    print("| step [s] | " + " | ".join(variants) + " |")
    print("|---|" + "---|" * len(variants))
    for h in STEPS:
        cells = [amplification(loop, fixed, h, *variant) for variant in variants.values()]
        print(f"| {h:g} | " + " | ".join(f"{a:.3f}" for a in cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

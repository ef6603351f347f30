"""Print a trace of the physics as exact floats, for comparing the compiled and the interpreted code.

    python tests/physics_trace.py ROOT SSP

imports the project from ``ROOT`` (run it there: the checkout, where mypyc's compiled
modules sit beside their sources, or a copy holding the sources only) and
prints one JSON object: which physics modules were imported compiled, and a
list of floats written with ``float.hex``.  The trace covers the force law
(:meth:`track_fmu.track.Track.respond`), the belt step and the step
derivatives over inputs that reach every branch (sliding, the regularised
zone, lift-off, off the ground, no tension), the stationary balance
(:mod:`track_cosim.balance`) and a curve of stationary turns, and the whole vehicle's FMU
shells stepped in-process through brake-steer, which runs the chassis, the
Cletrac transmission and both tracks.  ``tests/test_compiled.py`` runs it on
both and requires identical traces.
"""

from __future__ import annotations

import importlib
import importlib.machinery
import json
import sys
from pathlib import Path

PHYSICS_MODULES = ("track_fmu.load_distribution", "track_fmu.friction", "track_fmu.track", "track_fmu.drive",
                   "vehicle_fmus.chassis", "vehicle_fmus.cletrac", "vehicle_fmus.driver", "track_cosim.balance")

# (u, r, v, belt_left, belt_right, heave, roll, pitch): straight, a low-slip and a large-slip turn, the
# inner belt reversing, a deflection that lifts wheels off, at rest
BALANCE_INPUTS = (
    (4.0, 0.0, 0.0, 4.0, 4.0, 0.0, 0.0, 0.0),
    (4.0, 0.3, -0.05, 3.6, 4.4, -0.002, 0.004, 0.001),
    (5.5, 0.96, -1.3, 2.1, 6.9, 0.003, 0.03, -0.01),
    (2.0, 1.5, -0.4, -0.3, 4.2, 0.0, -0.02, 0.05),
    (3.0, 0.2, 0.1, 2.9, 3.1, 0.05, 0.2, -0.3),
    (1e-3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
)

# (v_x, v_y, omega_z, G, M_pitch, v_belt): turning and sliding, straight, inside the
# regularisation band, a pitch moment that lifts the front wheels, off the ground, reversing
RESPONSE_INPUTS = (
    (4.0, 0.1, 0.3, 58860.0, 5886.0, 3.9),
    (4.0, 0.0, 0.0, 58860.0, 0.0, 3.95),
    (0.001, 0.002, 0.001, 58860.0, -2000.0, 0.0),
    (2.0, -0.5, -0.8, 58860.0, -70000.0, 2.5),
    (2.0, 0.3, 0.2, 58860.0, 90000.0, -1.0),
    (1.0, 0.1, 0.1, 0.0, 0.0, 1.0),
    (-3.0, 0.2, 0.5, 40000.0, 1000.0, -3.1),
)


def _trace_force_law(trace: list[float]) -> None:
    from track_fmu.drive import step_derivatives, step_torque_driven
    from track_fmu.track import Track, TrackParameters

    for parameters in (TrackParameters(), TrackParameters(n=2), TrackParameters(n=10, alpha=0.0),
                       TrackParameters(n=20, mu_L=0.5, mu_T=0.8, v_s=0.05)):
        track = Track(parameters)
        for v_x, v_y, omega_z, load, pitch_moment, v_belt in RESPONSE_INPUTS:
            r = track.respond(v_x, v_y, omega_z, load, pitch_moment, v_belt)
            trace += [r.F_L, r.F_T, r.M_z, *r.wheel_loads, r.x_G, r.C_G, r.e_x, r.e_y, r.n_contact,
                      r.end_unloading]
            trace += track.jacobian(r.wheel_loads, v_x, v_y, omega_z, v_belt)
            for step in (1e-4, 0.01, 0.1):
                omega = step_torque_driven(track, v_x, v_y, omega_z, load, pitch_moment,
                                           v_belt / (0.5 * parameters.D_drive), 2000.0, step)
                derivatives, admittance = step_derivatives(track, r.wheel_loads, v_x, v_y, omega_z, v_belt,
                                                           step, True)
                trace += [omega, *derivatives, admittance]


def _trace_balance(trace: list[float]) -> None:
    import numpy as np

    from track_cosim.balance import Balance, CurveEquations
    from track_cosim.stationary import stationary_curve
    from track_fmu.track import Track, TrackParameters
    from vehicle_fmus.chassis import Chassis, ChassisParameters

    for chassis, track in ((ChassisParameters(), TrackParameters()),
                           (ChassisParameters(x_t=0.3, h=1.2), TrackParameters(n=10, mu_L=0.5, mu_T=0.8))):
        balance = Balance(Chassis(chassis), Track(track))
        for speed, *x in BALANCE_INPUTS:
            residuals, left, right = balance.residuals(speed, *x)
            trace += residuals + [left.F_L, left.F_T, left.M_z, right.F_L, right.F_T, right.M_z]
            trace += CurveEquations(balance, speed, (1.0, speed, speed, speed), [0.9 * value for value in x],
                                    [0.5, -0.5, 0.5, -0.5])(np.array(x))
    for point in stationary_curve(4.0):
        trace += [point.yaw_rate, point.lateral_speed, *point.belt_speeds, *point.deflection]


def _trace_vehicle(ssp: Path, trace: list[float]) -> None:
    from cosim_bench.bench import InProcess
    from track_cosim.scenario import load
    from track_cosim.scenario import scenario_setup

    scenario = load("brake-steer")
    for step, steps in ((0.01, 300), (0.05, 60)):
        start, inputs = scenario_setup(scenario, ssp, step)
        system = InProcess(ssp, start, inputs)
        system.run(steps, step)
        for slave in system.slaves.values():
            trace += slave.get_real(slave._output_refs)


def main(root: Path, ssp: Path) -> None:
    sys.path.insert(0, str(root))
    suffixes = tuple(importlib.machinery.EXTENSION_SUFFIXES)
    compiled = {name: str(importlib.import_module(name).__file__).endswith(suffixes) for name in PHYSICS_MODULES}
    trace: list[float] = []
    _trace_force_law(trace)
    _trace_balance(trace)
    _trace_vehicle(ssp, trace)
    print(json.dumps({"compiled": compiled, "trace": [float(x).hex() for x in trace]}))


if __name__ == "__main__":
    main(Path(sys.argv[1]).resolve(), Path(sys.argv[2]).resolve())

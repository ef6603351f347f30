"""Which communication step each master needs: the vehicle in four masters, all from the same SSP files.

    python -m cosim_bench.masters [--dist DIR] [--quick]

Runs brake-steer (``TrackedVehicle.ssp``, 10 s) and the speed family (the
``speed-hold`` scenario at 4, 5 and 6 m/s, ``TrackedVehicleWithDriver.ssp``,
20 s) at the communication steps 1e-3, 1e-2, 5e-2 and 0.1 s in

- ``own``: the project's Gauss-Seidel master (:mod:`cosim.master`);
- ``libcosim``, ``ecos``: their fixed-step Jacobi algorithms
  (:mod:`cosim.third_party`), reading the SSP files themselves;
- ``jacobi-physical``: a plain Jacobi loop over fmpy (:mod:`cosim.jacobi`)
  that wires only the physical signals, leaving the step derivatives, the
  sprocket admittance, the drive torque's slopes and the sprocket speeds
  that come with them at their start values, as a host that connects only
  the physics would (:func:`track_cosim.vehicle.step_response_connections`).

Each run is compared with a run of the own master at 1e-4 s: where that one
settles (:func:`track_cosim.metrics.settling`), by the relative error of the
settled yaw rate; where it swings (6 m/s, above the critical speed), by the
yaw rate's range over the last 5 s.  A run is *stable* when it completes
with finite values and ends as the reference does: settled, or swinging
within the reference's range widened by its width on either side.  It is
*within 1 %* when its settled yaw rate is within 1 % of the reference's, or
its swing's range within 25 % of the reference's.  Prints the table as
Markdown (a cell holds the error, marked where the run is not within 1 % or
not stable), then each master's advice: the largest step measured up to
which every scenario is stable and within 1 %.  ``--quick`` measures
brake-steer only, at 1e-2 and 5e-2 s, against a 1e-3 s reference.
"""

from __future__ import annotations

import argparse
import re
import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np

from cosim.jacobi import run_jacobi
from cosim.master import CosimulationError, Result
from cosim.third_party import run_ecos, run_libcosim
from track_cosim.building import default_dist
from track_cosim.metrics import settling
from track_cosim.scenario import Scenario, load, run_scenario, scenario_setup
from track_cosim.vehicle import step_response_connections

STEPS = (1e-3, 1e-2, 5e-2, 0.1)
"""The communication steps measured [s]."""
REFERENCE_STEP = 1e-4
"""The own master's step for the reference runs [s]."""
SPEEDS = (4.0, 5.0, 6.0)
"""The speed family's speeds [m/s]."""
BRAKE_STEER_STOP = 10.0
SPEED_FAMILY_STOP = 20.0
"""s: 4 and 5 m/s settle at about 13 and 9 s in the own master; 6 m/s swings."""
SWING_WINDOW = 5.0
"""s: the last part of a run whose yaw-rate range describes a swing."""
SWING_TOLERANCE = 0.25
"""A swing counts as the reference's when its yaw-rate range is within this fraction of the reference's."""
ACCURACY = 0.01
"""Within 1 % of the reference's settled yaw rate."""
RECORD = ("chassis.u", "chassis.v", "chassis.r")


@dataclass(frozen=True)
class Case:
    """One scenario of the table."""

    label: str
    scenario: Scenario
    stop_time: float


@dataclass(frozen=True)
class Outcome:
    """How one run ended, against the reference."""

    stable: bool
    accurate: bool
    """Stable and within 1 % (module docstring)."""
    text: str
    """What the table shows."""

    def cell(self) -> str:
        if not self.stable:
            return f"**{self.text}**"
        return self.text if self.accurate else f"{self.text} (beyond 1 %)"


def cases(quick: bool = False) -> list[Case]:
    brake_steer = load("brake-steer")
    if quick:
        return [Case("brake-steer", brake_steer, 6.0)]
    hold = load("speed-hold")
    return [Case("brake-steer", brake_steer, BRAKE_STEER_STOP)] + [
        Case(f"speed-hold {v:g} m/s", replace(hold, speed=v), SPEED_FAMILY_STOP) for v in SPEEDS]


def _own(ssp: Path, case: Case, step: float) -> Result:
    interval = max(step, 1e-2)  # a 1e-4 s run recorded every 10 ms: the settling window is 2 s
    return run_scenario(case.scenario, ssp, step=step, stop_time=case.stop_time, outputs=list(RECORD),
                        output_interval=interval)


def _third_party(run: Callable) -> Callable[[Path, Case, float], Result]:
    def master(ssp: Path, case: Case, step: float) -> Result:
        start_values, inputs = scenario_setup(case.scenario, ssp, step)
        return run(ssp, start_values, inputs, case.stop_time, step, RECORD)
    return master


def _jacobi_physical(ssp: Path, case: Case, step: float) -> Result:
    start_values, inputs = scenario_setup(case.scenario, ssp, step)
    return run_jacobi(ssp, start_values, inputs, case.stop_time, step, RECORD, dropped=step_response_connections())


MASTERS: dict[str, Callable[[Path, Case, float], Result]] = {
    "own": _own,
    "libcosim": _third_party(run_libcosim),
    "ecos": _third_party(run_ecos),
    "jacobi-physical": _jacobi_physical,
}
"""Master name -> run of a case at a step, returning the columns of RECORD."""


def _run(master: Callable, ssp: Path, case: Case, step: float) -> Result | str:
    """The run's result, or why it stopped."""
    try:
        result = master(ssp, case, step)
    except (CosimulationError, RuntimeError) as failure:  # the messages name the time of the failing call
        when = re.search(r"t = ([-+0-9.e]+) s", str(failure))
        return f"fails at t = {float(when.group(1)):.2f} s" if when else f"fails ({failure})"
    if not np.all(np.isfinite(result.rows)):
        first = result.column("time")[np.flatnonzero(~np.all(np.isfinite(result.rows), axis=1))[0]]
        return f"non-finite at t = {first:.2f} s"
    return result


def _swing(result: Result) -> tuple[float, float]:
    time = result.column("time")
    r = result.column("chassis.r")[time >= time[-1] - SWING_WINDOW - 1e-9]
    return float(r.min()), float(r.max())


def compare(run: Result | str, reference: Result) -> Outcome:
    """The outcome of ``run`` (a result, or why it failed) against the reference run."""
    if isinstance(run, str):
        return Outcome(False, False, run)
    c, ref = run.column, reference.column
    settled = settling(c("time"), c("chassis.u"), c("chassis.v"), c("chassis.r"))
    expected = settling(ref("time"), ref("chassis.u"), ref("chassis.v"), ref("chassis.r"))
    if expected.settled:
        if not settled.settled:
            return Outcome(False, False, f"not settled: r changes {settled.yaw_rate_change:.3g} rad/s in the last 2 s")
        error = settled.yaw_rate / expected.yaw_rate - 1.0
        return Outcome(True, abs(error) <= ACCURACY, f"{100 * error:+.2f} %")
    low, high = _swing(run)
    ref_low, ref_high = _swing(reference)
    width = ref_high - ref_low
    stable = not settled.settled and ref_low - width <= low and high <= ref_high + width
    accurate = stable and abs((high - low) / width - 1.0) <= SWING_TOLERANCE
    return Outcome(stable, accurate, f"swings, r {low:.2f} to {high:.2f} rad/s")


@dataclass(frozen=True)
class Measurement:
    """Every case's reference run and the outcome of every (master, case label, step)."""

    cases: list[Case]
    steps: tuple[float, ...]
    reference_step: float
    references: dict[str, Result]
    outcomes: dict[tuple[str, str, float], Outcome]


def measure(dist: Path, quick: bool = False, log=None) -> Measurement:
    """Run every case in the reference and in every master at every step (module docstring)."""
    steps = (1e-2, 5e-2) if quick else STEPS
    reference_step = 1e-3 if quick else REFERENCE_STEP
    references, outcomes = {}, {}
    for case in cases(quick):
        ssp = dist / f"{case.scenario.system}.ssp"
        references[case.label] = reference = _own(ssp, case, reference_step)
        for name, master in MASTERS.items():
            for step in steps:
                outcomes[(name, case.label, step)] = outcome = compare(_run(master, ssp, case, step), reference)
                if log:
                    log(f"{case.label}, {name}, {step:g} s: {outcome.text}")
    return Measurement(cases(quick), steps, reference_step, references, outcomes)


def table(m: Measurement) -> str:
    """The Markdown table: a row per master and step, a column per case, and the reference's row."""
    header = ["master", "step [s]"] + [case.label for case in m.cases]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for name in MASTERS:
        for step in m.steps:
            cells = [m.outcomes[(name, case.label, step)].cell() for case in m.cases]
            lines.append(f"| {name} | {step:g} | " + " | ".join(cells) + " |")
    reference_cells = []
    for case in m.cases:
        c = m.references[case.label].column
        s = settling(c("time"), c("chassis.u"), c("chassis.v"), c("chassis.r"))
        low, high = _swing(m.references[case.label])
        reference_cells.append(f"settled, r = {s.yaw_rate:.4f} rad/s" if s.settled else
                               f"swings, r {low:.2f} to {high:.2f} rad/s")
    lines.append(f"| reference: own | {m.reference_step:g} | " + " | ".join(reference_cells) + " |")
    return "\n".join(lines)


def advice(m: Measurement) -> str:
    """Per master, the largest step measured up to which every case is stable and within 1 %."""
    lines = []
    for name in MASTERS:
        largest = None
        for step in m.steps:  # ascending: the first step that fails ends the range
            if not all(m.outcomes[(name, case.label, step)].accurate for case in m.cases):  # (accurate: stable too)
                break
            largest = step
        lines.append(f"- {name}: " + (f"up to {largest:g} s" if largest is not None else
                                      f"none of {', '.join(f'{s:g}' for s in m.steps)} s"))
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cosim_bench.masters", description=__doc__.split("\n")[0])
    parser.add_argument("--dist", type=Path, default=None, help="folder of the built FMUs and SSP files")
    parser.add_argument("--quick", action="store_true", help="brake-steer only, two steps")
    args = parser.parse_args(argv)
    dist = args.dist or (Path("dist") if Path("dist/TrackedVehicle.ssp").is_file() else default_dist())
    measured = measure(dist, args.quick, log=lambda line: print(line, file=sys.stderr))
    print(table(measured))
    print()
    print("Largest step up to which every scenario is stable and its settled yaw rate within 1 %:")
    print(advice(measured))
    return 0


if __name__ == "__main__":
    sys.exit(main())

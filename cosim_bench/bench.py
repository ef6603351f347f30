"""Where the time goes: the benchmark of the co-simulation, printed as figures and ratios.

    python -m cosim_bench.bench [--dist DIR] [--quick]
    python -m cosim_bench.bench --instructions [--profile] [--dist DIR]

``--instructions`` prints instead the instruction counts of a vehicle step,
of a run's set-up and of a force-law evaluation under valgrind's callgrind
beside their wall times (:mod:`cosim_bench.instructions`); ``--profile`` adds
the table of where a step's instructions go, from the same profiles.

Without ``--dist`` it takes the FMUs from ./dist if built, else from the
per-user build (:func:`track_cosim.building.default_dist`).  In one run, on one
machine, it prints (medians of several repeats; the ratios are what matter,
since shared machines are noisy):

- the FMI floor: four trivial FMUs (:mod:`cosim_bench.floor_fmu`, six inputs
  and six outputs each, built the same way) in a ring, driven by the same
  master, in microseconds per system step;
- the vehicle's FMI exchange alone: the hollow FMUs of
  :mod:`cosim_bench.floor_fmu` (the vehicle's variables, no physics) wired
  and driven as the vehicle, the least the vehicle's exchange can cost;
- the vehicle system (``TrackedVehicle.ssp``, brake-steer), microseconds per
  step, and its ratio to the floor;
- the same with every FMI call forwarded to pythonfmu's layer
  (``FMU_KIT_SHIM_FORWARD_ALL=1``), which shows what the shim's direct calls
  to the slaves save (``fmu_build/shim/fmi2_shim.c``, "Direct calls");
- the force law alone (:meth:`track_fmu.track.Track.respond`) at n = 5 and 10;
- the same FMU shells stepped in-process without FMI (the Python objects
  called directly, through the master's schedule), the lower bound, and
  the ratio of the FMU system to it;
- the brake-steer family (five runs of 10 s, on one set of instances reset
  between runs) at the largest step whose yaw rate at 10 s stays within 1 %
  of the 1e-4 s run ("the 1 % step"): its wall time, set-up included, and
  its ratio to the floor's same five runs at that step, measured taking turns
  with them;
- libcosim and ecos running the same SSP file at the same step
  (:mod:`cosim.third_party`), and their ratio to the project's master;
  libcosim on the hollow vehicle too, the ratio the exchange alone allows;
- scaling: the cost per step against the number of road wheels n and the wall
  time against the simulated time.

The per-step figures of the floor, the hollow and the real vehicle, the
in-process shells, libcosim and ecos are measured together, taking turns in
every repeat (a machine that slows down for a while slows all alike).
Per-step figures come from the difference of two run lengths, so the set-up
(extraction, instantiation, initialisation) does not count in them.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from track_fmu.track import Track, TrackParameters

from cosim.host import declared_feedthrough
from cosim.master import Master
from cosim.schedule import make_schedule
from cosim.ssp import instance_descriptions, read_system, write_ssp
from cosim.system import Connection, System
from cosim.third_party import run_ecos, run_libcosim
from track_cosim.building import FMUS, default_dist, package_folder
from track_cosim.scenario import Scenario, load, run_scenario, run_scenarios, scenario_setup
from track_cosim.vehicle import MOTION, SYSTEMS
from cosim_bench.counted import FORCE_LAW_ARGS
from cosim_bench.instructions import report, target_line

FLOOR_INSTANCES = 4


def _median_time(action, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        action()
        times.append(time.perf_counter() - started)
    return statistics.median(times)


def per_step_together(runs: dict, short: int, long: int, repeats: int) -> dict[str, float]:
    """Seconds per step of each ``runs[name](steps)``, from the difference of two lengths (set-up excluded).

    The runs take turns within every repeat, so a machine that slows down for
    a while slows them all alike and their ratios stay meaningful.
    """
    times = {name: ([], []) for name in runs}
    for _ in range(repeats):
        for name, run in runs.items():
            for steps, store in zip((short, long), times[name]):
                started = time.perf_counter()
                run(steps)
                store.append(time.perf_counter() - started)
    return {name: (statistics.median(long_runs) - statistics.median(short_runs)) / (long - short)
            for name, (short_runs, long_runs) in times.items()}


BUNDLED = ("cosim_bench", "vehicle_fmus", "track_fmu", "fmu_kit")
"""The packages the benchmark's FMUs bundle (each carries the import closure of its shell)."""


def floor_system(work: Path) -> Path:
    """Build the trivial FMU and the ring of four of them as an SSP file in ``work``."""
    from fmu_build.packaging import build_fmu

    fmu = build_fmu("cosim_bench.floor_fmu:FloorSlave", "BenchFloor",
                    [package_folder(name) for name in BUNDLED], work)
    names = [f"floor{i}" for i in range(FLOOR_INSTANCES)]
    wiring = [Connection(a, f"y{k}", b, f"u{k}") for a, b in zip(names, names[1:] + names[:1])
              for k in range(1, 7)]
    return write_ssp(work / "BenchFloor.ssp", {"BenchFloor": fmu}, "BenchFloor",
                     System({name: "BenchFloor" for name in names}, wiring))


def hollow_system(work: Path) -> Path:
    """The vehicle system (``TrackedVehicle``) of the hollow FMUs of :mod:`cosim_bench.floor_fmu`, in ``work``."""
    from fmu_build.packaging import build_fmu

    packages = [package_folder(name) for name in BUNDLED]
    fmus = {identifier: build_fmu(f"cosim_bench.floor_fmu:Hollow{identifier}", f"Hollow{identifier}", packages,
                                  work)
            for identifier in ("TrackModule", "Chassis", "CletracTransmission")}
    return write_ssp(work / "HollowVehicle.ssp", fmus, "TrackedVehicle", SYSTEMS["TrackedVehicle"])


def _scenario_run(ssp: Path, scenario: Scenario, step: float):
    return lambda steps: run_scenario(scenario, ssp, step=step, stop_time=steps * step)


def _forwarded(run):
    """``run`` with every FMI call of the FMUs instantiated in it forwarded to pythonfmu (no direct calls)."""
    def forwarded(steps):
        os.environ["FMU_KIT_SHIM_FORWARD_ALL"] = "1"
        try:
            run(steps)
        finally:
            del os.environ["FMU_KIT_SHIM_FORWARD_ALL"]
    return forwarded


def _floor_run(ssp: Path, step: float):
    def run(steps):
        with Master(ssp) as master:
            master.run(steps * step, step)
    return run


class InProcess:
    """The FMU shells of an SSP system as Python objects, stepped without FMI, through the master's schedule.

    The schedule is the one :class:`cosim.master.Master` runs on the FMUs
    (:func:`cosim.schedule.make_schedule` of the SSP file's connections and
    its FMUs' declared feedthrough): each read is one ``get_real`` of a
    shell, each set one ``set_values``.
    """

    def __init__(self, ssp: Path, start_values: dict, inputs: dict):
        shells = {identifier: shell for identifier, shell, _ in FMUS}
        system = read_system(ssp)
        self.slaves = {}
        for name, source in system.components.items():
            module, _, cls = shells[Path(source).stem].partition(":")
            self.slaves[name] = getattr(__import__(module, fromlist=[cls]), cls)(instance_name=name)
        self.schedule = make_schedule(system.connections, {
            name: declared_feedthrough(description) for name, description in instance_descriptions(ssp).items()})
        self.levels = []
        for level in self.schedule.levels:
            position = {read.instance: {output: k for k, output in enumerate(read.outputs)} for read in level.reads}
            self.levels.append((
                [(read.instance, self._slave_refs(read)) for read in level.reads],
                [(self.slaves[wiring.target], [self.slaves[wiring.target].vr[name] for name in wiring.inputs],
                  [(source, position[source][output]) for source, output in wiring.sources])
                 for wiring in level.sets]))
        self.late = [self._slave_refs(read) for read in self.schedule.recorded_after]
        for key, value in start_values.items():
            instance, _, variable = key.partition(".")
            slave = self.slaves[instance]
            slave.set_values([slave.vr[variable]], [value])
        self.inputs = [(self.slaves[k.partition(".")[0]], self.slaves[k.partition(".")[0]].vr[k.partition(".")[2]], f)
                       for k, f in inputs.items()]

    def _slave_refs(self, read) -> tuple:
        """(the shell, the value references of the read's outputs)."""
        slave = self.slaves[read.instance]
        return slave, [slave.vr[output] for output in read.outputs]

    def run(self, steps: int, step: float) -> None:
        for slave in self.slaves.values():
            slave.enter_initialization_mode()
            slave.exit_initialization_mode()
        last = [None] * len(self.inputs)
        for k in range(steps):
            t = k * step
            for n, (slave, vr, function) in enumerate(self.inputs):
                value = function(t)
                if value != last[n]:  # as the master: input signals set when they change
                    slave.set_values([vr], [value])
                    last[n] = value
            for reads, sets in self.levels:
                read = {source: slave.get_real(refs) for source, (slave, refs) in reads}
                for target, refs, picks in sets:
                    target.set_values(refs, [read[source][position] for source, position in picks])
            for slave, refs in self.late:
                slave.get_real(refs)  # what the master records
            for slave in self.slaves.values():
                slave.do_step(t, step)


def _in_process_run(ssp: Path, scenario: Scenario, step: float):
    start, inputs = scenario_setup(scenario, ssp, step)  # what run_scenario sets, read from the SSP file

    def run(steps):
        InProcess(ssp, start, inputs).run(steps, step)
    return run


def force_law_time(n: int, repeats: int = 7, calls: int = 2000) -> float:
    """Seconds per Track.respond at n road wheels (a turning, sliding track).

    Each response is dropped as the FMU drops it (and as the counted
    evaluations of :mod:`cosim_bench.counted` do): keeping them in a list
    would time the list's allocations along with the force law.
    """
    respond = Track(TrackParameters(n=n)).respond

    def evaluations():
        for _ in range(calls):
            respond(*FORCE_LAW_ARGS)
    return _median_time(evaluations, repeats) / calls


FAMILY_K_B = (1.2, 1.5, 2.0, 3.0, 5.0)
"""The brake-steer family's brake ratios: one 10 s run each."""
FAMILY_STOP = 10.0
"""The simulated time of each run of the family, s."""
FAMILY_WALL_LIMIT = 0.1
"""The family's five runs, set-ups included, must not take longer than this, s (wall)."""


def family_step(ssp: Path, quick: bool) -> tuple[float, list[tuple[float, float]]]:
    """The largest step keeping the yaw rate at 10 s within 1 % of the 1e-4 s run (1e-3 s if ``quick``),
    and the relative error of each step tried, largest first."""
    scenario = load("brake-steer")
    reference = run_scenario(scenario, ssp, step=1e-3 if quick else 1e-4, stop_time=FAMILY_STOP
                             ).column("chassis.r")[-1]
    candidates = []
    for step in (0.1, 0.05, 0.02, 0.01, 0.005):
        r = run_scenario(scenario, ssp, step=step, stop_time=FAMILY_STOP).column("chassis.r")[-1]
        candidates.append((step, abs(r / reference - 1.0)))
        if candidates[-1][1] < 0.01:
            return step, candidates
    raise RuntimeError(f"no step within 1 % of the reference: {candidates}")


def family_runs(ssp: Path, floor_ssp: Path, step: float) -> dict:
    """The brake-steer family at ``step`` (:data:`FAMILY_K_B`, 10 s each, on one set of instances reset
    between runs), and the same runs of the FMI floor (the ring of trivial FMUs), each from the SSP file."""
    scenario = load("brake-steer")

    def family():
        run_scenarios([replace(scenario, brake_steer={"k_b": k_b}) for k_b in FAMILY_K_B], ssp, step=step,
                      stop_time=FAMILY_STOP)

    def floor_family():
        with Master(floor_ssp) as master:
            for k in range(len(FAMILY_K_B)):
                if k:
                    master.reset()
                master.run(FAMILY_STOP, step)
    return {"family": family, "floor family": floor_family}


def wall_together(runs: dict, repeats: int) -> dict[str, float]:
    """Median wall seconds of each ``runs[name]()``, the runs taking turns within every repeat."""
    times: dict = {name: [] for name in runs}
    for _ in range(repeats):
        for name, run in runs.items():
            started = time.perf_counter()
            run()
            times[name].append(time.perf_counter() - started)
    return {name: statistics.median(walls) for name, walls in times.items()}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="Benchmark of the tracked-vehicle co-simulation.")
    parser.add_argument("--dist", type=Path, help="built FMUs and systems (default: ./dist if it holds them, "
                        "else the per-user build)")
    parser.add_argument("--quick", action="store_true", help="fewer repeats and a 1e-3 s reference (a smoke run)")
    parser.add_argument("--instructions", action="store_true",
                        help="instruction counts under valgrind's callgrind (per step, per set-up, per force-law "
                        "evaluation) beside the wall times")
    parser.add_argument("--profile", action="store_true",
                        help="with --instructions: also the table of where a step's instructions go (Markdown)")
    args = parser.parse_args(argv)
    ssp = (args.dist if args.dist is not None else default_dist()) / "TrackedVehicle.ssp"
    if not ssp.is_file():
        print(f"error: no system file {ssp}; build it with 'track-cosim build --dest DIR'", file=sys.stderr)
        return 2
    if args.instructions:
        return report(ssp, 3 if args.quick else 7, profile=args.profile)
    repeats = 3 if args.quick else 7
    step = 0.01
    scenario = load("brake-steer")
    print(f"benchmark of the co-simulation, {time.strftime('%Y-%m-%d %H:%M')}, medians of {repeats} repeats")
    start, inputs = scenario_setup(scenario, ssp, step)
    with tempfile.TemporaryDirectory(prefix="bench_") as work:
        hollow_ssp, floor_ssp = hollow_system(Path(work)), floor_system(Path(work))
        runs = {
            "floor": _floor_run(floor_ssp, step),
            "hollow": _scenario_run(hollow_ssp, scenario, step),
            "libcosim, hollow": lambda steps: run_libcosim(hollow_ssp, start, inputs, steps * step, step, MOTION),
            "system": _scenario_run(ssp, scenario, step),
            "system, forwarded": _forwarded(_scenario_run(ssp, scenario, step)),
            "in-process": _in_process_run(ssp, scenario, step),
            "libcosim": lambda steps: run_libcosim(ssp, start, inputs, steps * step, step, MOTION),
            "ecos": lambda steps: run_ecos(ssp, start, inputs, steps * step, step, MOTION),
        }
        measured = per_step_together(runs, 50, 550 if args.quick else 2050, repeats)
        chosen, candidates = family_step(ssp, args.quick)
        family = wall_together(family_runs(ssp, floor_ssp, chosen), repeats)
    floor, hollow, system, in_process = (measured[name] for name in ("floor", "hollow", "system", "in-process"))
    print(f"FMI floor (4 trivial FMUs, 6 in/6 out)    {1e6 * floor:9.1f} us/step")
    print(f"vehicle's FMI exchange, no physics        {1e6 * hollow:9.1f} us/step   {hollow / floor:5.2f} x floor"
          "   (hollow FMUs: the same variables and calls)")
    print(f"vehicle system (4 FMUs, brake-steer)      {1e6 * system:9.1f} us/step   {system / floor:5.2f} x floor")
    forwarded = measured["system, forwarded"]
    print(f"the same, every FMI call forwarded        {1e6 * forwarded:9.1f} us/step   {forwarded / floor:5.2f} x floor"
          f"   (direct calls save {100 * (1 - system / forwarded):.0f} %)")
    print(f"same shells in-process, no FMI            {1e6 * in_process:9.1f} us/step   "
          f"FMU system {system / in_process:5.2f} x in-process")
    for n in (5, 10):
        print(f"force law alone, n = {n:2d}                  {1e6 * force_law_time(n):9.2f} us/evaluation")
    for name in ("libcosim", "ecos"):
        print(f"{name + ' on the same SSP (Jacobi)':42s}{1e6 * measured[name]:9.1f} us/step   "
              f"{measured[name] / system:5.2f} x the vehicle system here")
    print(f"libcosim on the hollow vehicle            {1e6 * measured['libcosim, hollow']:9.1f} us/step   "
          f"{measured['libcosim, hollow'] / hollow:5.2f} x the hollow vehicle here (the ratio without physics)")
    tried = ", ".join(f"{s:g} s: {100 * e:.2f} %" for s, e in candidates)
    print(f"brake-steer family at the 1 % step        {family['family']:9.3f} s wall   "
          f"{family['family'] / family['floor family']:5.2f} x floor   (5 runs x 10 s at {chosen:g} s, set-ups "
          f"included; the floor's same runs {family['floor family']:.3f} s; yaw rate at 10 s vs "
          f"{'1e-3' if args.quick else '1e-4'} s run: {tried})")
    print(target_line("brake-steer family", f"{family['family']:7.3f} s", f"{FAMILY_WALL_LIMIT:7.3f} s",
                      family["family"] <= FAMILY_WALL_LIMIT,
                      f"wall; {family['family'] / family['floor family']:.2f} x the floor's same runs"))
    wheels = {n: _scenario_run(ssp, replace(scenario, parameters={**scenario.parameters, "track_left.n": n,
                                                                  "track_right.n": n}), step)
              for n in (3, 5, 10, 20)}
    by_wheels = per_step_together(wheels, 50, 550, repeats)
    print("scaling with road wheels (per step):     " + "".join(f" n={n}: {1e6 * t:.0f} us"
                                                         for n, t in by_wheels.items()))
    print("scaling with simulated time (wall):      ", end="")
    for stop in (5.0, 10.0, 20.0):
        wall = _median_time(lambda: run_scenario(scenario, ssp, step=step, stop_time=stop), 3)
        print(f" {stop:g} s: {wall:.2f} s", end="")
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())

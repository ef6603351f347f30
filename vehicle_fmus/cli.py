"""``track-cosim``: run the vehicle co-simulation from the command line.

    track-cosim list
    track-cosim run SCENARIO [--step H] [--stop T] [--set NAME=VALUE ...] [--out DIR] [--ssp FILE]
    track-cosim steady --speed V [--ratio U | --radius R] [--brake left|right] [--set NAME=VALUE ...]
                       (every stationary turn, one row each, its stability; exit 1 if none exists)
    track-cosim report [--out DIR] [--quick]
    track-cosim sweep SCENARIO --grid NAME=START:STOP:N ... [--scheduler ADDRESS] [--out DIR]  (vehicle_fmus.sweep)
    track-cosim build [--dest DIR]   (the FMUs, the SSP systems, the cross-check files; vehicle_fmus.building)
    track-cosim --version

Each command is a thin wrapper over the Python API (:func:`vehicle_fmus.scenario.run_scenario`,
:func:`vehicle_fmus.scenario.available`); ``run`` writes ``DIR/SCENARIO.csv``
(column ``time``, then ``instance.variable``) and ``DIR/SCENARIO.png`` and prints
the run's summary figures (:mod:`vehicle_fmus.metrics`: settled and when, the
mean yaw rate, speed and CG path radius over the settling window, the drum-stop
time), the same figures as the report's and a sweep's.

Without ``--dist``, ``run``, ``report`` and ``sweep`` take the FMUs from ``./dist`` if it
holds them all, else from the per-user build of the installed version
(:func:`vehicle_fmus.building.default_dist`), built there on first use.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from . import metrics, report, stationary
from . import scenario as scenarios
from .master import CosimulationError
from .plots import plot_run
from . import sweep as sweeps

DEFAULT_DIST = None
"""``--dist`` not given: :func:`_dist` looks in ./dist, then in the per-user build."""
DIST_HELP = ("built FMUs and systems (default: ./dist if it holds them, else the per-user build of this "
             "version, made on first use)")


def _dist(args) -> Path:
    """``--dist``, else ./dist if built, else the per-user build (:func:`vehicle_fmus.building.default_dist`)."""
    from .building import default_dist

    return args.dist if args.dist is not None else default_dist()


class ProgressBar:
    """A one-line progress bar on stderr, shown only for runs longer than a second."""

    def __init__(self, label: str, stream=sys.stderr, delay: float = 1.0):
        self.label, self.stream, self.delay = label, stream, delay
        self.started = time.perf_counter()
        self.shown = False
        self.last = 0.0

    def __call__(self, fraction: float) -> None:
        now = time.perf_counter()
        elapsed = now - self.started
        if elapsed < self.delay or (now - self.last < 0.2 and fraction < 1.0):
            return
        self.last, self.shown = now, True
        left = elapsed * (1.0 - fraction) / max(fraction, 1e-9)
        bar = "#" * int(30 * fraction)
        self.stream.write(f"\r{self.label} [{bar:<30}] {100 * fraction:5.1f} %  {left:5.1f} s left")
        self.stream.flush()

    def close(self) -> None:
        if self.shown:
            self.stream.write("\n")


def _assignment(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep or "." not in name:
        raise argparse.ArgumentTypeError(f"--set takes instance.variable=value, not {text!r}")
    try:
        number = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--set {name}: {value!r} is not a number") from None
    return name, int(number) if number.is_integer() and "." not in value and "e" not in value.lower() else number


def _run(args) -> int:
    try:
        scenario = scenarios.load(args.scenario)
    except (FileNotFoundError, ValueError) as problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    ssp = args.ssp or _dist(args) / f"{scenario.system}.ssp"
    if not ssp.is_file():
        print(f"error: no system file {ssp}; build it with 'track-cosim build --dest DIR'", file=sys.stderr)
        return 2
    progress = ProgressBar(scenario.name)
    csv_path = args.out / f"{scenario.name}.csv"
    try:
        result = scenarios.run_scenario(scenario, ssp, step=args.step, stop_time=args.stop,
                                        overrides=dict(args.set), progress=progress)
    except CosimulationError as failure:
        progress.close()
        if len(failure.result.rows):
            failure.result.to_csv(csv_path)
            print(f"wrote the {len(failure.result.rows)} rows computed before the failure to {csv_path}",
                  file=sys.stderr)
        print(f"error: {failure}", file=sys.stderr)
        return 1
    except (KeyError, ValueError) as problem:
        progress.close()
        print(f"error: {problem}", file=sys.stderr)
        return 2
    progress.close()
    result.to_csv(csv_path)
    png_path = plot_run(result, args.out / f"{scenario.name}.png", f"{scenario.name}: {scenario.description}")
    print(f"wrote {csv_path} and {png_path}")
    figures = metrics.run_figures(result.column, result.columns, {**scenario.parameters, **dict(args.set)})
    print(metrics.describe(figures))
    return 0


def _steady(args) -> int:
    """Every stationary turn at the speed (and ratio, or the turn at the radius), each with its stability."""
    overrides = dict(args.set)
    if not (args.speed > 0.0 and args.speed < float("inf")):
        print(f"error: --speed {args.speed:g}: the speed must be positive (a forward turn, in m/s)", file=sys.stderr)
        return 2
    try:
        chassis, track, cletrac = stationary.reference_parameters(overrides)
        ratio = args.ratio or (1.0 + cletrac.U_p) / (1.0 - cletrac.U_p)
        if args.radius is not None:
            turns = [stationary.steady_turn_radius(args.speed, args.radius, chassis, track)]
        else:
            turns = stationary.steady_turns(args.speed, ratio, chassis, track)
        if not turns:
            limit = stationary.critical_speed(ratio, chassis, track)
            where = (f"stationary turns with this ratio exist only up to the critical speed {limit:.3f} m/s"
                     if args.speed > limit else f"(the critical speed at this ratio is {limit:.3f} m/s)")
            print(f"no stationary turn at u = {args.speed:g} m/s with belt-speed ratio U = {ratio:.4g} on any "
                  f"branch: {where}", file=sys.stderr)
            return 1
        stabilities = [stationary.stability(turn, chassis, track) for turn in turns]
    except stationary.NoStationaryTurn as problem:
        print(f"{problem}", file=sys.stderr)
        return 1
    except ValueError as problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    mirrored = args.brake == "right"
    print(stationary.summary(turns, stabilities, cletrac, mirrored=mirrored))
    for turn, stable in zip(turns, stabilities):
        print()
        print(stationary.describe(turn, cletrac, mirrored=mirrored, stability=stable))
    return 0


def _report(args) -> int:
    dist = _dist(args)
    missing = [name for name in ("TrackedVehicle", "TrackedVehicleWithDriver")
               if not (dist / f"{name}.ssp").is_file()]
    if missing:
        print(f"error: no system files {', '.join(missing)} in {dist}; build them with "
              "'track-cosim build --dest DIR'", file=sys.stderr)
        return 2
    page = report.write_report(dist, args.out, quick=args.quick)
    print(f"wrote {page} and {page.with_suffix('.md')}")
    return 0


def _list(args) -> int:
    for name, path in scenarios.available().items():
        print(f"{name:16s} {scenarios.load(path).description}")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="track-cosim", description="Tracked-vehicle co-simulation on FMUs.")
    from . import building  # track-cosim build and --version

    parser.add_argument("--version", action="version", version=f"%(prog)s {building.version()}")
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser("run", help="run a scenario, write CSV and PNG")
    run.add_argument("scenario", help="a scenario name (track-cosim list) or a scenario file")
    run.add_argument("--step", type=float, help="communication step [s] (default: the scenario's)")
    run.add_argument("--stop", type=float, help="stop time [s] (default: the scenario's)")
    run.add_argument("--set", type=_assignment, action="append", default=[], metavar="NAME=VALUE",
                     help="override a parameter, e.g. --set chassis.m=14000 (repeatable)")
    run.add_argument("--out", type=Path, default=Path("results"), help="output folder (default: results/)")
    run.add_argument("--ssp", type=Path, help="system file (default: DIST/<the scenario's system>.ssp)")
    run.add_argument("--dist", type=Path, default=DEFAULT_DIST, help=DIST_HELP)
    run.set_defaults(handler=_run)
    steady = commands.add_parser("steady", help="every stationary turn of the whole vehicle at a speed (Jakobsson), "
                                 "with its stability")
    steady.add_argument("--speed", type=float, required=True, help="forward speed of the CG [m/s]")
    given = steady.add_mutually_exclusive_group()
    given.add_argument("--ratio", type=float, help="outer/inner belt-speed ratio (default: the Cletrac's "
                       "full-brake ratio (1+U_p)/(1-U_p))")
    given.add_argument("--radius", type=float, help="radius of the CG path [m]")
    steady.add_argument("--brake", choices=("left", "right"), default="left",
                        help="the held (inner) brake: left turn or right turn (default: left)")
    steady.add_argument("--set", type=_assignment, action="append", default=[], metavar="NAME=VALUE",
                        help="override a parameter, e.g. --set chassis.m=14000 (repeatable)")
    steady.set_defaults(handler=_steady)
    reporting = commands.add_parser("report", help="run every verification manoeuvre, write DIR/index.html")
    reporting.add_argument("--out", type=Path, default=Path("report"), help="output folder (default: report/)")
    reporting.add_argument("--dist", type=Path, default=DEFAULT_DIST, help=DIST_HELP)
    reporting.add_argument("--quick", action="store_true", help="smaller families and shorter runs")
    reporting.set_defaults(handler=_report)
    sweeping = commands.add_parser("sweep", help="a parameter grid of co-simulations on Dask, with a stability map")
    sweeps.add_arguments(sweeping).set_defaults(handler=sweeps.command)
    builder = commands.add_parser("build", help="build the FMUs, the SSP systems and the cross-check files "
                                  "from the installed package (default: into ./dist)")
    building.add_arguments(builder).set_defaults(handler=building.command)
    listing = commands.add_parser("list", help="list the scenarios")
    listing.set_defaults(handler=_list)
    args = parser.parse_args(argv)
    return args.handler(args)


if __name__ == "__main__":
    sys.exit(main())

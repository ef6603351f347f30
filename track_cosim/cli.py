"""``track-cosim``: run the vehicle co-simulation from the command line.

    track-cosim list
    track-cosim run SCENARIO [--step H] [--stop T] [--set NAME=VALUE ...] [--out DIR] [--ssp FILE]
                    [--output-interval SECONDS] [--output-variables NAME ...] [--output-file PATH] [--quiet]
                    [--interface co-simulation|model-exchange] [--rtol R]
    track-cosim steady --speed V [--ratio U | --radius R] [--brake left|right] [--set NAME=VALUE ...]
                       (every stationary turn, one row each, its stability; exit 1 if none exists)
    track-cosim report [--out DIR] [--quick] [--interface co-simulation|model-exchange] [--rtol R]
    track-cosim sweep SCENARIO --grid NAME=START:STOP:N ... [--scheduler ADDRESS] [--out DIR] [--quiet]
                      [--interface co-simulation|model-exchange] [--rtol R]   (track_cosim.sweep)
    track-cosim build [--dest DIR]   (the FMUs, the SSP systems, the cross-check files; track_cosim.building)
    track-cosim --version
    track-cosim variables [SCENARIO]   (every name --set and --grid take: unit, start, range, description)
    track-cosim variables --outputs [SCENARIO]   (every name run --output-variables records: unit, description)

``--set NAME=VALUE`` is the same in every command (:mod:`track_cosim.settings`):
``instance.variable``, ``tracks.variable`` (both tracks) or a scenario field
(``speed``, ``k_b``, ``step``, ``stop``), checked before anything runs.  Exit
codes: 0 done, 1 the run failed, 2 a usage error (one line on stderr), 130
interrupted (Ctrl-C: ``run`` writes what it computed), 141 the output's reader
went away.

Each command is a thin wrapper over the Python API (:func:`track_cosim.scenario.run_scenario`,
:func:`track_cosim.scenario.available`); ``run`` writes ``DIR/SCENARIO.csv``
(or ``--output-file``: the names ``time``, then ``instance.variable``, on the
first line, their units on the second, then the records: every
``--output-interval``, the outputs ``--output-variables`` selects) and the
plot beside it (``.png``; its signals, :data:`RUN_SIGNALS`, are recorded
whatever the selection) and prints
the run's summary figures (:mod:`track_cosim.metrics`: settled and when, the
mean yaw rate, speed and CG path radius over the settling window, the drum-stop
time), the same figures as the report's and a sweep's.  On a terminal ``run``
and ``sweep`` show a progress bar (:func:`track_cosim.usage.progress_bar`);
``--quiet`` prints nothing but errors.

Without ``--dist``, ``run``, ``report`` and ``sweep`` take the FMUs from ``./dist`` if it
holds them all, else from the per-user build of the installed version
(:func:`track_cosim.building.default_dist`), built there on first use.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from pathlib import Path


def _interrupted_while_starting(signum, frame):
    """Ctrl-C while the tool's modules load (numpy, matplotlib, fmpy: about a second): one line, exit
    130, instead of a KeyboardInterrupt traceback from inside an import."""
    print("interrupted while starting: nothing computed", file=sys.stderr)
    raise SystemExit(130)


# Until the imports below are done (then the previous handler is back: importing this module as a
# library leaves Ctrl-C as it was).
_STARTING = (signal.signal(signal.SIGINT, _interrupted_while_starting)
             if threading.current_thread() is threading.main_thread() else None)

from . import metrics, report, settings, stationary  # noqa: E402
from . import scenario as scenarios  # noqa: E402
from cosim.master import CosimulationError, Interrupted  # noqa: E402
from cosim.results import match_outputs  # noqa: E402
from .usage import (Parser, add_interface_options, assignment, field_option, interface_of,  # noqa: E402
                    output_folder_problem, progress_bar, system_file)
from .manoeuvres import STUDIED_STEPS  # noqa: E402
from .plots import plot_run  # noqa: E402
from . import sweep as sweeps  # noqa: E402

if _STARTING is not None:
    signal.signal(signal.SIGINT, _STARTING)

DEFAULT_DIST = None
"""``--dist`` not given: :func:`_dist` looks in ./dist, then in the per-user build."""
DIST_HELP = ("built FMUs and systems (default: ./dist if it holds them, else the per-user build of this "
             "version, made on first use)")


def _dist(args) -> Path:
    """``--dist``, else ./dist if built, else the per-user build (:func:`track_cosim.building.default_dist`)."""
    from .building import default_dist

    return args.dist if args.dist is not None else default_dist()


SET_HELP = ("NAME=VALUE (repeatable): instance.variable (chassis.m=14000, track_left.alpha=0), tracks.variable "
            "(both tracks: tracks.mu_T=0.5) or a scenario field (speed, k_b, step, stop); "
            "'track-cosim variables' lists every name")
EXIT_CODES = """exit codes:
  0    done
  1    the run failed (an FMU call failed, no stationary turn at the ratio, an unfinished sweep)
  2    usage error (a bad option, name or value, a missing or unreadable file, a --radius too tight)
  130  interrupted (Ctrl-C); run writes what it computed, a sweep keeps its points
  141  the reader of the output went away (track-cosim ... | head)"""


def _finite(text: str) -> float:
    try:
        return settings.number(text, "value")
    except settings.SettingError as problem:
        raise argparse.ArgumentTypeError(str(problem).removeprefix("value: ")) from None


def _positive(text: str) -> float:
    value = _finite(text)
    if not value > 0.0:
        raise argparse.ArgumentTypeError(f"{value:g} is not positive")
    return value


def _file(text: str) -> Path:
    """``--output-file PATH``: a file name; ``somedir/`` names a folder and is refused, not written as a
    file called ``somedir``."""
    if text.endswith(("/", os.sep)):
        raise argparse.ArgumentTypeError(f"{text} ends with {text[-1]}: that is a folder; give a file "
                                         f"name in it, e.g. {text}<scenario>.csv")
    return Path(text)


class _CtrlC:
    """Ctrl-C as a flag, raised as KeyboardInterrupt at the next communication point.

    The FMUs run Python code in this process: a KeyboardInterrupt raised inside
    one would be caught there and reported as a failed FMU call.  A second
    Ctrl-C before the next point raises at once.
    """

    def __enter__(self):
        self.pending = False
        self.previous = signal.signal(signal.SIGINT, self._handler)
        return self

    def _handler(self, signum, frame):
        if self.pending:
            raise KeyboardInterrupt
        self.pending = True

    def check(self) -> None:
        if self.pending:
            raise KeyboardInterrupt

    def __exit__(self, *exc):
        signal.signal(signal.SIGINT, self.previous)


RUN_SIGNALS = ("chassis.X", "chassis.Y", "chassis.r", "chassis.speed", "chassis.u", "chassis.v", "chassis.a_y",
               "transmission.omega_brake_left", *(f"track_{side}.{force}" for side in ("left", "right")
                                                   for force in ("F_L", "F_T", "M_z")))
"""What the plot (:func:`track_cosim.plots.plot_run`) and the summary figures
(:func:`track_cosim.metrics.run_figures`) of ``run`` read: recorded besides an
``--output-variables`` selection (not written to the CSV unless selected)."""


def output_interval_problem(interval: float | None, step: float) -> str | None:
    """Why ``--output-interval`` cannot be used with the communication step, or None.

    It must be a positive whole multiple of the step, to 1e-9 relative (the
    records are taken at communication points).
    """
    if interval is None:
        return None
    multiple = interval / step
    if not (interval > 0.0 and round(multiple) >= 1 and abs(multiple - round(multiple)) <= 1e-9 * multiple):
        return (f"--output-interval {interval:g} s is not a positive multiple of the communication step "
                f"{step:g} s (records are taken at communication points)")
    return None


def _run(args) -> int:
    try:
        scenario = scenarios.load(args.scenario)
        given = list(args.set) + [(name, value) for name, value in (("step", args.step), ("stop_time", args.stop))
                                  if value is not None]
        values = settings.validate(given, scenario=scenario)
        scenario, overrides = settings.apply(scenario, values, settings.catalogue(scenario.system))
    except (FileNotFoundError, ValueError) as problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    interface, problem = interface_of(args)
    problem = problem or output_interval_problem(args.output_interval, scenario.step)
    if args.output_file is not None and args.output_file.is_dir():
        problem = problem or f"--output-file {args.output_file}: a folder of that name exists; give a file"
    csv_path = args.output_file if args.output_file is not None else args.out / f"{scenario.name}.csv"
    problem = problem or output_folder_problem(csv_path.parent, "--output-file" if args.output_file else "--out")
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    ssp, problem = system_file(args.ssp, args.dist, interface.system(scenario.system))
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    if scenario.step > max(STUDIED_STEPS) and not interface.model_exchange:
        print(f"note: step = {scenario.step:g} s is above {max(STUDIED_STEPS):g} s, the largest communication "
              "step the report's step study measures (track-cosim report): the results are not verified there",
              file=sys.stderr)
    png_path = csv_path.with_suffix(".png")
    title, description = scenario.name, scenario.description
    selection = args.output_variables

    def written(result) -> list[str]:  # the CSV's columns: the selection (the plot's signals stay out)
        return None if selection is None else ["time"] + match_outputs(result.columns[1:], selection)

    steps = max(1, round(scenario.stop_time / scenario.step))
    progress = progress_bar(steps, scenario.name, "step", enabled=False if args.quiet else None)
    try:
        with _CtrlC() as interrupt, progress:
            def step_done(fraction: float) -> None:
                interrupt.check()
                progress.update(round(fraction * steps) - progress.n)

            result = scenarios.run_scenario(scenario, ssp, overrides=overrides, progress=step_done,
                                            output_interval=args.output_interval, outputs=selection,
                                            keep=RUN_SIGNALS, interface=interface)
    except Interrupted as stop:
        kept = []
        if len(stop.result.rows):
            kept.append(stop.result.to_csv(csv_path, written(stop.result)))
        if len(stop.result.rows) > 1:
            kept.append(plot_run(stop.result, png_path, f"{title} (interrupted at t = {stop.time:g} s)",
                                 description))
        said = f"; wrote {' and '.join(map(str, kept))}" if kept else "; nothing computed yet"
        print(f"interrupted at t = {stop.time:g} s of {scenario.stop_time:g} s{said}", file=sys.stderr)
        return 130
    except CosimulationError as failure:
        if len(failure.result.rows):
            failure.result.to_csv(csv_path, written(failure.result))
            print(f"wrote the {len(failure.result.rows)} rows computed before the failure to {csv_path}",
                  file=sys.stderr)
        print(f"error: {failure}", file=sys.stderr)
        return 1
    except stationary.NoStationaryTurn as problem:
        print(f"error: {scenario.name} takes its torques from a stationary turn: {problem}", file=sys.stderr)
        return 1
    except (KeyError, ValueError) as problem:
        message = str(problem.args[0] if isinstance(problem, KeyError) and problem.args else problem)
        if message.startswith("no output "):
            message += f" (track-cosim variables --outputs {scenario.name} lists every output)"
        print(f"error: {message}", file=sys.stderr)
        return 2
    done, doing = [], f"writing {csv_path}"
    try:  # Ctrl-C after the run: say what is written and what is not
        done.append(result.to_csv(csv_path, written(result)))
        doing = f"drawing {png_path}"
        done.append(plot_run(result, png_path, title, description))
        if not args.quiet:
            print(f"wrote {csv_path} and {png_path}")
            doing = "computing the summary figures"
            figures = metrics.run_figures(result.column, result.columns, {**scenario.parameters, **overrides})
            print(metrics.describe(figures, duration=float(result.column("time")[-1] - result.column("time")[0])))
    except KeyboardInterrupt:
        wrote = " and ".join(map(str, done)) if done else "nothing"
        print(f"interrupted after the run had finished, while {doing}: wrote {wrote}", file=sys.stderr)
        return 130
    return 0


def _steady(args) -> int:
    """Every stationary turn at the speed (and ratio, or the turn at the radius), each with its stability."""
    try:
        overrides = settings.stationary_overrides(dict(args.set))
    except settings.SettingError as problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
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
        if args.radius is not None:  # a radius no stationary turn at this speed reaches: the line names the tightest
            print(f"error: {problem}", file=sys.stderr)
            return 2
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
    interface, problem = interface_of(args)
    problem = problem or output_folder_problem(args.out, "--out")
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    dist = _dist(args)
    systems = ("TrackedVehicle", "TrackedVehicleWithDriver")  # the step-size study runs the co-simulation's
    missing = [name for name in dict.fromkeys(systems + tuple(interface.system(name) for name in systems))
               if not (dist / f"{name}.ssp").is_file()]
    if missing:
        print(f"error: no system files {', '.join(missing)} in {dist}; build them with "
              "'track-cosim build --dest DIR'", file=sys.stderr)
        return 2
    page = report.write_report(dist, args.out, quick=args.quick, interface=interface)
    print(f"wrote {page} and {page.with_suffix('.md')}")
    return 0


def _list(args) -> int:
    for name, path in scenarios.available().items():
        print(f"{name:16s} {scenarios.load(path).description}")
    return 0


def _variables(args) -> int:
    """Every name --set and --grid take, with unit, start value, range and description; with
    ``--outputs`` every name ``run --output-variables`` records, with unit and description."""
    try:
        scenario = scenarios.load(args.scenario) if args.scenario else None
        known = settings.catalogue(scenario.system if scenario else settings.SYSTEM_NAME, scenario)
    except (FileNotFoundError, ValueError) as problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    if args.outputs:
        system = scenario.system if scenario else settings.SYSTEM_NAME
        print(f"--output-variables NAME (or a pattern such as 'chassis.*', 'track_*.F_L') of "
              f"{'scenario ' + scenario.name if scenario else 'every scenario'} (system {system}); "
              "time is always recorded")
        print(f"{'NAME':34s} {'UNIT':12s} DESCRIPTION")
        for name, (unit, description) in settings.recordable(system).items():
            print(f"{name:34s} {unit if unit and unit != '1' else '-':12s} {description}")
        return 0
    steady = settings.stationary_names(scenario.system if scenario else settings.SYSTEM_NAME)
    system = scenario.system if scenario else settings.SYSTEM_NAME
    print(f"--set NAME=VALUE and --grid NAME=... of {'scenario ' + scenario.name if scenario else 'every scenario'} "
          f"(system {system}); start: {'the scenario' if scenario else 'the FMU'}'s value; "
          "steady: used by track-cosim steady")
    print(f"{'NAME':28s} {'UNIT':10s} {'START':>11s}  {'RANGE':24s} {'':6s} DESCRIPTION")
    for name, setting in known.items():
        start = "" if setting.start is None else f"{setting.start:g}"
        low = "" if setting.minimum is None else f"{setting.minimum:g}"
        high = "" if setting.maximum is None else f"{setting.maximum:g}"
        kind = "whole " if setting.integer else ""
        unit = setting.unit if setting.unit and setting.unit != "1" else "-"
        alias = {v: k for k, v in settings.ALIASES.items()}.get(name)
        shown = f"{name} ({alias})" if alias else name
        print(f"{shown:28s} {unit:10s} {start:>11s}  {kind + '[' + low + ', ' + high + ']':24s} "
              f"{'steady' if name in steady else '':6s} {setting.description}")
    return 0


def main(argv=None) -> int:
    parser = Parser(prog="track-cosim", description="Tracked-vehicle co-simulation on FMUs.", epilog=EXIT_CODES,
                    formatter_class=argparse.RawDescriptionHelpFormatter)
    from . import building  # track-cosim build and --version

    parser.add_argument("--version", action="version", version=f"%(prog)s {building.version()}")
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser("run", help="run a scenario, write CSV and PNG")
    run.add_argument("scenario", help="a scenario name (track-cosim list) or a scenario file")
    run.add_argument("--step", type=field_option("step"), help="communication step [s] (default: the scenario's)")
    run.add_argument("--stop", type=field_option("stop_time"), help="stop time [s] (default: the scenario's)")
    run.add_argument("--set", type=assignment, action="append", default=[], metavar="NAME=VALUE",
                     help=SET_HELP)
    run.add_argument("--out", type=Path, default=Path("results"), help="output folder (default: results/)")
    run.add_argument("--ssp", type=Path, help="system file (default: DIST/<the scenario's system>.ssp)")
    run.add_argument("--dist", type=Path, default=DEFAULT_DIST, help=DIST_HELP)
    run.add_argument("--output-interval", type=_positive, metavar="SECONDS",
                     help="record every k-th communication point: a positive multiple of the step "
                     "(default: every point)")
    run.add_argument("--output-variables", nargs="+", metavar="NAME",
                     help="the outputs to record: instance.variable names and glob patterns (chassis.*, "
                     "track_*.F_L); default: every output")
    run.add_argument("--output-file", type=_file, metavar="PATH",
                     help="the CSV to write, the plot beside it as .png (default: OUT/<scenario>.csv)")
    run.add_argument("--quiet", action="store_true", help="no progress bar and no summary: errors only")
    add_interface_options(run).set_defaults(handler=_run)
    steady = commands.add_parser("steady", help="every stationary turn of the whole vehicle at a speed (Jakobsson), "
                                 "with its stability")
    steady.add_argument("--speed", type=_finite, required=True, help="forward speed of the CG [m/s]")
    given = steady.add_mutually_exclusive_group()
    given.add_argument("--ratio", type=_finite, help="outer/inner belt-speed ratio (default: the Cletrac's "
                       "full-brake ratio (1+U_p)/(1-U_p))")
    given.add_argument("--radius", type=_finite, help="radius of the CG path [m]")
    steady.add_argument("--brake", choices=("left", "right"), default="left",
                        help="the held (inner) brake: left turn or right turn (default: left)")
    steady.add_argument("--set", type=assignment, action="append", default=[], metavar="NAME=VALUE",
                        help="a vehicle parameter, e.g. --set chassis.m=14000 or tracks.mu_T=0.5 (repeatable; "
                        "chassis, tracks and transmission: those 'track-cosim variables' marks steady)")
    steady.set_defaults(handler=_steady)
    reporting = commands.add_parser("report", help="run every verification manoeuvre, write DIR/index.html")
    reporting.add_argument("--out", type=Path, default=Path("report"), help="output folder (default: report/)")
    reporting.add_argument("--dist", type=Path, default=DEFAULT_DIST, help=DIST_HELP)
    reporting.add_argument("--quick", action="store_true", help="smaller families and shorter runs")
    add_interface_options(reporting).set_defaults(handler=_report)
    sweeping = commands.add_parser("sweep", help="a parameter grid of co-simulations on Dask, with a stability map")
    sweeps.add_arguments(sweeping).set_defaults(handler=sweeps.command)
    builder = commands.add_parser("build", help="build the FMUs, the SSP systems and the cross-check files "
                                  "from the installed package (default: into ./dist)")
    building.add_arguments(builder).set_defaults(handler=building.command)
    listing = commands.add_parser("list", help="list the scenarios")
    listing.set_defaults(handler=_list)
    variables = commands.add_parser("variables", help="list every name --set and --grid take, with unit, start "
                                    "value, range and description")
    variables.add_argument("scenario", nargs="?", help="a scenario (its system and start values; default: "
                           "the TrackedVehicle system)")
    variables.add_argument("--outputs", action="store_true", help="list what run --output-variables can record "
                           "instead: every output, with unit and description")
    variables.set_defaults(handler=_variables)
    args = parser.parse_args(argv)
    try:
        return args.handler(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of the output went away (track-cosim ... | head)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except settings.SettingError as problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

"""Instruction counts of the co-simulation under valgrind's callgrind, beside the wall times.

    python -m cosim_bench.bench --instructions [--profile] [--dist DIR]

Callgrind counts the instructions a process executes, whatever else runs on
the machine, so these figures repeat within a few percent where the wall
times of a shared machine swing by a factor of two.  Python cannot switch
callgrind's collection on and off around a part of a run, so every figure is
the difference of two whole processes (each ``python -m
cosim_bench.counted ...`` under ``valgrind --tool=callgrind``, a module that
imports only what the counted work needs):

- per vehicle step: a 100- and a 1100-step brake-steer run at 1e-3 s
  (``TrackedVehicle.ssp``, :func:`track_cosim.scenario.run_scenario`), the
  difference / 1000, so the process start and the run's set-up do not count;
- per run set-up (instantiation, initialisation, and what ``run_scenario``
  does around the steps; the process's first run extracts and reads the
  files and solves the stationary turn for both, :mod:`cosim.files`): a
  process making two 100-step runs less the process making one, less 100
  steps;
- per force-law evaluation (:meth:`track_fmu.track.Track.respond`, n = 5, a
  turning, sliding track, the arguments of the benchmark's wall time): 1000
  and 11000 evaluations, the difference / 10000.

Before counting, the project's bytecode caches are written
(:func:`compile_bytecode`), as an installed package has them: where
``PYTHONDONTWRITEBYTECODE`` is set, every counted process would otherwise
compile the project's sources again (about 0.2 G instructions), which is the
cost of the environment, not of the tool.  The processes run with ``PYTHONHASHSEED=0`` (the same hashes, so the same
dictionary layouts, in every count) and ``OPENBLAS_NUM_THREADS=1`` (numpy's
OpenBLAS threads would wait spinning, which callgrind counts and the
machine's load moves by several thousand instructions a step).  valgrind is Debian's package
``valgrind``: when it is missing, :func:`find_valgrind` installs it with
apt-get if run as root, and otherwise says that it is missing.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from cosim_bench.counted import FORCE_LAW_N, STEP

SHORT, LONG = 100, 1100
"""The two run lengths, in steps."""
EVALUATIONS = (1000, 11000)
"""The two force-law evaluation counts."""


TARGETS = {
    "vehicle step": (400e3, ""),
    "one run's set-up": (486e6 / 4, "a quarter of 486 M, an earlier tree's count"),
    "force law": (32.2e3 / 3, "a third of 32.2 k, an earlier tree's count"),
    "process start": (2.585e9, "the tree of 01d2a10, counted the same way on this machine"),
}
"""The instruction counts each figure must not exceed: (limit, where the limit comes from)."""
FORCE_LAW_WALL_LIMIT = 1e-6
"""The force law's wall time per evaluation must not exceed this, s."""


PACKAGES = ("fmu_kit", "fmu_build", "track_fmu", "vehicle_fmus", "cosim", "track_cosim", "cosim_bench")
"""The project's packages, whose bytecode the counted processes find compiled."""


def compile_bytecode() -> None:
    """Write the bytecode caches of the project's packages (``__pycache__``, as Python writes them at import)."""
    import compileall
    import importlib.util

    for name in PACKAGES:
        spec = importlib.util.find_spec(name)
        for folder in (spec.submodule_search_locations or ()) if spec else ():
            compileall.compile_dir(folder, quiet=2)


def find_valgrind(say=lambda line: print(line, file=sys.stderr)) -> tuple[str | None, str]:
    """(valgrind's path, "") or (None, why it is missing).

    When valgrind is not on PATH and the process runs as root on a system with
    apt-get, installs Debian's ``valgrind`` package first (announced through
    ``say``), as ``scripts/setup.sh`` installs the test tools' packages.
    """
    found = shutil.which("valgrind")
    if found:
        return found, ""
    if os.name != "posix" or os.geteuid() != 0 or not shutil.which("apt-get"):
        return None, ("valgrind is missing: install Debian's package valgrind "
                      "(apt-get install valgrind, as root) for the instruction counts")
    say("cosim_bench: apt-get install valgrind: the instruction counts run under valgrind's callgrind, "
        "which is missing")
    environment = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    for command in (["apt-get", "update", "-qq"], ["apt-get", "install", "-y", "-qq", "valgrind"]):
        done = subprocess.run(command, env=environment, capture_output=True, text=True)
        if done.returncode != 0:
            return None, f"valgrind is missing and '{' '.join(command)}' failed: {done.stderr.strip()[-500:]}"
    found = shutil.which("valgrind")
    return (found, "") if found else (None, "valgrind is missing after apt-get install valgrind")


_TOTAL = re.compile(r"^(?:summary|totals):\s*(\d+)", re.MULTILINE)


def total_instructions(callgrind_file: Path) -> int:
    """The instructions (event Ir) a callgrind output file counts in all."""
    found = _TOTAL.search(Path(callgrind_file).read_text())
    if not found:
        raise ValueError(f"{callgrind_file}: no summary or totals line")
    return int(found.group(1))


def child_command(arguments: list[str]) -> list[str]:
    """The Python command of one counted process (:mod:`cosim_bench.counted`)."""
    return [sys.executable, "-m", "cosim_bench.counted", *arguments]


def count(valgrind: str, arguments: list[str], out_file: Path, extra_options: tuple[str, ...] = ()) -> int:
    """Instructions of one process ``child_command(arguments)`` under callgrind (its output in ``out_file``)."""
    environment = {**os.environ, "PYTHONHASHSEED": "0", "OPENBLAS_NUM_THREADS": "1"}
    command = [valgrind, "--tool=callgrind", f"--callgrind-out-file={out_file}", *extra_options,
               *child_command(arguments)]
    done = subprocess.run(command, env=environment, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} failed ({done.returncode}):\n{done.stderr[-3000:]}")
    return total_instructions(out_file)


@dataclass
class Counts:
    """Instruction counts of whole processes, and the figures drawn from them."""

    one_run: int
    """Process start to the end of one 100-step run."""
    long_run: int
    """Process start to the end of one 1100-step run."""
    two_runs: int
    """Process start to the end of two 100-step runs (each with its own set-up)."""
    evaluations: tuple[int, int]
    """Processes making 1000 and 11000 force-law evaluations."""

    @property
    def per_step(self) -> float:
        return (self.long_run - self.one_run) / (LONG - SHORT)

    @property
    def per_setup(self) -> float:
        return self.two_runs - self.one_run - SHORT * self.per_step

    @property
    def per_evaluation(self) -> float:
        return (self.evaluations[1] - self.evaluations[0]) / (EVALUATIONS[1] - EVALUATIONS[0])


def measure(valgrind: str, ssp: Path, work: Path, jobs: int | None = None) -> Counts:
    """The five counted processes, ``jobs`` at a time (default: the CPUs; counts do not depend on it)."""
    ssp = Path(ssp).resolve()
    compile_bytecode()
    processes = {
        "one_run": ["vehicle", str(ssp), str(SHORT), "1"],
        "long_run": ["vehicle", str(ssp), str(LONG), "1"],
        "two_runs": ["vehicle", str(ssp), str(SHORT), "2"],
        "few": ["force-law", str(EVALUATIONS[0])],
        "many": ["force-law", str(EVALUATIONS[1])],
    }
    with ThreadPoolExecutor(max_workers=jobs or os.cpu_count() or 1) as pool:
        futures = {name: pool.submit(count, valgrind, arguments, work / f"callgrind.{name}.out")
                   for name, arguments in processes.items()}
        counted = {name: future.result() for name, future in futures.items()}
    return Counts(counted["one_run"], counted["long_run"], counted["two_runs"], (counted["few"], counted["many"]))


def _si(value: float) -> str:
    for factor, prefix, digits in ((1e9, "G", 3), (1e6, "M", 1), (1e3, "k", 1)):
        if abs(value) >= factor:
            return f"{value / factor:7.{digits}f} {prefix}"
    return f"{value:7.0f}  "


def wall_times(ssp: Path, repeats: int) -> tuple[float, float, float]:
    """Wall seconds per step, per run set-up and per force-law evaluation, measured as the counts are.

    Per step from the medians of 100- and 1100-step runs, taking turns; the
    set-up as the median 100-step run less its 100 steps; the force law as
    the benchmark's ``force_law_time`` at n = 5.
    """
    from cosim_bench.bench import force_law_time, per_step_together, _median_time
    from track_cosim.scenario import load, run_scenario

    scenario = load("brake-steer")

    def run(steps):
        run_scenario(scenario, ssp, step=STEP, stop_time=steps * STEP)

    run(SHORT)  # imports, byte code caches: the first run is not measured
    per_step = per_step_together({"system": run}, SHORT, LONG, repeats)["system"]
    setup = _median_time(lambda: run(SHORT), repeats) - SHORT * per_step
    return per_step, setup, force_law_time(FORCE_LAW_N, repeats)


def report(ssp: Path, repeats: int = 7, profile: bool = False) -> int:
    """Print the instruction counts beside the wall times; 2 when valgrind is missing.

    With ``profile``, also count the hollow vehicle's two runs and print the
    table of where a step's instructions go (:func:`profile_table`).
    """
    valgrind, missing = find_valgrind()
    if valgrind is None:
        print(f"error: {missing}", file=sys.stderr)
        return 2
    wall_step, wall_setup, wall_law = wall_times(ssp, repeats)
    with tempfile.TemporaryDirectory(prefix="bench_callgrind_") as folder:
        work = Path(folder)
        counts = measure(valgrind, ssp, work)
        if profile:
            from cosim_bench.bench import hollow_system

            hollow = hollow_system(work / "hollow")
            with ThreadPoolExecutor(max_workers=2) as pool:
                list(pool.map(lambda steps: count(valgrind, ["vehicle", str(hollow), str(steps), "1"],
                                                  work / f"callgrind.hollow_{steps}.out"), (SHORT, LONG)))
            table = profile_table((work / "callgrind.one_run.out", work / "callgrind.long_run.out"),
                                  (work / f"callgrind.hollow_{SHORT}.out", work / f"callgrind.hollow_{LONG}.out"))
    print(f"instructions: valgrind --tool=callgrind, differences of whole processes; "
          f"wall: medians of {repeats} repeats")
    print(f"vehicle step, brake-steer at 1e-3 s     {_si(counts.per_step)} instructions/step       "
          f"{1e6 * wall_step:9.1f} us/step         (a {SHORT}- and a {LONG}-step run)")
    print(f"one run's set-up                        {_si(counts.per_setup)} instructions           "
          f"{1e3 * wall_setup:9.1f} ms              (instantiate, initialise: a second "
          f"{SHORT}-step run in the process, less its steps)")
    print(f"process start to a {SHORT}-step run's end   {_si(counts.one_run)} instructions")
    print(f"force law alone, n = {FORCE_LAW_N}                  {_si(counts.per_evaluation)} "
          f"instructions/evaluation {1e6 * wall_law:9.2f} us/evaluation   "
          f"(Track.respond, {EVALUATIONS[0]} and {EVALUATIONS[1]} evaluations)")
    print()
    for line in target_lines(counts, wall_law):
        print(line)
    if profile:
        print()
        print(table)
    return 0


def target_lines(counts: Counts, wall_law: float) -> list[str]:
    """One line per target of :data:`TARGETS`, then the force law's wall time (:func:`target_line`)."""
    figures = {"vehicle step": counts.per_step, "one run's set-up": counts.per_setup,
               "force law": counts.per_evaluation, "process start": counts.one_run}
    lines = [target_line(name, _si(figures[name]), _si(limit), figures[name] <= limit, origin)
             for name, (limit, origin) in TARGETS.items()]
    lines.append(target_line("force law wall", f"{1e6 * wall_law:7.2f} us", f"{1e6 * FORCE_LAW_WALL_LIMIT:7.2f} us",
                             wall_law <= FORCE_LAW_WALL_LIMIT, f"n = {FORCE_LAW_N}, Track.respond"))
    return lines


def target_line(name: str, figure: str, limit: str, met: bool, note: str = "") -> str:
    """A target's line of the benchmark: its figure, its limit, met or NOT MET, and a note in parentheses."""
    return f"target {name + ':':20s} {figure} <= {limit}   {'met' if met else 'NOT MET'}" + (
        f"   ({note})" if note else "")


class Profile:
    """A callgrind output file, summed by function: the self cost of each and the inclusive cost of each call arc.

    A function is ``(object file, function name)``; :attr:`arcs` maps
    ``(caller, callee)`` to the instructions executed in the calls of the
    caller to the callee and everything below them.
    """

    def __init__(self, callgrind_file: Path):
        self.self_cost: dict[tuple[str, str], int] = {}
        self.arcs: dict[tuple[tuple[str, str], tuple[str, str]], int] = {}
        self.total = 0
        names: dict[tuple[str, str], str] = {}

        def name(kind: str, value: str) -> str:
            match = re.match(r"\((\d+)\)\s*(.*)", value)
            if not match:
                return value
            if match.group(2):
                names[(kind, match.group(1))] = match.group(2)
            return names[(kind, match.group(1))]

        ob = fn = ""
        callee = None
        call_ob = None
        pending_call = False
        with open(callgrind_file) as lines:
            for line in lines:
                if not line or line[0] == "\n":
                    continue
                head = line[0]
                if head.isdigit() or head in "+-*":
                    cost = int(line.split()[1]) if len(line.split()) > 1 else 0
                    if pending_call:
                        key = (ob, fn), callee
                        self.arcs[key] = self.arcs.get(key, 0) + cost
                        pending_call = False
                    else:
                        self.self_cost[(ob, fn)] = self.self_cost.get((ob, fn), 0) + cost
                        self.total += cost
                    continue
                key, _, value = line.rstrip("\n").partition("=")
                if key == "ob":
                    ob = name("ob", value)
                elif key == "fn":
                    fn = name("fn", value)
                    call_ob = None
                elif key == "cob":
                    call_ob = name("ob", value)
                elif key == "cfn":
                    callee = (call_ob if call_ob is not None else ob, name("fn", value))
                elif key == "calls":
                    pending_call = True
                    call_ob = None

    def into(self, inside, entry=lambda caller, callee: True) -> int:
        """Inclusive instructions of the calls from functions not ``inside`` to functions ``inside``.

        Only the calls ``entry(caller, callee)`` accepts count: those that
        enter the part from outside, not the calls back into it from
        interpreter functions it called itself.  A call from a function
        callgrind places in no object file (``???``: the PLT stubs of a
        library's calls to itself) continues a call from inside and does not
        count again.
        """
        return sum(cost for (caller, callee), cost in self.arcs.items()
                   if inside(callee[0]) and not inside(caller[0]) and caller[0] != "???"
                   and entry(caller, callee))

    def out_of(self, inside, outside) -> int:
        """Inclusive instructions of the calls from functions ``inside`` to functions ``outside`` (by object)."""
        return sum(cost for (caller, callee), cost in self.arcs.items()
                   if inside(caller[0]) and outside(callee[0]))

    def calls_to(self, function: str, outside) -> int:
        """Inclusive instructions of the calls to ``function`` from functions in objects ``outside``."""
        return sum(cost for (caller, callee), cost in self.arcs.items()
                   if callee[1] == function and outside(caller[0]))


def _is_libffi(ob: str) -> bool:
    return "libffi" in Path(ob).name


def _is_ctypes(ob: str) -> bool:
    return "_ctypes" in Path(ob).name or _is_libffi(ob)


def _is_python(ob: str) -> bool:
    return "libpython" in Path(ob).name


def _is_physics(ob: str) -> bool:
    return "/resources/" in ob and ob.endswith(".so")


PARTS = (
    ("master", "the master's Python (cosim/master.py, the record) and the interpreter and numpy under it, "
               "outside ctypes"),
    ("ctypes", "ctypes and libffi around the FMI calls, the copies of the Integer outputs into the buffer"),
    ("shim", "the FMU binaries (binaries/linux64/*.so): state checks, Python lists of the values, results"),
    ("FmuSlave", "the slaves' Python methods the shim calls, less the physics, in the hollow FMUs "
                 "(the vehicle's variables, no physics)"),
    ("shells", "the same in the vehicle's FMUs less the hollow FMUs': the shells' Python around the physics"),
    ("physics", "the mypyc-compiled physics (the FMUs' resources/*.so) and what they call"),
)
"""The parts of a vehicle step in the profile table, and what each counts."""


def step_parts(short: Profile, long: Profile, steps: int) -> dict[str, float]:
    """Instructions per step by part, from the difference of two run lengths' profiles / ``steps``.

    ``ctypes``: the calls into ctypes and libffi (but the ``from_param``
    converters of the arguments and the deallocation of their ``PyCArg``
    objects, which ctypes calls through the interpreter inside the call of an
    FMI function) less the calls libffi makes (the FMI functions); ``shim``:
    those less the slaves' methods (``PyObject_CallMethodObjArgs`` called from
    outside the interpreter: from the FMU binaries, or from libffi where the
    binary's function ends in a tail call); ``slaves``: those less the
    physics, the calls of interpreted code (``_PyEval_EvalFrameDefault``)
    into the compiled physics, with everything the physics calls, also back
    through the interpreter; ``master``: everything else.
    """
    def parts(profile: Profile) -> dict[str, int]:
        ctypes = profile.into(_is_ctypes, lambda caller, callee: not callee[1].endswith(
            ("_from_param", "PyCArg_dealloc")))
        foreign = profile.out_of(_is_libffi, lambda ob: not _is_ctypes(ob))
        slaves = profile.calls_to("PyObject_CallMethodObjArgs", lambda ob: not _is_python(ob))
        physics = profile.into(_is_physics, lambda caller, callee: caller[1].startswith("_PyEval_EvalFrameDefault"))
        return {"master": profile.total - ctypes, "ctypes": ctypes - foreign, "shim": foreign - slaves,
                "slaves": slaves - physics, "physics": physics}
    a, b = parts(short), parts(long)
    return {name: (b[name] - a[name]) / steps for name in a}


def profile_table(vehicle: tuple[Path, Path], hollow: tuple[Path, Path], steps: int = LONG - SHORT) -> str:
    """The Markdown table of where a vehicle step's instructions go.

    From the callgrind files of the short and the long run of the vehicle
    and of the hollow vehicle: FmuSlave's part is the hollow FMUs' slave
    methods, the shells' the rest of the vehicle's.
    """
    real = step_parts(Profile(vehicle[0]), Profile(vehicle[1]), steps)
    empty = step_parts(Profile(hollow[0]), Profile(hollow[1]), steps)
    parts = {"master": real["master"], "ctypes": real["ctypes"], "shim": real["shim"],
             "FmuSlave": empty["slaves"], "shells": real["slaves"] - empty["slaves"], "physics": real["physics"]}
    total = sum(parts.values())
    rows = ["| part | instructions per step | share | what it counts |", "|---|---:|---:|---|"]
    for name, what in PARTS:
        rows.append(f"| {name} | {parts[name] / 1e3:.0f} k | {100 * parts[name] / total:.0f} % | {what} |")
    rows.append(f"| vehicle step | {total / 1e3:.0f} k | 100 % | brake-steer at 1e-3 s "
                f"({SHORT}- and {LONG}-step runs) |")
    hollow_total = sum(empty.values())
    rows.append(f"| hollow vehicle step | {hollow_total / 1e3:.0f} k | {100 * hollow_total / total:.0f} % | "
                f"the same exchange, no physics: master {empty['master'] / 1e3:.0f} k, ctypes "
                f"{empty['ctypes'] / 1e3:.0f} k, shim {empty['shim'] / 1e3:.0f} k, FmuSlave "
                f"{empty['slaves'] / 1e3:.0f} k |")
    return "\n".join(rows)

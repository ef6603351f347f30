"""A plain fixed-step Jacobi co-simulation of an SSP system over fmpy, as a simple third-party host runs it.

At every communication point the executor reads every connected output,
then sets every connected input from what it read and the input signals,
then steps every instance over the step with those inputs held (zero-order
hold).  No output is read after an input it depends on was set at the same
point, so a direct-feedthrough signal lags one step behind the Gauss-Seidel
exchange of :mod:`cosim.master`; the FMUs' declared dependencies are not
looked at.  Only at t = 0, after the initialisation, is the exchange repeated
once per instance, so that the first step starts from consistent values
(each exchange carries them one instance further along any chain of direct
feedthrough), as libcosim and ecos settle their initial values: with every
connection wired its runs are libcosim's to rounding.

``dropped`` leaves connections of the SSP file unwired, as a host that
connects only some of an FMU's signals would: their inputs keep the start
values the FMUs declare (or those ``start_values`` sets).  The executor knows
no particular system; the caller names the connections.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Callable, Collection, Iterable

import numpy as np

from .files import extract
from .host import FmuFile, FmuInstance
from .master import CosimulationError, find_variable, guarded_call
from .names import split_name
from .results import Result
from .schedule import communication_steps
from .ssp import read_system
from .system import Connection


def run_jacobi(ssp: Path, start_values: dict[str, float], inputs: dict[str, Callable[[float], float]],
               stop_time: float, step: float, record: Iterable[str],
               dropped: Collection[Connection] = ()) -> Result:
    """Run the SSP system from t = 0 to ``stop_time`` with the Jacobi exchange (module docstring).

    ``start_values`` map ``"instance.variable"`` to values set before
    initialisation; ``inputs`` map unconnected inputs to functions of time,
    set at every communication point; ``record`` names the
    ``"instance.variable"`` columns of the result, read at every
    communication point from t = 0 to ``stop_time`` with the connected
    outputs.  ``dropped`` are connections of the system left unwired.

    Raises:
        ValueError: a step that is not a finite number > 0, a stop time that
            leaves no step, or a dropped connection that is not in the system.
        KeyError: a variable that no instance has.
        CosimulationError: an FMU call failed (with the rows recorded before).
    """
    steps = communication_steps(stop_time, step)
    system = read_system(Path(ssp))
    dropped = set(dropped)
    unknown = [c for c in dropped if c not in system.connections]
    if unknown:
        raise ValueError(f"dropped connections not in {ssp}: {', '.join(map(_describe, unknown))}")
    wires = [c for c in system.connections if c not in dropped]
    record = list(record)
    package = extract(ssp)
    files = {source: FmuFile(Path(package.folder, source)) for source in set(system.components.values())}
    instances: dict[str, FmuInstance] = {}
    rows: list[list[float]] = []
    try:
        for name, source in system.components.items():
            instances[name] = files[source].instantiate(name)
        for key in (*start_values, *inputs, *record):
            find_variable(instances, key)
        for key, value in start_values.items():
            instance, variable = find_variable(instances, key)
            guarded_call(instance, "setting start values", [variable], 0.0,
                         lambda: instance.set(**{variable: value}))
        exchange = _Exchange(instances, wires, record, inputs)
        time = 0.0
        try:
            for instance in instances.values():
                guarded_call(instance, "initialisation", [], time, lambda: instance.initialize(0.0))
            for _ in instances:  # consistent values at t = 0: each exchange carries them one instance on
                exchange.read(0.0)
                exchange.set(0.0)
            for k in range(steps):
                time = k * step
                rows.append([time] + exchange.read(time))
                exchange.set(time)
                for instance in instances.values():
                    guarded_call(instance, "fmi2DoStep", [], time, lambda: instance.step(time, step))
            time = steps * step
            rows.append([time] + exchange.read(time))
        except CosimulationError as failure:
            failure.result = _result(record, rows)
            raise
    finally:
        for instance in instances.values():
            instance.free()
        for fmu in files.values():
            fmu.close()
        package.close()
    return _result(record, rows)


def _result(record: list[str], rows: list[list[float]]) -> Result:
    return Result(["time"] + record, np.array(rows, dtype=float).reshape(len(rows), 1 + len(record)))


def _describe(c: Connection) -> str:
    return f"{c.source}.{c.output} -> {c.target}.{c.input}"


class _Exchange:
    """The reads and sets of one communication point: each instance read once, then each set once."""

    def __init__(self, instances: dict[str, FmuInstance], wires: list[Connection], record: list[str],
                 inputs: dict[str, Callable[[float], float]]):
        self.instances = instances
        reads = defaultdict(list)  # instance -> its variables to read, in order
        for c in wires:
            reads[c.source].append(c.output)
        for key in record:
            instance, variable = split_name(key)
            reads[instance].append(variable)
        self.reads = {name: list(dict.fromkeys(names)) for name, names in reads.items()}
        self.values: dict[tuple[str, str], float] = {}
        self.sets = defaultdict(list)  # instance -> [(input, source, output)]
        for c in wires:
            self.sets[c.target].append((c.input, c.source, c.output))
        self.signals = defaultdict(list)  # instance -> [(input, function of time)]
        for key, function in inputs.items():
            instance, variable = split_name(key)
            self.signals[instance].append((variable, function))
        self.record = [split_name(key) for key in record]

    def read(self, time: float) -> list[float]:
        """Read every connected and recorded output at ``time``; return the recorded ones."""
        for name, variables in self.reads.items():
            read = guarded_call(self.instances[name], "fmi2GetReal", variables, time,
                                lambda: self.instances[name].get(*variables))
            self.values.update(zip(((name, v) for v in variables), read))
        return [self.values[key] for key in self.record]

    def set(self, time: float) -> None:
        """Set every connected input from the last read, and the input signals at ``time``."""
        for name in dict.fromkeys([*self.sets, *self.signals]):
            values = {variable: self.values[(source, output)] for variable, source, output in self.sets[name]}
            values.update((variable, float(function(time))) for variable, function in self.signals[name])
            guarded_call(self.instances[name], "fmi2SetReal", list(values), time,
                         lambda: self.instances[name].set(**values))

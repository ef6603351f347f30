"""The co-simulation master: a fixed-step Gauss-Seidel run of an SSP system with fmpy.

The wiring comes from the SSP package (:mod:`cosim.ssp`); the order of
the exchanges comes from the FMUs' model descriptions: a connection whose
source output depends directly on some input (ModelStructure/Outputs
``dependencies``) is carried out only after the connections that set that
input.  Connections are sorted into levels this way.  In each level every
source instance is read with one ``fmi2GetReal`` and every target instance
set with one ``fmi2SetReal``, on value-reference and value arrays built
once.  Where no input set later feeds any of an instance's outputs, that read
takes all its outputs and is also the record of the communication point, so
recording costs no extra call; the other instances are recorded after the
exchange.  Input signals are set only when their value changes.  The stepping
loop calls the FMI functions that fmpy loaded directly and checks their status
itself (fmpy's wrappers add a Python call per FMI call).

Stability over communication steps from 1e-4 s to 0.1 s does not come from the
master: the FMUs exchange their stiff signals with their step derivatives and
integrate linearly implicitly (docs/coupling.md), so a plain zero-order hold
is enough here and in any other master.

What is recorded is chosen before the run, and only that is kept (the memory
of a long run at a small step is the record): every output of every instance
by default, or those ``outputs`` names and glob patterns select
(:func:`cosim.results.match_outputs`), at every communication point or every
``output_interval`` (a whole number of steps).  Each column's unit is the one
the FMU's model description declares (:attr:`cosim.results.Result.units`;
``time`` is in s).  A failing FMU call stops the run with a
:class:`CosimulationError` naming the instance, the call, the variables and the
time, and carrying the rows computed so far; a KeyboardInterrupt raised
between FMU calls (by a progress callback) stops it with :class:`Interrupted`,
which carries them too.
"""

from __future__ import annotations

import ctypes
import math
import operator
import shutil
from collections import defaultdict
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
from fmpy import extract
from fmpy.fmi1 import FMICallException

from cosim.host import FmuFile, FmuInstance

from .results import Result, match_outputs
from .ssp import read_system
from .system import Connection


class CosimulationError(RuntimeError):
    """An FMU call failed; ``result`` holds every row recorded before the failure."""

    def __init__(self, message: str, result: "Result"):
        super().__init__(message)
        self.result = result


class Interrupted(KeyboardInterrupt):
    """The run was interrupted (Ctrl-C); ``result`` holds every row recorded before, ``time`` the last one's."""

    def __init__(self, result: "Result"):
        self.result = result
        self.time = float(result.rows[-1, 0]) if len(result.rows) else math.nan
        super().__init__(f"interrupted at t = {self.time:g} s")


_WARNING = 1
"""fmi2Warning: a status above it is a failed call."""


def _unit(variable) -> str:
    """The unit a model variable declares (its own or its type's), empty if none."""
    declared = getattr(variable, "declaredType", None)
    return variable.unit or (declared.unit if declared is not None and declared.unit else "") or ""


def _function(instance: FmuInstance, name: str):
    """The FMI function ``name`` of the instance's library, as fmpy loaded it (argument types set)."""
    return instance.slave._functions[name]


class _CallFailed(FMICallException):
    """A failed FMI call of the stepping loop, with the instance and the variables it concerned."""

    def __init__(self, instance: FmuInstance, call: str, variables, status: int):
        super().__init__(call, status)
        self.instance, self.call, self.variables = instance, call, variables


class _Setter:
    """One fmi2SetReal of a fixed list of inputs of one instance."""

    def __init__(self, target: FmuInstance, inputs: list[str], wires: list[str]):
        n = len(inputs)
        self.target, self.wires = target, wires
        self.values = (ctypes.c_double * n)()
        self._set = _function(target, "fmi2SetReal")
        self._arguments = (target.slave.component, (ctypes.c_uint * n)(*target._refs(inputs, "Real")),
                           ctypes.c_size_t(n), self.values)

    def set(self, values) -> None:
        """fmi2SetReal of ``values`` (a sequence, one per input); raises _CallFailed if it fails."""
        self.values[:] = values
        status = self._set(*self._arguments)
        if status > _WARNING:
            raise _CallFailed(self.target, "fmi2SetReal", self.wires, status)


class _Reader:
    """One read (fmi2GetReal, and fmi2GetInteger if any) of a fixed list of outputs of one instance.

    ``values`` holds the last read: the Reals, then the Integers as floats.
    """

    def __init__(self, instance: FmuInstance, real_names: list[str], integer_names: list[str] = ()):
        self.instance = instance
        self.real_names, self.integer_names = list(real_names), list(integer_names)
        self.names = self.real_names + self.integer_names
        self.values: list[float] = []
        self.real_refs = (ctypes.c_uint * len(self.real_names))(*instance._refs(self.real_names, "Real"))
        self.integer_refs = (ctypes.c_uint * len(self.integer_names))(
            *instance._refs(self.integer_names, "Integer"))
        self.reals = (ctypes.c_double * len(self.real_names))()
        self.integers = (ctypes.c_int * len(self.integer_names))()
        self._get_real, self._get_integer = _function(instance, "fmi2GetReal"), _function(instance, "fmi2GetInteger")
        component = instance.slave.component
        self._real_arguments = (component, self.real_refs, len(self.real_names), self.reals)
        self._integer_arguments = (component, self.integer_refs, len(self.integer_names), self.integers)

    @classmethod
    def every_output(cls, instance: FmuInstance) -> "_Reader":
        variables = instance.fmu.model_description.modelVariables
        return cls(instance, [v.name for v in variables if v.causality == "output" and v.type == "Real"],
                   [v.name for v in variables if v.causality == "output" and v.type == "Integer"])

    def columns(self) -> list[str]:
        return [f"{self.instance.name}.{n}" for n in self.names]

    def read(self) -> list[float]:
        """Read the outputs into :attr:`values` and return them; raises _CallFailed if a call fails."""
        if self.real_names:
            status = self._get_real(*self._real_arguments)
            if status > _WARNING:
                raise _CallFailed(self.instance, "fmi2GetReal", self.real_names, status)
        if self.integer_names:
            status = self._get_integer(*self._integer_arguments)
            if status > _WARNING:
                raise _CallFailed(self.instance, "fmi2GetInteger", self.integer_names, status)
            # a ctypes array's slice is a list made in C, several times faster than list() of it
            self.values = self.reals[:] + [float(i) for i in self.integers[:]]
        else:
            self.values = self.reals[:]
        return self.values


class _Level:
    """The exchange of one level: read each source instance once, then set each target instance once."""

    def __init__(self, readers: list[_Reader], setters: list[tuple[Callable[[], tuple], _Setter]]):
        self.readers = readers
        self.setters = setters
        """(gathers the target's values from the readers' last reads, setter)"""


def _picker(indices: list[int]) -> Callable[[list], tuple]:
    """A function taking the items at ``indices`` of a list, as a tuple."""
    return operator.itemgetter(*indices) if len(indices) > 1 else lambda values, i=indices[0]: (values[i],)


def _gather(parts: list[tuple[_Reader, Callable[[list], tuple]]]) -> Callable[[], tuple]:
    """A function joining, in order, the values each ``(reader, picker)`` picks from the reader's last read."""
    if len(parts) == 1:
        (reader, pick), = parts
        return lambda: pick(reader.values)

    def gather() -> tuple:
        values: tuple = ()
        for reader, pick in parts:
            values += pick(reader.values)
        return values
    return gather


def exchange_levels(connections: list[Connection], feedthrough: dict[str, dict[str, set[str]]]
                    ) -> list[list[Connection]]:
    """Sort connections into levels: each only after those that set the inputs its output depends on.

    ``feedthrough[instance][output]`` is the set of inputs that output depends
    on directly.  Raises ValueError on an algebraic loop.
    """
    feeding = defaultdict(list)  # (instance, input) -> connections that set it
    for c in connections:
        feeding[(c.target, c.input)].append(c)
    level: dict[Connection, int] = {}

    def depth(c: Connection, trail: tuple) -> int:
        if c in level:
            return level[c]
        if c in trail:
            loop = " -> ".join(f"{x.source}.{x.output}" for x in trail + (c,))
            raise ValueError(f"algebraic loop through direct feedthrough: {loop}")
        preceding = [p for name in feedthrough[c.source].get(c.output, ())
                     for p in feeding[(c.source, name)]]
        level[c] = 1 + max((depth(p, trail + (c,)) for p in preceding), default=-1)
        return level[c]

    for c in connections:
        depth(c, ())
    levels = [[] for _ in range(1 + max(level.values(), default=-1))]
    for c in connections:
        levels[level[c]].append(c)
    return levels


class Master:
    """A fixed-step Gauss-Seidel co-simulation of the SSP system at ``ssp_path``.

    ``start_values`` maps ``"instance.variable"`` to parameter or input values set
    before initialisation; ``inputs`` maps ``"instance.variable"`` (unconnected
    inputs) to functions of time evaluated at every communication point.
    Use as a context manager, or call :meth:`close`.
    """

    def __init__(self, ssp_path: Path, start_values: dict | None = None,
                 inputs: dict[str, Callable[[float], float]] | None = None):
        self.system = read_system(Path(ssp_path))
        self._unzip_dir = extract(str(ssp_path))
        self._files = {source: FmuFile(Path(self._unzip_dir, source))
                       for source in set(self.system.components.values())}
        self.instances: dict[str, FmuInstance] = {}
        try:
            for name, source in self.system.components.items():
                self.instances[name] = self._files[source].instantiate(name)
            self.set_start_values(start_values or {})
            self.set_inputs(inputs or {})
            self._recorders = {name: _Reader.every_output(i) for name, i in self.instances.items()}
            self._levels, self._recorded_late = self._plan(exchange_levels(self.system.connections,
                                                                           self._feedthrough()))
        except Exception:
            self.close()
            raise
        self.outputs = [c for r in self._recorders.values() for c in r.columns()]
        """Every output of every instance, ``instance.variable``, in record order."""
        self.units = {"time": "s", **{f"{name}.{v.name}": _unit(v) for name, instance in self.instances.items()
                                      for v in instance.fmu.model_description.modelVariables
                                      if v.causality == "output"}}
        """The unit of every output (and of ``time``) from the model descriptions; empty where none."""
        self._select(None)

    # ---- set-up --------------------------------------------------------------
    def _split(self, key: str) -> tuple[FmuInstance, str]:
        instance, _, variable = key.partition(".")
        if instance not in self.instances or variable not in self.instances[instance].fmu.variables:
            raise KeyError(f"no variable {key!r} in the system (instances: {', '.join(self.instances)})")
        return self.instances[instance], variable

    def set_start_values(self, start_values: dict) -> None:
        """Set parameters and inputs by ``"instance.variable"`` (before :meth:`run`)."""
        for key, value in start_values.items():
            instance, variable = self._split(key)
            try:
                self._call(instance, "setting start values", [variable], 0.0,
                           lambda: instance.set(**{variable: value}))
            except _Failure as failure:
                raise CosimulationError(str(failure), Result([], np.empty((0, 0)))) from failure.__cause__

    def set_inputs(self, inputs: dict[str, Callable[[float], float]]) -> None:
        """Replace the input signals (``"instance.variable"`` -> function of time)."""
        grouped = defaultdict(list)
        for key, function in inputs.items():
            instance, variable = self._split(key)
            grouped[instance.name].append((variable, function))
        self._inputs = [(_Setter(self.instances[name], [v for v, _ in signals], [f"{name}.{v}" for v, _ in signals]),
                         [f for _, f in signals]) for name, signals in grouped.items()]
        self._inputs_set: list = [None] * len(self._inputs)  # the values last set, per instance

    def reset(self) -> None:
        """Return every instance to its state after instantiation (fmi2Reset), for the next run.

        Reusing the instances saves the extraction and instantiation of every
        FMU; the start values must be set again.
        """
        for instance in self.instances.values():
            self._call(instance, "fmi2Reset", [], 0.0, instance.slave.reset)

    def _feedthrough(self) -> dict[str, dict[str, set[str]]]:
        graph = {}
        for name, instance in self.instances.items():
            md = instance.fmu.model_description
            graph[name] = {u.variable.name: {d.name for d in (u.dependencies or [])} for u in md.outputs}
        return graph

    def _plan(self, levels: list[list[Connection]]) -> tuple[list[_Level], list[_Reader]]:
        """The reads and sets of each level, and the recorders to read after the exchange.

        An instance's record is its read in the last level it is a source of, if
        every connected input that feeds one of its outputs is set in an earlier
        level: no later set changes its outputs then.
        """
        feedthrough = self._feedthrough()
        set_in = {(c.target, c.input): k for k, level in enumerate(levels) for c in level}
        last_source = {c.source: k for k, level in enumerate(levels) for c in level}
        merged = {name for name, k in last_source.items()
                  if all(set_in.get((name, x), -1) < k for x in set().union(*feedthrough[name].values()))}
        planned = []
        for k, level in enumerate(levels):
            by_source = defaultdict(list)
            for c in level:
                by_source[c.source].append(c)
            readers = {}
            for source, connections in by_source.items():
                if source in merged and last_source[source] == k:
                    readers[source] = self._recorders[source]
                else:
                    readers[source] = _Reader(self.instances[source],
                                              list(dict.fromkeys(c.output for c in connections)))
            setters = []
            by_target = defaultdict(lambda: defaultdict(list))  # target -> source -> its connections
            for c in level:
                by_target[c.target][c.source].append(c)
            for target, sources in by_target.items():
                wires = [c for group in sources.values() for c in group]
                setter = _Setter(self.instances[target], [c.input for c in wires],
                                 [f"{c.source}.{c.output} -> {target}.{c.input}" for c in wires])
                parts = [(readers[source], _picker([readers[source].names.index(c.output) for c in group]))
                         for source, group in sources.items()]
                setters.append((_gather(parts), setter))
            planned.append(_Level(list(readers.values()), setters))
        return planned, [r for name, r in self._recorders.items() if name not in merged]

    # ---- running ---------------------------------------------------------------
    @staticmethod
    def _failure(instance: FmuInstance, call: str, variables, time: float, failure) -> "_Failure":
        names = ", ".join(variables) if variables else "-"
        log = "; ".join(instance.errors()[-3:]) or "no message logged"
        return _Failure(f"instance {instance.name}: {call} failed at t = {time:.6g} s "
                        f"(variables: {names}): {log} [{failure}]")

    def _call(self, instance: FmuInstance, call: str, variables, time: float, action):
        """``action()``; a failed FMI call in it becomes a _Failure naming instance, call and time.

        For the calls outside the stepping loop; in it, readers, setters and
        doStep raise _CallFailed, which :meth:`run` turns into the same _Failure.
        """
        try:
            return action()
        except FMICallException as failure:
            raise self._failure(instance, call, variables, time, failure) from failure

    def _exchange(self, time: float) -> None:
        """Set the input signals that changed, then carry out every level's reads and sets."""
        for k, (setter, functions) in enumerate(self._inputs):
            values = [f(time) for f in functions]
            if values != self._inputs_set[k]:
                setter.set(values)
                self._inputs_set[k] = values
        for level in self._levels:
            for reader in level.readers:
                reader.read()
            for gather, setter in level.setters:
                setter.set(gather())

    def _select(self, outputs: Sequence[str] | None, keep: Sequence[str] = ()) -> None:
        """Record the outputs ``outputs`` select (:func:`match_outputs`; None: all) and those of ``keep``
        the system has: the columns, and per recorder what to take from its read."""
        chosen = set(self.outputs if outputs is None else match_outputs(self.outputs, outputs))
        chosen |= set(keep) & set(self.outputs)
        self._picks = []
        for recorder in self._recorders.values():
            indices = [k for k, column in enumerate(recorder.columns()) if column in chosen]
            if indices:
                whole = len(indices) == len(recorder.names)
                self._picks.append((recorder, None if whole else _picker(indices)))
        picked = {id(recorder) for recorder, _ in self._picks}
        self._late_reads = [r for r in self._recorded_late if id(r) in picked]
        self.columns = ["time"] + [c for r in self._recorders.values() for c in r.columns() if c in chosen]

    def _record(self) -> list[float]:
        """The chosen outputs of the communication point just exchanged (reading the instances not read in it)."""
        for recorder in self._late_reads:
            recorder.read()
        row: list[float] = []
        for recorder, pick in self._picks:
            row += recorder.values if pick is None else pick(recorder.values)
        return row

    def run(self, stop_time: float, step: float, start_time: float = 0.0,
            output_interval: float | None = None, progress: Callable[[float], None] | None = None,
            outputs: Sequence[str] | None = None, keep: Sequence[str] = ()) -> Result:
        """Initialise, step to ``stop_time`` with communication step ``step``, return the record.

        The record holds the outputs ``outputs`` select (names or glob
        patterns, :func:`match_outputs`; default every output) and those of
        ``keep`` that the system has, at every ``output_interval`` (rounded to
        a whole number of steps; default every step) and at the stop time.
        """
        if not (math.isfinite(step) and step > 0.0):
            raise ValueError(f"communication step = {step!r} s; it must be a finite number > 0")
        steps = int(round((stop_time - start_time) / step))
        if steps < 1:
            raise ValueError(f"stop time {stop_time!r} s leaves no step of {step!r} s after {start_time!r} s")
        every = max(1, int(round((output_interval or step) / step)))
        self._select(outputs, keep)
        rows: list[list[float]] = []
        time = start_time
        self._inputs_set = [None] * len(self._inputs)  # start values may have changed the inputs: set all
        exchange, record = self._exchange, self._record
        try:
            for instance in self.instances.values():
                self._call(instance, "initialisation", [], time, lambda i=instance: i.initialize(start_time))
            stepping = [(instance, instance.slave.component, _function(instance, "fmi2DoStep"))
                        for instance in self.instances.values()]
            for k in range(steps):
                time = start_time + k * step
                exchange(time)
                if k % every == 0:
                    rows.append([time] + record())
                for instance, component, do_step in stepping:
                    status = do_step(component, time, step, 1)
                    if status > _WARNING:
                        raise _CallFailed(instance, "fmi2DoStep", (), status)
                if progress is not None:
                    progress((k + 1) / steps)
            time = start_time + steps * step
            exchange(time)
            rows.append([time] + record())
        except _CallFailed as failed:
            failure = self._failure(failed.instance, failed.call, failed.variables, time, failed)
            raise CosimulationError(str(failure), self._result(rows)) from failed
        except _Failure as failure:
            raise CosimulationError(str(failure), self._result(rows)) from failure.__cause__
        except KeyboardInterrupt:  # between FMU calls (a progress callback): keep the rows so far
            raise Interrupted(self._result(rows)) from None
        return self._result(rows)

    def _result(self, rows) -> Result:
        return Result(self.columns, np.array(rows, dtype=float).reshape(len(rows), len(self.columns)),
                      [self.units[c] for c in self.columns])

    # ---- clean-up --------------------------------------------------------------
    def close(self) -> None:
        """Free every instance and remove the extracted files."""
        for instance in self.instances.values():
            instance.free()
        self.instances = {}
        for fmu in getattr(self, "_files", {}).values():
            fmu.close()
        shutil.rmtree(self._unzip_dir, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class _Failure(Exception):
    """Internal: an FMU call failed; the message names instance, call, variables and time."""

"""The co-simulation master: a fixed-step Gauss-Seidel run of an SSP system's FMUs with fmpy.

The wiring comes from the SSP package (:mod:`cosim.ssp`), the declared
direct feedthrough from the FMUs' model descriptions
(:func:`cosim.host.declared_feedthrough`); from both,
:func:`cosim.schedule.make_schedule` gives the order of the exchange
(:attr:`Master.schedule`).  The master carries it out on the FMU instances:
each read of the schedule is one ``fmi2GetReal`` (and one ``fmi2GetInteger``
for Integer outputs), each set one ``fmi2SetReal``, on value-reference and
value arrays built once; a read that also serves as the record costs no
extra call.  Input signals are set only when their value changes.  The
stepping loop calls the FMI functions of each FMU's shared library directly
(fmpy's ``FMU2Slave.dll``) with ctypes arguments built once, and checks their
status itself: fmpy's wrappers add a Python call to each FMI call.

No value passes through a Python object: the reads write into one buffer
of doubles, the sets pass the FMUs their values from there (or from one
array per level that one ``take`` fills from it), and the record appends
the row's bytes, which lie side by side in the buffer when every output is
recorded.

Stability over communication steps from 1e-4 s to 0.1 s does not come from the
master: the FMUs exchange their stiff signals with their step derivatives and
integrate linearly implicitly (docs/coupling.md), so a plain zero-order hold
is enough here and in any other master.

The instances, their start values and input signals, the exchange of the
schedule and the record are :class:`FmuSystem`'s, which
:class:`cosim.model_exchange.ModelExchange` shares: it runs the same system
as Model Exchange FMUs with a stiff solver instead of stepping it.

What is recorded is chosen before the run, and only that is kept (the memory
of a long run at a small step is the record): every output of every instance
by default, or those ``outputs`` names and glob patterns select
(:func:`cosim.results.match_outputs`), at every communication point or every
``output_interval`` (a whole number of steps).  Each column's unit is the one
the FMU's model description declares (:attr:`cosim.results.Result.units`;
``time`` is in s).  A failing FMU call stops the run with a
:class:`CosimulationError` naming the instance, the call, the variables and
the time, and carrying the rows computed so far; a KeyboardInterrupt raised
between FMU calls (by a progress callback) stops it with :class:`Interrupted`,
which carries them too.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import operator
import shutil
from collections import defaultdict
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2Component, fmi2Integer, fmi2Real, fmi2Status, fmi2ValueReference

from .files import extract
from .host import FmuFile, FmuInstance, declared_feedthrough
from .names import split_name
from .results import Result, match_outputs
from .schedule import Read, Schedule, Set, communication_steps, make_schedule, record_every
from .ssp import read_system


class CosimulationError(RuntimeError):
    """An FMU call failed; ``result`` holds every row recorded before the failure (none before the run)."""

    def __init__(self, message: str, result: Result | None = None):
        super().__init__(message)
        self.result = Result([], np.empty((0, 0))) if result is None else result


class Interrupted(KeyboardInterrupt):
    """The run was interrupted (Ctrl-C); ``result`` holds every row recorded before, ``time`` the last one's.

    A KeyboardInterrupt, so that whatever does not handle it stops as Ctrl-C stops it.
    """

    def __init__(self, result: Result):
        self.result = result
        self.time = float(result.rows[-1, 0]) if len(result.rows) else math.nan
        super().__init__(f"interrupted at t = {self.time:g} s")


FMI2_WARNING = 1
"""fmi2Warning: a status above it is a failed call."""

_PROTOTYPES = {
    "fmi2SetTime": (fmi2Component, fmi2Real),
    "fmi2SetContinuousStates": (fmi2Component, ctypes.POINTER(fmi2Real), ctypes.c_size_t),
    "fmi2GetDerivatives": (fmi2Component, ctypes.POINTER(fmi2Real), ctypes.c_size_t),
    "fmi2GetEventIndicators": (fmi2Component, ctypes.POINTER(fmi2Real), ctypes.c_size_t),
}
"""The argument types of the FMI 2.0 functions the Model Exchange loop calls directly (fmi2Functions.h)."""

_UNDECLARED = {"fmi2GetReal", "fmi2GetInteger", "fmi2SetReal", "fmi2DoStep"}
"""The FMI functions of the co-simulation step, called without declared argument types.

Their callers pass ctypes objects of the C types, built once (the
component as a pointer, :func:`_component`; the value references and
values as arrays, the counts as ``c_size_t``, the times as ``fmi2Real``,
which fmi2DoStep's caller updates; fmi2DoStep's fmi2Boolean as a Python
int, which ctypes passes as a C int): ctypes passes those as they are,
where declared ``argtypes`` would convert every argument of every call
through its type's ``from_param``, called through the interpreter.
"""


def _component(instance: FmuInstance):
    """The instance's fmi2Component as an argument of the undeclared calls: a ctypes pointer, which ctypes
    passes as it is (a ``c_void_p`` would have ctypes look its format up in a table at every call)."""
    return ctypes.cast(instance.slave.component, ctypes.POINTER(ctypes.c_char))


def c_function(instance: FmuInstance, name: str):
    """The FMI function ``name`` of the instance's shared library as loaded by fmpy, returning its status,
    with its C prototype unless it is one of :data:`_UNDECLARED`."""
    function = instance.slave.dll[name]
    if name not in _UNDECLARED:
        function.argtypes = _PROTOTYPES[name]
    function.restype = fmi2Status
    return function


def _unit(variable) -> str:
    """The unit a model variable declares (its own or its type's), empty if none."""
    declared = getattr(variable, "declaredType", None)
    return variable.unit or (declared.unit if declared is not None and declared.unit else "") or ""


def find_variable(instances: dict[str, FmuInstance], key: str) -> tuple[FmuInstance, str]:
    """The instance and the variable name of ``"instance.variable"``; KeyError if no instance has it."""
    instance, variable = split_name(key)
    if instance not in instances or variable not in instances[instance].fmu.variables:
        raise KeyError(f"no variable {key!r} in the system (instances: {', '.join(instances)})")
    return instances[instance], variable


def failed_call(instance: FmuInstance, call: str, variables, time: float, cause: FMICallException
                ) -> CosimulationError:
    """The error of a failed FMI call: instance, call, variables, time and the instance's last logged errors."""
    names = ", ".join(variables) if variables else "-"
    log = "; ".join(instance.errors()[-3:]) or "no message logged"
    error = CosimulationError(f"instance {instance.name}: {call} failed at t = {time:.6g} s "
                              f"(variables: {names}): {log} [{cause}]")
    error.__cause__ = cause
    return error


def guarded_call(instance: FmuInstance, call: str, variables, time: float, action):
    """``action()``, an fmpy call; a failed FMI call in it raises CosimulationError naming instance, call,
    variables and time (the caller attaches the rows recorded so far)."""
    try:
        return action()
    except FMICallException as failure:
        raise failed_call(instance, call, variables, time, failure) from failure


REAL_SIZE = ctypes.sizeof(fmi2Real)

_Operation = tuple[Callable[..., object], tuple, "tuple[FmuInstance, str, Sequence[str]] | None"]
"""One operation of the step: (a function, its arguments, and for an FMI call (the instance, the call's name,
the variables) for its error; None for a copy of values in the buffer)."""


def _carry_out(operations: list[_Operation], time: float) -> None:
    """Carry out the ``operations`` in order; the first FMI call that fails raises CosimulationError."""
    for function, arguments, call in operations:
        status = function(*arguments)
        if call is not None and status > FMI2_WARNING:
            instance, name, variables = call
            raise failed_call(instance, name, variables, time, FMICallException(name, status))


class _Setter:
    """One fmi2SetReal of a fixed list of inputs of one instance from ``values``; ``wires`` name them in errors.

    ``values`` is an array of the inputs' values: the setter's own (default),
    or a place in the system's buffer that the exchange fills (a view).
    """

    def __init__(self, target: FmuInstance, inputs: Sequence[str], wires: list[str], values=None):
        n = len(inputs)
        self.target, self.wires = target, wires
        self.values = (fmi2Real * n)() if values is None else values
        self.call: _Operation = (c_function(target, "fmi2SetReal"), (
            _component(target), (fmi2ValueReference * n)(*target.value_references(inputs, "Real")),
            ctypes.c_size_t(n), self.values), (target, "fmi2SetReal", wires))

    def set(self, values, time: float) -> None:
        """fmi2SetReal of ``values`` (a sequence, one per input); raises CosimulationError if it fails."""
        self.values[:] = values
        _carry_out([self.call], time)


class _Reader:
    """One read (fmi2GetReal, and fmi2GetInteger if any) of a fixed list of outputs of one instance.

    ``names`` are the Real outputs, then the Integers; the read leaves their
    values in that order at ``offset`` in the system's buffer, the Integers as
    floats (the last of :attr:`operations` copies them there).
    """

    def __init__(self, instance: FmuInstance, outputs: Sequence[str], buffer, offset: int):
        variables = instance.fmu.variables
        self.instance, self.offset = instance, offset
        self.real_names = [name for name in outputs if variables[name].type == "Real"]
        self.integer_names = [name for name in outputs if variables[name].type == "Integer"]
        self.names = self.real_names + self.integer_names
        nr, ni = len(self.real_names), len(self.integer_names)
        integers = (fmi2Integer * ni)()
        component = _component(instance)
        self.operations: list[_Operation] = [
            (c_function(instance, function), (
                component, (fmi2ValueReference * len(names))(*instance.value_references(names, kind)),
                ctypes.c_size_t(len(names)), values), (instance, function, names))
            for function, names, kind, values in (
                ("fmi2GetReal", self.real_names, "Real", (fmi2Real * nr).from_buffer(buffer, offset * REAL_SIZE)),
                ("fmi2GetInteger", self.integer_names, "Integer", integers))
            if names]
        """fmi2GetReal, fmi2GetInteger and the copy of the Integers into the buffer, of those the read has."""
        if ni:
            self.operations.append(((fmi2Real * ni).from_buffer(buffer, (offset + nr) * REAL_SIZE).__setitem__,
                                    (slice(None), integers), None))

    def columns(self) -> list[str]:
        return [f"{self.instance.name}.{n}" for n in self.names]


class _Level:
    """The operations of one level of the schedule: its reads, the gathering of the values to set, its sets.

    A setter whose values lie side by side in the system's buffer, in its
    inputs' order, sets them from there; the others' values are gathered by
    one ``take`` from the buffer into one array of the level, where their
    arrays lie.
    """

    def __init__(self, readers: list[_Reader], setters: list[_Setter], gather: _Operation | None):
        self.readers = readers
        self.setters = setters
        self.operations = [operation for reader in readers for operation in reader.operations] + \
            ([gather] if gather is not None else []) + [setter.call for setter in setters]


def _joined_sets(schedule: Schedule) -> list[list[list[tuple[Set, int]]]]:
    """The sets of each level of ``schedule``, a set of a target joined to its next set in a later level
    when no level between them (nor that level) reads the target: one fmi2SetReal instead of two.

    Per level, per fmi2SetReal, the schedule's sets it makes, each with the level whose reads feed it,
    in the schedule's order (the earlier levels' first).  Nothing reads the target between its two sets,
    so the values it holds at its next read or step are the same.
    """
    levels = schedule.levels
    joined: list[list[list[tuple[Set, int]]]] = [[] for _ in levels]
    pending: dict[str, list[tuple[Set, int]]] = {}  # target -> sets of earlier levels waiting for its next one
    for k, level in enumerate(levels):
        for read in level.reads:
            if read.instance in pending:  # the target is read before its next set: the waiting sets are made
                waiting = pending.pop(read.instance)
                joined[waiting[-1][1]].append(waiting)
        for wiring in level.sets:
            pending[wiring.target] = pending.get(wiring.target, []) + [(wiring, k)]
    for waiting in pending.values():
        joined[waiting[-1][1]].append(waiting)
    return joined


class FmuSystem:
    """The FMU instances of the SSP system at ``ssp_path`` and the exchange of its schedule.

    What every master of this package runs on: the instances (in the FMI
    interface :attr:`interface`), the start values, the input signals, the
    exchange in the schedule's order and the record.  ``start_values`` maps
    ``"instance.variable"`` to parameter or input values set before
    initialisation; ``inputs`` maps ``"instance.variable"`` (unconnected
    inputs) to functions of time.  Use as a context manager, or call
    :meth:`close`.
    """

    interface = "CoSimulation"
    """The FMI interface the instances are instantiated in (:data:`cosim.host.INTERFACES`)."""

    def __init__(self, ssp_path: Path, start_values: dict | None = None,
                 inputs: dict[str, Callable[[float], float]] | None = None):
        self.system = read_system(Path(ssp_path))
        self._package = extract(ssp_path)  # the process's extraction (cosim.files), handed back at close
        self._files: dict[str, FmuFile] = {}
        self.instances: dict[str, FmuInstance] = {}
        try:
            for source in sorted(set(self.system.components.values())):
                self._files[source] = FmuFile(Path(self._package.folder, source))
            for name, source in self.system.components.items():
                self.instances[name] = self._files[source].instantiate(name, interface=self.interface)
            self._check_connections()
            self.set_start_values(start_values or {})
            self.set_inputs(inputs or {})
            self.schedule: Schedule = make_schedule(self.system.connections, {
                name: declared_feedthrough(instance.fmu.model_description)
                for name, instance in self.instances.items()})
            """The order of the exchange (:mod:`cosim.schedule`)."""
            self._levels, self._recorded_late = self._executor(self.schedule)
            self._operations = [operation for level in self._levels for operation in level.operations]
            """The exchange's operations, every level's in order."""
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
    def _check_connections(self) -> None:
        """ValueError naming the first connection whose output or input its instance does not have."""
        for c in self.system.connections:
            for instance, variable, causality in ((c.source, c.output, "output"), (c.target, c.input, "input")):
                declared = self.instances[instance].fmu.variables.get(variable) if instance in self.instances else None
                if declared is None or declared.causality != causality:
                    raise ValueError(f"connection {c.source}.{c.output} -> {c.target}.{c.input}: "
                                     f"{instance} has no {causality} {variable}")

    def set_start_values(self, start_values: dict) -> None:
        """Set parameters and inputs by ``"instance.variable"`` (before :meth:`run`)."""
        for key, value in start_values.items():
            instance, variable = find_variable(self.instances, key)
            guarded_call(instance, "setting start values", [variable], 0.0,
                         lambda: instance.set(**{variable: value}))

    def set_inputs(self, inputs: dict[str, Callable[[float], float]]) -> None:
        """Replace the input signals (``"instance.variable"`` -> function of time)."""
        grouped = defaultdict(list)
        for key, function in inputs.items():
            instance, variable = find_variable(self.instances, key)
            grouped[instance.name].append((variable, function))
        self._inputs = [(_Setter(self.instances[name], [v for v, _ in signals], [f"{name}.{v}" for v, _ in signals]),
                         [f for _, f in signals]) for name, signals in grouped.items()]
        self._inputs_set: list = [None] * len(self._inputs)  # the values last set, per instance

    def reset(self) -> None:
        """Return every instance to its state after instantiation (fmi2Reset), for the next run.

        Reusing the instances saves the instantiation of every FMU (the
        files are extracted once per process anyway, :mod:`cosim.files`); the
        start values must be set again.
        """
        for instance in self.instances.values():
            guarded_call(instance, "fmi2Reset", [], 0.0, instance.slave.reset)

    def _executor(self, schedule: Schedule) -> tuple[list[_Level], list[_Reader]]:
        """The readers and setters of each level of ``schedule``, and the readers of the record after it.

        Every instance has one record reader (:attr:`_recorders`): the read of
        a level that the schedule marks as the record, else a read after the
        exchange.  The readers read into one buffer (:attr:`_buffer`): the
        time of the record, the record readers' outputs in record order (a
        record row as it is, when it takes every output), then the other reads.
        """
        records = {read.instance: read for level in schedule.levels for read in level.reads if read.records}
        records.update({read.instance: read for read in schedule.recorded_after})
        others = [read for level in schedule.levels for read in level.reads if not read.records]
        self._buffer = (fmi2Real * (1 + sum(len(read.outputs) for read in [*records.values(), *others])))()
        self._buffer_array = np.frombuffer(self._buffer, dtype=float)
        offset = 1

        def reader(read: Read) -> _Reader:
            nonlocal offset
            made = _Reader(self.instances[read.instance], read.outputs, self._buffer, offset)
            offset += len(made.names)
            return made
        self._recorders = {name: reader(records[name]) for name in self.instances}
        readers = [{read.instance: self._recorders[read.instance] if read.records else reader(read)
                    for read in level.reads} for level in schedule.levels]
        levels = []
        for k, sets in enumerate(_joined_sets(schedule)):
            places, gathered = [], []  # per set: (its values' array, offset in it); the positions gathered
            for parts in sets:
                positions = [readers[m][source].offset + readers[m][source].names.index(output)
                             for wiring, m in parts for source, output in wiring.sources]
                if positions == list(range(positions[0], positions[0] + len(positions))):
                    places.append((self._buffer, positions[0]))
                else:
                    places.append((None, len(gathered)))
                    gathered += positions
            into = (fmi2Real * len(gathered))()
            setters = []
            for parts, (array, at) in zip(sets, places):
                target = parts[0][0].target
                inputs = [name for wiring, _ in parts for name in wiring.inputs]
                wires = [f"{source}.{output} -> {target}.{name}" for wiring, _ in parts
                         for (source, output), name in zip(wiring.sources, wiring.inputs)]
                values = (fmi2Real * len(inputs)).from_buffer(into if array is None else array, REAL_SIZE * at)
                setters.append(_Setter(self.instances[target], inputs, wires, values))
            gather = (self._buffer_array.take, (np.array(gathered, dtype=np.intp), None,
                                                np.frombuffer(into, dtype=float), "clip"), None) if gathered else None
            levels.append(_Level(list(readers[k].values()), setters, gather))
        return levels, [self._recorders[read.instance] for read in schedule.recorded_after]

    # ---- the exchange -----------------------------------------------------------
    def _exchange(self, time: float) -> None:
        """Set the input signals that changed, then carry out every level's reads and sets."""
        for k, (setter, functions) in enumerate(self._inputs):
            values = [f(time) for f in functions]
            if values != self._inputs_set[k]:
                setter.set(values, time)
                self._inputs_set[k] = values
        _carry_out(self._operations, time)

    def _select(self, outputs: Sequence[str] | None, keep: Sequence[str] = ()) -> None:
        """Record the outputs ``outputs`` select (:func:`match_outputs`; None: all) and those of ``keep``
        the system has, from now on: the columns, the operations of a record (the reads after the
        exchange, the ``take`` of the row's values from the buffer unless they lie there as a row), the
        row, and an empty record."""
        chosen = set(self.outputs if outputs is None else match_outputs(self.outputs, outputs))
        chosen |= set(keep) & set(self.outputs)
        positions = [0] + [recorder.offset + k for recorder in self._recorders.values()
                           for k, column in enumerate(recorder.columns()) if column in chosen]
        self._recording = [operation for r in self._recorded_late if chosen & set(r.columns())
                           for operation in r.operations]
        self.columns = ["time"] + [c for r in self._recorders.values() for c in r.columns() if c in chosen]
        if positions == list(range(len(positions))):
            self._row = memoryview(self._buffer)[:len(positions)]
        else:
            row = np.empty(len(positions))
            self._recording.append((self._buffer_array.take, (np.array(positions, dtype=np.intp), None, row, "clip"),
                                    None))
            self._row = memoryview(row)
        self._rows = bytearray()

    def _record(self, time: float) -> None:
        """Record the chosen outputs of the communication point just exchanged at ``time`` (reading the
        instances not read in it)."""
        self._buffer[0] = time
        _carry_out(self._recording, time)
        self._rows += self._row

    def _result(self) -> Result:
        """The record so far."""
        return Result(self.columns, np.frombuffer(self._rows, dtype=float).reshape(-1, len(self.columns)),
                      [self.units[c] for c in self.columns])

    @contextlib.contextmanager
    def _keeping(self):
        """A run's failure path: a failed FMU call or a KeyboardInterrupt between FMU calls (a progress
        callback) carries every row recorded so far, as :class:`CosimulationError` or :class:`Interrupted`."""
        try:
            yield
        except CosimulationError as failure:
            failure.result = self._result()
            raise
        except KeyboardInterrupt:
            raise Interrupted(self._result()) from None

    # ---- clean-up --------------------------------------------------------------
    def close(self) -> None:
        """Free every instance and hand the extracted files back (:mod:`cosim.files`)."""
        for instance in self.instances.values():
            instance.free()
        self.instances = {}
        for fmu in self._files.values():
            fmu.close()
        self._files = {}
        self._package.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class Master(FmuSystem):
    """A fixed-step Gauss-Seidel co-simulation of the SSP system at ``ssp_path``.

    ``start_values`` maps ``"instance.variable"`` to parameter or input values set
    before initialisation; ``inputs`` maps ``"instance.variable"`` (unconnected
    inputs) to functions of time evaluated at every communication point.
    Use as a context manager, or call :meth:`close`.
    """

    def run(self, stop_time: float, step: float, start_time: float = 0.0,
            output_interval: float | None = None, progress: Callable[[float], None] | None = None,
            outputs: Sequence[str] | None = None, keep: Sequence[str] = ()) -> Result:
        """Initialise, step to ``stop_time`` with communication step ``step``, return the record.

        The record holds the outputs ``outputs`` select (names or glob
        patterns, :func:`match_outputs`; default every output) and those of
        ``keep`` that the system has, at every ``output_interval`` (rounded to
        a whole number of steps; default every step) and at the stop time.
        """
        steps = communication_steps(stop_time, step, start_time)
        every = record_every(step, output_interval)
        self._select(outputs, keep)
        time = start_time
        self._inputs_set = [None] * len(self._inputs)  # start values may have changed the inputs: set all
        exchange, record = self._exchange, self._record
        with self._keeping():
            for instance in self.instances.values():
                guarded_call(instance, "initialisation", [], time, lambda i=instance: i.initialize(start_time))
            now = fmi2Real()  # the time of every fmi2DoStep, set once per step
            stepping = [(c_function(instance, "fmi2DoStep"),
                         (_component(instance), now, fmi2Real(step), 1),
                         (instance, "fmi2DoStep", ())) for instance in self.instances.values()]
            for k in range(steps):
                time = start_time + k * step
                exchange(time)
                if k % every == 0:
                    record(time)
                now.value = time
                _carry_out(stepping, time)
                if progress is not None:
                    progress((k + 1) / steps)
            time = start_time + steps * step
            exchange(time)
            record(time)
        return self._result()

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
(fmpy's ``FMU2Slave.dll``, with the FMI 2.0 prototypes declared here) and
checks their status itself: fmpy's wrappers add a Python call to each FMI call.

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
import itertools
import math
import operator
import shutil
from collections import defaultdict
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
from fmpy import extract
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2Boolean, fmi2Component, fmi2Integer, fmi2Real, fmi2Status, fmi2ValueReference

from .host import FmuFile, FmuInstance, declared_feedthrough
from .names import split_name
from .results import Result, match_outputs
from .schedule import Read, Schedule, communication_steps, make_schedule, record_every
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
component as ``fmi2Component``, the value references and values as
arrays, the counts as ``c_size_t``, the times as ``fmi2Real``, which
fmi2DoStep's caller updates): ctypes passes those as they are, where
declared ``argtypes`` would convert every argument of every call through
its type's ``from_param``, called through the interpreter.
"""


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


class _Setter:
    """One fmi2SetReal of a fixed list of inputs of one instance; ``wires`` name them in errors."""

    def __init__(self, target: FmuInstance, inputs: Sequence[str], wires: list[str]):
        n = len(inputs)
        self.target, self.wires = target, wires
        self.values = (ctypes.c_double * n)()
        self._set = c_function(target, "fmi2SetReal")
        self._arguments = (fmi2Component(target.slave.component),
                           (fmi2ValueReference * n)(*target.value_references(inputs, "Real")), ctypes.c_size_t(n),
                           self.values)

    def set(self, values, time: float) -> None:
        """fmi2SetReal of ``values`` (a sequence, one per input); raises CosimulationError if it fails."""
        self.values[:] = values
        status = self._set(*self._arguments)
        if status > FMI2_WARNING:
            raise failed_call(self.target, "fmi2SetReal", self.wires, time, FMICallException("fmi2SetReal", status))


class _Reader:
    """One read (fmi2GetReal, and fmi2GetInteger if any) of a fixed list of outputs of one instance.

    ``names`` are the Reals, then the Integers; ``values`` holds the last
    read in that order, the Integers as floats.
    """

    def __init__(self, instance: FmuInstance, real_names: Sequence[str], integer_names: Sequence[str] = ()):
        self.instance = instance
        self.real_names, self.integer_names = list(real_names), list(integer_names)
        self.names = self.real_names + self.integer_names
        self.values: list[float] = []
        nr, ni = len(self.real_names), len(self.integer_names)
        self.reals = (fmi2Real * nr)()
        self.integers = (fmi2Integer * ni)()
        self._get_real, self._get_integer = c_function(instance, "fmi2GetReal"), c_function(instance,
                                                                                             "fmi2GetInteger")
        component = fmi2Component(instance.slave.component)
        self._real_arguments = (component, (fmi2ValueReference * nr)(
            *instance.value_references(self.real_names, "Real")), ctypes.c_size_t(nr), self.reals)
        self._integer_arguments = (component, (fmi2ValueReference * ni)(
            *instance.value_references(self.integer_names, "Integer")), ctypes.c_size_t(ni), self.integers)

    @classmethod
    def record(cls, instance: FmuInstance, read: Read) -> "_Reader":
        """The reader of a record read: its Real and Integer outputs."""
        variables = instance.fmu.variables
        return cls(instance, [name for name in read.outputs if variables[name].type == "Real"],
                   [name for name in read.outputs if variables[name].type == "Integer"])

    def columns(self) -> list[str]:
        return [f"{self.instance.name}.{n}" for n in self.names]

    def read(self, time: float) -> list[float]:
        """Read the outputs into :attr:`values` and return them; raises CosimulationError if a call fails."""
        if self.real_names:
            status = self._get_real(*self._real_arguments)
            if status > FMI2_WARNING:
                raise failed_call(self.instance, "fmi2GetReal", self.real_names, time,
                                  FMICallException("fmi2GetReal", status))
        if self.integer_names:
            status = self._get_integer(*self._integer_arguments)
            if status > FMI2_WARNING:
                raise failed_call(self.instance, "fmi2GetInteger", self.integer_names, time,
                                  FMICallException("fmi2GetInteger", status))
            # a ctypes array's slice is a list made in C, several times faster than list() of it
            self.values = self.reals[:] + [float(i) for i in self.integers[:]]
        else:
            self.values = self.reals[:]
        return self.values


class _Level:
    """The calls of one level of the schedule: its reads, then its sets."""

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
        self._unzip_dir = extract(str(ssp_path))
        self._files = {source: FmuFile(Path(self._unzip_dir, source))
                       for source in set(self.system.components.values())}
        self.instances: dict[str, FmuInstance] = {}
        try:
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

        Reusing the instances saves the extraction and instantiation of every
        FMU; the start values must be set again.
        """
        for instance in self.instances.values():
            guarded_call(instance, "fmi2Reset", [], 0.0, instance.slave.reset)

    def _executor(self, schedule: Schedule) -> tuple[list[_Level], list[_Reader]]:
        """The readers and setters of each level of ``schedule``, and the readers of the record after it.

        Every instance has one record reader (:attr:`_recorders`): the read of
        a level that the schedule marks as the record, else a read after the
        exchange.
        """
        records = {read.instance: read for level in schedule.levels for read in level.reads if read.records}
        records.update({read.instance: read for read in schedule.recorded_after})
        self._recorders = {name: _Reader.record(instance, records[name]) for name, instance in self.instances.items()}
        levels = []
        for level in schedule.levels:
            readers = {read.instance: self._recorders[read.instance] if read.records
                       else _Reader(self.instances[read.instance], read.outputs) for read in level.reads}
            setters = []
            for wiring in level.sets:
                wires = [f"{source}.{output} -> {wiring.target}.{name}"
                         for (source, output), name in zip(wiring.sources, wiring.inputs)]
                setter = _Setter(self.instances[wiring.target], wiring.inputs, wires)
                parts = [(readers[source], _picker([readers[source].names.index(output) for _, output in group]))
                         for source, group in itertools.groupby(wiring.sources, key=operator.itemgetter(0))]
                setters.append((_gather(parts), setter))
            levels.append(_Level(list(readers.values()), setters))
        return levels, [self._recorders[read.instance] for read in schedule.recorded_after]

    # ---- the exchange -----------------------------------------------------------
    def _exchange(self, time: float) -> None:
        """Set the input signals that changed, then carry out every level's reads and sets."""
        for k, (setter, functions) in enumerate(self._inputs):
            values = [f(time) for f in functions]
            if values != self._inputs_set[k]:
                setter.set(values, time)
                self._inputs_set[k] = values
        for level in self._levels:
            for reader in level.readers:
                reader.read(time)
            for gather, setter in level.setters:
                setter.set(gather(), time)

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

    def _record(self, time: float) -> list[float]:
        """The chosen outputs of the communication point just exchanged (reading the instances not read in it)."""
        for recorder in self._late_reads:
            recorder.read(time)
        row: list[float] = []
        for recorder, pick in self._picks:
            row += recorder.values if pick is None else pick(recorder.values)
        return row

    def _result(self, rows) -> Result:
        return Result(self.columns, np.array(rows, dtype=float).reshape(len(rows), len(self.columns)),
                      [self.units[c] for c in self.columns])

    @contextlib.contextmanager
    def _keeping(self, rows: list):
        """A run's failure path: a failed FMU call or a KeyboardInterrupt between FMU calls (a progress
        callback) carries every row recorded so far, as :class:`CosimulationError` or :class:`Interrupted`."""
        try:
            yield
        except CosimulationError as failure:
            failure.result = self._result(rows)
            raise
        except KeyboardInterrupt:
            raise Interrupted(self._result(rows)) from None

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
        rows: list[list[float]] = []
        time = start_time
        self._inputs_set = [None] * len(self._inputs)  # start values may have changed the inputs: set all
        exchange, record = self._exchange, self._record
        with self._keeping(rows):
            for instance in self.instances.values():
                guarded_call(instance, "initialisation", [], time, lambda i=instance: i.initialize(start_time))
            now = fmi2Real()  # the time of every fmi2DoStep, set once per step
            stepping = [(instance, c_function(instance, "fmi2DoStep"),
                         (fmi2Component(instance.slave.component), now, fmi2Real(step), fmi2Boolean(1)))
                        for instance in self.instances.values()]
            for k in range(steps):
                time = start_time + k * step
                exchange(time)
                if k % every == 0:
                    rows.append([time] + record(time))
                now.value = time
                for instance, do_step, arguments in stepping:
                    status = do_step(*arguments)
                    if status > FMI2_WARNING:
                        raise failed_call(instance, "fmi2DoStep", (), time, FMICallException("fmi2DoStep", status))
                if progress is not None:
                    progress((k + 1) / steps)
            time = start_time + steps * step
            exchange(time)
            rows.append([time] + record(time))
        return self._result(rows)

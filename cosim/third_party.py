"""Run an SSP system in third-party co-simulation masters: libcosim and ecos.

Both masters read the system -- instances, FMUs and connections -- from the
SSP file itself (libcosim's and ecos's own SSP loaders); nothing of the wiring
is repeated here.  What an SSP file does not hold, the start values and the
input signals of a run, is set through each master's Python API.

Coupling method of each master (all three hold the exchanged signals over the
step, zero-order hold):

- the project's master (:mod:`cosim.master`): Gauss-Seidel, outputs read
  after the inputs they depend on are set (declared feedthrough);
- libcosim (PyPI ``libcosimpy``), ``cosim_ssp_fixed_step_execution_create``:
  its fixed-step algorithm is Jacobi -- every instance steps (in a thread
  pool), then every connection is transferred with the outputs read after the
  step, before the new inputs are set;
- ecos (PyPI ``ecospy``), ``ecos_simulation_create_from_ssp``: its fixed-step
  algorithm is Jacobi too -- each instance sets its buffered inputs, steps and
  reads its outputs, then the connections are transferred.

So the third-party masters lag the direct-feedthrough signals by one step
against the project's master (what that does to the tracked vehicle:
docs/coupling.md).

Both return a :class:`cosim.results.Result` with ``time`` and the requested
``instance.variable`` columns at every communication point after the
initialisation, from ``step`` to ``stop_time``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from .names import split_name
from .results import Result
from .schedule import communication_steps
from .ssp import instance_variables

NANOSECONDS_PER_SECOND = 1_000_000_000
"""libcosim counts time in integer nanoseconds."""

def _integers(ssp: Path) -> set[str]:
    """``"instance.variable"`` of every Integer variable of the system (set as integers)."""
    return {f"{instance}.{v.name}" for instance, variables in instance_variables(ssp).items()
            for v in variables if v.type == "Integer"}


def run_libcosim(ssp: Path, start_values: dict[str, float], inputs: dict[str, Callable[[float], float]],
                 stop_time: float, step: float, record: Iterable[str]) -> Result:
    """Run the SSP system in libcosim's fixed-step (Jacobi) algorithm.

    ``start_values`` are set as libcosim initial values (in the instantiated
    state, before initialisation; Integer variables as integers); ``inputs`` are evaluated at every
    communication point and set through an override manipulator whenever they
    change (their t = 0 values are initial values).  ``step`` must be a whole
    number of nanoseconds.

    Raises:
        RuntimeError: libcosim cannot load the SSP file or a step fails (the
            message is libcosim's last error).
    """
    from libcosimpy import CosimLogging
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy._internal import get_last_error_message

    steps = communication_steps(stop_time, step)
    step_ns = round(step * NANOSECONDS_PER_SECOND)
    if abs(step_ns - step * NANOSECONDS_PER_SECOND) > 1e-6 * step_ns:
        raise ValueError(f"libcosim needs a step of whole nanoseconds, not {step!r} s")
    CosimLogging.log_output_level(CosimLogging.CosimLogLevel.WARNING)  # debug names every XML element
    try:
        execution = CosimExecution.from_ssp_file(str(ssp), step_size=step_ns)
    except AssertionError as exc:
        raise RuntimeError(f"libcosim cannot load {ssp}: {get_last_error_message()}") from exc
    index = {info.name.decode(): info.index for info in execution.slave_infos()}
    references = {name: {v.name.decode(): v.reference for v in execution.slave_variables(i)}
                  for name, i in index.items()}

    def address(key: str) -> tuple[int, int]:
        instance, variable = split_name(key)
        try:
            return index[instance], references[instance][variable]
        except KeyError:
            raise KeyError(f"libcosim has no variable {key!r} (instances: {', '.join(index)})") from None

    integers = _integers(ssp)
    for key, value in start_values.items():
        slave, reference = address(key)
        if key in integers:
            accepted = execution.integer_initial_value(slave, reference, int(value))
        else:
            accepted = execution.real_initial_value(slave, reference, float(value))
        if not accepted:
            raise RuntimeError(f"libcosim refused the initial value {key} = {value!r}: "
                               f"{get_last_error_message()}")
    held = {}
    for key, function in inputs.items():
        held[key] = float(function(0.0))
        if not execution.real_initial_value(*address(key), held[key]):
            raise RuntimeError(f"libcosim refused the initial value {key} = {held[key]!r}: "
                               f"{get_last_error_message()}")
    override = CosimManipulator.create_override()
    execution.add_manipulator(override)
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    record = list(record)
    recorded = [address(key) for key in record]
    rows = []
    for k in range(steps):
        time = k * step
        for key, function in inputs.items():
            value = float(function(time))
            if k > 0 and value != held[key]:
                slave, reference = address(key)
                override.slave_real_values(slave, [reference], [value])
                held[key] = value
        if not execution.step(1):
            raise RuntimeError(f"libcosim step from t = {time!r} s failed: {get_last_error_message()}")
        rows.append([(k + 1) * step] + [observer.last_real_values(slave, [reference])[0]
                                         for slave, reference in recorded])
    execution.stop()
    return Result(["time"] + record, np.array(rows, dtype=float))


def run_ecos(ssp: Path, start_values: dict[str, float], inputs: dict[str, Callable[[float], float]],
             stop_time: float, step: float, record: Iterable[str]) -> Result:
    """Run the SSP system in ecos's fixed-step (Jacobi) algorithm.

    ``start_values`` are set before ``init`` (ecos applies them in
    initialisation mode; Integer variables as integers); ``inputs`` are set at every communication point
    before the step.  ecos names a variable ``instance::variable``.

    Raises:
        RuntimeError: ecos cannot load the SSP file, initialise or step (the
            message is ecos's last error).
    """
    from ecospy import EcosLib, EcosSimulation

    steps = communication_steps(stop_time, step)
    EcosLib.set_log_level("warn")

    def name(key: str) -> str:
        return "::".join(split_name(key))

    try:
        simulation = EcosSimulation(ssp_path=str(ssp), step_size=step)
    except Exception as exc:
        raise RuntimeError(f"ecos cannot load {ssp}: {exc}") from exc
    try:
        integers = _integers(ssp)
        for key, value in start_values.items():
            if key in integers:
                simulation.set_integer(name(key), int(value))
            else:
                _ecos_set(simulation, name(key), float(value))
        for key, function in inputs.items():
            _ecos_set(simulation, name(key), float(function(0.0)))
        if not simulation.init(0.0):
            raise RuntimeError(f"ecos could not initialise {ssp}: {EcosLib.get_last_error()}")
        record = list(record)
        names = [name(key) for key in record]
        rows = []
        for k in range(steps):
            time = k * step
            for key, function in inputs.items():
                _ecos_set(simulation, name(key), float(function(time)))
            simulation.step()
            rows.append([(k + 1) * step] + [simulation.get_real(n) for n in names])
        simulation.terminate()
    finally:
        simulation.free()
    return Result(["time"] + record, np.array(rows, dtype=float))


def _ecos_set(simulation, identifier: str, value: float) -> None:
    """``set_real`` of ecospy, which raises a bare Exception with ecos's last error."""
    try:
        simulation.set_real(identifier, value)
    except Exception as exc:
        raise RuntimeError(f"ecos refused {identifier} = {value!r}: {exc}") from exc

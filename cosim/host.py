"""Running one FMU instance from Python through fmpy, by variable name.

A small convenience layer over fmpy's ``FMU2Slave`` (co-simulation) and
``FMU2Model`` (Model Exchange) for scripts, examples, tests and the masters:
it extracts the FMU and reads its model description once per process
(:mod:`cosim.files`), maps names to value references, captures the
instance's log messages (status, category, text) and gives the FMI status of
a failed call.  Every call goes through the FMU's real binary.

    with FmuFile("dist/TrackModule.fmu") as fmu:
        track = fmu.instantiate("left", start_values={"n": 5})
        track.initialize()
        track.set(v_x=4.0, tau_drive=1000.0)
        track.step(0.0, 0.01)
        F_L, = track.get("F_L")
"""

from __future__ import annotations

from ctypes import byref
from pathlib import Path

from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Model, FMU2Slave, calloc, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, free)
from fmpy.logging import addLoggerProxy

from .files import extract

__all__ = ["FmuFile", "FmuInstance", "FMICallException", "declared_feedthrough"]

# fmpy's logger proxy (addLoggerProxy) keeps ONE logger for the whole process,
# the last one registered, so a logger per instance would receive the messages
# of every instance.  Every instance therefore registers this one dispatcher
# and its own componentEnvironment, by which the message finds its instance.
_INSTANCES: dict[int, "FmuInstance"] = {}


def _dispatch(environment, instance_name, status, category, message):
    instance = _INSTANCES.get(environment or 0)
    if instance is not None:
        instance._log(environment, instance_name, status, category, message)


_LOGGER = fmi2CallbackLoggerTYPE(_dispatch)
_next_environment = 0


def declared_feedthrough(model_description) -> dict[str, set[str]]:
    """Every output of an FMU (fmpy's model description), in order -> the inputs it depends on directly.

    From ModelStructure/Outputs ``dependencies``; an output without that
    attribute depends on every input (FMI 2.0, section 2.2.8).
    """
    inputs = {v.name for v in model_description.modelVariables if v.causality == "input"}
    return {u.variable.name: set(inputs) if u.dependencies is None else
            {d.name for d in u.dependencies if d.causality == "input"}
            for u in model_description.outputs}


class FmuFile:
    """An extracted FMU; instantiate it any number of times.  Use as a context manager.

    The extraction (:attr:`unzip_dir`) and the model description are the
    process's (:mod:`cosim.files`): every FmuFile of the same file shares
    them, so neither may be changed (copy the folder to change a file of it).
    """

    def __init__(self, path):
        self.path = Path(path)
        self._extraction = extract(self.path)
        try:
            self.model_description = self._extraction.read(read_model_description)
        except BaseException:
            self._extraction.close()
            raise
        self.variables = {v.name: v for v in self.model_description.modelVariables}
        self.unzip_dir = self._extraction.folder

    def instantiate(self, instance_name: str, start_values: dict | None = None,
                    logging_on: bool = False, interface: str = "CoSimulation") -> "FmuInstance":
        """Instantiate the FMU and set ``start_values`` (parameters, inputs) by name.

        ``interface`` is ``"CoSimulation"`` or ``"ModelExchange"``, the FMI
        interface the instance lives in; ValueError if the FMU does not
        declare it.
        """
        instance = FmuInstance(self, instance_name, logging_on, interface)
        if start_values:
            instance.set(**start_values)
        return instance

    def close(self) -> None:
        """Hand the extracted files back (free every instance first); the process keeps them for its next
        FmuFile of the same file, and removes them at its exit."""
        extraction, self._extraction = self._extraction, None
        if extraction is not None:
            extraction.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class _SignaturesOnce:
    """fmpy's instance classes, reading the FMI functions' signatures once per class instead of per instance.

    fmpy's ``_loadFunctions`` gives each function of the instance's shared
    library the argument names and types and the result type of the
    ``fmi2*`` method of the same name, read with ``inspect`` from every
    method of the class, for every instance: about as much as the rest of
    fmi2Instantiate.  The first instance of a class runs it; every later one
    gives its library's functions the same attributes from the table it left.
    """

    _tables: dict[type, list[tuple]] = {}

    def _loadFunctions(self) -> None:
        table = self._tables.get(type(self))
        if table is None:
            super()._loadFunctions()  # type: ignore[misc]
            self._tables[type(self)] = [(name, f.argnames, f.argtypes, f.restype)
                                        for name, f in self._functions.items()]  # type: ignore[attr-defined]
            return
        dll, functions = self.dll, self._functions  # type: ignore[attr-defined]
        for name, argnames, argtypes, restype in table:
            function = getattr(dll, name)
            function.argnames, function.argtypes, function.restype = argnames, argtypes, restype
            functions[name] = function


class FMU2SlaveOfHost(_SignaturesOnce, FMU2Slave):
    """fmpy's FMU2Slave (:class:`_SignaturesOnce`); fmpy names its FMI 2.0 classes ``FMU2...``."""


class FMU2ModelOfHost(_SignaturesOnce, FMU2Model):
    """fmpy's FMU2Model (:class:`_SignaturesOnce`)."""


INTERFACES = {"CoSimulation": ("coSimulation", FMU2SlaveOfHost), "ModelExchange": ("modelExchange", FMU2ModelOfHost)}
"""FMI interface -> (its attribute in fmpy's model description, the fmpy class of its instances)."""


class FmuInstance:
    """One instance of an FMU, addressed by variable names."""

    def __init__(self, fmu: FmuFile, instance_name: str, logging_on: bool, interface: str = "CoSimulation"):
        self.fmu = fmu
        self.name = instance_name
        self.messages: list[tuple[int, str, str]] = []
        md = fmu.model_description
        if interface not in INTERFACES:
            raise ValueError(f"interface {interface!r}: an FMI 2.0 interface is one of {', '.join(INTERFACES)}")
        attribute, kind = INTERFACES[interface]
        declared = getattr(md, attribute)
        if declared is None:
            raise ValueError(f"{fmu.path} ({md.modelName}) declares no <{interface}> interface; "
                             f"instance {instance_name} cannot be instantiated in it")
        self.interface = interface
        self.slave = kind(guid=md.guid, unzipDirectory=fmu.unzip_dir, modelIdentifier=declared.modelIdentifier,
                          instanceName=instance_name)
        """fmpy's FMU2Slave, or its FMU2Model for a Model Exchange instance."""
        global _next_environment
        _next_environment += 1
        self._environment = _next_environment
        _INSTANCES[self._environment] = self
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = _LOGGER
        self._callbacks.componentEnvironment = self._environment
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(self._callbacks))  # formats the variadic message in C
        self.slave.instantiate(callbacks=self._callbacks, loggingOn=logging_on)

    def _log(self, component, instance_name, status, category, message):
        self.messages.append((status, (category or b"").decode("utf-8", "replace"),
                              message.decode("utf-8", "replace")))

    def errors(self) -> list[str]:
        """Texts of the messages logged with status error or worse."""
        return [text for status, _, text in self.messages if status >= 3]

    def value_references(self, names, kind: str) -> list[int]:
        """The value references of the variables ``names``, each of FMI type ``kind`` (TypeError if not)."""
        variables = self.fmu.variables
        refs = []
        for name in names:
            v = variables[name]
            if v.type != kind:
                raise TypeError(f"{name} is an FMI {v.type}, not {kind}")
            refs.append(v.valueReference)
        return refs

    def set(self, **values) -> None:
        """Set Real and Integer variables by name."""
        for kind, setter in (("Real", self.slave.setReal), ("Integer", self.slave.setInteger)):
            names = [n for n in values if self.fmu.variables[n].type == kind]
            if names:
                setter(self.value_references(names, kind), [values[n] for n in names])

    def get(self, *names) -> list:
        """Values of Real or Integer variables, in the order of ``names``."""
        variables = self.fmu.variables
        reals = [n for n in names if variables[n].type == "Real"]
        integers = [n for n in names if variables[n].type == "Integer"]
        found = {}
        if reals:
            found.update(zip(reals, self.slave.getReal(self.value_references(reals, "Real"))))
        if integers:
            found.update(zip(integers, self.slave.getInteger(self.value_references(integers, "Integer"))))
        return [found[n] for n in names]

    def initialize(self, start_time: float = 0.0) -> None:
        """setupExperiment, enterInitializationMode, exitInitializationMode."""
        self.slave.setupExperiment(startTime=start_time)
        self.slave.enterInitializationMode()
        self.slave.exitInitializationMode()

    def step(self, time: float, step_size: float) -> None:
        self.slave.doStep(currentCommunicationPoint=time, communicationStepSize=step_size)

    def free(self) -> None:
        """Terminate (where the instance's state allows it) and free the instance."""
        try:
            self.slave.terminate()
        except FMICallException:
            pass  # an instance in the error state may only be freed
        self.slave.freeInstance()
        _INSTANCES.pop(self._environment, None)

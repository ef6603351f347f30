"""The FMI side of every FMU in this project, written once (runtime part).

:class:`FmuSlave` is a pythonfmu ``Fmi2Slave`` that keeps all variable values
in one list indexed by value reference and leaves only the physics to the
subclass, which provides:

- ``VARIABLES``: the tuple of :class:`fmu_kit.variables.Variable`;
- ``build_model()``: build the physics object from the parameters and return
  the list of problems with them (each naming the parameter and its value);
- ``start_states()``: set the internal states at the end of initialisation;
- ``compute_outputs()``: write every output from inputs and states;
- ``advance(step)``: integrate the internal states over one step, inputs held;
- optionally ``analytic_derivatives()``: the partial derivatives of outputs
  with respect to inputs that the physics gives analytically (the others are
  central differences of ``compute_outputs``, :mod:`fmu_kit.jacobian`);
- ``STATE``: the NamedTuple type of the internal states, which the shell keeps
  in ``self.state`` (one immutable value: saving it for a rollback or an FMU
  state costs nothing, and the physics takes and returns it whole).

What the base class guarantees to an FMI host:

- outputs are computed lazily from the inputs set at the current
  communication point, so a Gauss-Seidel master reads outputs that reflect
  the inputs it has just set (the direct feedthrough of ModelStructure);
  setting an input that no output depends on directly recomputes nothing
  (nor, in Co-Simulation, one that only the outputs the shell names in
  ``MODEL_EXCHANGE_FEEDTHROUGH`` depend on: their dependencies hold in Model
  Exchange only);
- a non-finite value, a parameter set after initialisation or an output set
  at all is refused with an error log naming the variable and the value; the
  old value stays.  So are a value reference that names no variable and one
  of the wrong type (fmi2Get/SetInteger of a Real variable, fmi2GetReal of
  an Integer one, a value that is not a whole number for an Integer one); a
  get returns 0 for it.  A set with one refused value stores none of its
  values (all or nothing).  Through the project's FMI shim
  (:mod:`fmu_build.shim`) an error logged during a call makes that call
  return fmi2Error;
- parameters outside their declared range, or out of the range the physics
  accepts, make fmi2ExitInitializationMode fail the same way; so do outputs
  that are not finite for the parameters and the start state (a trial
  evaluation at the end of initialisation);
- no Python exception ever escapes (pythonfmu would turn it into fmi2Fatal
  and destroy the instance): a failing step is logged as an error, the state
  is rolled back and doStep returns False;
- no output is ever NaN or infinite: a non-finite result is refused and the
  last finite outputs are kept (outputs are computed lazily, so a step whose
  end state gives non-finite outputs is refused at the next fmi2GetReal or
  fmi2DoStep, whose message names that step);
- fmi2GetDirectionalDerivative (through the FMI shim) gives ``J dvKnown``
  with ``J[i][j] = d(output i)/d(input j)`` at the current state and inputs,
  0 wherever the model description declares no dependency; a reference that
  is not a Real output (unknowns) or a Real input (knowns), a seed that is not
  finite, a call before a successful initialisation and a derivative that
  comes out non-finite are refused with an error naming them, and nothing
  is returned;
- the FMU state (get/set and serialise) holds every value and internal state;
  a state that is not one of this FMU's (corrupt bytes, another FMU's state,
  a value that is not a finite number of the variable's type or, for an
  input, outside its declared range, an internal state that is not a finite
  number of its field's type, parameters out of range) is refused with
  fmi2Error naming the variable or field and the value, instead of fmi2Fatal.
"""

from __future__ import annotations

import array
import ctypes
import json
import math
import sys
import threading
import typing
import weakref
from types import MappingProxyType
from typing import Any, Dict, List, NamedTuple, Sequence, Tuple

from pythonfmu import Fmi2Slave, Integer, Real
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability

from .jacobian import central_difference, difference_step, directional_derivative
from .variables import INPUT, INTEGER, LOCAL, OUTPUT, PARAMETER, ContinuousState, Variable

_isfinite = math.isfinite

FMI2_INTEGER_RANGE = (-2**31, 2**31 - 1)
"""The values of an fmi2Integer (a C int of 32 bits)."""

SHIM_GET_REAL, SHIM_GET_INTEGER, SHIM_SET_REAL, SHIM_FEEDS_CO_SIMULATION, SHIM_FEEDS_MODEL_EXCHANGE = 1, 2, 4, 8, 16
"""The flags of :meth:`FmuSlave._shim_tables` (the FAST_* of ``fmu_build/shim/fmi2_shim.c``)."""

_LARGEST = sys.float_info.max
_NEVER = (math.inf, -math.inf)
"""The fast-path bounds of a variable that only the full checks of set_values may set (none passes)."""


def _finite(value) -> bool:
    """Whether ``value`` is a finite number (an int too large for a float is not)."""
    try:
        return _isfinite(value)
    except OverflowError:
        return False


def number_problem(value, integer: bool) -> str | None:
    """Why ``value`` is no finite number of its kind (None if it is one): the one check of every value.

    ``integer``: a whole number within :data:`FMI2_INTEGER_RANGE` (an fmi2Integer,
    or an int field of the internal states); otherwise a number that is finite
    as a float.
    """
    if not integer:
        return None if _finite(value) else "is not a finite number"
    if type(value) is not int and not (_isfinite(value) and value == int(value)):
        return "is not a whole number"
    low, high = FMI2_INTEGER_RANGE
    if not low <= value <= high:
        return f"is outside the fmi2Integer range [{low}, {high}]"
    return None


def stored_number_problem(value, integer: bool) -> str | None:
    """:func:`number_problem` of a value read from an FMU state, whose type must be exact too.

    (JSON gives int for a whole number, float for a real, bool for true and
    false: an Integer needs an int, a Real an int or a float.)
    """
    if not (type(value) is int or (not integer and type(value) is float)):
        return f"is not {'an integer' if integer else 'a number'}"
    return number_problem(value, integer)


def range_rule(variable: Variable, value) -> str | None:
    """The declared range of ``variable`` as a rule, if ``value`` is outside it (None if within)."""
    low, high = variable.minimum, variable.maximum
    if (low is None or low <= value) and (high is None or value <= high):
        return None
    unit = f" {variable.unit}" if variable.unit and variable.unit != "1" else ""
    if low is None:
        return f"need {variable.name} <= {high:g}{unit}"
    if high is None:
        return f"need {variable.name} >= {low:g}{unit}"
    return f"need {low:g} <= {variable.name} <= {high:g}{unit}"


def _first_non_finite(values) -> int | None:
    """Index of the first value that is not finite, None if all are.

    One sum checks the usual case at once: a sum of finite values is finite,
    unless it overflows, when the scan finds none.
    """
    if _isfinite(sum(values)):
        return None
    return next((k for k, value in enumerate(values) if not _isfinite(value)), None)


_new_slaves: Dict[int, "weakref.ref[FmuSlave]"] = {}
"""The slave each thread created last and nobody claimed yet (thread id -> weak reference)."""


def _claim_new_slave() -> "FmuSlave | None":
    """The slave this thread created since the last claim, or None; for the FMI shim's direct calls.

    The shim (``fmu_build/shim/fmi2_shim.c``, "Direct calls") claims once before
    it forwards fmi2Instantiate or fmi2Reset, discarding what is there, and
    once after: what it gets is the slave pythonfmu created in that call.
    """
    reference = _new_slaves.pop(threading.get_ident(), None)
    return None if reference is None else reference()


class _Repr:
    """An object whose repr is always the same str object (see :data:`SHELL_FINDER`)."""

    __slots__ = ("text",)

    def __init__(self, text: str):
        self.text = text

    def __repr__(self) -> str:
        return self.text


class _FinderType(type):
    """The type of :data:`SHELL_FINDER`: its ``__mro__``, as Python code reads it, is ``_finder_mro``."""

    @property
    def __mro__(cls):  # type: ignore[override]
        return cls._finder_mro


class _ShellFinder(metaclass=_FinderType):
    """What an FMU's entry module binds when pythonfmu executes it again (``fmu_build.packaging``)."""

    _finder_mro = (_Repr(""), _Repr("<class 'fmu_kit.Fmi2Slave'>"))


SHELL_FINDER = _ShellFinder
"""The class pythonfmu 0.7.0's findClass finds at every fmi2Instantiate, in place of a new shell class.

findClass executes the entry module again with fresh locals, takes the
name of the class among them whose ``__mro__`` has a member with the repr
``<class '....Fmi2Slave'>`` deepest, and instantiates the entry module's
attribute of that name.  On the way it keeps, never released, the list it
makes of each such class's ``__mro__`` and, for each member, its repr and
that repr's UTF-8 bytes, and the bytes of the name.  A real class there
(a new shell class per execution, its MRO's classes, their reprs) cost
about 6 kB per instantiation and one class object each.  This one's
``__mro__`` has two members whose reprs are always the same str objects:
what stays is the list of two and the bytes of one 28-character repr
(those of the empty one, and of the one-letter name ``S``, are objects
Python shares), about 140 bytes.  They cannot be freed from here: nothing
reaches them, and a list of another thread's findClass still in use looks
the same.
"""


def _after_find_class(namespace: dict) -> None:
    """What an FMU's entry module does when pythonfmu 0.7.0's findClass executes it again.

    findClass releases a reference to the entry module's globals that it
    never took, right after the execution: one is taken here for it, never
    released, so the namespace is never freed while in use.  Just before,
    pythonfmu inserted the FMU's resources folder at the head of
    ``sys.path`` once more, a new str it keeps one reference too many to:
    when the folder is on ``sys.path`` already, that entry is taken out again
    and the extra reference dropped (checked by the reference count a new str
    in a list has), so ``sys.path`` and memory do not grow with every
    instantiation.
    """
    ctypes.pythonapi.Py_IncRef(ctypes.py_object(namespace))
    path = sys.path
    if not path or type(path[0]) is not str or path[0] not in path[1:]:
        return
    entry = path[0]
    holder = [entry[:1] + entry[1:]]  # a new str held by one list and one name, as the entry should be
    control = holder[0]
    if control is entry or sys.getrefcount(entry) != sys.getrefcount(control) + 1:  # + pythonfmu's
        return
    del path[0]
    ctypes.pythonapi.Py_DecRef(ctypes.py_object(entry))


class NoState(NamedTuple):
    """The internal states of an FMU that has none."""


class FmuSlave(Fmi2Slave):
    """Base of the project's FMU shells: values, set-rules, lazy outputs, state."""

    VARIABLES: tuple[Variable, ...] = ()
    STATE: type = NoState
    CONTINUOUS_STATES: tuple[ContinuousState, ...] = ()
    EVENT_INDICATORS: int = 0
    MODEL_EXCHANGE_FEEDTHROUGH: frozenset = frozenset()
    """The outputs whose declared dependencies on inputs (``depends_on``, the one ModelStructure of both
    interfaces) hold in Model Exchange only: in Co-Simulation they are functions of the states, and setting
    those inputs leaves them up to date (no recomputation)."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        tables = _class_tables(type(self))
        self.__dict__.update(tables.shared)  # the class's tables, shared by its instances (immutable)
        self.values: List[Any] = list(tables.start_values)
        self.model_exchange = False  # set by the FMI shim for an instance of Model Exchange
        self._set_feedthrough()
        self._consecutive: Dict[tuple, List[int]] = {}  # (first, end) -> the run of references, made once
        self.state = tables.start_state
        self.initialized = False
        self.model = None
        self.time = 0.0  # the time of Model Exchange (fmi2SetTime)
        self.modes: Tuple[int, ...] = ()  # the discrete states of Model Exchange, switched in event mode
        self._outputs_stale = True
        self._last_step = None  # (t, h) of the last doStep, for error messages
        self._pin_entry_namespace()
        self.set_real = self.set_values  # see set_real
        _new_slaves[threading.get_ident()] = weakref.ref(self)

    @property
    def vars(self) -> Dict[int, Any]:
        """pythonfmu's variable objects (``Real``, ``Integer``), registered at the first read.

        pythonfmu 0.7.0 reads them in its Python code only: ``to_xml`` (the
        model description it writes at the build) and the methods fmu_kit
        does not replace (``get_boolean``, ``set_string``, ...), which the FMI
        shim does not forward for an FMU without Boolean and String
        variables; neither pythonfmu's C++ layer nor the shim reads them.
        Each has a getter and a setter bound to its slave: registered at
        every fmi2Instantiate and fmi2Reset (a new slave), they were most of
        the cost of both.
        """
        registered = self.__dict__["_pythonfmu_vars"]
        if not self.__dict__["_pythonfmu_vars_registered"]:
            self.__dict__["_pythonfmu_vars_registered"] = True
            for vr, v in enumerate(self.VARIABLES):
                self.register_variable(self._pythonfmu_variable(vr, v))
        return registered

    @vars.setter
    def vars(self, mapping) -> None:
        """``Fmi2Slave.__init__``'s empty mapping, which the first read of :attr:`vars` fills."""
        self.__dict__["_pythonfmu_vars"] = mapping
        self.__dict__["_pythonfmu_vars_registered"] = False

    def _set_feedthrough(self) -> None:
        """The variables whose sets make the outputs stale, for the instance's interface.

        (``_feeds_outputs``: per variable, whether setting it changes outputs;
        ``_feeding_inputs``: the real inputs among them, :func:`_feedthrough`.)
        """
        self._feeds_outputs, self._feeding_inputs = self._feedthrough_tables[self.model_exchange]

    def _pin_entry_namespace(self) -> None:
        """Hold one reference to the globals of the pythonfmu entry module, never released.

        pythonfmu 0.7.0 releases a reference to the entry module's globals
        that it never took at every fmi2Instantiate; :func:`_after_find_class`
        takes one for it in the same call.  A reference taken here per slave
        object (one per fmi2Instantiate or fmi2Reset) keeps the count above
        the real number of holders whatever pythonfmu does, so the namespace
        is never freed early (a crash at the exit of an fmpy process when it
        was); it lives as long as the process, as it would anyway.  It costs
        no memory: the count is the only thing that grows.
        """
        module = sys.modules.get(type(self).__module__)
        if module is not None and type(self).__module__ != __name__:
            ctypes.pythonapi.Py_IncRef(ctypes.py_object(module.__dict__))

    # ---- to be provided by the FMU shell ---------------------------------
    def build_model(self) -> List[str]:
        raise NotImplementedError

    def start_states(self) -> None:
        raise NotImplementedError

    def compute_outputs(self) -> List[Any]:
        """Return the values of every output, in the order of the output variables."""
        raise NotImplementedError

    def advance(self, step: float) -> None:
        raise NotImplementedError

    def analytic_derivatives(self) -> Dict[Tuple[str, str], float]:
        """``{(output, input): d(output)/d(input)}`` at the current state and inputs, where the physics has it.

        Called with the outputs computed for the inputs set now (:meth:`current`
        reads them).  Only pairs the output's ``depends_on`` declares are used;
        every other declared pair is a central difference of
        :meth:`compute_outputs` (:mod:`fmu_kit.jacobian`).  In Model Exchange
        the pairs may also be ``(output or der(x), state)`` and ``(der(x),
        input)``.  None here.
        """
        return {}

    # ---- Model Exchange, to be provided by a shell with continuous states ----
    # The continuous states live in ``self.state`` as in Co-Simulation; in Model Exchange nothing is
    # integrated inside: every output and derivative is a function of the states, the inputs and the
    # discrete ``self.modes`` at that instant.
    def continuous_states(self) -> Sequence[float]:
        """The values of ``CONTINUOUS_STATES``, in their order (in Co-Simulation: their values now)."""
        return ()

    def state_with(self, states: Sequence[float]):
        """``self.state`` with the continuous states ``states`` (a STATE; fmi2SetContinuousStates)."""
        return self.state

    def state_derivatives(self, outputs: Sequence[float]) -> Sequence[float]:
        """The time derivatives of the continuous states, given ``outputs`` (compute_outputs's values now)."""
        return ()

    def event_indicators(self, outputs: Sequence[float]) -> Sequence[float]:
        """``EVENT_INDICATORS`` values; a mode changes only where one changes sign (a state event)."""
        return ()

    def select_modes(self) -> Tuple[int, ...]:
        """The discrete states for the continuous states and inputs now, given ``self.modes`` (() at the start)."""
        return ()

    # ---- helpers for the shells -----------------------------------------
    def value(self, name: str):
        """The current value of a variable, by name."""
        return self.values[self.vr[name]]

    def current(self, name: str):
        """An output's value for the inputs set now (computed if they changed)."""
        if self._outputs_stale:
            self._refresh_outputs()
        return self.values[self.vr[name]]

    def error(self, message: str) -> None:
        """Log an error; through the FMI shim the current call returns fmi2Error."""
        self.log(message, Fmi2Status.error)

    # ---- pythonfmu registration -----------------------------------------
    def _pythonfmu_variable(self, vr: int, v: Variable):
        kind = Integer if v.type == INTEGER else Real
        initial = {"exact": Fmi2Initial.exact, "calculated": Fmi2Initial.calculated}.get(v.initial)
        return kind(
            v.name,
            causality=Fmi2Causality[v.causality],
            variability=Fmi2Variability[v.variability],
            initial=initial,
            description=v.description,
            getter=lambda: self.values[vr],
            setter=lambda value: self.set_values([vr], [value]),
        )

    # ---- FMI calls ---------------------------------------------------------
    def enter_initialization_mode(self):
        self._outputs_stale = True

    def exit_initialization_mode(self):
        problems = self._ensure_model()
        if problems:
            for problem in problems:
                self.error(f"{self.instance_name}: {problem}")
            return
        try:
            self._start()
        except Exception as exc:  # never let pythonfmu turn this into fmi2Fatal
            self.error(f"{self.instance_name}: initialisation failed: {exc!r} for the parameters "
                       f"{self._parameters()}")
            return
        self.initialized = True
        self._outputs_stale = True
        if not self._refresh_outputs():  # the trial evaluation: the outputs of the start, logged if they fail
            self.initialized = False
            self._outputs_stale = True
            self.error(f"{self.instance_name}: initialisation failed: the outputs at the start are not finite "
                       f"for the parameters {self._parameters()}")

    def _start(self) -> None:
        """The internal states at the start, and in Model Exchange the modes they are in."""
        self.start_states()
        if self.model_exchange:
            self._start_modes()

    def _start_modes(self) -> None:
        """The modes the continuous states and inputs are in, chosen afresh."""
        self.modes = ()
        self.modes = tuple(self.select_modes())

    def _parameters(self) -> str:
        """The parameters, named with their values, for an error message."""
        return ", ".join(f"{v.name} = {self.values[i]!r}" for i, v in enumerate(self.VARIABLES)
                         if v.causality == PARAMETER)

    def do_step(self, current_time: float, step_size: float) -> bool:
        if not self.initialized:
            self.error(f"{self.instance_name}: doStep called before a successful initialisation")
            return False
        if not (_isfinite(step_size) and step_size > 0.0):
            self.error(f"{self.instance_name}: communication step size = {step_size!r} at t = "
                       f"{current_time!r} s; it must be a finite number > 0 s")
            return False
        if self._outputs_stale and not self._refresh_outputs():
            return False  # the outputs at the start of the step fail: logged with the inputs
        saved = self.state
        try:
            self.advance(step_size)
            failure = None if _isfinite(sum(self.state)) else self._non_finite_state()  # (the usual case inline)
        except Exception as exc:  # never let pythonfmu turn this into fmi2Fatal
            failure = f"exception {exc!r}"
        if failure is not None:
            self.state = saved
            self.error(f"{self.instance_name}: step from t = {current_time!r} s with h = {step_size!r} s "
                       f"failed ({failure}); the state is kept at t = {current_time!r} s")
            return False
        self._last_step = (current_time, step_size)
        self._outputs_stale = True
        return True

    def _non_finite_state(self) -> str | None:
        """``"name = value"`` of the first internal state that is not finite (None if all are)."""
        k = _first_non_finite(self.state)
        return None if k is None else f"{self.STATE._fields[k]} = {self.state[k]!r}"

    def get_real(self, vrs):
        """fmi2GetReal; an Integer variable's reference in it is an error (0 is returned for it).

        A run of consecutive references without an Integer variable (a master
        reading every Real output) is one slice of the values, the run's
        check made once; other references are checked in one set operation.
        """
        if self._outputs_stale:
            self._refresh_outputs()
        values = self.values
        if vrs and vrs[-1] - vrs[0] == len(vrs) - 1:  # perhaps consecutive (a master reading every output)
            first, end = vrs[0], vrs[0] + len(vrs)
            consecutive = self._consecutive.get((first, end))
            if consecutive is None and 0 <= first and end <= len(values):  # [] for a run holding an Integer
                consecutive = self._consecutive[(first, end)] = [] if any(self._integer[first:end]) else list(
                    range(first, end))
            if vrs == consecutive:  # a comparison in C, with the list made once
                if end > self._first_local:
                    self._refresh_locals()
                return values[first:end]
        if vrs and max(vrs) >= self._first_local:
            self._refresh_locals()
        if self._integer_refs.isdisjoint(vrs):
            try:
                return [values[vr] for vr in vrs]
            except IndexError:
                pass
        return self._typed_values(vrs, False)

    def _typed_values(self, vrs, integer: bool) -> list:
        """fmi2GetReal (``integer`` False) or fmi2GetInteger of ``vrs``: the values, 0 for each refused one.

        The first reference that names no variable, and the first of a
        variable of the other type, are logged as errors.
        """
        values, count, types = self.values, len(self.values), self._integer
        result = [values[vr] if vr < count and types[vr] == integer else 0 for vr in vrs]
        if any(vr >= count for vr in vrs):
            self._unknown_reference(vrs, "0 is returned for it")
        wrong = next((vr for vr in vrs if vr < count and types[vr] != integer), None)
        if wrong is not None:
            call, kind = ("fmi2GetInteger", "a Real") if integer else ("fmi2GetReal", "an Integer")
            self.error(f"{self.instance_name}: {call} of {self.VARIABLES[wrong].name}, {kind} variable; "
                       "0 is returned for it")
        return result

    def get_directional_derivative(self, vUnknown_ref, vKnown_ref, dvKnown) -> List[float] | None:
        """fmi2GetDirectionalDerivative (the FMI shim calls it): ``J dvKnown`` for the outputs ``vUnknown_ref``.

        ``J[i][j] = d(output i)/d(input j)`` at the current state and inputs
        (:mod:`fmu_kit.jacobian`).  None, with an error logged that names the
        reference or the value, if the call is refused; never a list with a
        value that is not finite.
        """
        call = f"{self.instance_name}: fmi2GetDirectionalDerivative"
        if not self.initialized:
            self.error(f"{call} before a successful fmi2ExitInitializationMode: the derivatives are those at "
                       "a communication point; refused")
            return None
        problem = self._derivative_request_problem(vUnknown_ref, vKnown_ref, dvKnown)
        if problem is not None:
            self.error(f"{call}: {problem}; refused")
            return None
        if self._outputs_stale and not self._refresh_outputs():
            self.error(f"{call}: the outputs for the inputs set now cannot be computed (the message before); "
                       "refused")
            return None
        try:
            if self.model_exchange:
                derivatives = self._model_exchange_derivative(vUnknown_ref, vKnown_ref, dvKnown)
            else:
                derivatives = directional_derivative(self.VARIABLES, self._direct_inputs, self._output_position,
                                                     self.analytic_derivatives, self._difference, vUnknown_ref,
                                                     vKnown_ref, dvKnown)
        except Exception as exc:  # never let pythonfmu or the shim see an exception
            self.error(f"{call}: computing the derivatives failed: {exc!r} for {self._conditions()}; refused")
            return None
        k = _first_non_finite(derivatives)
        if k is not None:
            self.error(f"{call}: the derivative of {self.VARIABLES[vUnknown_ref[k]].name} = {derivatives[k]!r} "
                       f"is not finite for {self._conditions()}; refused")
            return None
        return derivatives

    def _difference(self, vr: int, evaluate=None) -> List[float]:
        """The central difference in input ``vr`` of ``evaluate()`` (default: every output, compute_outputs).

        (:func:`fmu_kit.jacobian.central_difference`.)
        """
        try:
            return central_difference(evaluate or self.compute_outputs, self.values, vr,
                                      self.VARIABLES[vr].nominal or 1.0)
        finally:
            self._outputs_stale = True  # what compute_outputs keeps is that of the last difference

    def _derivative_request_problem(self, unknowns, knowns, seeds) -> str | None:
        """Why the references and seeds of fmi2GetDirectionalDerivative are refused (None if they are not)."""
        variables, count = self.VARIABLES, len(self.VARIABLES)
        extra = ((self._derivative_refs, "or the state derivatives"), (self._state_refs, "or the continuous states")
                 ) if self.model_exchange else (((), ""), ((), ""))
        for (role, refs, causality), (also, more) in zip((("unknown", unknowns, OUTPUT), ("known", knowns, INPUT)),
                                                          extra):
            for vr in refs:
                if not 0 <= vr < count:
                    return (f"{role} value reference {vr} names no variable of this FMU (its value references "
                            f"are 0 to {count - 1})")
                v = variables[vr]
                if (v.causality != causality or v.type == INTEGER) and vr not in also:
                    kind = f"an Integer {v.causality}" if v.type == INTEGER else article(v.causality)
                    return (f"{role} value reference {vr} is {v.name}, {kind}: the {role}s are the Real "
                            f"{causality}s" + (f" {more}" if more else ""))
        for vr, seed in zip(knowns, seeds):
            if not _finite(seed):
                return f"dvKnown = {seed!r} for {variables[vr].name} is not a finite number"
        return None

    def _unknown_reference(self, vrs, consequence: str) -> None:
        """Log the error of the first value reference in ``vrs`` that names no variable."""
        unknown = next(vr for vr in vrs if not 0 <= vr < len(self.values))
        self.error(f"{self.instance_name}: value reference {unknown} names no variable of this FMU "
                   f"(its value references are 0 to {len(self.values) - 1}); {consequence}")

    def get_integer(self, vrs):
        """fmi2GetInteger; a Real variable's reference in it is an error (0 is returned for it)."""
        if self._outputs_stale:
            self._refresh_outputs()
        if self._real_refs.isdisjoint(vrs):
            values = self.values
            try:
                return [values[vr] for vr in vrs]
            except IndexError:
                pass
        return self._typed_values(vrs, True)

    def _shim_tables(self) -> Tuple[bytes, bytes, bytes] | None:
        """What the FMI shim's fast paths read, asked once per slave (``fmu_build/shim/fmi2_shim.c``, "Fast paths").

        Per value reference a byte of flags: :data:`SHIM_GET_REAL` where
        :meth:`get_real` returns the stored value (a Real variable that is no
        local), :data:`SHIM_GET_INTEGER` where :meth:`get_integer` does (an
        Integer variable), :data:`SHIM_SET_REAL` where :meth:`set_values`'
        fast path stores the value when it lies within the range (a real
        input whose bounds are doubles exactly), :data:`SHIM_FEEDS_CO_SIMULATION`
        and :data:`SHIM_FEEDS_MODEL_EXCHANGE` where storing it makes the
        outputs stale in that interface; then the low and the high
        bounds of that fast path as doubles (native byte order).  None when
        the class replaces one of those methods: the shim then calls them.
        Made once per class (:func:`_class_tables`).
        """
        return _class_tables(type(self)).shim

    def _real_variable(self, vr: int) -> bool:
        """Whether ``vr`` names a Real variable (an unknown reference names none: get and set report it)."""
        return vr < len(self._integer) and not self._integer[vr]

    def set_real(self, vrs, values):
        """pythonfmu's fmi2SetReal: :meth:`set_values`.

        ``__init__`` binds the name on the instance straight to ``set_values``
        (a shell's override included): pythonfmu and the shim look the method
        up on the instance, so each set saves a Python call.
        """
        self.set_values(vrs, values)

    def set_integer(self, vrs, values):
        """fmi2SetInteger; a Real variable's reference in it is an error (no value of the call is stored)."""
        if self._real_refs.isdisjoint(vrs):
            self.set_values(vrs, values)
            return
        others = []
        for vr, value in zip(vrs, values):
            if self._real_variable(vr):
                self.error(f"{self.instance_name}: fmi2SetInteger of {self.VARIABLES[vr].name}, a Real "
                           f"variable; the value {value!r} is refused")
            else:
                others.append((vr, value))
        self._set_checked([vr for vr, _ in others], [value for _, value in others], True, len(vrs))

    def set_values(self, vrs, values) -> None:
        """Store input and parameter values, all or none; refuse what FMI or the physics forbids.

        The usual case, real inputs within their declared ranges, is checked
        in one loop that compares each value with its range (which refuses
        NaN and +-inf too) and stored in a second; at the first value that
        fails, :meth:`_set_checked` takes the whole call again one value at a
        time, and stores nothing if it refuses any value.
        """
        store, low, high = self.values, self._low, self._high
        try:
            for vr, value in zip(vrs, values):
                if not low[vr] <= value <= high[vr]:
                    break
            else:
                for vr, value in zip(vrs, values):
                    store[vr] = value
                if not self._outputs_stale and not self._feeding_inputs.isdisjoint(vrs):
                    self._outputs_stale = True  # an input without direct feedthrough changes no output
                return
        except IndexError:  # a value reference that names no variable: reported below
            pass
        self._set_checked(vrs, values)

    def _set_checked(self, vrs, values, refused: bool = False, count: int | None = None) -> None:
        """:meth:`set_values` one value at a time: every refusal logged, then all values stored or none.

        ``refused``: the caller has refused a value of the call already (and
        logged why), so nothing is stored; ``count``: the number of values of
        the whole call (``len(vrs)`` by default).
        """
        variables, store = self.VARIABLES, self.values
        accepted = []
        for vr, value in zip(vrs, values):
            if not 0 <= vr < len(store):
                self._unknown_reference([vr], f"the value {value!r} is refused")
                refused = True
                continue
            v = variables[vr]
            if self._input[vr]:
                pass
            elif self._parameter[vr]:
                if self.initialized:
                    self.error(f"{self.instance_name}: parameter {v.name} is fixed after "
                               f"initialisation; refused the value {value!r}")
                    refused = True
                    continue
            else:
                self.error(f"{self.instance_name}: {v.name} is {article(v.causality)} variable and cannot be set "
                           f"(refused the value {value!r})")
                refused = True
                continue
            problem = number_problem(value, v.type == INTEGER)
            if problem is None and self._input[vr]:
                rule = range_rule(v, value)
                problem = None if rule is None else f"is refused: {rule}"
            if problem is not None:
                self.error(f"{self.instance_name}: {v.causality} {v.name} = {value!r} {problem}; "
                           f"keeping {store[vr]!r}")
                refused = True
                continue
            accepted.append((vr, int(value) if v.type == INTEGER else value))
        if refused:
            count = len(vrs) if count is None else count
            if count > 1:
                self.error(f"{self.instance_name}: none of the {count} values of the call is stored "
                           "(a call sets all its values or none)")
            return
        for vr, value in accepted:
            store[vr] = value
            if self._parameter[vr]:
                self.model = None
            if self._feeds_outputs[vr]:
                self._outputs_stale = True  # an input without direct feedthrough changes no output

    # ---- Model Exchange (the FMI shim calls these directly) -------------------
    def _begin_model_exchange(self) -> None:
        """This instance is one of Model Exchange (the shim says so right after fmi2Instantiate, fmi2Reset)."""
        self.model_exchange = True
        self._set_feedthrough()
        self._outputs_stale = True

    def me_sizes(self) -> Tuple[int, int]:
        """The number of continuous states and of event indicators."""
        return len(self.CONTINUOUS_STATES), self.EVENT_INDICATORS

    def me_set_time(self, time: float) -> None:
        """fmi2SetTime: the outputs and derivatives do not depend on time itself, so nothing is recomputed."""
        if not _finite(time):
            self.error(f"{self.instance_name}: fmi2SetTime: time = {time!r} s is not a finite number; the time "
                       f"stays {self.time!r} s")
            return
        self.time = time

    def me_set_continuous_states(self, states: Sequence[float]) -> None:
        """fmi2SetContinuousStates: all of them or, if one is not a finite number, none."""
        k = _first_non_finite(states)
        if k is not None:
            self.error(f"{self.instance_name}: fmi2SetContinuousStates: {self.CONTINUOUS_STATES[k].variable} = "
                       f"{states[k]!r} is not a finite number; the states are kept")
            return
        try:
            self.state = self.state_with(states)
        except Exception as exc:  # never let the shim see an exception
            self.error(f"{self.instance_name}: fmi2SetContinuousStates failed: {exc!r}; the states are kept")
            return
        self._outputs_stale = True

    def me_get_continuous_states(self) -> List[float] | None:
        """fmi2GetContinuousStates (at the start of initialisation: those the parameters give)."""
        if self._outputs_stale and not self._refresh_outputs():
            return None
        return [float(x) for x in self.continuous_states()]

    def me_get_nominals(self) -> List[float]:
        """fmi2GetNominalsOfContinuousStates: the declared nominal of each state."""
        return [state.nominal for state in self.CONTINUOUS_STATES]

    def me_get_derivatives(self) -> List[float] | None:
        """fmi2GetDerivatives at the time, states and inputs set now; None (error logged) if they fail."""
        return self._model_exchange_values("fmi2GetDerivatives", self.state_derivatives,
                                           self._derivative_names)

    def me_get_event_indicators(self) -> List[float] | None:
        """fmi2GetEventIndicators at the time, states and inputs set now; None (error logged) if they fail."""
        return self._model_exchange_values("fmi2GetEventIndicators", self.event_indicators,
                                           self._indicator_names)

    def _model_exchange_values(self, call: str, function, names: List[str]) -> List[float] | None:
        """``function(outputs)`` for the outputs now, checked finite; None with an error naming the failure."""
        if self._outputs_stale and not self._refresh_outputs():
            self.error(f"{self.instance_name}: {call}: the outputs for the states and inputs set now cannot be "
                       "computed (the message before); refused")
            return None
        if self.model is None:
            self.error(f"{self.instance_name}: {call}: the parameters are not valid (see "
                       "fmi2ExitInitializationMode); refused")
            return None
        try:
            values = [float(x) for x in function(self._current_outputs())]
        except Exception as exc:  # never let the shim see an exception
            self.error(f"{self.instance_name}: {call} failed: {exc!r} for {self._conditions()}; refused")
            return None
        k = _first_non_finite(values)
        if k is not None:
            self.error(f"{self.instance_name}: {call}: {names[k]} = {values[k]!r} is not finite for "
                       f"{self._conditions()}; refused")
            return None
        return values

    def _current_outputs(self) -> List[Any]:
        """The stored outputs, in the order of compute_outputs."""
        if self._output_slice is not None:
            return self.values[self._output_slice]
        return [self.values[vr] for vr in self._output_refs]

    def me_enter_event_mode(self) -> None:
        """fmi2EnterEventMode: nothing to prepare (the modes switch in fmi2NewDiscreteStates)."""

    def me_new_discrete_states(self) -> Tuple[bool, bool, bool, bool, bool, float] | None:
        """fmi2NewDiscreteStates: the modes for the states now; one pass settles them (no time events)."""
        if self._outputs_stale and not self._refresh_outputs():
            return None
        try:
            modes = tuple(self.select_modes())
        except Exception as exc:  # never let the shim see an exception
            self.error(f"{self.instance_name}: fmi2NewDiscreteStates failed: {exc!r} for {self._conditions()}")
            return None
        if modes != self.modes:
            self.modes = modes
            self._outputs_stale = True
        return False, False, False, False, False, 0.0

    def me_enter_continuous_time_mode(self) -> None:
        """fmi2EnterContinuousTimeMode: nothing to do."""

    def me_completed_integrator_step(self) -> Tuple[bool, bool]:
        """fmi2CompletedIntegratorStep: never an event at a step (the model has state events only)."""
        return False, False

    def _refresh_locals(self) -> None:
        """Store the continuous states that are local variables and the derivatives, for fmi2GetReal."""
        if self.model is None:
            return
        values = self.values
        derivatives = self._model_exchange_values("fmi2GetReal", self.state_derivatives,
                                                  self._derivative_names)
        if derivatives is None:
            return
        for vr, x in zip(self._state_refs, self.continuous_states()):
            values[vr] = x
        for vr, x in zip(self._derivative_refs, derivatives):
            values[vr] = x

    def _state_difference(self, position: int) -> List[float]:
        """Every output's and derivative's central difference in continuous state ``position``."""
        states = list(self.continuous_states())
        saved, value = self.state, states[position]
        h = difference_step(value, self.CONTINUOUS_STATES[position].nominal)
        up, down = value + h, value - h
        try:
            states[position] = up
            self.state = self.state_with(states)
            above = self._evaluation()
            states[position] = down
            self.state = self.state_with(states)
            below = self._evaluation()
        finally:
            self.state = saved
            self._outputs_stale = True
        width = up - down
        return [(a - b) / width for a, b in zip(above, below)]

    def _evaluation(self) -> List[float]:
        """The outputs, then the state derivatives, for the states and inputs as they are."""
        outputs = list(self.compute_outputs())
        return outputs + list(self.state_derivatives(outputs))

    def _model_exchange_derivative(self, unknowns, knowns, seeds) -> List[float]:
        """``J seeds`` of Model Exchange: unknowns outputs or derivatives, knowns inputs or states.

        Analytic where the shell has the pair (:meth:`analytic_derivatives`,
        which in Model Exchange may also name states and derivatives), 0
        where an output declares no dependency on an input, otherwise central
        differences of the outputs and derivatives together (one per known).
        """
        names = [v.name for v in self.VARIABLES]
        state_position = {vr: k for k, vr in enumerate(self._state_refs)}
        place = dict(self._output_position)
        place.update({vr: len(self._output_refs) + k for k, vr in enumerate(self._derivative_refs)})
        active = [(vr, seed) for vr, seed in zip(knowns, seeds) if seed != 0.0]
        analytic = self.analytic_derivatives() if active else {}
        result = [0.0] * len(unknowns)
        for known, seed in active:
            column = None
            for i, u in enumerate(unknowns):
                if known not in state_position and u in self._output_position and known not in self._direct_inputs[u]:
                    continue
                value = analytic.get((names[u], names[known]))
                if value is None:
                    if column is None:
                        column = (self._state_difference(state_position[known]) if known in state_position
                                  else self._difference(known, self._evaluation))
                    value = column[place[u]]
                result[i] += value * seed
        return result

    # ---- outputs -----------------------------------------------------------
    def _ensure_model(self) -> List[str]:
        if self.model is not None:
            return []
        problems = [f"parameter {v.name} = {value!r} is out of range: {rule}"
                    for v, value, is_parameter in zip(self.VARIABLES, self.values, self._parameter)
                    if is_parameter and (rule := range_rule(v, value)) is not None]
        if problems:
            return problems
        try:
            return self.build_model()
        except Exception as exc:  # never let pythonfmu turn this into fmi2Fatal
            self.model = None
            return [f"the parameters could not be used: {exc!r}"]

    def _refresh_outputs(self) -> bool:
        """Compute, check and store the outputs for the inputs set now; False (error logged) if they fail.

        One method for the usual path (each Python call costs about 0.1 us, and
        this runs once per instance and step).
        """
        self._outputs_stale = False
        if self.model is None and self._ensure_model():
            return True  # parameters invalid: exitInitializationMode reports them
        if not self.initialized:
            try:
                self._start()
            except Exception:
                return True
        try:
            outputs = self.compute_outputs()
        except Exception as exc:  # never let pythonfmu turn this into fmi2Fatal
            failure = f"computing the outputs failed: {exc!r}"
        else:
            k = None if _isfinite(sum(outputs)) else _first_non_finite(outputs)  # (the usual case inline)
            if k is None:
                if self._output_slice is not None:
                    self.values[self._output_slice] = outputs
                else:
                    store = self.values
                    for vr, value in zip(self._output_refs, outputs):
                        store[vr] = value
                return True
            failure = f"output {self.VARIABLES[self._output_refs[k]].name} = {outputs[k]!r} is not finite"
        self.error(f"{self.instance_name}: {failure} for {self._conditions()}; the last finite outputs are kept")
        return False

    def _conditions(self) -> str:
        """The inputs and internal states, named with their values, for an error message."""
        inputs = ", ".join(f"{v.name} = {self.values[i]!r}" for i, v in enumerate(self.VARIABLES)
                           if v.causality == INPUT)
        states = ", ".join(f"{name} = {value!r}" for name, value in zip(self.STATE._fields, self.state))
        text = f"the inputs {inputs}" + (f" and the internal states {states}" if states else "")
        if self._last_step is not None:
            text += f", after the step from t = {self._last_step[0]!r} s with h = {self._last_step[1]!r} s"
        return text

    # ---- FMU state -----------------------------------------------------------
    def _state_tag(self) -> str:
        """Which FMU a state belongs to: the model and its number of variables."""
        return f"{type(self).__name__}/{len(self.VARIABLES)}"

    def _get_fmu_state(self) -> Dict[str, Any]:
        return {"fmu": self._state_tag(), "values": list(self.values), "initialized": self.initialized,
                "states": self.state._asdict(), "modes": list(self.modes)}

    def _state_problem(self, state) -> str | None:
        """Why ``state`` is not a state of this FMU (None if it is one)."""
        if isinstance(state, dict) and set(state) == {"refused"}:
            return str(state["refused"])
        if not isinstance(state, dict) or set(state) != {"fmu", "values", "initialized", "states", "modes"}:
            return "it is not an FMU state of this project's FMUs"
        if state["fmu"] != self._state_tag():
            return f"it is a state of {state['fmu']!r}, not of {self._state_tag()!r}"
        values, states = state["values"], state["states"]
        if not isinstance(values, list) or len(values) != len(self.VARIABLES):
            return "its values do not match the variables"
        for v, value, is_input in zip(self.VARIABLES, values, self._input):
            problem = stored_number_problem(value, v.type == INTEGER)
            if problem is None and is_input:
                rule = range_rule(v, value)
                problem = None if rule is None else f"is out of range: {rule}"
            if problem is not None:
                return f"{v.causality} {v.name} = {value!r} {problem}"
        if not isinstance(states, dict) or set(states) != set(self.STATE._fields):
            return "its internal states do not match this FMU's"
        for name, value in states.items():
            problem = stored_number_problem(value, self._state_integer[name])
            if problem is not None:
                return f"internal state {name} = {value!r} {problem}"
        if type(state["initialized"]) is not bool:
            return f"initialized = {state['initialized']!r} is not a boolean"
        modes = state["modes"]
        if not isinstance(modes, list) or any(stored_number_problem(mode, True) for mode in modes):
            return f"its modes {modes!r} are not a list of integers"
        return None

    @staticmethod
    def _fmu_state_from_bytes(data) -> Dict[str, Any]:
        """fmi2DeSerializeFMUstate (pythonfmu calls it on the class, with no instance to log).

        Bytes that are no JSON state give a placeholder that fmi2SetFMUstate
        refuses with fmi2Error and the reason, as it refuses a state of
        another FMU; pythonfmu would turn the exception into fmi2Fatal.
        """
        try:
            return json.loads(bytes(data).decode("utf-8"))
        except Exception as exc:
            return {"refused": f"the serialized bytes are not an FMU state ({exc!r})"}

    def _set_fmu_state(self, state: Dict[str, Any]):
        problem = self._state_problem(state)
        if problem is not None:
            self.error(f"{self.instance_name}: fmi2SetFMUstate refused: {problem}; the instance is unchanged")
            return
        old = (self.values, self.initialized, self.state)
        # a whole number of a Real variable or field as the float the physics computes with
        values = [value if self._integer[vr] else float(value) for vr, value in enumerate(state["values"])]
        if any(values[vr] != self.values[vr] for vr, is_parameter in enumerate(self._parameter)
               if is_parameter):
            self.model = None  # a state from an instance with other parameters
        self.values = values
        self.initialized = state["initialized"]
        problems = self._ensure_model()
        if problems and self.initialized:  # an initialised state with parameters out of range
            self.values, self.initialized = old[0], old[1]
            self.model = None
            self._ensure_model()
            self.state = old[2]
            self.error(f"{self.instance_name}: fmi2SetFMUstate refused: {problems[0]}; the instance is unchanged")
            return
        self.state = self.STATE(**{name: value if self._state_integer[name] else float(value)
                                   for name, value in state["states"].items()})
        self.modes = tuple(state["modes"])
        if self.model_exchange and self.initialized and not self.modes:
            try:  # a state of a Co-Simulation instance carries none: those of its states
                self._start_modes()
            except Exception as exc:  # never let pythonfmu turn this into fmi2Fatal
                self.error(f"{self.instance_name}: fmi2SetFMUstate: the modes of the state cannot be chosen "
                           f"({exc!r})")
        self._last_step = None
        self._outputs_stale = True


class _ClassTables(NamedTuple):
    """What :class:`FmuSlave` derives from a shell class's declarations alone, made once per class."""

    shared: Dict[str, Any]
    """Attributes every instance binds to the same immutable objects (its ``__init__`` copies them in)."""
    start_values: Tuple[Any, ...]
    """Each variable's value in a fresh instance: its start, 0 of its type for an output."""
    start_state: Any
    """The internal states of a fresh instance: the STATE's defaults, 0.0 where it has none."""
    shim: Tuple[bytes, bytes, bytes] | None
    """:meth:`FmuSlave._shim_tables`."""


def _class_tables(kind: type) -> _ClassTables:
    """The :class:`_ClassTables` of the shell class ``kind``, kept in the class itself.

    A class's VARIABLES, STATE, CONTINUOUS_STATES, EVENT_INDICATORS and
    MODEL_EXCHANGE_FEEDTHROUGH are fixed, so every fmi2Instantiate and
    fmi2Reset (a new slave) of one FMU shares them.  They live as long as the
    class (in an FMU: the entry module's, made once per process), so new
    instances add nothing to memory.  (Two threads making a class's first
    instances at once may each make them: equal tables, the class keeps one.)
    """
    tables = kind.__dict__.get("_fmu_kit_class_tables")
    if tables is None:
        tables = _make_class_tables(kind)
        kind._fmu_kit_class_tables = tables
    return tables


def _make_class_tables(kind: type) -> _ClassTables:
    """The :class:`_ClassTables` of ``kind``, from its declarations (what :func:`_class_tables` keeps)."""
    variables = kind.VARIABLES
    vr = {v.name: i for i, v in enumerate(variables)}
    integer = tuple(v.type == INTEGER for v in variables)
    low, high = [], []  # set_values' fast path: a real input's declared range (the finite doubles where none
    for v in variables:  # is declared, so NaN and +-inf fail); no value passes for the other variables
        real_input = v.causality == INPUT and v.type != INTEGER
        bounds = (-_LARGEST if v.minimum is None else v.minimum,
                  _LARGEST if v.maximum is None else v.maximum) if real_input else _NEVER
        low.append(bounds[0])
        high.append(bounds[1])
    output_refs = tuple(i for i, v in enumerate(variables) if v.causality == OUTPUT)
    first = output_refs[0] if output_refs else 0
    contiguous = output_refs == tuple(range(first, first + len(output_refs)))
    first_local = next((i for i, v in enumerate(variables) if v.causality == LOCAL), len(variables))
    feedthrough = (_feedthrough(kind, False), _feedthrough(kind, True))
    shared = {
        "vr": MappingProxyType(vr),
        "_parameter": tuple(v.causality == PARAMETER for v in variables),
        "_input": tuple(v.causality == INPUT for v in variables),
        "_integer": integer,
        "_real_refs": frozenset(i for i, is_integer in enumerate(integer) if not is_integer),
        "_integer_refs": frozenset(i for i, is_integer in enumerate(integer) if is_integer),
        "_feedthrough_tables": tuple(
            (feeds, frozenset(i for i, (v, feeding) in enumerate(zip(variables, feeds))
                              if feeding and v.causality == INPUT and v.type != INTEGER))
            for feeds in feedthrough),
        "_low": tuple(low),
        "_high": tuple(high),
        "_state_integer": MappingProxyType({name: hint is int
                                            for name, hint in typing.get_type_hints(kind.STATE).items()}),
        "_output_refs": output_refs,
        "_output_slice": slice(first, first + len(output_refs)) if contiguous else None,
        "_output_position": MappingProxyType({i: k for k, i in enumerate(output_refs)}),  # in compute_outputs
        "_direct_inputs": tuple(frozenset(vr[name] for name in v.depends_on) for v in variables),
        "_state_refs": tuple(vr[c.variable] for c in kind.CONTINUOUS_STATES),
        "_derivative_refs": tuple(vr[c.derivative] for c in kind.CONTINUOUS_STATES),
        "_derivative_names": tuple(c.derivative for c in kind.CONTINUOUS_STATES),  # for messages
        "_indicator_names": tuple(f"event indicator {k}" for k in range(kind.EVENT_INDICATORS)),
        "_first_local": first_local,
    }
    defaults = kind.STATE._field_defaults
    return _ClassTables(
        shared=shared,
        start_values=tuple(v.start if v.causality != OUTPUT else type_zero(v) for v in variables),
        start_state=kind.STATE._make(defaults.get(name, 0.0) for name in kind.STATE._fields),  # 0 where none
        shim=_fast_path_tables(kind, integer, low, high, first_local, feedthrough))


def _feedthrough(kind: type, model_exchange: bool) -> Tuple[bool, ...]:
    """Per variable, whether setting it changes outputs in the interface: a parameter, or an input an output
    depends on directly (:data:`FmuSlave.MODEL_EXCHANGE_FEEDTHROUGH` aside in Co-Simulation)."""
    feeding = {name for v in kind.VARIABLES if model_exchange or v.name not in kind.MODEL_EXCHANGE_FEEDTHROUGH
               for name in v.depends_on}
    return tuple(v.name in feeding or v.causality == PARAMETER for v in kind.VARIABLES)


def _fast_path_tables(kind: type, integer, low, high, first_local: int,
                      feedthrough) -> Tuple[bytes, bytes, bytes] | None:
    """:meth:`FmuSlave._shim_tables` of the class ``kind``, from its tables (:func:`_make_class_tables`)."""
    if (kind.get_real is not FmuSlave.get_real or kind.get_integer is not FmuSlave.get_integer
            or kind.set_values is not FmuSlave.set_values):
        return None
    flags = bytearray(len(integer))
    feeds = zip(*feedthrough)
    for vr, (is_integer, vr_low, vr_high, (co_simulation, model_exchange)) in enumerate(zip(integer, low, high,
                                                                                            feeds)):
        if is_integer:
            flags[vr] |= SHIM_GET_INTEGER
        elif vr < first_local:
            flags[vr] |= SHIM_GET_REAL
        if vr_low <= vr_high and float(vr_low) == vr_low and float(vr_high) == vr_high:  # a real input, bounds
            flags[vr] |= (SHIM_SET_REAL | (SHIM_FEEDS_CO_SIMULATION if co_simulation else 0)  # as doubles
                          | (SHIM_FEEDS_MODEL_EXCHANGE if model_exchange else 0))
    return bytes(flags), array.array("d", low).tobytes(), array.array("d", high).tobytes()


def article(causality: str) -> str:
    """``an input``, ``an output``, ``a parameter``: a causality for a message."""
    return f"{'an' if causality[0] in 'aeiou' else 'a'} {causality}"


def type_zero(variable: Variable):
    """0 of the variable's type: the value of an output before it is first computed."""
    return 0 if variable.type == INTEGER else 0.0

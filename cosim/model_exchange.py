"""Model Exchange: an SSP system of FMI 2.0 Model Exchange FMUs integrated as one ODE by a stiff solver.

Every instance of the SSP system is instantiated in its Model Exchange
interface (the binary and model identifier that also serve co-simulation),
and the continuous states of all of them -- in instance order, each FMU's in
the order of its ``ModelStructure/Derivatives`` -- form one state vector
``x``.  The right-hand side at ``(t, x)`` sets the time and the states of
every instance (``fmi2SetTime``, ``fmi2SetContinuousStates``), carries out
the exchange of :mod:`cosim.schedule` with the co-simulation master's
readers and setters (an output is read only after the inputs it depends on
directly are set; in Model Exchange the declared dependencies name states
too, which :func:`cosim.host.declared_feedthrough` leaves out) and reads
every instance's derivatives (``fmi2GetDerivatives``).  The last point
evaluated is kept: the event indicators, the Jacobian and the record at the
same point cost no second exchange.  The system's wiring is the SSP file's,
so the file decides which signals are coupled: nothing integrates inside an
FMU, and signals that only a co-simulation step needs are better left out of
the file.

**Solver.**  scipy's BDF (:class:`scipy.integrate.BDF`, variable order 1 to
5 with a Newton iteration on a user Jacobian; ``method="Radau"`` takes its
Radau IIA of order 5), stepped here one step at a time.  Not fmpy's bundled
CVODE: :class:`fmpy.sundials.CVodeSolver` takes no Jacobian (its dense
linear solver forms difference quotients, one right-hand side per state and
Jacobian), gives no dense output and counts nothing; scipy's solvers take a
Jacobian function, give each step's dense output and count their
evaluations.  Stepped here rather than through ``solve_ivp`` so that the FMI
event rules are kept in one place: an event indicator's domains are
``z > 0`` and ``z <= 0``, the event is at the first point found in the new
domain, ``fmi2CompletedIntegratorStep`` follows each accepted step, and the
solver restarts after every event.  ``rtol`` is the solver's relative
tolerance (default 1e-4); the absolute tolerance of each state is ``rtol``
times its nominal value (``fmi2GetNominalsOfContinuousStates``, read again
after each event), as fmpy's CVODE sets it.

**Jacobian.**  From every instance's directional derivatives
(``fmi2GetDirectionalDerivative``, one unit seed per known) with respect to
its states and its connected inputs, of its derivatives and of its outputs
that feed a connection, chained through the connections in the schedule's
order (:func:`chain_jacobian`): ``d der_i/dx = d der_i/d x_i + d der_i/d u_i
du_i/dx``, each connected input's ``du/dx`` the ``dy/dx`` of its source,
``dy/dx = dy/d x_j + dy/d u_j du_j/dx`` with the inputs of the source set in
earlier levels.

**Events.**  *State events*: every instance's event indicators are
evaluated at the end of each accepted step; where one changed domain the
earliest crossing is located on the step's dense output (Illinois, to
:data:`EVENT_TOLERANCE`), the state is set there, every instance enters
event mode and ``fmi2NewDiscreteStates`` is called on all of them, with the
exchange between rounds, until none needs another round and the exchange
changes no input (:data:`EVENT_ROUNDS` at most); then continuous-time mode,
the states and nominals read again and the solver restarted.  *Time events*:
the input signals' breakpoints (``breakpoints``: the times of their steps
and kinks) and the earliest ``nextEventTime`` of the instances end the
solver's interval and are events there.  Up to a breakpoint the signals are
evaluated at most at the last double before it, so that a step is the
signal's left value until the event and its right value from there on.
``fmi2CompletedIntegratorStep`` is called only on instances that do not
declare ``completedIntegratorStepNotNeeded``; one that asks for an event gets
it at the step's end.

**Record.**  The same columns as :class:`cosim.master.Master` at the same
times: ``step`` is the communication step a co-simulation run would take
and ``output_interval`` a whole number of them; each record time's state is
the dense output of the step it falls in, the system is evaluated there and
its outputs read.  A record time at an event is taken after the event.
:attr:`ModelExchange.statistics` counts what the last run cost.
"""

from __future__ import annotations

import bisect
import ctypes
import math
from dataclasses import dataclass
from typing import Callable, Iterable, NamedTuple, Sequence

import numpy as np
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2True

from .host import FmuInstance
from .master import FMI2_WARNING, CosimulationError, FmuSystem, c_function, failed_call, guarded_call
from .results import Result
from .schedule import Schedule, communication_steps, record_every

SOLVERS = ("BDF", "Radau")
"""The stiff solvers of scipy a run may take, by name."""
DEFAULT_RTOL = 1e-4
"""The solver's relative tolerance unless one is given."""
EVENT_TOLERANCE = 1e-10
"""A state event is located to this many seconds per second of time (at least this many seconds)."""
EVENT_ROUNDS = 100
"""The rounds of fmi2NewDiscreteStates at one event before the run is refused."""
REPEATED_EVENTS = 100
"""The events at one instant (to the event tolerance) before the run is refused as chattering."""


@dataclass
class Statistics:
    """What a run cost, counted over the whole run."""

    steps: int = 0
    """Accepted solver steps."""
    rhs_evaluations: int = 0
    """Right-hand sides the solver asked for."""
    jacobian_evaluations: int = 0
    """Jacobians assembled from the directional derivatives."""
    lu_decompositions: int = 0
    """LU decompositions of the solver's iteration matrix."""
    evaluations: int = 0
    """Points (t, x) at which the system was evaluated (the exchange carried out): the solver's, the event
    location's and the record's."""
    state_events: int = 0
    """Events of an event indicator's change of domain, or asked for by fmi2CompletedIntegratorStep."""
    time_events: int = 0
    """Events at an input breakpoint or an instance's next event time."""


class Partials(NamedTuple):
    """The partial derivatives of one instance at a point, the blocks of its directional derivatives.

    ``x`` its states, ``u`` its connected inputs, ``y`` its outputs that feed
    a connection, ``der`` its state derivatives.
    """

    offset: int
    """Where the instance's states start in the system's state vector."""
    inputs: tuple[str, ...]
    """The connected inputs u, in the columns' order."""
    outputs: tuple[str, ...]
    """The outputs y that feed connections, in the rows' order."""
    dder_dx: np.ndarray
    """d der/dx, (states x states)."""
    dder_du: np.ndarray
    """d der/du, (states x inputs)."""
    dy_dx: np.ndarray
    """dy/dx, (outputs x states)."""
    dy_du: np.ndarray
    """dy/du, (outputs x inputs): non-zero only where an output depends on an input directly."""


def chain_jacobian(schedule: Schedule, partials: dict[str, Partials], size: int) -> np.ndarray:
    """The Jacobian ``d der/dx`` (``size`` x ``size``) of the system whose exchange is ``schedule``.

    Level by level, as the exchange runs: every output a level reads gets
    ``dy/dx = dy/d x_j + dy/d u_j du_j/dx`` from the ``du/dx`` of its
    instance's inputs set in earlier levels (0 for an input no connection
    sets), then each input the level sets takes its source's ``dy/dx``.
    Then ``d der_i/dx = d der_i/d x_i + d der_i/d u_i du_i/dx``.
    """
    du_dx: dict[tuple[str, str], np.ndarray] = {}

    def input_rows(name: str) -> np.ndarray:
        p = partials[name]
        rows = np.zeros((len(p.inputs), size))
        for k, variable in enumerate(p.inputs):
            if (name, variable) in du_dx:
                rows[k] = du_dx[(name, variable)]
        return rows

    for level in schedule.levels:
        read: dict[tuple[str, str], np.ndarray] = {}
        for wiring in level.sets:
            for source in wiring.sources:
                if source not in read:
                    name, output = source
                    p = partials[name]
                    k = p.outputs.index(output)
                    row = p.dy_du[k] @ input_rows(name)
                    row[p.offset:p.offset + p.dy_dx.shape[1]] += p.dy_dx[k]
                    read[source] = row
        for wiring in level.sets:
            for variable, source in zip(wiring.inputs, wiring.sources):
                du_dx[(wiring.target, variable)] = read[source]
    jacobian = np.zeros((size, size))
    for name, p in partials.items():
        states = slice(p.offset, p.offset + p.dder_dx.shape[0])
        jacobian[states, states] += p.dder_dx
        jacobian[states] += p.dder_du @ input_rows(name)
    return jacobian


def breakpoint_times(times: Iterable[float]) -> list[float]:
    """Breakpoints of input signals, sorted and each once; ValueError naming a time that is not finite."""
    checked = set()
    for time in times:
        value = float(time)
        if not math.isfinite(value):
            raise ValueError(f"input breakpoint {time!r} s: a breakpoint is a finite time")
        checked.add(value)
    return sorted(checked)


def _pointer(buffer, offset: int):
    """A ``double *`` to element ``offset`` of the ctypes array ``buffer``."""
    return ctypes.cast(ctypes.addressof(buffer) + ctypes.sizeof(ctypes.c_double) * offset,
                       ctypes.POINTER(ctypes.c_double))


class _Model:
    """One instance's continuous part: its states' place in the system's vectors and its FMI calls."""

    def __init__(self, instance: FmuInstance, offset: int, indicator_offset: int, buffers: tuple,
                 inputs: Sequence[str], outputs: Sequence[str]):
        md = instance.fmu.model_description
        self.instance = instance
        self.derivatives = [unknown.variable.name for unknown in md.derivatives]
        self.states = [unknown.variable.derivative.name for unknown in md.derivatives]
        self.nx, self.nz = len(self.states), md.numberOfEventIndicators
        self.offset = offset
        self.needs_completed_step = md.modelExchange.needsCompletedIntegratorStep
        self.inputs, self.outputs = tuple(inputs), tuple(outputs)
        variables = instance.fmu.variables
        self._knowns = [variables[name].valueReference for name in self.states + list(self.inputs)]
        self._unknowns = [variables[name].valueReference for name in self.derivatives + list(self.outputs)]
        states, derivatives, indicators = buffers
        component = instance.slave.component
        self._calls = {name: (c_function(instance, name), arguments) for name, arguments in (
            ("fmi2SetContinuousStates", (component, _pointer(states, offset), self.nx)),
            ("fmi2GetDerivatives", (component, _pointer(derivatives, offset), self.nx)),
            ("fmi2GetEventIndicators", (component, _pointer(indicators, indicator_offset), self.nz)))}
        self._set_time = c_function(instance, "fmi2SetTime")
        self._component = component

    def _c(self, name: str, variables, time: float) -> None:
        function, arguments = self._calls[name]
        status = function(*arguments)
        if status > FMI2_WARNING:
            raise failed_call(self.instance, name, variables, time, FMICallException(name, status))

    def set_time_and_states(self, time: float) -> None:
        """fmi2SetTime, then fmi2SetContinuousStates from the system's state buffer."""
        status = self._set_time(self._component, time)
        if status > FMI2_WARNING:
            raise failed_call(self.instance, "fmi2SetTime", (), time, FMICallException("fmi2SetTime", status))
        if self.nx:
            self._c("fmi2SetContinuousStates", self.states, time)

    def get_derivatives(self, time: float) -> None:
        """fmi2GetDerivatives into the system's derivative buffer."""
        if self.nx:
            self._c("fmi2GetDerivatives", self.derivatives, time)

    def get_indicators(self, time: float) -> None:
        """fmi2GetEventIndicators into the system's indicator buffer."""
        if self.nz:
            self._c("fmi2GetEventIndicators", (), time)

    def read_states(self, time: float) -> tuple[list[float], list[float]]:
        """The states and their nominal values (fmi2GetContinuousStates, fmi2GetNominalsOfContinuousStates)."""
        states, nominals = (ctypes.c_double * self.nx)(), (ctypes.c_double * self.nx)()
        if self.nx:
            slave = self.instance.slave
            guarded_call(self.instance, "fmi2GetContinuousStates", self.states, time,
                         lambda: slave.getContinuousStates(states, self.nx))
            guarded_call(self.instance, "fmi2GetNominalsOfContinuousStates", self.states, time,
                         lambda: slave.getNominalsOfContinuousStates(nominals, self.nx))
        for name, value in zip(self.states, nominals):
            if not (math.isfinite(value) and value > 0.0):
                raise CosimulationError(f"instance {self.instance.name}: the nominal value of state {name} is "
                                        f"{value!r} at t = {time:.6g} s; a nominal value is a number > 0")
        return states[:], nominals[:]

    def partials(self, time: float) -> Partials:
        """The blocks of the instance's directional derivatives at the point it holds (one call per known)."""
        slave = self.instance.slave
        known_names = self.states + list(self.inputs)
        columns = [guarded_call(self.instance, "fmi2GetDirectionalDerivative", [name], time,
                                lambda ref=ref: slave.getDirectionalDerivative(self._unknowns, [ref], [1.0]))
                   for name, ref in zip(known_names, self._knowns)]
        matrix = np.array(columns, dtype=float).reshape(len(self._knowns), len(self._unknowns)).T
        nx = self.nx
        return Partials(self.offset, self.inputs, self.outputs, matrix[:nx, :nx], matrix[:nx, nx:],
                        matrix[nx:, :nx], matrix[nx:, nx:])


class ModelExchange(FmuSystem):
    """The SSP system at ``ssp_path`` as Model Exchange FMUs, integrated as one ODE (module docstring).

    ``start_values`` and ``inputs`` as for :class:`cosim.master.Master`;
    ``breakpoints`` are the times [s] at which the input signals step or
    kink.  ``rtol`` is the solver's relative tolerance, ``method`` the solver
    (:data:`SOLVERS`).  Use as a context manager, or call :meth:`close`.
    """

    interface = "ModelExchange"

    def __init__(self, ssp_path, start_values: dict | None = None,
                 inputs: dict[str, Callable[[float], float]] | None = None, breakpoints: Iterable[float] = (),
                 rtol: float = DEFAULT_RTOL, method: str = "BDF"):
        if not (math.isfinite(rtol) and 0.0 < rtol < 1.0):
            raise ValueError(f"rtol = {rtol!r}: a relative tolerance is a number between 0 and 1")
        if method not in SOLVERS:
            raise ValueError(f"solver {method!r}: one of {', '.join(SOLVERS)}")
        self.rtol, self.method = rtol, method
        super().__init__(ssp_path, start_values)
        try:
            self.set_inputs(inputs or {}, breakpoints)
            self._models = self._continuous_parts()
        except Exception:
            self.close()
            raise
        self.size = sum(model.nx for model in self._models)
        """The number of continuous states of the system."""
        self.states = [f"{model.instance.name}.{name}" for model in self._models for name in model.states]
        """Every continuous state, ``instance.variable``, in the order of the system's state vector."""
        self.statistics = Statistics()
        """What the last run cost."""
        self._key = None
        self._signal_limit = math.inf

    def set_inputs(self, inputs: dict[str, Callable[[float], float]], breakpoints: Iterable[float] = ()) -> None:
        """Replace the input signals (``"instance.variable"`` -> function of time) and their breakpoints [s]."""
        super().set_inputs(inputs)
        self.breakpoints = breakpoint_times(breakpoints)
        """The times [s] at which the input signals step or kink: time events."""

    def _continuous_parts(self) -> list["_Model"]:
        """Every instance's continuous part, with the system's state, derivative and indicator buffers."""
        sizes = {name: (len(instance.fmu.model_description.derivatives),
                        instance.fmu.model_description.numberOfEventIndicators)
                 for name, instance in self.instances.items()}
        n, nz = sum(nx for nx, _ in sizes.values()), sum(ni for _, ni in sizes.values())
        self._states, self._derivatives = (ctypes.c_double * max(1, n))(), (ctypes.c_double * max(1, n))()
        self._indicators = (ctypes.c_double * max(1, nz))()
        self._state_view = np.ctypeslib.as_array(self._states)[:n]
        self._derivative_view = np.ctypeslib.as_array(self._derivatives)[:n]
        self._indicator_view = np.ctypeslib.as_array(self._indicators)[:nz]
        connections = self.system.connections
        models, offset, indicator_offset = [], 0, 0
        for name, instance in self.instances.items():
            inputs = dict.fromkeys(c.input for c in connections if c.target == name)
            outputs = dict.fromkeys(c.output for c in connections if c.source == name)
            models.append(_Model(instance, offset, indicator_offset,
                                 (self._states, self._derivatives, self._indicators), list(inputs), list(outputs)))
            offset, indicator_offset = offset + sizes[name][0], indicator_offset + sizes[name][1]
        return models

    # ---- the system at a point ---------------------------------------------------------------
    def _point(self, time: float, x: np.ndarray) -> None:
        """Make every instance hold ``(time, x)`` with every input set (unless it already does)."""
        signal_time = min(time, self._signal_limit)
        key = (time, signal_time, np.ascontiguousarray(x, dtype=float).tobytes())
        if key == self._key:
            return
        self._key = None
        self._state_view[:] = x
        for model in self._models:
            model.set_time_and_states(time)
        self._exchange(signal_time)
        self._key, self._have_derivatives, self._have_indicators = key, False, False
        self.statistics.evaluations += 1

    def derivatives(self, time: float, x: np.ndarray) -> np.ndarray:
        """The state derivatives of the system at ``(time, x)``."""
        self._point(time, x)
        if not self._have_derivatives:
            for model in self._models:
                model.get_derivatives(time)
            self._have_derivatives = True
        return self._derivative_view.copy()

    def event_indicators(self, time: float, x: np.ndarray) -> np.ndarray:
        """Every instance's event indicators at ``(time, x)``, in instance order."""
        self._point(time, x)
        if not self._have_indicators:
            for model in self._models:
                model.get_indicators(time)
            self._have_indicators = True
        return self._indicator_view.copy()

    def jacobian(self, time: float, x: np.ndarray) -> np.ndarray:
        """``d der/dx`` of the system at ``(time, x)`` from the instances' directional derivatives
        (:func:`chain_jacobian`)."""
        self._point(time, x)
        self.statistics.jacobian_evaluations += 1
        return chain_jacobian(self.schedule, {model.instance.name: model.partials(time) for model in self._models},
                              self.size)

    def state(self, time: float) -> np.ndarray:
        """The continuous states the instances hold (fmi2GetContinuousStates), in the order of :attr:`states`;
        ``time`` names the instant in errors."""
        return np.array([value for model in self._models for value in model.read_states(time)[0]], dtype=float)

    def _rhs(self, time: float, x: np.ndarray) -> np.ndarray:
        self.statistics.rhs_evaluations += 1
        return self.derivatives(time, x)

    # ---- events ----------------------------------------------------------------------------------
    def _set_inputs_now(self) -> list[tuple[float, ...]]:
        """The values of every connected input as last set."""
        return [tuple(setter.values) for level in self._levels for setter in level.setters]

    def _event(self, time: float) -> tuple[np.ndarray, float]:
        """The event iteration at ``time`` (every instance in event mode); then continuous-time mode.

        Returns the states after the event and the earliest next time event
        of the instances (inf if none); sets the absolute tolerances from the
        states' nominal values.
        """
        previous, needed, next_time = None, True, math.inf
        for _ in range(EVENT_ROUNDS):
            self._exchange(time)
            now = self._set_inputs_now()
            if now == previous and not needed:
                break
            needed, next_time, changing = False, math.inf, []
            for model in self._models:
                instance = model.instance
                more, terminate, _, _, defined, event_time = guarded_call(
                    instance, "fmi2NewDiscreteStates", [], time, instance.slave.newDiscreteStates)
                if terminate:
                    raise CosimulationError(f"instance {instance.name}: fmi2NewDiscreteStates asks to terminate "
                                            f"the simulation at t = {time:.6g} s")
                if defined:
                    if not event_time > time:
                        raise CosimulationError(f"instance {instance.name}: fmi2NewDiscreteStates gives the next "
                                                f"event time {event_time!r} s, not after the event at t = "
                                                f"{time:.6g} s")
                    next_time = min(next_time, event_time)
                if more:
                    needed = True
                    changing.append(instance.name)
            previous = now
        else:
            raise CosimulationError(f"no consistent discrete states at t = {time:.6g} s after {EVENT_ROUNDS} rounds "
                                    f"of fmi2NewDiscreteStates (still changing: {', '.join(changing) or 'inputs'})")
        states, nominals = [], []
        for model in self._models:
            instance = model.instance
            guarded_call(instance, "fmi2EnterContinuousTimeMode", [], time, instance.slave.enterContinuousTimeMode)
            x, nominal = model.read_states(time)
            states += x
            nominals += nominal
        self._key = None  # the discrete states changed: no evaluation before holds
        self._atol = self.rtol * np.array(nominals, dtype=float)
        return np.array(states, dtype=float), next_time

    def _enter_event_mode(self, time: float) -> None:
        """fmi2EnterEventMode on every instance."""
        for model in self._models:
            instance = model.instance
            guarded_call(instance, "fmi2EnterEventMode", [], time, instance.slave.enterEventMode)

    def _locate(self, index: int, start: float, end: float, z_start: float, z_end: float, state) -> float:
        """The first time found in ``[start, end]`` at which indicator ``index`` is in its new domain.

        Illinois iteration on the step's dense output ``state``, until the
        bracket is shorter than the event tolerance; the bracket's end is
        always in the new domain.
        """
        old = z_start > 0.0
        side = 0
        while end - start > EVENT_TOLERANCE * max(1.0, abs(end)):
            guess = (start * z_end - end * z_start) / (z_end - z_start)
            if not start < guess < end:
                guess = 0.5 * (start + end)
            value = self.event_indicators(guess, state(guess))[index]
            if (value > 0.0) == old:
                start, z_start = guess, value
                if side == -1:
                    z_end *= 0.5
                side = -1
            else:
                end, z_end = guess, value
                if side == 1:
                    z_start *= 0.5
                side = 1
        return end

    def _completed_step(self, time: float) -> bool:
        """fmi2CompletedIntegratorStep on every instance that needs it; True if one asks for an event."""
        event = False
        for model in self._models:
            if model.needs_completed_step:
                instance = model.instance
                enter, terminate = guarded_call(instance, "fmi2CompletedIntegratorStep", [], time,
                                                lambda: instance.slave.completedIntegratorStep(fmi2True))
                if terminate:
                    raise CosimulationError(f"instance {instance.name}: fmi2CompletedIntegratorStep asks to "
                                            f"terminate the simulation at t = {time:.6g} s")
                event = event or enter
        return event

    # ---- running ---------------------------------------------------------------------------------
    def run(self, stop_time: float, step: float, start_time: float = 0.0,
            output_interval: float | None = None, progress: Callable[[float], None] | None = None,
            outputs: Sequence[str] | None = None, keep: Sequence[str] = ()) -> Result:
        """Initialise, integrate to ``stop_time``, return the record.

        The record holds the outputs ``outputs`` and ``keep`` select (as
        :meth:`cosim.master.Master.run`) at the times a co-simulation run
        with communication step ``step`` records them: every
        ``output_interval`` (a whole number of steps; default every step)
        and at the stop time.  ``progress`` gets the fraction of the time
        integrated after every solver step.
        """
        steps = communication_steps(stop_time, step, start_time)
        every = record_every(step, output_interval)
        grid = [start_time + k * step for k in range(0, steps, every)] + [start_time + steps * step]
        stop = grid[-1]
        self._select(outputs, keep)
        self.statistics = Statistics()
        self._inputs_set = [None] * len(self._inputs)  # start values may have changed the inputs: set all
        self._key, self._signal_limit = None, math.inf
        time = start_time
        with self._keeping():
            for instance in self.instances.values():
                guarded_call(instance, "initialisation", [], time, lambda i=instance: i.initialize(start_time))
            x, time_event = self._event(time)
            last_event, repeats, pending = time, 0, 0
            while time < stop:
                end = min(stop, time_event, *self.breakpoints[bisect.bisect_right(self.breakpoints, time):][:1])
                if end in self.breakpoints:
                    self._signal_limit = float(np.nextafter(end, -math.inf))
                time, x, pending, event = self._integrate(time, x, end, grid, pending, progress, start_time)
                self._signal_limit = math.inf
                if not event and time >= stop:
                    break
                self._point(time, x)  # the instances hold the event's point as continuous-time mode left it
                self._enter_event_mode(time)
                if event:
                    self.statistics.state_events += 1
                else:
                    self.statistics.time_events += 1
                x, time_event = self._event(time)
                repeats = repeats + 1 if time - last_event <= EVENT_TOLERANCE * max(1.0, abs(time)) else 0
                if repeats >= REPEATED_EVENTS:
                    raise CosimulationError(f"{REPEATED_EVENTS} events at t = {time:.6g} s without time advancing "
                                            "(the event indicators chatter)")
                last_event = time
            for record_time in grid[pending:]:
                self._point(record_time, x)
                self._record(record_time)
        return self._result()

    def _integrate(self, time: float, x: np.ndarray, end: float, grid: list[float], pending: int,
                   progress, start_time: float) -> tuple[float, np.ndarray, int, bool]:
        """Integrate from ``(time, x)`` towards ``end`` until a state event or ``end``, recording the grid.

        Returns the time reached, the state there, the index of the next
        record time and whether a state event (or a step event) ends the
        interval there.
        """
        from scipy import integrate  # here, not at import: a Co-Simulation run never loads scipy.integrate

        solver = getattr(integrate, self.method)(self._rhs, time, x, end, rtol=self.rtol, atol=self._atol,
                                                 jac=self.jacobian)
        z_start = self.event_indicators(time, x)
        span = grid[-1] - start_time
        try:
            while True:
                message = solver.step()
                if solver.status == "failed":
                    raise CosimulationError(f"the {self.method} solver failed at t = {solver.t:.6g} s: {message}")
                self.statistics.steps += 1
                start, reached, state = solver.t_old, solver.t, solver.dense_output()
                z_end = self.event_indicators(reached, solver.y)
                crossed = np.flatnonzero((z_start > 0.0) != (z_end > 0.0))
                if crossed.size:
                    reached = min(self._locate(k, start, reached, z_start[k], z_end[k], state) for k in crossed)
                    x = state(reached)
                else:
                    x = solver.y.copy()
                while pending < len(grid) and grid[pending] < reached:
                    record_time = grid[pending]
                    self._point(record_time, state(record_time))
                    self._record(record_time)
                    pending += 1
                self._point(reached, x)
                event = self._completed_step(reached) or bool(crossed.size)
                if progress is not None:
                    progress((reached - start_time) / span)
                if event or solver.status == "finished":
                    return reached, x, pending, event
                z_start = z_end
        finally:
            self.statistics.lu_decompositions += solver.nlu

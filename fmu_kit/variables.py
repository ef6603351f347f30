"""Declarative description of an FMU's variables, shared by the runtime and the build.

Each FMU shell lists its variables once as :class:`Variable` objects.  The
runtime (:mod:`fmu_kit.slave`) takes value references, start values and the
set-rules from that list; the build (:mod:`fmu_build.model_description`) writes
the model description from the same list: units, causality, variability,
initial, the declared ranges and the output dependencies.  Value references
are the positions in the list.
"""

from __future__ import annotations

from typing import NamedTuple, Optional

PARAMETER = "parameter"
INPUT = "input"
OUTPUT = "output"
LOCAL = "local"

REAL = "Real"
INTEGER = "Integer"

UNITS: dict[str, dict[str, int]] = {
    "1": {},
    "m": {"m": 1},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
    "s": {"s": 1},
    "kg": {"kg": 1},
    "kg.m2": {"kg": 1, "m": 2},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N/m": {"kg": 1, "s": -2},
    "N.s": {"kg": 1, "m": 1, "s": -1},
    "N.s/m": {"kg": 1, "s": -1},
    "N.s/rad": {"kg": 1, "m": 1, "s": -1, "rad": -1},
    "N.m/rad": {"kg": 1, "m": 2, "s": -2, "rad": -1},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
    "rad/(N.m.s)": {"rad": 1, "kg": -1, "m": -2, "s": 1},
}
"""SI units by their FMI name, as exponents of the SI base units (UnitDefinitions)."""


class _VariableFields(NamedTuple):
    """The fields of a :class:`Variable`, in the order of its positional arguments."""

    name: str
    causality: str
    description: str
    unit: Optional[str] = None
    start: float = 0.0
    type: str = REAL
    depends_on: tuple[str, ...] = ()
    minimum: Optional[float] = None
    maximum: Optional[float] = None
    nominal: Optional[float] = None
    derivative_of: Optional[str] = None
    """For the derivative of a continuous state (a local ``der(x)``): the name of the state's variable."""


class Variable(_VariableFields):
    """One FMI scalar variable: an immutable named tuple, checked when it is made.

    ``depends_on`` names, for an output, the inputs it depends on directly
    (its value at a communication point changes when they are set, before the
    next doStep); it becomes the ``dependencies`` of ModelStructure/Outputs.

    ``minimum`` and ``maximum`` (inclusive; None: unbounded) are the range of
    an input or a parameter that the model can compute with: wide physical
    bounds that no real vehicle leaves, orders of magnitude beyond the
    reference vehicle.  They become the ``min`` and ``max`` of the model
    description; :class:`fmu_kit.slave.FmuSlave` refuses an input outside
    them at fmi2SetReal and a parameter outside them at
    fmi2ExitInitializationMode (the physics may refuse more: ranges that
    depend on other parameters, open bounds).

    ``nominal`` (> 0; None: FMI's default 1) is the typical magnitude of a
    Real, the ``nominal`` of the model description.  The central differences
    of :mod:`fmu_kit.jacobian` step an input by a fraction of
    ``max(|value|, nominal)``: an input whose values are far from 1 in its SI
    unit (a load of 3e4 N, a step response of 1e-5 rad/(N m s)) needs it.
    """

    __slots__ = ()

    def __new__(cls, *args, **kwargs):
        self = super().__new__(cls, *args, **kwargs)
        if self.minimum is not None and self.maximum is not None and not self.minimum <= self.maximum:
            raise ValueError(f"variable {self.name}: minimum {self.minimum!r} > maximum {self.maximum!r}")
        if self.causality != OUTPUT and not ((self.minimum is None or self.minimum <= self.start)
                                              and (self.maximum is None or self.start <= self.maximum)):
            raise ValueError(f"variable {self.name}: start {self.start!r} is outside [{self.minimum!r}, "
                             f"{self.maximum!r}]")
        if self.nominal is not None and not (self.type == REAL and self.nominal > 0.0):
            raise ValueError(f"variable {self.name}: nominal {self.nominal!r} must be > 0, of a Real")
        if self.type == REAL and self.unit not in UNITS:
            raise ValueError(f"variable {self.name}: unit {self.unit!r} is not in fmu_kit.variables.UNITS")
        if self.type == INTEGER and self.unit is not None:
            raise ValueError(f"variable {self.name}: FMI 2.0 Integer variables carry no unit")
        if self.depends_on and self.causality != OUTPUT:
            raise ValueError(f"variable {self.name}: only outputs have dependencies")
        if self.derivative_of is not None and self.causality != LOCAL:
            raise ValueError(f"variable {self.name}: only a local variable is the derivative of a state")
        return self

    @property
    def variability(self) -> str:
        """fixed for parameters, continuous for Reals, discrete for Integers (FMI 2.0 table 2.2.7)."""
        if self.causality == PARAMETER:
            return "fixed"
        return "continuous" if self.type == REAL else "discrete"

    @property
    def initial(self) -> Optional[str]:
        """exact for parameters, calculated for outputs; FMI 2.0 allows no initial on inputs."""
        return {PARAMETER: "exact", OUTPUT: "calculated", LOCAL: "calculated"}.get(self.causality)


DERIVATIVE_UNITS = {"m": "m/s", "m/s": "m/s2", "rad": "rad/s", "rad/s": "rad/s2"}
"""The unit of a state's time derivative, by the state's unit."""


class ContinuousState(NamedTuple):
    """One continuous state of Model Exchange: the variable that holds it, and its derivative's.

    ``variable`` names an output of the shell whose value is the state (the
    chassis's ``u``), or a local variable that :func:`with_continuous_states`
    declares with ``description`` and ``unit``.  ``nominal`` (> 0) is its
    typical magnitude: fmi2GetNominalsOfContinuousStates, and the step of the
    central differences of the Jacobian.
    """

    variable: str
    description: str
    unit: str
    nominal: float = 1.0

    @property
    def derivative(self) -> str:
        """The name of the derivative's variable."""
        return f"der({self.variable})"


def with_continuous_states(variables: tuple[Variable, ...],
                           states: tuple[ContinuousState, ...]) -> tuple[Variable, ...]:
    """``variables`` with a local for each state that is no output, then the derivative of each state.

    The additions come last, so the value references of ``variables`` stay.
    """
    names = {v.name: v for v in variables}
    added = []
    for state in states:
        if state.unit not in DERIVATIVE_UNITS:
            raise ValueError(f"state {state.variable}: unit {state.unit!r} has no derivative unit in "
                             "fmu_kit.variables.DERIVATIVE_UNITS")
        existing = names.get(state.variable)
        if existing is None:
            added.append(Variable(state.variable, LOCAL, state.description, state.unit, nominal=state.nominal))
        elif existing.causality != OUTPUT or existing.unit != state.unit:
            raise ValueError(f"state {state.variable}: the variable of that name is not an output in {state.unit}")
    added += [Variable(state.derivative, LOCAL, f"Time derivative of {state.variable}",
                       DERIVATIVE_UNITS[state.unit], derivative_of=state.variable) for state in states]
    return variables + tuple(added)


def within(limit: float) -> dict[str, float]:
    """The range ``-limit <= value <= limit``, as the keyword arguments ``minimum`` and ``maximum`` of a Variable."""
    return {"minimum": -limit, "maximum": limit}

"""Hostile inputs through fmpy on every FMU of the project, with hypothesis.

Each hypothesis example is one *input case* on one FMU: parameters and inputs
set before initialisation (random, or hostile: NaN, +-inf, 1e300, the largest
double, subnormals, negative loads, n = 0, 1, 1000, int32 extremes), the
initialisation, then a random sequence of input changes, parameter changes
after initialisation, communication steps of random or hostile size (0, < 0,
5e-324, 1e300, non-finite), output reads and restores of the FMU state taken
after initialisation.  The cases run on one instance per FMU, which every
case starts with fmi2Reset, through the FMU's real binary (the C shim and
pythonfmu) in this process.

Checked on every call:

- the host process survives and no call ever returns fmi2Fatal (the instance
  would be dead);
- every value an fmi2GetReal/fmi2GetInteger returns with fmi2OK is finite;
- every refused call returns fmi2Error or fmi2Discard together with a log
  message of status >= fmi2Discard, logged during that call, that names the
  variable and the value: for fmi2SetReal/Integer the variable set and its
  value, for fmi2ExitInitializationMode a parameter and its value, for
  fmi2DoStep the step size (or, when the outputs at the start of the step
  fail, an output or input and its value), for fmi2GetReal an output or
  input and its value (outputs are lazy: a step whose end state gives
  non-finite outputs is refused at the next get or step);
- a refused fmi2SetReal/Integer keeps the variable's old value;
- any value reference, of either type or of no variable, in a raw
  fmi2Get/SetReal or fmi2Get/SetInteger is answered, with fmi2Error and a
  message naming the reference or the variable where it is wrong;
- after an fmi2Error the instance goes on from the FMU state saved after
  initialisation (fmi2SetFMUstate), as FMI 2.0 prescribes, and runs again.

The number of cases is fixed (:data:`CASES`, 10 000 in all) and the examples
derandomised, so every CI run executes the same cases; the test counts them.
"""

from __future__ import annotations

import ctypes
import math
import re
import sys

import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from cosim.host import FMICallException

pytestmark = pytest.mark.slow  # long runs, subprocesses or third-party tools: not in the quick run

DISCARD, ERROR, FATAL = 2, 3, 4

CASES = {"TrackModule": 5000, "Chassis": 2500, "CletracTransmission": 2500}
"""Input cases (hypothesis examples) per FMU: 10 000 in all."""

LARGEST = sys.float_info.max
HOSTILE_REALS = (math.nan, math.inf, -math.inf, 1e300, -1e300, LARGEST, -LARGEST, 1e154, -1e154,
                 1e20, -1e20, 5e-324, -5e-324, 1e-300, 0.0, -0.0, -1.0, -1e6)
HOSTILE_INTEGERS = (0, 1, 2, 3, 20, 21, 1000, -1, -1000, 2**31 - 1, -2**31)
HOSTILE_STEPS = (0.0, -0.0, -0.01, -math.inf, math.inf, math.nan, 5e-324, 1e-300, 1e-12, 1e300, LARGEST,
                 1e6, 100.0)

_NAMED_VALUE = re.compile(r"([A-Za-z_][\w\[\]]*) = ([-+]?(?:nan|inf|\d[\w.+-]*))")


def real_values(start: float):
    """Hostile reals, any double, and values around the start value."""
    scale = abs(start) if start else 10.0
    return st.one_of(st.sampled_from(HOSTILE_REALS), st.floats(),
                     st.floats(-3.0 * scale, 3.0 * scale), st.just(start))


def integer_values(start: int):
    return st.one_of(st.sampled_from(HOSTILE_INTEGERS), st.integers(-2**31, 2**31 - 1), st.just(start),
                     st.integers(0, 25))


STEPS = st.one_of(st.sampled_from(HOSTILE_STEPS), st.floats(), st.floats(1e-5, 0.2), st.just(0.01))


class Case:
    """One input case on one instance: calls through fmpy, checks on every result."""

    def __init__(self, instance, variables):
        self.instance = instance
        self.slave = instance.slave
        self.variables = variables
        self.names = set(variables)
        self.reals = [n for n, v in variables.items() if v.type == "Real"]
        self.integers = [n for n, v in variables.items() if v.type == "Integer"]
        self.start = {n: start_value(v) for n, v in variables.items() if v.causality in ("parameter", "input")}
        self.values = dict(self.start)  # what the FMU should hold, from the sets it accepted
        self.at_initialisation = dict(self.start)
        self.saved = None
        self.time = 0.0

    # ---- one FMI call -----------------------------------------------------------
    def call(self, what, action, names_value):
        """Run one FMI call; a refusal must be Discard/Error with a message that ``names_value``."""
        first = len(self.instance.messages)
        try:
            action()
            return True
        except FMICallException as failure:
            new = self.instance.messages[first:]
            assert failure.status in (DISCARD, ERROR), f"{what}: status {failure.status}; log {new}"
            texts = [text for status, _, text in new if status >= DISCARD]
            assert texts, f"{what} returned status {failure.status} without a message"
            assert any(names_value(text) for text in texts), f"{what}: the log does not say why: {texts}"
            return False

    def named_value(self, text) -> bool:
        """The message names some variable of the FMU with a value."""
        return any(name in self.names for name, _ in _NAMED_VALUE.findall(text))

    # ---- the calls --------------------------------------------------------------
    def set(self, name, value) -> bool:
        text = repr(int(value) if self.variables[name].type == "Integer" else value)
        ok = self.call(f"set {name} = {value!r}", lambda: self.instance.set(**{name: value}),
                       lambda t: name in t and text in t)
        if ok:
            self.values[name] = value
        else:
            kept = self.get_values([name], check=False)  # allowed in the error state
            if kept is not None:
                assert kept == [self.values[name]], f"refused {name} = {value!r} changed it to {kept}"
        return ok

    def raw(self, call, vr, value) -> bool:
        """One fmi2GetReal/GetInteger/SetReal/SetInteger of one value reference, whatever it names."""
        s, first = self.slave, len(self.instance.messages)
        refs = (ctypes.c_uint * 1)(vr)
        buffer = (ctypes.c_double if call.endswith("Real") else ctypes.c_int) * 1
        values = buffer(value)
        status = getattr(s.dll, f"fmi2{call}")(s.component, refs, 1, values)
        named = [v for v in self.variables.values() if v.valueReference == vr]
        what = f"fmi2{call} of reference {vr} ({named[0].name if named else 'no variable'}, value {value!r})"
        assert status in (0, 1, DISCARD, ERROR), f"{what}: status {status}"
        if status >= DISCARD:
            texts = [text for level, _, text in self.instance.messages[first:] if level >= DISCARD]
            # the reference or its variable; or, a get that meets failing outputs, what get_values accepts
            assert any(str(vr) in t or (named and named[0].name in t)
                       or (call.startswith("Get") and self.named_value(t)) for t in texts), f"{what}: {texts}"
            return False
        if call.startswith("Get"):
            assert math.isfinite(values[0]), f"{what} gave {values[0]!r}"
        elif named[0].name in self.values:
            self.values[named[0].name] = value if named[0].type == "Real" else int(value)
        return True

    def reset(self) -> None:
        self.slave.reset()
        self.values = dict(self.start)

    def get_values(self, names, check=True):
        """The values of ``names`` (None if the FMU refused); each must be finite."""
        values = []
        ok = self.call(f"get {names[:3]}...", lambda: values.extend(self.instance.get(*names)),
                       self.named_value)
        if not ok:
            return None
        if check:
            bad = [(n, x) for n, x in zip(names, values) if not math.isfinite(x)]
            assert not bad, f"non-finite values {bad}"
        return values

    def get_all(self):
        return self.get_values(self.reals + self.integers)

    def initialize(self) -> bool:
        self.slave.setupExperiment(startTime=0.0)
        self.slave.enterInitializationMode()
        if self.get_all() is None:  # allowed in initialization mode: outputs for the values set so far
            return False
        ok = self.call("exitInitializationMode", self.slave.exitInitializationMode, self.names_parameter)
        if ok:
            self.saved = self.slave.getFMUstate()
            self.at_initialisation = dict(self.values)
        return ok

    def names_parameter(self, text) -> bool:
        return any(f"{name} = {self.values[name]!r}" in text for name, v in self.variables.items()
                   if v.causality == "parameter")

    def step(self, h) -> bool:
        ok = self.call(f"doStep(t = {self.time!r}, h = {h!r})", lambda: self.instance.step(self.time, h),
                       lambda t: (repr(h) in t and ("h = " in t or "step size" in t)) or self.named_value(t))
        if ok:
            self.time += h
        return ok

    def recover(self) -> None:
        """After an error: back to the state saved after initialisation, and it must run."""
        self.slave.setFMUstate(self.saved)
        self.values = dict(self.at_initialisation)
        self.time = 0.0
        self.get_all()

    def finish(self) -> None:
        if self.saved is not None:
            self.slave.freeFMUstate(self.saved)
            self.saved = None


def start_value(variable):
    if variable.start is None:
        return 0 if variable.type == "Integer" else 0.0
    return int(variable.start) if variable.type == "Integer" else float(variable.start)


def assignments(variables, causality):
    names = [n for n, v in variables.items() if v.causality == causality]
    choices = [st.tuples(st.just(n), integer_values(start_value(variables[n])) if variables[n].type == "Integer"
                         else real_values(start_value(variables[n]))) for n in names]
    return st.one_of(*choices)


@pytest.mark.parametrize("identifier", list(CASES))
def test_hostile_inputs_never_crash_never_give_non_finite_outputs_and_name_each_rejection(fmu_files, identifier):
    fmu = fmu_files[identifier]
    variables = {v.name: v for v in fmu.model_description.modelVariables}
    parameters, inputs = assignments(variables, "parameter"), assignments(variables, "input")
    references = st.one_of(st.integers(0, len(variables) + 2), st.just(2**32 - 1))
    raw_calls = st.one_of(st.tuples(st.just("GetReal"), references, st.just(0.0)),
                          st.tuples(st.just("GetInteger"), references, st.just(0)),
                          st.tuples(st.just("SetReal"), references, real_values(1.0)),
                          st.tuples(st.just("SetInteger"), references, integer_values(1)))
    operation = st.one_of(
        st.tuples(st.just("set"), st.lists(inputs, min_size=1, max_size=4)),
        st.tuples(st.just("step"), STEPS),
        st.tuples(st.just("step"), st.floats(1e-4, 0.1)),
        st.tuples(st.just("steps"), st.integers(1, 20)),
        st.tuples(st.just("get"), st.none()),
        st.tuples(st.just("parameter"), parameters),
        st.tuples(st.just("restore"), st.none()),
        st.tuples(st.just("raw"), raw_calls),
    )
    instance = fmu.instantiate(f"fuzz_{identifier}")
    counts = {"cases": 0, "initialised": 0, "steps": 0, "refused": 0}

    @settings(max_examples=CASES[identifier], deadline=None, derandomize=True, database=None,
              suppress_health_check=list(HealthCheck), phases=(Phase.explicit, Phase.generate, Phase.shrink))
    @given(before=st.lists(st.one_of(parameters, inputs), max_size=5),
           operations=st.lists(operation, max_size=10))
    def case(before, operations):
        counts["cases"] += 1
        c = Case(instance, variables)
        c.reset()  # the start state, whatever the case before did
        instance.messages.clear()
        try:
            for name, value in before:  # inputs and parameters before initialisation
                if not c.set(name, value):
                    counts["refused"] += 1
                    c.reset()  # FMI 2.0: after fmi2Error only reset, a saved state or free
            if not c.initialize():
                counts["refused"] += 1
                return
            counts["initialised"] += 1
            for kind, argument in operations:
                if kind == "set":
                    ok = all(c.set(name, value) for name, value in argument)  # stops at a refusal
                elif kind == "parameter":
                    ok = c.set(*argument)
                    assert not ok, "a parameter was accepted after initialisation"
                elif kind == "step":
                    ok = c.step(argument)
                    counts["steps"] += ok
                elif kind == "steps":  # a run of ordinary steps, outputs read after each
                    ok = True
                    for _ in range(argument):
                        ok = c.step(0.01) and c.get_all() is not None
                        counts["steps"] += ok
                        if not ok:
                            break
                elif kind == "get":
                    ok = c.get_all() is not None
                elif kind == "raw":
                    ok = c.raw(*argument)
                else:
                    ok = True
                    c.recover()
                if not ok:
                    counts["refused"] += 1
                    c.recover()
            c.get_all()
        finally:
            c.finish()

    try:
        case()
    finally:
        instance.free()
    print(f"{identifier}: {counts}")
    assert counts["cases"] >= CASES[identifier]
    # the cases reach the physics, not only the parameter checks
    assert counts["initialised"] > CASES[identifier] // 4 and counts["steps"] > CASES[identifier]

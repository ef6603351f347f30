"""fmu_kit.variables: a Variable is checked when it is made, immutable, and a state adds its variables."""

from __future__ import annotations

import pytest

from fmu_kit.variables import (INPUT, INTEGER, LOCAL, OUTPUT, PARAMETER, ContinuousState, Variable,
                               with_continuous_states, within)


@pytest.mark.parametrize("arguments, keywords, message", [
    (("x", INPUT, "d", "m"), {"minimum": 2.0, "maximum": 1.0}, "variable x: minimum 2.0 > maximum 1.0"),
    (("x", PARAMETER, "d", "m", 5.0), within(1.0), "variable x: start 5.0 is outside [-1.0, 1.0]"),
    (("x", INPUT, "d", "m"), {"nominal": 0.0}, "variable x: nominal 0.0 must be > 0"),
    (("n", PARAMETER, "d", None, 5, INTEGER), {"nominal": 2.0}, "variable n: nominal 2.0 must be > 0, of a Real"),
    (("x", INPUT, "d", "furlong"), {}, "variable x: unit 'furlong' is not in fmu_kit.variables.UNITS"),
    (("n", PARAMETER, "d", "m", 5, INTEGER), {}, "variable n: FMI 2.0 Integer variables carry no unit"),
    (("x", INPUT, "d", "m"), {"depends_on": ("y",)}, "variable x: only outputs have dependencies"),
    (("x", OUTPUT, "d", "m/s"), {"derivative_of": "y"}, "only a local variable is the derivative of a state"),
])
def test_a_variable_is_refused_when_it_is_made_naming_it(arguments, keywords, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace("[", r"\[")):
        Variable(*arguments, **keywords)


def test_a_variable_keeps_its_fields_by_position_and_name_and_cannot_be_changed():
    v = Variable("v_x", INPUT, "Velocity", "m/s", 1.5, minimum=-100.0, maximum=100.0)
    assert (v.name, v.causality, v.unit, v.start, v.minimum, v.maximum, v.nominal) == \
        ("v_x", INPUT, "m/s", 1.5, -100.0, 100.0, None)
    assert v == Variable("v_x", INPUT, "Velocity", "m/s", 1.5, **within(100.0))
    assert v != Variable("v_x", INPUT, "Velocity", "m/s", 1.5, **within(50.0))
    assert hash(v) == hash(Variable("v_x", INPUT, "Velocity", "m/s", 1.5, **within(100.0)))
    assert repr(v).startswith("Variable(name='v_x', causality='input'")
    with pytest.raises(AttributeError):
        v.start = 2.0
    assert (v.variability, v.initial) == ("continuous", None)
    assert (Variable("L", PARAMETER, "Length", "m", 2.0).variability,
            Variable("L", PARAMETER, "Length", "m", 2.0).initial) == ("fixed", "exact")


def test_each_state_adds_a_local_unless_an_output_holds_it_and_then_each_derivative():
    declared = (Variable("u", OUTPUT, "Forward speed", "m/s"), Variable("F", INPUT, "Force", "N"))
    states = (ContinuousState("u", "Forward speed", "m/s", 4.0), ContinuousState("psi", "Heading", "rad"))
    variables = with_continuous_states(declared, states)
    assert variables[:2] == declared
    assert [(v.name, v.causality, v.unit, v.nominal, v.derivative_of) for v in variables[2:]] == [
        ("psi", LOCAL, "rad", 1.0, None),
        ("der(u)", LOCAL, "m/s2", None, "u"),
        ("der(psi)", LOCAL, "rad/s", None, "psi"),
    ]
    with pytest.raises(ValueError, match="state F: unit 'N' has no derivative unit"):
        with_continuous_states(declared, (ContinuousState("F", "Force", "N"),))
    with pytest.raises(ValueError, match="state u: the variable of that name is not an output in m"):
        with_continuous_states(declared, (ContinuousState("u", "Forward position", "m"),))

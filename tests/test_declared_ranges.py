"""The declared ranges of every parameter and input, through fmpy on the built FMUs.

Each FMU declares for its parameters and inputs the range its model computes
with (``min``/``max`` in the model description, from ``Variable.minimum`` and
``maximum``).  A value outside it is refused with fmi2Error naming the
variable and the value: an input at fmi2SetReal, keeping its old value, a
parameter at fmi2ExitInitializationMode.  The instance goes on: after the
refused set from a saved FMU state, after the refused initialisation from
fmi2Reset, and its outputs are finite and those of a run without the
refused value.
"""

from __future__ import annotations

import math

import pytest

from cosim.host import FMICallException

ERROR = 3
IDENTIFIERS = ("TrackModule", "Chassis", "CletracTransmission", "Driver")
H = 0.01


def declared(fmu, causality):
    """The variables of ``causality`` with their declared range: [(name, minimum, maximum)]."""
    return [(v.name, v.min, v.max) for v in fmu.model_description.modelVariables
            if v.causality == causality and (v.min is not None or v.max is not None)]


def outside(minimum, maximum):
    """Values beyond each declared bound: far beyond, and just beyond a bound of its own size."""
    values = []
    if maximum is not None:
        values += [1e300, float(maximum) * 10.0 if float(maximum) > 0 else 1.0]
    if minimum is not None:
        values += [-1e300, float(minimum) * 10.0 if float(minimum) < 0 else
                   (float(minimum) / 10.0 if float(minimum) > 0 else -1.0)]
    return values


def real_outputs(instance):
    return [v.name for v in instance.fmu.model_description.modelVariables
            if v.causality == "output" and v.type == "Real"]


def cases(causality):
    return pytest.mark.parametrize("identifier", IDENTIFIERS, ids=lambda identifier: f"{identifier}-{causality}")


def test_every_parameter_and_input_declares_a_range_that_holds_its_start_value(fmu_files):
    for identifier in IDENTIFIERS:
        variables = fmu_files[identifier].model_description.modelVariables
        for v in variables:
            if v.causality in ("parameter", "input"):
                assert v.min is not None and v.max is not None, (identifier, v.name)
                assert float(v.min) <= float(v.start) <= float(v.max), (identifier, v.name)


@pytest.mark.parametrize("name,value", [("L", 5e-324), ("L", 1e308), ("v_s", 5e-324), ("D_drive", 1e300),
                                        ("J_drive", 1e308), ("jacobian_step", 5e-324)])
def test_a_track_parameter_the_model_cannot_compute_with_fails_the_initialisation(instantiate, track_fmu,
                                                                                  name, value):
    refused_initialisation(instantiate(track_fmu, "track", **{name: value}), name, value)


@cases("parameter")
def test_a_parameter_outside_its_declared_range_fails_the_initialisation_naming_it(instantiate, fmu_files,
                                                                                   identifier):
    fmu = fmu_files[identifier]
    ranges = declared(fmu, "parameter")
    assert ranges
    for name, minimum, maximum in ranges:
        for value in outside(minimum, maximum):
            if fmu.variables[name].type == "Integer":
                value = int(max(min(value, 2**31 - 1), -2**31))
            refused_initialisation(instantiate(fmu, "outside", **{name: value}), name, value)


def refused_initialisation(instance, name, value):
    """fmi2ExitInitializationMode fails naming the parameter; after fmi2Reset the instance runs."""
    instance.slave.setupExperiment(startTime=0.0)
    instance.slave.enterInitializationMode()
    with pytest.raises(FMICallException) as failure:
        instance.slave.exitInitializationMode()
    assert failure.value.status == ERROR, (name, value)
    assert any(f"parameter {name} = {value!r} is out of range" in text for text in instance.errors()), (
        name, value, instance.errors())
    instance.slave.reset()
    instance.initialize()
    instance.step(0.0, H)
    assert all(math.isfinite(x) for x in instance.get(*real_outputs(instance)))


@pytest.mark.parametrize("name", ["v_x", "G", "tau_drive"])
def test_a_track_input_of_1e300_is_refused_at_the_set(instantiate, track_fmu, name):
    refused_input(instantiate(track_fmu, "track"), instantiate(track_fmu, "twin"), name, 1e300)


@cases("input")
def test_an_input_outside_its_declared_range_is_refused_naming_it_and_the_old_value_kept(instantiate, fmu_files,
                                                                                        identifier):
    fmu = fmu_files[identifier]
    ranges = declared(fmu, "input")
    assert ranges
    for name, minimum, maximum in ranges:
        for value in outside(minimum, maximum):
            refused_input(instantiate(fmu, "instance"), instantiate(fmu, "twin"), name, value)


def refused_input(instance, twin, name, value):
    """The set is fmi2Error naming the input and the value; the run goes on as the twin's without it."""
    for fmu_instance in (instance, twin):
        fmu_instance.initialize()
        fmu_instance.step(0.0, H)
    outputs = real_outputs(instance)
    kept = instance.get(name)
    before = instance.get(*outputs)
    saved = instance.slave.getFMUstate()
    with pytest.raises(FMICallException) as failure:
        instance.set(**{name: value})
    assert failure.value.status == ERROR, (name, value)
    assert any(f"input {name} = {value!r} is refused" in text for text in instance.errors()), (
        name, value, instance.errors())
    assert instance.get(name) == kept  # the old value stays, nothing is recomputed from the refused one
    assert instance.get(*outputs) == before
    instance.slave.setFMUstate(saved)  # FMI 2.0: after fmi2Error, on from a saved state
    instance.slave.freeFMUstate(saved)
    for fmu_instance in (instance, twin):  # a valid set and a step work, as if the refused value never came
        fmu_instance.set(**{name: kept[0]})
        fmu_instance.step(H, H)
    after = instance.get(*outputs)
    assert after == twin.get(*outputs) and all(math.isfinite(x) for x in after)

"""FMI calls in orders the standard forbids, on every FMU, through fmpy.

For each state an instance can be brought into (instantiated,
initializationMode, stepComplete, terminated, error) every call of the FMI 2.0
co-simulation state table is tried: a call the standard forbids there must
return fmi2Error with a message naming the call and the state, and change
nothing (the call that is allowed next still works); a call it allows must not
be refused by the sequence guard.  fmi2Reset must restore the start state
exactly: every variable as after fmi2Instantiate, the serialised FMU state
byte for byte, and a second run identical bit for bit to the first.
"""

from __future__ import annotations

import ctypes
import math

import pytest
from fmpy.fmi2 import fmi2Real, fmi2ValueReference

from cosim.host import FMICallException

ERROR = 3
IDENTIFIERS = ("TrackModule", "Chassis", "CletracTransmission")

# A driving input for each FMU, so that a run changes the state.
DRIVE = {"TrackModule": {"v_x": 2.0, "omega_z": 0.3, "tau_drive": 800.0},
         "Chassis": {"F_L_left": 3000.0, "F_L_right": 1000.0, "M_z_left": 200.0},
         "CletracTransmission": {"M_engine": 300.0, "M_brake_left": 100.0, "omega_drive_left": 5.0}}
# A parameter changed before a run that fmi2Reset must undo.
CHANGED = {"TrackModule": {"L": 3.0}, "Chassis": {"m": 15000.0}, "CletracTransmission": {"J_c": 2.0}}


@pytest.fixture
def make(fmu_files):
    created = []

    def instantiate(identifier, name="seq"):
        instance = fmu_files[identifier].instantiate(name)
        created.append(instance)
        return instance

    yield instantiate
    for instance in created:
        instance.free()


def an_output(instance):
    return next(v for v in instance.fmu.model_description.modelVariables if v.causality == "output"
                and v.type == "Real")


def an_input(instance):
    return next(v for v in instance.fmu.model_description.modelVariables if v.causality == "input")


def calls(instance):
    """Every call of the state table, by name, as a function of the instance."""
    s = instance.slave
    out, inp = an_output(instance), an_input(instance)
    return {
        "fmi2SetupExperiment": lambda: s.setupExperiment(startTime=0.0),
        "fmi2EnterInitializationMode": s.enterInitializationMode,
        "fmi2ExitInitializationMode": s.exitInitializationMode,
        "fmi2DoStep": lambda: s.doStep(0.0, 0.01),
        "fmi2Terminate": s.terminate,
        "fmi2GetReal": lambda: s.getReal([out.valueReference]),
        "fmi2SetReal": lambda: s.setReal([inp.valueReference], [0.5]),
    }


# FMI 2.0 co-simulation state table (section 4.2.4), for the calls above.
ALLOWED = {
    "instantiated": {"fmi2SetupExperiment", "fmi2EnterInitializationMode", "fmi2SetReal"},
    "initializationMode": {"fmi2ExitInitializationMode", "fmi2GetReal", "fmi2SetReal"},
    "stepComplete": {"fmi2DoStep", "fmi2Terminate", "fmi2GetReal", "fmi2SetReal"},
    "terminated": {"fmi2GetReal"},
    "error": {"fmi2GetReal"},
}


def bring_into(instance, state):
    s = instance.slave
    if state == "instantiated":
        return
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    if state == "initializationMode":
        return
    s.exitInitializationMode()
    if state == "terminated":
        s.terminate()
    elif state == "error":
        with pytest.raises(FMICallException):
            s.doStep(0.0, -1.0)  # refused: a negative step


@pytest.mark.parametrize("identifier", IDENTIFIERS)
@pytest.mark.parametrize("state", list(ALLOWED))
def test_every_call_the_standard_forbids_is_an_error_that_changes_nothing(make, identifier, state):
    for name in calls(make(identifier, "probe")):
        instance = make(identifier, f"{state}_{name}")
        bring_into(instance, state)
        call = calls(instance)[name]
        first = len(instance.messages)
        if name in ALLOWED[state]:
            call()  # not refused by the sequence guard
            assert not any("not allowed in state" in text for _, _, text in instance.messages[first:])
            continue
        with pytest.raises(FMICallException) as failure:
            call()
        assert failure.value.status == ERROR
        texts = [text for _, _, text in instance.messages[first:]]
        assert any(name in text and f"not allowed in state '{state}'" in text for text in texts), texts
        # nothing changed: the call the standard allows next still works
        follow_up = {"instantiated": "fmi2SetupExperiment", "initializationMode": "fmi2ExitInitializationMode",
                     "stepComplete": "fmi2DoStep", "terminated": "fmi2GetReal", "error": "fmi2GetReal"}[state]
        calls(instance)[follow_up]()


@pytest.mark.parametrize("identifier", IDENTIFIERS)
def test_calls_on_no_instance_are_errors_not_crashes(fmu_files, identifier):
    """A host whose fmi2Instantiate failed (NULL) and calls on regardless gets fmi2Error."""
    instance = fmu_files[identifier].instantiate("live")
    try:
        s = instance.slave
        vr = (fmi2ValueReference * 1)(0)
        value = (fmi2Real * 1)()
        null = ctypes.c_void_p(None)
        library = s.dll
        for function, arguments in (("fmi2GetReal", (null, vr, ctypes.c_size_t(1), value)),
                                    ("fmi2SetReal", (null, vr, ctypes.c_size_t(1), value)),
                                    ("fmi2DoStep", (null, fmi2Real(0.0), fmi2Real(0.01), ctypes.c_int(1))),
                                    ("fmi2ExitInitializationMode", (null,)),
                                    ("fmi2Terminate", (null,)),
                                    ("fmi2Reset", (null,))):
            f = getattr(library, function)
            f.restype = ctypes.c_int
            assert f(*arguments) == ERROR, function
        library.fmi2FreeInstance(null)  # the standard allows NULL here: nothing happens
        # the live instance is untouched by all of it
        instance.initialize()
        instance.step(0.0, 0.01)
    finally:
        instance.free()


def all_values(instance):
    names = [v.name for v in instance.fmu.model_description.modelVariables]
    return dict(zip(names, instance.get(*names)))


def run(instance, identifier, steps=50, h=0.01):
    instance.initialize()
    instance.set(**DRIVE[identifier])
    record = []
    for k in range(steps):
        instance.step(k * h, h)
        record.append(all_values(instance))
    return record


@pytest.mark.parametrize("identifier", IDENTIFIERS)
@pytest.mark.parametrize("ending", ["stepComplete", "terminated", "error"])
def test_reset_restores_the_start_state_exactly_and_runs_again_bit_for_bit(make, identifier, ending):
    fresh = make(identifier, "fresh")
    fresh.slave.setupExperiment(startTime=0.0)
    fresh.slave.enterInitializationMode()
    start_values = all_values(fresh)  # every variable before anything was set
    start_state = fresh.slave.serializeFMUstate(fresh.slave.getFMUstate())

    instance = make(identifier, "fresh")  # same name: the serialised states must match byte for byte
    instance.set(**CHANGED[identifier])
    first = run(instance, identifier)
    if ending == "terminated":
        instance.slave.terminate()
    elif ending == "error":
        with pytest.raises(FMICallException):
            instance.step(0.5, math.nan)
    instance.slave.reset()
    instance.slave.setupExperiment(startTime=0.0)
    instance.slave.enterInitializationMode()
    assert all_values(instance) == start_values  # the changed parameter is back at its start value
    assert instance.slave.serializeFMUstate(instance.slave.getFMUstate()) == start_state
    instance.slave.reset()
    again = make(identifier, "again")
    expected = run(again, identifier)
    second = run(instance, identifier)
    assert second == expected  # bit for bit, every variable at every step
    assert first != second  # (the first run had another parameter value)

"""The shim's direct calls to fmu_kit slaves (``fmu_build/shim/fmi2_shim.c``, "Direct calls").

fmi2GetReal, fmi2GetInteger, fmi2SetReal, fmi2SetInteger and fmi2DoStep of an
fmu_kit FMU call the slave's Python methods from the shim instead of through
pythonfmu's layer.  They must be taken, be switched off by
``FMU_KIT_SHIM_FORWARD_ALL=1``, and give exactly what the forwarded calls give:
values, statuses, messages, the state after fmi2Reset, fmi2LastSuccessfulTime.
Each comparison runs the real FMUs both ways, in this process, through fmpy.
"""

from __future__ import annotations

import ctypes
import gc
import resource

import numpy as np
import pytest
from fmpy.fmi2 import fmi2LastSuccessfulTime

from fmu_kit.slave import FmuSlave
from track_cosim.scenario import load, run_scenario

FORWARDED = ("FMU_KIT_SHIM_FORWARD_ALL=1: every call goes through pythonfmu's own layer, which is slower "
             "(meant for comparisons)")
OK, ERROR, FATAL = 0, 3, 4
NONE_STORED = "none of the {} values of the call is stored (a call sets all its values or none)"


@pytest.fixture(params=["direct", "forwarded"])
def path(request, monkeypatch):
    """Each test once with direct calls and once with every call forwarded to pythonfmu."""
    if request.param == "forwarded":
        monkeypatch.setenv("FMU_KIT_SHIM_FORWARD_ALL", "1")
    else:
        monkeypatch.delenv("FMU_KIT_SHIM_FORWARD_ALL", raising=False)
    return request.param


@pytest.fixture
def track(track_fmu, path):
    """An initialised TrackModule instance with logging on, freed after the test."""
    instance = track_fmu.instantiate("track", logging_on=True)
    instance.initialize(0.0)
    yield instance
    instance.slave.fmi2FreeInstance(instance.slave.component)


def _texts(instance) -> list[str]:
    return [text for _, _, text in instance.messages]


def test_direct_calls_are_taken_unless_switched_off(track, path):
    """Only the switch is named (it makes the calls slower); how the calls are made is no user's business."""
    said = [text for text in _texts(track) if "FMU_KIT_SHIM_FORWARD_ALL" in text]
    if path == "direct":
        assert said == []
    else:
        assert said == ["fmi2Instantiate: " + FORWARDED]
    assert not [text for text in _texts(track) if "directly" in text or "fmu_kit slave" in text]


def test_runs_are_bit_identical_both_ways(built_fmus, monkeypatch):
    ssp = built_fmus["TrackedVehicle"]
    rows = {}
    for forward_all in ("0", "1"):
        monkeypatch.setenv("FMU_KIT_SHIM_FORWARD_ALL", forward_all)
        result = run_scenario(load("brake-steer"), ssp, step=0.01, stop_time=3.0)
        rows[forward_all] = result.rows
    assert rows["0"].shape == rows["1"].shape and rows["0"].shape[0] == 301
    assert np.array_equal(rows["0"], rows["1"])  # same calls, same order: the same bits


def test_statuses_and_messages_are_the_same_both_ways(track, path):
    s = track.slave
    vr = track.fmu.variables
    refs = (ctypes.c_uint * 2)(vr["v_x"].valueReference, 9999)
    values = (ctypes.c_double * 2)(3.0, 1.0)
    assert s.dll.fmi2SetReal(s.component, refs, 1, values) == OK
    read = (ctypes.c_double * 2)(7.0, 7.0)
    assert s.dll.fmi2GetReal(s.component, refs, 1, read) == OK and read[0] == 3.0
    nan = (ctypes.c_double * 1)(float("nan"))
    assert s.dll.fmi2SetReal(s.component, refs, 1, nan) == ERROR
    assert "input v_x = nan is not a finite number; keeping 3.0" in _texts(track)[-1]
    assert s.dll.fmi2GetReal(s.component, refs, 2, read) == ERROR
    assert read[:] == [3.0, 0.0]
    assert _texts(track)[-1] == ("track: value reference 9999 names no variable of this FMU (its value "
                                 f"references are 0 to {len(vr) - 1}); 0 is returned for it")


def test_an_unknown_value_reference_in_a_set_is_an_error(track_fmu, path):
    instance = track_fmu.instantiate("setting", logging_on=True)
    try:
        s = instance.slave
        refs = (ctypes.c_uint * 2)(track_fmu.variables["v_y"].valueReference, 9999)
        assert s.dll.fmi2SetReal(s.component, refs, 2, (ctypes.c_double * 2)(0.25, 1.5)) == ERROR
        assert _texts(instance)[-2].endswith("names no variable of this FMU (its value references are 0 to "
                                             f"{len(track_fmu.variables) - 1}); the value 1.5 is refused")
        assert _texts(instance)[-1] == f"setting: {NONE_STORED.format(2)}"
        assert instance.get("v_y") == [0.0]  # nor is the known one set: all or nothing
    finally:
        s.fmi2FreeInstance(s.component)


@pytest.mark.parametrize("call, name, value, initialised, message", [
    ("fmi2GetInteger", "F_L", None, True, "fmi2GetInteger of F_L, a Real variable; 0 is returned for it"),
    ("fmi2GetReal", "n", None, True, "fmi2GetReal of n, an Integer variable; 0 is returned for it"),
    ("fmi2GetReal", "n_contact", None, True, "fmi2GetReal of n_contact, an Integer variable; 0 is returned for it"),
    ("fmi2SetInteger", "v_x", 3, True, "fmi2SetInteger of v_x, a Real variable; the value 3 is refused"),
    ("fmi2SetReal", "n", float("nan"), False, "parameter n = nan is not a whole number; keeping 5"),
    ("fmi2SetReal", "n", 5.7, False, "parameter n = 5.7 is not a whole number; keeping 5"),
])
def test_a_value_of_the_wrong_type_is_an_error_not_fatal(track_fmu, path, call, name, value, initialised,
                                                          message):
    instance = track_fmu.instantiate("typed", logging_on=True)
    try:
        s = instance.slave
        if initialised:
            instance.initialize(0.0)
        ref = (ctypes.c_uint * 1)(track_fmu.variables[name].valueReference)
        if call == "fmi2SetReal":
            status = s.dll.fmi2SetReal(s.component, ref, 1, (ctypes.c_double * 1)(value))
        elif call == "fmi2SetInteger":
            status = s.dll.fmi2SetInteger(s.component, ref, 1, (ctypes.c_int * 1)(value))
        elif call == "fmi2GetReal":
            read_real = (ctypes.c_double * 1)(-1.0)
            status = s.dll.fmi2GetReal(s.component, ref, 1, read_real)
            assert read_real[0] == 0.0
        else:
            read = (ctypes.c_int * 1)(-1)
            status = s.dll.fmi2GetInteger(s.component, ref, 1, read)
            assert read[0] == 0
        assert status == ERROR
        assert _texts(instance)[-1] == f"typed: {message}"
        if not call.startswith("fmi2Get"):  # the refused value is not stored (a get is allowed in the error state)
            assert instance.get(name) == [{"n": 5, "v_x": 0.0}[name]]
    finally:
        s.fmi2FreeInstance(s.component)


def test_do_step_and_last_successful_time_both_ways(track, path):
    s = track.slave
    n_contact = (ctypes.c_uint * 1)(track.fmu.variables["n_contact"].valueReference)
    count = (ctypes.c_int * 1)(-1)
    assert s.dll.fmi2GetInteger(s.component, n_contact, 1, count) == OK and count[0] > 0
    for k in range(3):
        assert s.dll.fmi2DoStep(s.component, 0.01 * k, 0.01, 1) == OK
    time = ctypes.c_double()
    assert s.fmi2GetRealStatus(s.component, fmi2LastSuccessfulTime, ctypes.byref(time)) == OK
    assert time.value == 0.01 * 2 + 0.01


def test_reset_takes_the_new_slave(track_fmu, instantiate, path):
    fresh = instantiate(track_fmu, "fresh")
    fresh.initialize(0.0)
    reset = track_fmu.instantiate("reset", logging_on=True)
    try:
        reset.initialize(0.0)
        reset.set(v_x=2.0)
        reset.step(0.0, 0.01)
        reset.slave.reset()  # pythonfmu makes a new Python slave: start values again
        assert (f"fmi2Reset: {FORWARDED}" in _texts(reset)) == (path == "forwarded")
        reset.initialize(0.0)
        names = [v.name for v in track_fmu.model_description.modelVariables if v.causality == "output"]
        for instance in (fresh, reset):
            instance.step(0.0, 0.01)
        assert reset.get(*names) == fresh.get(*names)
    finally:
        reset.free()


@pytest.mark.parametrize("method, stale", [("get_real", False), ("_refresh_outputs", True)])
def test_an_exception_escaping_a_direct_call_is_fatal(track_fmu, method, stale):
    """Through the slave's get_real (an Integer variable's reference: the shim's fast path leaves it to the
    method) and through the fast path's refresh of stale outputs."""
    instance = track_fmu.instantiate(f"raising in {method}", logging_on=True)
    instance.initialize(0.0)
    slave, = [o for o in gc.get_objects() if isinstance(o, FmuSlave) and o.instance_name == f"raising in {method}"]

    def broken(*arguments):
        raise RuntimeError(f"a bug in {method}")
    setattr(slave, method, broken)  # the shim calls the object's attribute, as pythonfmu does
    slave._outputs_stale = stale
    s = instance.slave
    refs, values = (ctypes.c_uint * 1)(track_fmu.variables["n" if method == "get_real" else "F_L"].valueReference), (
        ctypes.c_double * 1)()
    assert s.dll.fmi2GetReal(s.component, refs, 1, values) == FATAL
    assert _texts(instance)[-1] == f"fmi2GetReal: the slave raised RuntimeError('a bug in {method}')"
    assert s.dll.fmi2DoStep(s.component, 0.0, 0.01, 1) == FATAL  # a fatal instance can only be freed
    s.fmi2FreeInstance(s.component)
    assert not any("leaking" in text for text in _texts(instance))  # pythonfmu's instance was intact


def test_direct_calls_keep_no_memory(track):
    """50 000 steps of direct calls (set, get, get Integer, doStep) grow the process by less than 1 MiB.

    One Python object kept per call would be 200 000 objects, over 5 MiB.
    """
    s = track.slave
    variables = track.fmu.variables
    outputs = [v.valueReference for v in track.fmu.model_description.modelVariables
               if v.causality == "output" and v.type == "Real"]
    refs, values = (ctypes.c_uint * len(outputs))(*outputs), (ctypes.c_double * len(outputs))()
    inputs = (ctypes.c_uint * 2)(variables["v_x"].valueReference, variables["omega_z"].valueReference)
    motion = (ctypes.c_double * 2)(4.0, 0.1)
    count_ref, count = (ctypes.c_uint * 1)(variables["n_contact"].valueReference), (ctypes.c_int * 1)()

    def steps(first: int, n: int) -> None:
        for k in range(first, first + n):
            motion[0] = 4.0 + 1e-6 * k  # a new input: the outputs are computed again
            assert s.dll.fmi2SetReal(s.component, inputs, 2, motion) == OK
            assert s.dll.fmi2GetReal(s.component, refs, len(outputs), values) == OK
            assert s.dll.fmi2GetInteger(s.component, count_ref, 1, count) == OK
            assert s.dll.fmi2DoStep(s.component, 0.01 * k, 0.01, 1) == OK

    steps(0, 5000)  # the first calls make what every later call reuses
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB
    steps(5000, 50000)
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before < 1024


@pytest.mark.parametrize("bad", ["NaN", "out of its range", "an output", "no variable", "a fixed parameter"])
def test_a_set_with_one_refused_value_stores_none_of_its_values(track_fmu, path, bad):
    """fmi2SetReal of three values, the second refused: fmi2Error, and the other two are not stored either."""
    instance = track_fmu.instantiate("all", logging_on=True)
    try:
        s = instance.slave
        instance.initialize(0.0)
        variables = track_fmu.variables
        names = ["v_x", "v_y", "omega_z"]
        before = instance.get(*names)
        refs, values = [variables[name].valueReference for name in names], [2.0, 0.25, 0.1]
        if bad in ("NaN", "out of its range"):
            values[1] = {"NaN": float("nan"), "out of its range": 1e300}[bad]
        else:
            refs[1] = {"an output": variables["F_L"].valueReference, "no variable": 9999,
                       "a fixed parameter": variables["L"].valueReference}[bad]
        status = s.dll.fmi2SetReal(s.component, (ctypes.c_uint * 3)(*refs), 3, (ctypes.c_double * 3)(*values))
        assert status == ERROR
        assert instance.get(*names) == before
        assert _texts(instance)[-1] == f"all: {NONE_STORED.format(3)}"
    finally:
        s.fmi2FreeInstance(s.component)


def test_a_set_integer_with_a_real_variable_stores_none_of_its_values(track_fmu, path):
    """fmi2SetInteger of n = 7 and v_x (a Real variable): fmi2Error, and n stays 5."""
    instance = track_fmu.instantiate("integers", logging_on=True)
    try:
        s = instance.slave
        variables = track_fmu.variables
        refs = (ctypes.c_uint * 2)(variables["n"].valueReference, variables["v_x"].valueReference)
        assert s.dll.fmi2SetInteger(s.component, refs, 2, (ctypes.c_int * 2)(7, 3)) == ERROR
        assert instance.get("n") == [5]
        assert _texts(instance)[-1] == f"integers: {NONE_STORED.format(2)}"
    finally:
        s.fmi2FreeInstance(s.component)


def test_get_real_of_a_run_of_outputs_holding_an_integer_is_an_error_for_it_alone(track, path):
    """Every output, n_contact (an Integer) last: fmi2Error, 0 for n_contact, the Reals as a Real-only read gives."""
    s = track.slave
    outputs = [v for v in track.fmu.model_description.modelVariables if v.causality == "output"]
    assert outputs[-1].name == "n_contact" and all(v.type == "Real" for v in outputs[:-1])
    refs = (ctypes.c_uint * len(outputs))(*(v.valueReference for v in outputs))
    assert list(refs) == list(range(refs[0], refs[0] + len(outputs)))  # one consecutive run
    reals, every = (ctypes.c_double * (len(outputs) - 1))(), (ctypes.c_double * len(outputs))()
    for _ in range(2):  # the run's check made, then taken from the cache
        assert s.dll.fmi2GetReal(s.component, refs, len(outputs) - 1, reals) == OK
        assert s.dll.fmi2GetReal(s.component, refs, len(outputs), every) == ERROR
        assert every[:-1] == reals[:] and every[-1] == 0.0
        assert _texts(track)[-1] == "track: fmi2GetReal of n_contact, an Integer variable; 0 is returned for it"

"""The plain Jacobi executor (cosim.jacobi) through fmpy, against libcosim's Jacobi algorithm."""

from __future__ import annotations

import numpy as np
import pytest

from cosim.jacobi import run_jacobi
from cosim.master import CosimulationError
from cosim.system import Connection
from cosim.third_party import run_libcosim
from track_cosim.scenario import load, scenario_setup
from track_cosim.vehicle import MOTION, SYSTEM_NAME, step_response_connections

pytestmark = pytest.mark.slow  # a third-party tool (libcosim): not in the quick run

STEP = 0.01


@pytest.fixture(scope="module")
def brake_steer(built_fmus):
    ssp = built_fmus[SYSTEM_NAME]
    start_values, inputs = scenario_setup(load("brake-steer"), ssp, STEP)
    return ssp, start_values, inputs


def test_with_every_connection_it_gives_libcosim_s_numbers(brake_steer):
    """Both read every output before they set an input; the same FMUs give the same numbers to rounding."""
    ssp, start_values, inputs = brake_steer
    ours = run_jacobi(ssp, start_values, inputs, 1.0, STEP, MOTION)
    theirs = run_libcosim(ssp, start_values, inputs, 1.0, STEP, MOTION)
    assert ours.columns == theirs.columns
    np.testing.assert_allclose(ours.column("time"), np.arange(101) * STEP, rtol=0, atol=1e-12)
    assert np.max(np.abs(ours.column("chassis.r"))) > 0.1  # it turns
    for name in MOTION:  # libcosim records from the first step on
        np.testing.assert_allclose(ours.column(name)[1:], theirs.column(name), rtol=1e-12, atol=1e-12, err_msg=name)


def test_dropped_connections_leave_their_inputs_at_their_start_values(brake_steer):
    ssp, start_values, inputs = brake_steer
    record = ["track_left.tau_drive", "track_left.dtau_drive_domega_drive", "chassis.dF_L_dv_x_left",
              "transmission.domega_drive_dtau_drive_left"]
    wired = run_jacobi(ssp, start_values, inputs, 0.05, STEP, record)
    dropped = run_jacobi(ssp, start_values, inputs, 0.05, STEP, record, dropped=step_response_connections())
    for name in record[1:]:
        assert np.all(wired.column(name)[1:] != 0.0), name
        assert np.all(dropped.column(name) == 0.0), name  # the FMUs' start values
    assert np.ptp(dropped.column("track_left.tau_drive")) > 100.0  # the physical signals still flow


def test_a_dropped_connection_that_is_not_in_the_system_is_refused(brake_steer):
    ssp, start_values, inputs = brake_steer
    missing = Connection("chassis", "u", "track_left", "v_x")
    with pytest.raises(ValueError, match=r"chassis\.u -> track_left\.v_x"):
        run_jacobi(ssp, start_values, inputs, 0.05, STEP, MOTION, dropped=[missing])


def test_an_unknown_variable_is_refused_by_name(brake_steer):
    ssp, start_values, inputs = brake_steer
    with pytest.raises(KeyError, match="chassis.nothing"):
        run_jacobi(ssp, start_values, inputs, 0.05, STEP, ["chassis.nothing"])


def test_a_failing_step_stops_the_run_with_the_rows_so_far(brake_steer):
    """Without the step derivatives the chassis integrates the friction explicitly: at 0.05 s it diverges
    until an FMU refuses an input; the error names the time and keeps every row before it."""
    ssp, _, inputs = brake_steer
    start_values = scenario_setup(load("brake-steer"), ssp, 0.05)[0]
    with pytest.raises(CosimulationError, match=r"t = \d") as failure:
        run_jacobi(ssp, start_values, inputs, 5.0, 0.05, MOTION, dropped=step_response_connections())
    rows = failure.value.result.rows
    assert 2 < len(rows) < 100 and rows[0, 0] == 0.0 and np.all(np.diff(rows[:, 0]) > 0)
    assert "instance transmission: fmi2SetReal failed at t = " in str(failure.value)
    assert "omega_drive_left" in str(failure.value) and "is refused" in str(failure.value)

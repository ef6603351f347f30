"""The whole vehicle through the real FMUs and the real master (fmpy), against the physics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from track_fmu.load_distribution import contact_positions
from track_cosim import cli
from vehicle_fmus.chassis import ChassisParameters
from cosim.master import Master
from cosim.ssp import write_ssp
from cosim.system import System
from track_cosim.vehicle import SYSTEMS
from track_cosim.scenario import Scenario, load, run_scenario

CHASSIS = ChassisParameters()
WEIGHT = CHASSIS.m * CHASSIS.g


@pytest.fixture(scope="session")
def ssp(built_fmus):
    return built_fmus["TrackedVehicle"]


def settled(result, name, fraction=0.1):
    """Mean of the last ``fraction`` of a column."""
    column = result.column(name)
    return float(np.mean(column[-max(1, int(len(column) * fraction)):]))


def test_straight_running_keeps_yaw_side_slip_and_belt_slip_at_zero(ssp):
    result = run_scenario("straight", ssp, stop_time=2.0)
    assert np.all(np.isfinite(result.rows))
    assert np.max(np.abs(result.column("chassis.r"))) < 1e-12
    assert np.max(np.abs(result.column("chassis.v"))) < 1e-12
    assert np.max(np.abs(result.column("chassis.u") - 4.0)) < 1e-9
    for side in ("left", "right"):
        slip = result.column(f"track_{side}.v_belt") - result.column("chassis.u")
        assert np.max(np.abs(slip)) < 1e-9


def test_at_rest_the_track_loads_carry_the_weight(ssp):
    scenario = Scenario("rest", "at rest", 1.0, 0.01, speed=0.0, inputs={"transmission.M_engine": 0.0})
    result = run_scenario(scenario, ssp)
    total = result.column("chassis.G_left") + result.column("chassis.G_right")
    assert np.max(np.abs(total - WEIGHT)) < 1e-6 * WEIGHT
    assert np.max(np.abs(result.column("track_left.G_wheel[1]") - WEIGHT / 10)) < 1e-6 * WEIGHT


def pivot(ssp, step=0.01):
    scenario = Scenario("pivot", "belts at -1 and +1 m/s", 8.0, step, speed=0.0,
                        parameters={"track_left.drive_mode": 1, "track_right.drive_mode": 1,
                                    "track_left.alpha": 0.0, "track_right.alpha": 0.0},
                        inputs={"track_left.v_belt_cmd": -1.0, "track_right.v_belt_cmd": 1.0,
                                "transmission.M_engine": 0.0})
    return run_scenario(scenario, ssp)


def test_equal_and_opposite_belt_speeds_spin_the_vehicle_about_its_centre(ssp):
    result = pivot(ssp)
    r = settled(result, "chassis.r")
    assert r > 0.1
    assert abs(settled(result, "chassis.u")) < 1e-6 and abs(settled(result, "chassis.v")) < 1e-6
    F_L = {side: settled(result, f"track_{side}.F_L") for side in ("left", "right")}
    M_z = {side: settled(result, f"track_{side}.M_z") for side in ("left", "right")}
    # yaw balance: the tracks' propulsion couple equals the turning resistance
    assert 0.5 * CHASSIS.B * (F_L["right"] - F_L["left"]) == pytest.approx(-(M_z["left"] + M_z["right"]),
                                                                           rel=1e-6)
    # the turning moment is the force law at the settled spin poles (eqs. 3.14-3.16) ...
    G_track, n, L, mu_L, mu_T = WEIGHT / 2, 5, 2.67, 0.7, 0.6
    for side in ("left", "right"):
        e_x, e_y = settled(result, f"track_{side}.e_x"), settled(result, f"track_{side}.e_y")
        moment = 0.0
        for x_q in contact_positions(L, n):
            distance = math.hypot(e_y, x_q - e_x)
            moment += -mu_T * (G_track / n) * (x_q - e_x) / distance * x_q
        assert M_z[side] == pytest.approx(moment, rel=1e-4)
        # ... below the pure-spin value mu_T G L (n+1)/(4n): each track also slips along itself
        assert 0.5 * mu_T * G_track * L * (n + 1) / (4 * n) < abs(M_z[side]) < mu_T * G_track * L * (n + 1) / (4 * n)
    assert mu_L > 0


def test_a_full_brake_cletrac_turn_settles_on_the_kinematic_ratio(ssp):
    result = run_scenario("brake-steer", ssp, stop_time=12.0)
    assert np.all(np.isfinite(result.rows))
    U_p, k_b, omega_s = 0.2, 2.0, 0.05
    ratio = settled(result, "track_right.v_belt") / settled(result, "track_left.v_belt")
    assert ratio == pytest.approx((1 + U_p) / (1 - U_p), rel=1e-3)
    # The drum is held by a regularised brake: it creeps at omega_s M_bs/capacity = omega_s/k_b,
    # and the belt-speed ratio is exactly the Cletrac kinematics (A.16-A.19) of that creep.
    drum = settled(result, "transmission.omega_brake_left")
    assert drum == pytest.approx(omega_s / k_b, rel=0.02)
    carrier, drum, belt_left, belt_right = (result.column(name)[-1] for name in (
        "transmission.omega_carrier", "transmission.omega_brake_left", "track_left.v_belt",
        "track_right.v_belt"))
    delta = drum - carrier
    assert belt_right / belt_left == pytest.approx((carrier - U_p * delta) / (carrier + U_p * delta), rel=1e-5)
    # lateral load transfer in the steady turn: (G_right - G_left)/2 = m a_y h / B
    a_y = settled(result, "chassis.a_y")
    transfer = 0.5 * (settled(result, "chassis.G_right") - settled(result, "chassis.G_left"))
    assert a_y > 1.0
    assert transfer == pytest.approx(CHASSIS.m * a_y * CHASSIS.h / CHASSIS.B, rel=0.01)


@pytest.mark.parametrize("step", [1e-4, 1e-3, 1e-2, 0.1])
def test_the_coupled_system_is_stable_at_every_step(ssp, step):
    stop = 0.5 if step == 1e-4 else 3.0
    result = run_scenario("brake-steer", ssp, step=step, stop_time=stop)
    assert np.all(np.isfinite(result.rows))
    assert np.max(np.abs(result.column("chassis.r"))) < 1.5
    assert np.max(np.abs(result.column("chassis.u"))) < 10.0


# The track inputs by which it takes the drive torque again at the current sprocket speeds (docs/coupling.md).
_TORQUE_AGAIN = ("dtau_drive_domega_drive", "dtau_drive_domega_other", "omega_drive_ref", "omega_other_ref",
                 "omega_drive_now", "omega_other_now")


@pytest.mark.parametrize("scenario,system,step", [("brake-steer", "TrackedVehicle", 0.01),
                                                  ("brake-steer", "TrackedVehicle", 0.1),
                                                  ("speed-hold", "TrackedVehicleWithDriver", 0.1)])
def test_in_the_own_master_the_drive_torque_s_slopes_change_nothing_bit_for_bit(built_fmus, tmp_path, scenario,
                                                                               system, step):
    """The master hands the tracks the speeds the torques were solved for: every correction is 0.0."""
    full = SYSTEMS[system]
    without = System(full.instances, [c for c in full.connections if c.input not in _TORQUE_AGAIN])
    assert len(full.connections) - len(without.connections) == 2 * len(_TORQUE_AGAIN)
    fmus = {identifier: built_fmus[identifier] for identifier in set(full.instances.values())}
    plain = write_ssp(tmp_path / f"{system}.ssp", fmus, system, without)
    a = run_scenario(scenario, built_fmus[system], step=step, stop_time=2.0)
    b = run_scenario(scenario, plain, step=step, stop_time=2.0)
    assert a.columns == b.columns and np.max(np.abs(a.column("chassis.r"))) > 0.1
    assert np.array_equal(a.rows, b.rows)


def test_a_failing_fmu_input_stops_the_run_naming_instance_variable_and_time(ssp, tmp_path, capsys):
    scenario = tmp_path / "failing.toml"
    scenario.write_text('description = "NaN engine torque at 0.3 s"\nstop_time = 1.0\nstep = 0.01\n'
                        'speed = 4.0\n[inputs]\n'
                        '"transmission.M_engine" = { table = [[0.0, 0.0], [0.3, 0.0], [0.3, nan]] }\n')
    code = cli.main(["run", str(scenario), "--ssp", str(ssp), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 1
    assert "instance transmission" in err and "M_engine" in err and "t = 0.3 s" in err and "nan" in err
    rows = np.loadtxt(tmp_path / "out" / "failing.csv", delimiter=",", skiprows=2)  # names, units
    assert rows[-1, 0] == pytest.approx(0.29) and len(rows) == 30  # every step before the failure


def test_cli_writes_csv_and_plot(ssp, tmp_path):
    assert cli.main(["run", "straight", "--stop", "0.2", "--ssp", str(ssp), "--out", str(tmp_path)]) == 0
    header = (tmp_path / "straight.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "time" and "chassis.r" in header and "track_left.F_L" in header
    assert (tmp_path / "straight.png").stat().st_size > 10_000
    assert load("straight").speed == 4.0


def test_runs_on_reset_instances_equal_fresh_runs(ssp):
    """run_scenarios reuses the instances through fmi2Reset: each run is the same as a fresh one."""
    from track_cosim.scenario import run_scenarios

    brake, straight = load("brake-steer"), load("straight")
    reused = run_scenarios([brake, straight, brake], ssp, stop_time=1.0)
    fresh = [run_scenario(s, ssp, stop_time=1.0) for s in (brake, straight)]
    assert np.array_equal(reused[0].rows, fresh[0].rows) and np.array_equal(reused[2].rows, fresh[0].rows)
    assert np.array_equal(reused[1].rows, fresh[1].rows)


def test_the_master_reads_each_instance_once_and_sets_each_target_once_between_its_reads(built_fmus):
    """17 FMI calls per step for the vehicle: 4 reads (+2 of Integers), 6 sets, 4 doSteps, the chassis's record.

    The schedule sets the tracks (level 0), the chassis, the transmission and each track with the two
    sprocket speeds (its own connected back, the other track's; level 1), the tracks with the drive
    torques (level 2); nothing reads a track between its sets of levels 1 and 2, so the master makes
    them one fmi2SetReal of level 2, with the values of both levels' reads.
    """
    with Master(built_fmus["TrackedVehicle"]) as master:
        reads = [reader.instance.name for level in master._levels for reader in level.readers]
        sets = [(k, setter.target.name) for k, level in enumerate(master._levels) for setter in level.setters]
        assert sorted(reads) == sorted(master.instances)  # every instance read once per step ...
        # ... and that read is its record, but the chassis's (a_x, a_y depend on the forces set after it)
        assert [reader.instance.name for reader in master._recorded_late] == ["chassis"]
        assert sorted(sets) == [(0, "track_left"), (0, "track_right"), (1, "chassis"), (1, "transmission"),
                                (2, "track_left"), (2, "track_right")]
        joined = {setter.target.name: setter.wires for setter in master._levels[2].setters}
        assert joined["track_left"][:2] == ["track_left.omega_drive -> track_left.omega_drive_now",
                                            "track_right.omega_drive -> track_left.omega_other_now"]
        assert joined["track_left"][2] == "transmission.tau_drive_left -> track_left.tau_drive"

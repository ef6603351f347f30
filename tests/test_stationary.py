"""The stationary (Jakobsson) solver: its balances, Wong's closed forms in their limits, every branch of
turns, the critical speed as the limit of existence, stability, and the speed-held co-simulation."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import root

from track_fmu.track import Track, TrackParameters
from track_cosim import cli
from track_cosim.balance import Balance, CurveEquations
from vehicle_fmus.chassis import Chassis, ChassisParameters, ChassisState
from vehicle_fmus.cletrac import CletracParameters, generalized_forces, stationary_torques
from track_cosim.scenario import load, run_scenario
from track_cosim.stationary import (NoStationaryTurn, brake_steer_torques, critical_speed, largest_ratio,
                                     stability, steady_turn, steady_turn_radius, steady_turns,
                                     tightest_turn)

# The solver's closed forms, its balance and the critical speed run in the quick run; the scans of
# whole curves, the co-simulation and the command are marked slow.
slow = pytest.mark.slow

CRITICAL_SPEED = 5.585
"""The critical speed [m/s] of the reference vehicle's full-brake turn (U = 1.5) the README states."""


def test_the_turn_balances_forces_and_moments():
    chassis = ChassisParameters()
    turn = steady_turn(4.0, 1.5)
    left, right = turn.tracks
    m, B = chassis.m, chassis.B
    assert left.F_L + right.F_L == pytest.approx(-m * turn.lateral_speed * turn.yaw_rate, rel=1e-8)
    assert left.F_T + right.F_T == pytest.approx(m * turn.speed * turn.yaw_rate, rel=1e-8)
    assert left.M_z + right.M_z - 0.5 * B * (left.F_L - right.F_L) == pytest.approx(0.0, abs=1e-6 * m)
    # lateral load transfer m a_y h / B, exactly (static deflection of the suspension)
    transfer = 0.5 * (sum(right.wheel_loads) - sum(left.wheel_loads))
    assert transfer == pytest.approx(m * turn.lateral_acceleration * chassis.h / B, rel=1e-8)
    assert turn.ratio == pytest.approx(1.5, rel=1e-12)
    # spin poles from the track velocities (eqs. 3.5-3.6)
    v_y = turn.lateral_speed  # x_t = 0
    assert left.e_x == pytest.approx(-v_y / turn.yaw_rate, rel=1e-9)


def test_the_compiled_balance_is_the_chassis_and_track_equations():
    """The residuals of track_cosim.balance, recomputed here from the chassis's track inputs and the force law."""
    chassis, track = Chassis(ChassisParameters(x_t=0.3)), Track(TrackParameters())
    p = chassis.parameters
    speed, r, v, belts, q = 4.0, 0.3, -0.05, (3.6, 4.4), (-0.002, 0.004, 0.001)
    residuals, left, right = Balance(chassis, track).residuals(speed, r, v, *belts, *q)
    state = ChassisState(0.0, 0.0, 0.0, speed, v, r, *q, 0.0, 0.0, 0.0, 0.0, 0.0)
    tracks = [track.respond(*inputs, belt) for inputs, belt in zip(chassis.track_inputs(state), belts)]
    assert (left, right) == tuple(tracks)
    sum_L, sum_T = tracks[0].F_L + tracks[1].F_L, tracks[0].F_T + tracks[1].F_T
    weight = p.m * p.g
    load = (0.0, p.h * sum_T, -p.h * sum_L)
    expected = [(sum_L + p.m * v * r) / weight, (sum_T - p.m * speed * r) / weight,
                sum(t.M_z + p.x_t * t.F_T - y * t.F_L for t, y in zip(tracks, chassis.track_y))
                / (weight * track.parameters.L),
                *((sum(chassis.stiffness[i][j] * q[j] for j in range(3)) - load[i]) / weight for i in range(3))]
    assert residuals == pytest.approx(expected, rel=1e-12, abs=1e-15)
    assert residuals != pytest.approx([0.0] * 6, abs=1e-3)  # a state off the balance: the residuals say so


def test_root_returns_the_corrector_equations_at_the_point_it_returns():
    """The continuation checks the balance from scipy's hybr result (its ``fun``) instead of evaluating it
    again: that is the equations at the returned ``x``, bit for bit."""
    vehicle = Balance(Chassis(ChassisParameters()), Track(TrackParameters()))
    predicted = [0.3, -0.05, 3.7, 4.3, 0.0, 0.0, 0.0]
    equations = CurveEquations(vehicle, 4.0, (1.5, 4.0, 4.0, 4.0), predicted, [0.6, -0.2, 0.5, 0.6])
    solution = root(equations, predicted, method="hybr", options={"xtol": 1e-12})
    assert solution.success
    assert list(solution.fun) == equations(solution.x)
    assert max(abs(x) for x in solution.fun) < 1e-9


def test_the_corrector_equations_repeat_only_the_first_point_from_memory():
    """scipy's root evaluates at its starting point twice: the second call at the same bytes gets the first
    answer, any other point is evaluated."""
    vehicle = Balance(Chassis(ChassisParameters()), Track(TrackParameters()))
    x = np.array([0.3, -0.05, 3.7, 4.3, 0.0, 0.001, 0.0])
    y = x.copy()
    y[0] += 0.01

    def equations():
        return CurveEquations(vehicle, 4.0, (1.5, 4.0, 4.0, 4.0), list(x), [0.6, -0.2, 0.5, 0.6])

    repeated = equations()
    assert repeated(x) == repeated(x.copy()) == equations()(x)
    moved = equations()
    assert moved(x) != moved(y)
    assert moved(y) == equations()(y)


def test_radius_entry_and_ratio_entry_agree():
    by_ratio = steady_turn(3.0, 1.5)
    by_radius = steady_turn_radius(3.0, by_ratio.radius)
    assert by_radius.yaw_rate == pytest.approx(by_ratio.yaw_rate, rel=1e-8)
    assert by_radius.ratio == pytest.approx(1.5, rel=1e-8)


@slow
def test_the_tightest_turn_at_a_speed_is_the_limit_of_the_radius_entry():
    """At 4 m/s the least CG path radius along the curve of turns (3.4305 m, above the friction's
    u^2/(mu_L g) = 2.33 m) is solvable from the radius entry just above it and refused just below it,
    with that radius named; near the fold at 1 m/s, where the solve from straight running fails,
    the radius entry finds the turn from the curve."""
    tightest, _ = tightest_turn(4.0)
    assert tightest == pytest.approx(3.4305, abs=1e-4)
    assert tightest > 4.0 ** 2 / (TrackParameters().mu_L * ChassisParameters().g)
    assert steady_turn_radius(4.0, tightest * 1.0001).radius == pytest.approx(tightest * 1.0001, rel=1e-9)
    with pytest.raises(NoStationaryTurn, match="tightest stationary turn at this speed has a CG path radius of "
                                               "3.4305 m") as refused:
        steady_turn_radius(4.0, 3.0)
    assert refused.value.tightest == tightest
    near_fold = steady_turn_radius(1.0, tightest_turn(1.0)[0] * 1.0004)
    assert near_fold.radius == pytest.approx(tightest_turn(1.0)[0] * 1.0004, rel=1e-9)


def test_the_turns_are_memoised_by_every_argument_and_its_type():
    """Asked again, the solver gives the same turns; another parameter set, or the same values of
    another type, are solved for themselves, and changing a returned list changes no later answer."""
    first = steady_turns(4.0, 1.5, first_only=True)
    first.append("changed by the caller")
    again = steady_turns(4.0, 1.5, first_only=True)
    assert len(again) == 1 and again[0] == first[0]
    integer_speed = steady_turns(4, 1.5, first_only=True)[0]
    assert type(integer_speed.speed) is int and type(again[0].speed) is float
    slippery = steady_turns(4.0, 1.5, track_parameters=TrackParameters(mu_T=0.5), first_only=True)[0]
    assert slippery.yaw_rate != again[0].yaw_rate
    assert steady_turns(4.0, 1.5, track_parameters=TrackParameters(), first_only=True) == again


@pytest.mark.parametrize("n", [21, 201])
def test_low_speed_uniform_load_many_wheels_reaches_wongs_closed_form(n):
    """Low speed (no load transfer), uniform load, a tread wide against the track: each track
    turns about its own centre, its turning moment is the pure-spin value mu G L (n+1)/(4n), and
    the thrusts are +-mu W L (n+1)/(4 n B), Wong's mu W L/(4B) as n grows."""
    mu, L = 0.6, 1.0
    errors, moment_errors = [], []
    for ratio_B_to_L in (2, 4, 8, 16, 32):
        B = ratio_B_to_L * L
        chassis = ChassisParameters(B=B, h=0.01)
        track = TrackParameters(L=L, n=n, alpha=0.0, v_s=1e-6, mu_L=mu, mu_T=mu)
        weight = chassis.m * chassis.g
        turn = steady_turn_radius(0.02, B, chassis, track)
        closed_form = mu * weight * L * (n + 1) / (4 * n * B)
        errors.append(abs(turn.tracks[1].F_L / closed_form - 1.0))
        assert -turn.tracks[0].F_L == pytest.approx(turn.tracks[1].F_L, rel=1e-6)
        moment_errors.append(abs(-turn.tracks[0].M_z / (mu * weight / 2 * L * (n + 1) / (4 * n)) - 1.0))
    assert errors == sorted(errors, reverse=True) and errors[-1] < 1e-4
    # the pure-spin moment: (n+1)/(4n) of mu G L, not the continuous track's 1/4 (4.8 % apart at
    # n = 21); within 2 % at B = 2 L (the tracks' spin poles still move), to 1e-4 at B = 32 L
    assert moment_errors == sorted(moment_errors, reverse=True)
    assert moment_errors[0] < 0.02 and moment_errors[-1] < 1e-4
    wong = mu * weight * L / (4 * B)
    assert turn.tracks[1].F_L == pytest.approx(wong, rel=1.1 / n)


def test_the_critical_speed_is_the_readmes_figure():
    """5.585 m/s at U = 1.5, to the bisection's 1e-3 m/s (a speed 0.09 m/s lower fails), and the
    README and the report say that figure."""
    limit = critical_speed(1.5)
    assert limit == pytest.approx(CRITICAL_SPEED, abs=1e-3)
    assert f"{limit:.3f}" == f"{CRITICAL_SPEED:.3f}"
    root_dir = Path(__file__).resolve().parents[1]
    texts = [path.read_text() for path in [root_dir / "README.md", *sorted((root_dir / "docs").glob("*.md"))]]
    assert any(f"critical speed of {CRITICAL_SPEED:.3f} m/s" in " ".join(text.split()) for text in texts)


@slow
def test_no_stationary_turn_above_the_critical_speed_between_5_and_6_m_s():
    limit = critical_speed(1.5)
    assert limit == pytest.approx(CRITICAL_SPEED, abs=1e-3)
    steady_turn(limit - 0.01, 1.5)
    with pytest.raises(NoStationaryTurn, match="no stationary turn"):
        steady_turn(limit + 0.05, 1.5)
    with pytest.raises(NoStationaryTurn):
        steady_turn(6.0, 1.5)


def _balance_errors(turn, chassis=ChassisParameters()):
    """The stationary balances recomputed from the turn's track forces, relative to the weight."""
    left, right = turn.tracks
    m, B, weight = chassis.m, chassis.B, chassis.m * chassis.g
    return (abs(left.F_L + right.F_L + m * turn.lateral_speed * turn.yaw_rate) / weight,
            abs(left.F_T + right.F_T - m * turn.speed * turn.yaw_rate) / weight,
            abs(left.M_z + right.M_z - 0.5 * B * (left.F_L - right.F_L)) / (weight * B))


def _recount(speed, ratio, v_end=-6.0, samples=1200):
    """An independent count of the turns: continuation in the lateral speed v (not along the curve),
    solving at each v for yaw rate, inner belt, ratio and deflection, and counting U = ratio crossings."""
    chassis, track = Chassis(ChassisParameters()), Track(TrackParameters())
    p = chassis.parameters
    r0 = 1e-3
    z = [r0, speed - 0.5 * p.B * r0, (speed + 0.5 * p.B * r0) / (speed - 0.5 * p.B * r0), 0.0, 0.0, 0.0]
    crossings, last = 0, None
    for v in np.linspace(-1e-5, v_end, samples):
        def residuals(z):
            state = ChassisState(0.0, 0.0, 0.0, speed, v, z[0], *z[3:], 0.0, 0.0, 0.0, 0.0, 0.0)
            tracks = [track.respond(*inputs, belt)
                      for inputs, belt in zip(chassis.track_inputs(state), (z[1], z[1] * z[2]))]
            load = (0.0, p.h * sum(t.F_T for t in tracks), -p.h * sum(t.F_L for t in tracks))
            deflection = [sum(chassis.stiffness[i][j] * z[3 + j] for j in range(3)) - load[i] for i in range(3)]
            weight = p.m * p.g
            return [(sum(t.F_L for t in tracks) + p.m * v * z[0]) / weight,
                    (sum(t.F_T for t in tracks) - p.m * speed * z[0]) / weight,
                    sum(t.M_z - y * t.F_L for t, y in zip(tracks, chassis.track_y)) / (weight * track.parameters.L),
                    *(d / weight for d in deflection)]
        solution = root(residuals, z, method="hybr", options={"xtol": 1e-12})
        assert max(abs(x) for x in solution.fun) < 1e-9, f"the v-continuation lost the curve at v = {v}"
        z = list(solution.x)
        if last is not None and (last - ratio) * (z[2] - ratio) < 0.0:
            crossings += 1
        last = z[2]
    return crossings


@slow
def test_both_branches_at_5_5_m_s_are_solved_and_balanced():
    """At 5.5 m/s U along the turns has a low-slip and a large-slip hump; at U = 1.478 (between the dip
    and the low-slip top) the ratio crosses both humps twice: four turns, every one balanced."""
    turns = steady_turns(5.5, 1.478)
    assert [t.branch for t in turns] == ["low-slip", "large-slip", "large-slip", "large-slip"]
    assert [t.index for t in turns] == [1, 2, 3, 4]
    assert [t.lateral_speed for t in turns] == sorted((t.lateral_speed for t in turns), reverse=True)
    for turn in turns:
        assert max(_balance_errors(turn)) < 1e-8
        assert turn.ratio == pytest.approx(1.478, rel=1e-9) and turn.yaw_rate > 0.0
        assert turn.radius == pytest.approx(math.hypot(turn.speed, turn.lateral_speed) / turn.yaw_rate)
    assert _recount(5.5, 1.478) == len(turns)
    # at the full-brake ratio 1.5 the low-slip branch has ended (at 5.42 m/s): two large-slip turns,
    # the one with r about 0.96 rad/s and v about -1.3 m/s stable, the other unstable
    full_brake = steady_turns(5.5, 1.5)
    assert [t.branch for t in full_brake] == ["large-slip", "large-slip"]
    assert 0.9 < full_brake[0].yaw_rate < 1.0 and -1.4 < full_brake[0].lateral_speed < -1.2
    for turn in full_brake:
        assert max(_balance_errors(turn)) < 1e-8 and turn.ratio == pytest.approx(1.5, rel=1e-9)
    assert _recount(5.5, 1.5) == 2
    assert [stability(t).stable for t in full_brake] == [True, False]
    assert steady_turn(5.5, 1.5) == full_brake[0]


@slow
def test_stability_alternates_along_the_curve_and_the_low_slip_turn_is_stable():
    """Along the curve of turns a stable and an unstable turn alternate (the ratio's crossings of U
    rise and fall in turn); the low-slip turn the co-simulation settles on below 5 m/s is stable."""
    assert [stability(t).stable for t in steady_turns(5.5, 1.478)] == [True, False, True, False]
    for speed in (2.0, 4.0):
        low, *others = steady_turns(speed, 1.5)
        assert low.branch == "low-slip" and stability(low).stable
        assert others and not any(stability(t).stable for t in others)
        eigenvalues = stability(low).eigenvalues
        assert all(z.real < 0.0 for z in eigenvalues)


@slow
def test_the_critical_speed_is_the_limit_of_existence_over_every_branch():
    limit = critical_speed(1.5)
    assert limit == pytest.approx(CRITICAL_SPEED, abs=1e-3)
    below, above = steady_turns(limit - 0.005, 1.5), steady_turns(limit + 0.005, 1.5)
    assert below and all(t.branch == "large-slip" for t in below) and above == []
    for turn in below:
        assert max(_balance_errors(turn)) < 1e-8
    # the fold: the top of U over the curve comes down to the ratio there
    assert largest_ratio(limit) == pytest.approx(1.5, abs=1e-3)
    assert largest_ratio(limit - 0.05) > 1.5 > largest_ratio(limit + 0.05)
    # the low-slip branch alone ends lower (where the previous solver stopped)
    assert any(t.branch == "low-slip" for t in steady_turns(5.40, 1.5))
    assert not any(t.branch == "low-slip" for t in steady_turns(5.45, 1.5))


@slow
def test_the_speed_held_run_at_5_5_m_s_settles_on_the_large_slip_turn(built_fmus):
    """The speed family's scenario (driver holding the speed, inner drum held) at 5.5 m/s, a coarse
    step: it settles on the stable large-slip turn of the solver (at the run's own speed and belt ratio)."""
    ssp = built_fmus["TrackedVehicleWithDriver"]
    result = run_scenario(replace(load("speed-hold"), speed=5.5), ssp, step=0.05, stop_time=40.0)
    time_ = result.column("time")
    last = time_ >= time_[-1] - 5.0
    u, v, r = (result.column(f"chassis.{name}") for name in ("u", "v", "r"))
    for signal in (u, v, r):
        assert np.ptp(signal[last]) < 1e-4 * abs(signal[-1])  # settled
    ratio = result.column("track_right.v_belt")[-1] / result.column("track_left.v_belt")[-1]
    assert ratio == pytest.approx(1.5, abs=1e-3)
    turns = steady_turns(float(u[-1]), float(ratio))
    settled = min(turns, key=lambda t: abs(t.yaw_rate - r[-1]))
    assert settled.branch == "large-slip" and stability(settled).stable
    assert settled.yaw_rate == pytest.approx(r[-1], rel=1e-3)
    assert settled.lateral_speed == pytest.approx(v[-1], rel=1e-3)
    assert not any(t.branch == "low-slip" for t in turns)


def test_cletrac_torques_hold_the_stationary_turn():
    parameters = CletracParameters()
    turn = steady_turn(4.0, 1.5)
    torques = stationary_torques(parameters, *turn.sprocket_torques)
    M_2, M_4 = (-t / parameters.U_t for t in turn.sprocket_torques)
    Q_c, Q_delta = generalized_forces(parameters.U_p, parameters.U_m * torques.engine, M_2, M_4,
                                      -torques.brake, 0.0)
    assert Q_c == pytest.approx(0.0, abs=1e-9) and Q_delta == pytest.approx(0.0, abs=1e-9)  # A.22, A.24
    assert torques.brake > 0.0 and torques.engine > 0.0
    # the sprockets' power comes from the engine (the held drum takes none)
    sprocket_power = sum(t * v / 0.3 for t, v in zip(turn.sprocket_torques, turn.belt_speeds))
    carrier = 0.5 * sum(turn.belt_speeds) / 0.3 * parameters.U_t
    assert torques.engine * parameters.U_m * carrier == pytest.approx(sprocket_power, rel=1e-9)
    assert brake_steer_torques(4.0, 2.0) == pytest.approx((torques.engine, 2.0 * torques.brake))


@slow
def test_steady_command_prints_every_turn_and_reports_the_critical_speed(capsys):
    assert cli.main(["steady", "--speed", "4"]) == 0
    out = capsys.readouterr().out
    assert "yaw rate" in out and "spin pole e_y" in out and "brake torque M_bs" in out
    assert "CG path radius" in out and "side-slip" in out
    assert cli.main(["steady", "--speed", "5.5"]) == 0
    out = capsys.readouterr().out
    rows = [line.split() for line in out.splitlines() if line[:2].strip().isdigit()]
    turns = steady_turns(5.5, 1.5)
    assert len(rows) == len(turns) == 2
    for row, turn in zip(rows, turns):
        assert row[1] == turn.branch and float(row[2]) == pytest.approx(turn.yaw_rate, abs=1e-5)
        assert float(row[3]) == pytest.approx(turn.lateral_speed, abs=1e-5)
        assert float(row[4]) == pytest.approx(turn.radius, abs=1e-4)
        assert row[-1] == ("stable" if stability(turn).stable else "unstable")
    assert cli.main(["steady", "--speed", "6"]) == 1
    err = capsys.readouterr().err
    assert "no stationary turn" in err and f"critical speed {critical_speed(1.5):.3f}" in err
    for speed in ("-1", "0"):
        assert cli.main(["steady", "--speed", speed]) == 2
        err = capsys.readouterr().err
        assert "speed must be positive" in err and "critical" not in err
    assert cli.main(["steady", "--speed", "4", "--brake", "right"]) == 0
    assert "right turn" in capsys.readouterr().out
    assert math.isfinite(steady_turn(1.0, 1.2).radius)


@slow
@pytest.mark.parametrize("n", [3, 10, 20])
def test_a_stationary_turn_exists_below_the_critical_speed_for_any_number_of_wheels(n):
    """With tension unloading and lift-off the loads are continuous, so the balance has its root."""
    track = TrackParameters(n=n)
    limit = critical_speed(1.5, None, track)
    assert 5.0 < limit < 6.0
    for speed in (1.0, 2.0, 3.0, 4.0, 0.95 * limit):
        assert steady_turn(speed, 1.5, None, track).yaw_rate > 0.0

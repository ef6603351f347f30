"""The summary figures of :mod:`track_cosim.metrics` against closed forms, and the report and a sweep
agreeing on the same run."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from fmpy import read_model_description

from track_cosim import manoeuvres, metrics
from vehicle_fmus.cletrac import CletracParameters
from track_cosim.metrics import SettleCriterion, cg_path_radius, drum_stop_time, settling
from track_cosim.scenario import load, run_scenario
from track_cosim.sweep import run_point

CRITERION = SettleCriterion()


def _constant(time, value):
    return np.full_like(time, value)


def _reference_holds(time, r, speed, c: SettleCriterion) -> np.ndarray:
    """The criterion at every record time, straight from its definition (one window at a time)."""
    holds = np.zeros(len(time), dtype=bool)
    for k, t in enumerate(time):
        if t - time[0] < c.window - 1e-9:
            continue
        w = (time >= t - c.window - 1e-9) & (time <= t)
        holds[k] = (np.all(np.isfinite(r[w])) and np.all(np.isfinite(speed[w]))
                    and np.ptp(r[w]) <= c.yaw_rate_floor + c.relative * abs(np.mean(r[w]))
                    and np.ptp(speed[w]) <= c.speed_floor + c.relative * abs(np.mean(speed[w])))
    return holds


def _exponential_settle_time(final, amplitude, tau, floor, c: SettleCriterion) -> float:
    """When ``final - amplitude exp(-t/tau)`` first meets the criterion (continuous record).

    Over ``[t - W, t]`` it changes by ``A g x`` with ``x = exp(-t/tau)``, ``g = exp(W/tau) - 1``,
    and its mean is ``final - A (tau/W) g x``; the criterion ``A g x <= floor + rel (final - A (tau/W) g x)``
    holds from ``x* = (floor + rel final) / (A g (1 + rel tau/W))`` on.
    """
    g = math.expm1(c.window / tau)
    x = (floor + c.relative * final) / (amplitude * g * (1.0 + c.relative * tau / c.window))
    return -tau * math.log(x)


# ---- settled -----------------------------------------------------------------------------------
def test_a_decaying_exponential_settles_at_the_closed_form_time():
    time = np.linspace(0.0, 30.0, 30_001)
    dt = time[1]
    yaw_rate = 0.5 - 0.5 * np.exp(-time / 2.0)  # the yaw rate building up to its stationary value
    expected = _exponential_settle_time(0.5, 0.5, 2.0, CRITERION.yaw_rate_floor, CRITERION)
    assert 8.0 < expected < 20.0  # the case is not trivial: later than the window, earlier than the end
    figures = settling(time, _constant(time, 4.0), _constant(time, 0.5), yaw_rate)
    assert figures.settled and figures.settle_time == pytest.approx(expected, abs=2 * dt)
    # stopped before that time the run is not settled; the settle time does not depend on the stop time
    before = time <= expected - 0.05
    assert not settling(time[before], _constant(time, 4.0)[before], _constant(time, 0.5)[before],
                        yaw_rate[before]).settled
    later = time <= expected + 1.0
    assert settling(time[later], _constant(time, 4.0)[later], _constant(time, 0.5)[later],
                    yaw_rate[later]).settle_time == figures.settle_time
    # the final window's figures are its max - min and its means
    last = time >= 28.0 - 1e-9
    assert figures.yaw_rate_change == pytest.approx(np.ptp(yaw_rate[last]), rel=1e-12)
    assert figures.yaw_rate == pytest.approx(np.mean(yaw_rate[last]), rel=1e-12)
    assert figures.speed == pytest.approx(math.hypot(4.0, 0.5)) and figures.speed_change == 0.0


def test_speed_and_yaw_rate_each_must_settle_the_later_one_counts():
    time = np.linspace(0.0, 40.0, 8_001)
    yaw_rate = 0.55 - 0.3 * np.exp(-time / 1.5)
    speed = 4.0 - 1.5 * np.exp(-time / 3.0)  # forward speed, no side slip: the CG speed
    t_yaw = _exponential_settle_time(0.55, 0.3, 1.5, CRITERION.yaw_rate_floor, CRITERION)
    t_speed = _exponential_settle_time(4.0, 1.5, 3.0, CRITERION.speed_floor, CRITERION)
    assert t_speed > t_yaw + 1.0
    figures = settling(time, speed, np.zeros_like(time), yaw_rate)
    assert figures.settle_time == pytest.approx(t_speed, abs=2 * time[1])
    assert settling(time, _constant(time, 4.0), np.zeros_like(time), yaw_rate).settle_time == \
        pytest.approx(t_yaw, abs=2 * time[1])


def test_an_oscillation_above_the_tolerance_never_settles():
    period, amplitude, mean = 5.0, 0.01, 0.5
    time = np.linspace(0.0, 60.0, 12_001)
    yaw_rate = mean + amplitude * np.sin(2.0 * np.pi * time / period)
    # the smallest change over a window is about an extremum: A (1 - cos(pi W / P))
    least = amplitude * (1.0 - math.cos(math.pi * CRITERION.window / period))
    assert least > CRITERION.yaw_rate_tolerance(mean + amplitude)
    for stop in np.arange(2.0, 60.0, 0.37):
        kept = time <= stop
        figures = settling(time[kept], _constant(time, 4.0)[kept], np.zeros(kept.sum()), yaw_rate[kept])
        assert not figures.settled and math.isnan(figures.settle_time)
    # the same oscillation below the tolerance is a stationary motion within it
    small = mean + 0.2 * least * np.sin(2.0 * np.pi * time / period)
    assert settling(time, _constant(time, 4.0), np.zeros_like(time), small).settle_time == \
        pytest.approx(CRITERION.window)


def test_the_settle_time_is_the_start_of_the_last_unbroken_run_of_the_criterion():
    rng = np.random.default_rng(7)
    time = np.linspace(0.0, 20.0, 2_001)
    yaw_rate = 0.5 + np.exp(-time / 2.0) * rng.normal(0.0, 0.05, len(time))  # noise dying out ...
    yaw_rate += 0.02 * np.exp(-((time - 12.0) / 0.3) ** 2)  # ... and a gust after it has settled once
    speed = 4.0 + 0.3 * np.exp(-time / 2.0) * np.sin(3.0 * time)
    u, v = speed * math.cos(0.1), speed * math.sin(0.1)
    holds = _reference_holds(time, yaw_rate, speed, CRITERION)
    assert holds[-1] and not holds.all() and not holds[np.flatnonzero(holds)[0]:].all()  # holds, fails, holds
    for k in range(0, len(time), 7):  # the run stopped at every 7th record time
        figures = settling(time[:k + 1], u[:k + 1], v[:k + 1], yaw_rate[:k + 1])
        assert figures.settled == holds[k]
        if holds[k]:
            assert figures.settle_time == time[np.flatnonzero(~holds[:k + 1])[-1] + 1]


def test_a_run_shorter_than_the_window_or_with_a_nan_in_it_is_not_settled():
    time = np.linspace(0.0, 1.5, 151)
    figures = settling(time, _constant(time, 4.0), np.zeros_like(time), _constant(time, 0.5))
    assert not figures.settled and math.isnan(figures.yaw_rate_change)
    time = np.linspace(0.0, 10.0, 1_001)
    yaw_rate = _constant(time, 0.5)
    yaw_rate[950] = math.nan  # in the last 2 s
    assert not settling(time, _constant(time, 4.0), np.zeros_like(time), yaw_rate).settled
    yaw_rate[950], yaw_rate[50] = 0.5, math.nan  # at 0.5 s: settled once the (closed) window has passed it
    figures = settling(time, _constant(time, 4.0), np.zeros_like(time), yaw_rate)
    assert figures.settled and figures.settle_time == pytest.approx(0.5 + CRITERION.window + time[1])


def test_straight_running_and_standstill_settle_on_the_absolute_tolerances():
    time = np.linspace(0.0, 5.0, 501)
    wobble = 0.4 * CRITERION.yaw_rate_floor * np.sin(2.0 * np.pi * time)
    straight = settling(time, _constant(time, 4.0), np.zeros_like(time), wobble)
    assert straight.settled and abs(straight.yaw_rate) < CRITERION.yaw_rate_floor
    creep = 0.4 * CRITERION.speed_floor * (1.0 + np.sin(2.0 * np.pi * time)) / 2.0
    assert settling(time, creep, np.zeros_like(time), np.zeros_like(time)).settled
    assert not settling(time, 3.0 * creep, np.zeros_like(time), np.zeros_like(time)).settled


# ---- the CG path radius ------------------------------------------------------------------------
@pytest.mark.parametrize("turn", [1.0, -1.0], ids=["left", "right"])
def test_a_circle_with_side_slip_has_its_analytic_cg_path_radius(turn):
    radius, path_speed, slip = 7.3, 4.0, math.radians(8.5)  # about the full-brake turn at 4 m/s
    omega = turn * path_speed / radius
    time = np.linspace(0.0, 10.0, 100_001)
    angle = omega * time  # the CG's position angle about the centre
    X, Y = radius * np.sin(angle) * turn, -radius * np.cos(angle) * turn + turn * radius
    heading = angle - turn * slip  # the body's x axis, turned by the slip angle away from the path
    X_dot, Y_dot = np.gradient(X, time), np.gradient(Y, time)
    u = X_dot * np.cos(heading) + Y_dot * np.sin(heading)
    v = -X_dot * np.sin(heading) + Y_dot * np.cos(heading)
    r = np.gradient(heading, time)
    inner = slice(1, -1)
    assert np.allclose(np.abs(v[inner]), path_speed * math.sin(slip), rtol=1e-6)  # side slip
    assert np.allclose(cg_path_radius(u[inner], v[inner], r[inner]), radius, rtol=1e-6)
    assert np.all(u[inner] / np.abs(r[inner]) < radius * (1.0 - 0.01))  # u/r is the radius times cos(slip)
    figures = settling(time, u, v, r)
    assert figures.settled and figures.radius == pytest.approx(radius, rel=1e-6)


def test_the_cg_path_radius_of_straight_running_is_infinite_and_of_standstill_undefined():
    assert cg_path_radius(4.0, 0.0, 0.0) == math.inf
    assert math.isnan(cg_path_radius(0.0, 0.0, 0.0)) and math.isnan(cg_path_radius(math.nan, 0.0, 0.5))
    assert cg_path_radius(3.0, 4.0, -0.5) == pytest.approx(10.0)


# ---- the drum stop -----------------------------------------------------------------------------
def test_a_drum_decaying_exponentially_stops_when_it_falls_below_the_regularisation_speed():
    time = np.linspace(0.0, 5.0, 5_001)
    omega_0, tau, omega_s = 40.0, 0.3, 0.05
    drum = -omega_0 * np.exp(-time / tau)  # either sense of rotation
    stop = drum_stop_time(time, drum, omega_s)
    assert tau * math.log(omega_0 / omega_s) < stop <= tau * math.log(omega_0 / omega_s) + time[1]
    assert math.isnan(drum_stop_time(time, drum - 2 * omega_s, omega_s))  # a slipping brake: never held
    assert math.isnan(drum_stop_time(time, _constant(time, omega_s), omega_s))  # at the speed: slipping


def test_the_regularisation_speed_is_the_runs_and_by_default_the_fmus(built_fmus):
    description = read_model_description(str(built_fmus["CletracTransmission"]))
    start = next(float(v.start) for v in description.modelVariables if v.name == "omega_brake_s")
    assert metrics.brake_regularisation_speed({}) == start == CletracParameters().omega_brake_s
    assert metrics.brake_regularisation_speed({"transmission.omega_brake_s": 0.2, "chassis.m": 1.0}) == 0.2


# ---- one definition: the report and a sweep on the same run -------------------------------------
def test_the_report_and_a_sweep_give_the_same_figures_for_the_same_run(built_fmus):
    ssp = built_fmus["TrackedVehicle"]
    scenario = replace(load("brake-steer"), brake_steer={"k_b": 2.0})
    result = run_scenario(scenario, ssp, stop_time=6.0, step=0.01)
    report = manoeuvres.figures_of(result, scenario)
    row = run_point(load("brake-steer"), {"speed": scenario.speed, "brake_steer.k_b": 2.0, "stop_time": 6.0,
                                          "step": 0.01}, str(ssp))["record"]
    assert row["status"] == "ok"
    assert report.settling.settled and row["settled"]
    assert row["settle_time"] == pytest.approx(report.settling.settle_time, abs=1e-9)
    assert row["drum_stop_time"] == pytest.approx(report.drum_stop_time, abs=1e-9)
    assert 0.0 < report.drum_stop_time < 1.0
    assert row["cg_path_radius"] == pytest.approx(report.settling.radius, rel=1e-9)
    assert row["settled_yaw_rate"] == pytest.approx(report.settling.yaw_rate, rel=1e-9)
    # and the radius is the CG's circle of the means, not u/r
    s = report.settling
    assert s.radius == pytest.approx(math.hypot(s.forward_speed, s.lateral_speed) / s.yaw_rate, rel=1e-12)
    assert s.radius > 1.002 * s.forward_speed / s.yaw_rate

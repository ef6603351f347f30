"""The report's claims (chapter 6), each checked on the real co-simulation."""

from __future__ import annotations

import numpy as np
import pytest

from vehicle_fmus import cli, manoeuvres
from vehicle_fmus.stationary import steady_turn


@pytest.fixture(scope="session")
def dist(built_fmus):
    return built_fmus["TrackedVehicle"].parent


def test_the_settled_turn_matches_the_stationary_solver_within_one_percent(dist, tmp_path):
    comparison = manoeuvres.stationary_comparison(dist, tmp_path, speeds=(2.0, 3.0, 4.0), stop_time=15.0)
    assert np.all(np.abs(comparison.cosim_yaw_rates / comparison.solver_yaw_rates - 1.0) < 0.01)
    assert np.all(np.abs(comparison.cosim_radii / comparison.solver_radii - 1.0) < 0.01)
    assert (tmp_path / "stationary.csv").is_file() and (tmp_path / "stationary.png").is_file()


def test_4_and_5_m_s_settle_and_6_m_s_does_not(dist, tmp_path):
    family = manoeuvres.speed_family(dist, tmp_path, speeds=(4.0, 5.0, 6.0), stop_time=15.0)
    assert [run.settled for run in family.runs] == [True, True, False]
    # and the stationary solver agrees on which side of the critical speed each lies
    for run, speed in zip(family.runs[:2], (4.0, 5.0)):
        assert run.yaw_rate == pytest.approx(steady_turn(speed, 1.5).yaw_rate, rel=0.01)
    six = family.runs[2].result
    assert np.max(np.abs(six.column("chassis.v"))) > 2 * abs(steady_turn(5.0, 1.5).lateral_speed)


def test_in_the_brake_steer_family_the_drum_stops_sooner_as_k_b_rises_and_all_end_on_one_circle(dist, tmp_path):
    family = manoeuvres.brake_steer_family(dist, tmp_path, k_b=(1.5, 2.0, 3.0, 5.0), stop_time=8.0)
    stops = [run.drum_stop_time for run in family.runs]
    assert all(np.isfinite(stops)) and stops == sorted(stops, reverse=True) and stops[0] > 2 * stops[-1]
    radii = np.array([run.radius for run in family.runs])
    assert np.ptp(radii) < 0.01 * radii.mean()
    settled_speed = family.runs[0].figures.settling.forward_speed
    assert radii.mean() == pytest.approx(steady_turn(settled_speed, 1.5).radius, rel=0.01)
    assert all(run.settled for run in family.runs)


def test_the_yaw_rate_converges_at_least_first_order_and_each_step_s_cpu_time_is_recorded(dist, tmp_path):
    study = manoeuvres.step_study(dist, tmp_path, steps=(5e-4, 1e-3, 1e-2, 1e-1), at_time=3.0)
    differences = np.abs(study.yaw_rates[1:] - study.yaw_rates[0])
    assert np.all(np.diff(differences) > 0)  # the larger the step, the larger the difference
    assert differences[2] / differences[1] > 0.5 * 10.0  # first order: 10x the step, about 10x the error
    # the CPU times are plotted (Fig. 6.7) but not compared: no timed assertions (the benchmark measures speed)
    assert study.cpu_times.shape == (4,) and np.all(np.isfinite(study.cpu_times)) and np.all(study.cpu_times > 0)


def test_report_writes_every_figure_with_its_reading(dist, tmp_path):
    assert cli.main(["report", "--quick", "--dist", str(dist), "--out", str(tmp_path)]) == 0
    page = (tmp_path / "index.html").read_text()
    for figure in ("brake-steer-family.png", "speed-family.png", "step-study.png", "stationary.png", "slope.png"):
        assert figure in page and (tmp_path / figure).stat().st_size > 10_000
    assert "critical speed" in page and (tmp_path / "index.md").is_file()

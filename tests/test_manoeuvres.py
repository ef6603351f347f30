"""The report's claims (chapter 6), each checked on the real co-simulation."""

from __future__ import annotations

import numpy as np
import pytest

from track_cosim import cli, manoeuvres, report
from track_cosim.stationary import critical_speed, largest_ratio, stability, steady_turn, steady_turns

pytestmark = pytest.mark.slow  # long runs, subprocesses or third-party tools: not in the quick run


@pytest.fixture(scope="session")
def dist(built_fmus):
    return built_fmus["TrackedVehicle"].parent


def test_the_settled_turn_matches_the_stationary_solver_within_one_percent(dist, tmp_path):
    comparison = manoeuvres.stationary_comparison(dist, tmp_path, speeds=(2.0, 3.0, 4.0), stop_time=15.0)
    assert np.all(np.abs(comparison.cosim_yaw_rates / comparison.solver_yaw_rates - 1.0) < 0.01)
    assert np.all(np.abs(comparison.cosim_radii / comparison.solver_radii - 1.0) < 0.01)
    assert (tmp_path / "stationary.csv").is_file() and (tmp_path / "stationary.png").is_file()


def test_4_5_and_5_5_m_s_settle_on_their_stable_turns_and_6_m_s_swings(dist, tmp_path):
    family = manoeuvres.speed_family(dist, tmp_path, speeds=(4.0, 5.0, 5.5, 6.0), stop_time=40.0)
    assert [run.settled for run in family.runs] == [True, True, True, False]
    # 4 and 5 m/s on the low-slip turn; 5.5 m/s, above the end of the low-slip branch, on the stable large-slip one
    low_end = critical_speed(1.5, branch="low-slip")
    assert low_end < 5.5 < critical_speed(1.5) < 6.0
    assert steady_turns(low_end - 2e-3, 1.5)[0].branch == "low-slip"
    assert steady_turns(low_end + 2e-3, 1.5)[0].branch == "large-slip"
    for reading, branch in zip(family.readings[:3], ("low-slip", "low-slip", "large-slip")):
        end = reading.run.figures.settling
        stable = [t for t in steady_turns(end.forward_speed, 1.5) if stability(t).stable]
        assert len(stable) == 1 and stable[0].branch == branch
        assert reading.settled_on.turn == stable[0] and reading.settled_on.stable
        assert end.yaw_rate == pytest.approx(stable[0].yaw_rate, rel=1e-3)
        assert end.lateral_speed == pytest.approx(stable[0].lateral_speed, rel=1e-3)
    six = family.readings[3]
    assert six.turns == [] and six.settled_on is None
    last = six.run.result.column("time") >= 40.0 - family.swing_window - 1e-9
    for name in "uvr":
        values = six.run.result.column(f"chassis.{name}")[last]
        assert getattr(six.swing, name) == (values.min(), values.max())
    assert six.swing.r[1] - six.swing.r[0] > 0.1 and np.isfinite(six.swing.period)
    # the report's reading states these figures
    text = report._speed_text(family)
    for reading in family.readings[:3]:
        end = reading.run.figures.settling
        assert (f"At {reading.run.label} it settles on the {reading.settled_on.turn.branch} turn (stable) from "
                f"{end.settle_time:.1f} s: over the last 2 s r = {end.yaw_rate:.4f} rad/s") in text
        assert f"solver's r = {reading.settled_on.turn.yaw_rate:.4f} rad/s" in text
    swing = six.swing
    assert (f"u runs from {swing.u[0]:.2f} to {swing.u[1]:.2f} m/s, v from {swing.v[0]:.2f} to {swing.v[1]:.2f} m/s "
            f"and r from {swing.r[0]:.3f} to {swing.r[1]:.3f} rad/s, a swing with a period of {swing.period:.1f} s"
            in text)
    assert f"critical speed of {critical_speed(1.5):.3f} m/s" in text


def _crossings(rows, ratio):
    """(branch code, r) where U crosses ``ratio`` between consecutive curve points (linear interpolation);
    a crossing takes the branch of the later point, as steady_turns labels its turns."""
    found = []
    for a, b in zip(rows[:-1], rows[1:]):
        ua, ub = a[7], b[7]
        if np.isfinite(ua) and np.isfinite(ub) and (ua - ratio) * (ub - ratio) < 0.0:
            t = (ratio - ua) / (ub - ua)
            found.append((int(b[1]), a[2] + t * (b[2] - a[2])))
    return found


def test_the_map_has_both_branches_at_5_5_m_s_crossing_u_1_5_where_steady_turns_says(tmp_path):
    result = manoeuvres.stationary_map(tmp_path, speeds=(4.0, 5.5, 6.0))
    table = np.loadtxt(tmp_path / "stationary-map.csv", delimiter=",", skiprows=2)
    critical = critical_speed(1.5)
    assert sorted(set(table[:, 0])) == pytest.approx(sorted({4.0, 5.5, 6.0, critical}), abs=1e-8)
    # at 5.5 m/s the curve has both branches, and crosses U = 1.5 where steady_turns finds its turns
    at = table[table[:, 0] == 5.5]
    assert set(at[:, 1]) == {0.0, 1.0}
    turns = steady_turns(5.5, 1.5)
    crossings = _crossings(at, 1.5)
    assert [code for code, _ in crossings] == [{"low-slip": 0, "large-slip": 1}[t.branch] for t in turns]
    assert [r for _, r in crossings] == pytest.approx([t.yaw_rate for t in turns], abs=2e-3)
    assert [t.branch for t in turns] == ["large-slip", "large-slip"]
    assert [bool(row[6]) for row in np.loadtxt(tmp_path / "stationary-map-turns.csv", delimiter=",", skiprows=2)
            if row[0] == 5.5] == [stability(t).stable for t in turns] == [True, False]
    # no crossing at 6 m/s; the marker sits on the top of U of the curve at the critical speed, at U = 1.5
    assert _crossings(table[table[:, 0] == 6.0], 1.5) == []
    assert result.critical_speed == critical
    top = table[np.isclose(table[:, 0], critical, rtol=0.0, atol=1e-8)]
    assert result.critical_point[1] == pytest.approx(np.max(top[np.isfinite(top[:, 7]), 7]), rel=1e-9)
    assert result.critical_point[1] == pytest.approx(1.5, abs=1e-3)
    assert result.critical_point[0] == pytest.approx(top[np.argmax(np.where(np.isfinite(top[:, 7]), top[:, 7], -1)), 2],
                                                     rel=1e-9)
    # the report's paragraph states the computed figures
    text = report._map_text(result)
    assert f"critical speed of {critical:.3f} m/s" in text
    assert f"branch alone ends at {critical_speed(1.5, branch='low-slip'):.3f} m/s" in text
    for turn in turns:
        assert (f"r = {turn.yaw_rate:.4f} rad/s, v = {turn.lateral_speed:.4f} m/s, CG path radius "
                f"{turn.radius:.3f} m ({'stable' if stability(turn).stable else 'unstable'}") in text
    assert f"the largest U on its curve is {largest_ratio(6.0):.4f}" in text
    assert (tmp_path / "stationary-map.png").stat().st_size > 10_000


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
    for figure in ("brake-steer-family.png", "stationary-map.png", "speed-family.png", "step-study.png",
                   "stationary.png", "slope.png"):
        assert figure in page and (tmp_path / figure).stat().st_size > 10_000
    assert "stationary-map.csv" in page and "stationary-map-turns.csv" in page
    assert "critical speed" in page and (tmp_path / "index.md").is_file()

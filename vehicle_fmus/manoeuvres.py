"""The report's verification manoeuvres (chapter 6), each run on the co-simulation.

Each function runs a family of scenarios on the built systems in ``dist``,
writes its data as CSV and its figure as PNG into ``out`` and returns a
summary for the report page (:mod:`vehicle_fmus.report`) and the tests.  The
summary figures -- settled, the drum-stop time, the CG path radius -- are
those of :mod:`vehicle_fmus.metrics`, the same as a sweep's:

- :func:`brake_steer_family`: Gerbert & Olsson's manoeuvre at 4 m/s over the
  brake factor k_b (Fig. 6.2);
- :func:`speed_family`: turns at a held speed of 4, 5 and 6 m/s with the inner
  drum held (Fig. 6.3);
- :func:`step_study`: yaw rate at a fixed time and CPU time against the
  communication step (Figs. 6.6 and 6.7);
- :func:`stationary_comparison`: the settled co-simulation against the
  stationary solver over a range of speeds (the comparison with Jakobsson,
  section 6.4);
- :func:`slope_turns`: turning towards and away from the downhill side of a
  side slope (section 6.5).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from . import metrics
from .master import Result
from .scenario import Scenario, load, run_scenario, run_scenarios
from .stationary import critical_speed, steady_turn


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _ssp(dist: Path, scenario: Scenario) -> Path:
    return Path(dist) / f"{scenario.system}.ssp"


def _write_columns(path: Path, columns: dict[str, np.ndarray]) -> Path:
    names = list(columns)
    np.savetxt(path, np.column_stack([columns[n] for n in names]), delimiter=",", header=",".join(names),
               comments="", fmt="%.10g")
    return path


@dataclass
class FamilyRun:
    """One run of a family: its label, its record and its summary figures (:mod:`vehicle_fmus.metrics`)."""

    label: str
    result: Result
    figures: metrics.RunFigures

    @property
    def settled(self) -> bool:
        """The run ends settled (:class:`vehicle_fmus.metrics.SettleCriterion`)."""
        return self.figures.settling.settled

    @property
    def yaw_rate(self) -> float:
        """Mean yaw rate over the settling window at the end [rad/s]."""
        return self.figures.settling.yaw_rate

    @property
    def radius(self) -> float:
        """CG path radius of the settling window at the end, sqrt(u^2 + v^2)/|r| [m]."""
        return self.figures.settling.radius

    @property
    def drum_stop_time(self) -> float:
        """First time the left drum is held (:func:`vehicle_fmus.metrics.drum_stop_time`) [s]."""
        return self.figures.drum_stop_time


def figures_of(result: Result, scenario: Scenario) -> metrics.RunFigures:
    """The summary figures of a run of ``scenario`` (its parameters give the brake's regularisation speed)."""
    return metrics.run_figures(result.column, result.columns, scenario.parameters)


def _family_runs(labels, scenarios, dist, **kwargs) -> list[FamilyRun]:
    """Run the scenarios (all on one system) on the same FMU instances, reset between runs."""
    results = run_scenarios(scenarios, _ssp(dist, scenarios[0]), **kwargs)
    return [FamilyRun(label, result, figures_of(result, scenario))
            for label, result, scenario in zip(labels, results, scenarios)]


def _family_csv(out: Path, name: str, runs: list[FamilyRun], columns: dict[str, str]) -> None:
    series = {"time": runs[0].result.column("time")}
    for run in runs:
        for short, column in columns.items():
            series[f"{short} ({run.label})"] = run.result.column(column)
    _write_columns(out / f"{name}.csv", series)
    _write_columns(out / f"{name}-summary.csv", {
        "run": np.arange(len(runs)), "settled": np.array([r.settled for r in runs], dtype=float),
        "settle time [s]": np.array([r.figures.settling.settle_time for r in runs]),
        "yaw rate [rad/s]": np.array([r.yaw_rate for r in runs]),
        "CG path radius [m]": np.array([r.radius for r in runs]),
        "drum stop time [s]": np.array([r.drum_stop_time for r in runs])})


def _family_figure(out: Path, name: str, title: str, runs: list[FamilyRun]) -> Path:
    plt = _plt()
    figure, axes = plt.subplots(2, 2, figsize=(12, 8))
    ax_path, ax_yaw, ax_speed, ax_drum = axes.ravel()
    for run in runs:
        c = run.result.column
        ax_path.plot(c("chassis.X"), c("chassis.Y"), label=run.label)
        ax_yaw.plot(c("time"), c("chassis.r"), label=run.label)
        ax_speed.plot(c("time"), c("chassis.u"), label=f"u, {run.label}")
        ax_speed.plot(c("time"), c("chassis.v"), ":", color=ax_speed.lines[-1].get_color())
        ax_drum.plot(c("time"), c("transmission.omega_brake_left"), label=run.label)
    ax_path.set(xlabel="X [m]", ylabel="Y [m]", title="Trajectory of the CG", aspect="equal")
    ax_yaw.set(xlabel="time [s]", ylabel="yaw rate r [rad/s]", title="Yaw rate")
    ax_speed.set(xlabel="time [s]", ylabel="u (solid), v (dotted) [m/s]", title="Forward and lateral speed")
    ax_drum.set(xlabel="time [s]", ylabel="left drum speed [rad/s]", title="Inner brake drum")
    for ax in (ax_path, ax_yaw, ax_drum):
        ax.legend(fontsize=8)
    figure.suptitle(title)
    figure.tight_layout()
    path = out / f"{name}.png"
    figure.savefig(path, dpi=100)
    plt.close(figure)
    return path


@dataclass
class Family:
    """A family of runs with its files."""

    runs: list[FamilyRun]
    csv: Path
    figure: Path


_FAMILY_COLUMNS = {"r [rad/s]": "chassis.r", "u [m/s]": "chassis.u", "v [m/s]": "chassis.v",
                   "X [m]": "chassis.X", "Y [m]": "chassis.Y", "left drum [rad/s]": "transmission.omega_brake_left"}


def brake_steer_family(dist: Path, out: Path, k_b=(1.2, 1.5, 2.0, 3.0, 5.0), stop_time: float = 10.0,
                       step: float = 0.01) -> Family:
    """Fig. 6.2: brake-steer at 4 m/s with the stationary engine torque and k_b M_bs on the inner brake."""
    out.mkdir(parents=True, exist_ok=True)
    base = load("brake-steer")
    runs = _family_runs([f"k_b = {k:g}" for k in k_b], [replace(base, brake_steer={"k_b": k}) for k in k_b], dist,
                        stop_time=stop_time, step=step)
    _family_csv(out, "brake-steer-family", runs, _FAMILY_COLUMNS)
    figure = _family_figure(out, "brake-steer-family", "Brake-steer at 4 m/s over the brake factor k_b "
                            "(report Fig. 6.2)", runs)
    return Family(runs, out / "brake-steer-family.csv", figure)


def speed_family(dist: Path, out: Path, speeds=(4.0, 5.0, 6.0), stop_time: float = 15.0,
                 step: float = 0.01) -> Family:
    """Fig. 6.3: the driver holds 4, 5 and 6 m/s while the inner drum is held."""
    out.mkdir(parents=True, exist_ok=True)
    base = load("speed-hold")
    runs = _family_runs([f"{v:g} m/s" for v in speeds], [replace(base, speed=v) for v in speeds], dist,
                        stop_time=stop_time, step=step)
    _family_csv(out, "speed-family", runs, _FAMILY_COLUMNS)
    figure = _family_figure(out, "speed-family", "Turns at a held speed with the inner drum held "
                            "(report Fig. 6.3)", runs)
    return Family(runs, out / "speed-family.csv", figure)


@dataclass
class StepStudy:
    """Yaw rate at ``at_time`` and CPU time for each communication step."""

    steps: np.ndarray
    yaw_rates: np.ndarray
    cpu_times: np.ndarray
    at_time: float
    csv: Path
    figure: Path


def step_study(dist: Path, out: Path, steps=(1e-4, 2e-4, 5e-4, 1e-3, 2e-3, 5e-3, 1e-2, 2e-2, 5e-2, 1e-1),
               at_time: float = 3.0) -> StepStudy:
    """Figs. 6.6 and 6.7: brake-steer (k_b = 2) yaw rate at ``at_time`` and CPU time against the step."""
    out.mkdir(parents=True, exist_ok=True)
    scenario = load("brake-steer")
    yaw_rates, cpu_times = [], []
    for step in steps:
        started = time.process_time()
        result = run_scenario(scenario, _ssp(dist, scenario), step=step, stop_time=at_time)
        cpu_times.append(time.process_time() - started)
        yaw_rates.append(float(result.column("chassis.r")[-1]))
    steps, yaw_rates, cpu_times = np.array(steps), np.array(yaw_rates), np.array(cpu_times)
    csv = _write_columns(out / "step-study.csv", {"step [s]": steps, f"yaw rate at {at_time:g} s [rad/s]": yaw_rates,
                                                  "CPU time [s]": cpu_times})
    plt = _plt()
    figure, (ax_yaw, ax_cpu) = plt.subplots(1, 2, figsize=(12, 4.5))
    ax_yaw.semilogx(steps, yaw_rates, "o-")
    ax_yaw.set(xlabel="communication step [s]", ylabel=f"yaw rate at t = {at_time:g} s [rad/s]",
               title="Convergence of the yaw rate (report Fig. 6.6)")
    ax_cpu.loglog(steps, cpu_times, "o-")
    ax_cpu.set(xlabel="communication step [s]", ylabel="CPU time [s]", title="CPU time (report Fig. 6.7)")
    figure.tight_layout()
    path = out / "step-study.png"
    figure.savefig(path, dpi=100)
    plt.close(figure)
    return StepStudy(steps, yaw_rates, cpu_times, at_time, csv, path)


@dataclass
class StationaryComparison:
    """Settled co-simulation against the stationary solver, per speed (the co-simulation's figures are
    the means over the settling window at the end, the solver runs at their mean forward speed)."""

    speeds: np.ndarray
    cosim_yaw_rates: np.ndarray
    solver_yaw_rates: np.ndarray
    cosim_radii: np.ndarray
    solver_radii: np.ndarray
    critical_speed: float
    csv: Path
    figure: Path


def stationary_comparison(dist: Path, out: Path, speeds=(1.0, 2.0, 3.0, 4.0, 5.0), stop_time: float = 20.0,
                          step: float = 0.01) -> StationaryComparison:
    """The driver-held turn with the inner drum held, settled, against :func:`steady_turn` at ratio 1.5."""
    out.mkdir(parents=True, exist_ok=True)
    base = load("speed-hold")
    rows = []
    scenarios = [replace(base, speed=speed) for speed in speeds]
    results = run_scenarios(scenarios, _ssp(dist, base), stop_time=stop_time, step=step)
    for speed, result, scenario in zip(speeds, results, scenarios):
        end = figures_of(result, scenario).settling  # the means over the settling window
        turn = steady_turn(end.forward_speed, 1.5)
        rows.append((speed, end.yaw_rate, turn.yaw_rate, end.radius, turn.radius))
    table = np.array(rows)
    critical = critical_speed(1.5)
    csv = _write_columns(out / "stationary.csv", {
        "speed [m/s]": table[:, 0], "yaw rate, co-simulation [rad/s]": table[:, 1],
        "yaw rate, stationary solver [rad/s]": table[:, 2], "radius, co-simulation [m]": table[:, 3],
        "radius, stationary solver [m]": table[:, 4]})
    plt = _plt()
    figure, (ax_yaw, ax_radius) = plt.subplots(1, 2, figsize=(12, 4.5))
    fine = np.linspace(0.5, critical - 1e-3, 60)
    solver = [steady_turn(v, 1.5) for v in fine]
    ax_yaw.plot(fine, [t.yaw_rate for t in solver], "k-", lw=0.8, label="stationary solver")
    ax_yaw.plot(table[:, 0], table[:, 1], "o", label="co-simulation, settled")
    ax_radius.plot(fine, [t.radius for t in solver], "k-", lw=0.8, label="stationary solver")
    ax_radius.plot(table[:, 0], table[:, 3], "o", label="co-simulation, settled")
    for ax in (ax_yaw, ax_radius):
        ax.axvline(critical, color="tab:red", ls="--", lw=0.8, label=f"critical speed {critical:.2f} m/s")
        ax.legend(fontsize=8)
    ax_yaw.set(xlabel="forward speed [m/s]", ylabel="yaw rate [rad/s]",
               title="Stationary turn, inner drum held (U = 1.5)")
    ax_radius.set(xlabel="forward speed [m/s]", ylabel="radius of the CG path [m]", title="Turning radius")
    figure.tight_layout()
    path = out / "stationary.png"
    figure.savefig(path, dpi=100)
    plt.close(figure)
    return StationaryComparison(table[:, 0], table[:, 1], table[:, 2], table[:, 3], table[:, 4], critical, csv, path)


def slope_turns(dist: Path, out: Path, slope: float = math.radians(10.0), speed: float = 3.0,
                stop_time: float = 12.0, step: float = 0.01) -> Family:
    """Section 6.5: on a side slope (downhill to the left of the start heading), turn left (downhill)
    and right (uphill) at a held speed, and on level ground for reference."""
    out.mkdir(parents=True, exist_ok=True)
    base = replace(load("speed-hold"), speed=speed)
    on_slope = {"chassis.slope_angle": slope, "chassis.slope_direction": 0.5 * math.pi}
    cases = (
        ("level, left", {}, "left"),
        ("slope, left (downhill)", on_slope, "left"),
        ("slope, right (uphill)", on_slope, "right"),
    )
    scenarios = []
    for label, parameters, side in cases:
        other = "right" if side == "left" else "left"
        scenarios.append(replace(base, parameters={**base.parameters, **parameters},
                                 inputs={**base.inputs, f"transmission.M_brake_{side}": 3000.0,
                                         f"transmission.M_brake_{other}": 0.0}))
    runs = _family_runs([label for label, _, _ in cases], scenarios, dist, stop_time=stop_time, step=step)
    _family_csv(out, "slope", runs, {k: v for k, v in _FAMILY_COLUMNS.items() if "drum" not in k})
    plt = _plt()
    figure, (ax_path, ax_yaw) = plt.subplots(1, 2, figsize=(12, 5))
    for run in runs:
        c = run.result.column
        ax_path.plot(c("chassis.X"), c("chassis.Y"), label=run.label)
        ax_yaw.plot(c("time"), np.abs(c("chassis.r")), label=run.label)
    ax_path.annotate("downhill", xy=(0.05, 0.9), xytext=(0.05, 0.6), xycoords="axes fraction",
                     arrowprops={"arrowstyle": "->"})
    ax_path.set(xlabel="X [m]", ylabel="Y [m] (downhill: +Y)", aspect="equal",
                title=f"Turning on a {math.degrees(slope):.0f} degree side slope at {speed:g} m/s")
    ax_yaw.set(xlabel="time [s]", ylabel="|yaw rate| [rad/s]", title="Yaw rate")
    for ax in (ax_path, ax_yaw):
        ax.legend(fontsize=8)
    figure.tight_layout()
    path = out / "slope.png"
    figure.savefig(path, dpi=100)
    plt.close(figure)
    return Family(runs, out / "slope.csv", path)

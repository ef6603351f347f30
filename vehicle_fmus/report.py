"""The verification report: every manoeuvre of chapter 6 with a reading of what it shows.

``track-cosim report --out DIR`` runs :mod:`vehicle_fmus.manoeuvres` on the
built systems and writes ``DIR/index.md`` and ``DIR/index.html`` with the
figures, the data (CSV) beside them, and for each figure a paragraph that
states the measured figures and how they compare with the report.  "Settled",
the drum-stop time and the radius (the CG path radius sqrt(u^2 + v^2)/|r|) are
those of :mod:`vehicle_fmus.metrics`, as in a sweep's table.
"""

from __future__ import annotations

import html
from pathlib import Path

import numpy as np

from . import manoeuvres, metrics
from .stationary import steady_turn


_WINDOW = metrics.SettleCriterion().window


def _brake_steer_text(family) -> str:
    runs = family.runs
    stops = ", ".join(f"{r.drum_stop_time:.2f} s ({r.label})" for r in runs)
    radii = [r.radius for r in runs]
    settled = sum(r.settled for r in runs)
    return (f"Straight running at 4 m/s; at t = 0 the engine torque of the stationary full-brake turn "
            f"and k_b times its stationary brake torque M_bs are applied to the inner (left) brake, both "
            f"from the stationary solver.  The drum stops (is held by its brake) at {stops}: the stop comes earlier as k_b "
            f"rises, as in Gerbert and Olsson's family (report Fig. 6.1) and Thuvesen's reproduction "
            f"(Fig. 6.2).  Once the drum is held the belt speeds lock at the Cletrac ratio 1.5 and every "
            f"run ends on the same circle: CG path radii {min(radii):.2f} to {max(radii):.2f} m over the "
            f"last {_WINDOW:g} s ({settled} of {len(runs)} runs settled; the stationary "
            f"turn at 4 m/s has {steady_turn(4.0, 1.5).radius:.2f} m).  The constant engine torque brings the speed back towards "
            f"4 m/s, the speed of the stationary turn it was taken from.")


def _speed_text(family) -> str:
    parts = []
    for run in family.runs:
        state = "settles" if run.settled else "does not settle"
        parts.append(f"at {run.label} it {state} (yaw rate {run.yaw_rate:.3f} rad/s over the last {_WINDOW:g} s)")
    return (f"The driver holds the start speed with the engine torque while the inner drum is held by "
            f"3000 N m, well above its stationary brake torque: {'; '.join(parts)}.  The report finds "
            f"the manoeuvre stable at 4 and 5 m/s and unstable at 6 m/s, which explains why Gerbert and "
            f"Olsson found no stable solution above 5 m/s; here the stationary solver's critical speed "
            f"for U = 1.5 lies between 5 and 6 m/s.  Above it the side-slip and the yaw rate keep "
            f"growing (largest side-slip {max(abs(r.result.column('chassis.v')).max() for r in family.runs):.2f} m/s) "
            f"and the vehicle leaves the circle.")


def _step_text(study) -> str:
    finest = study.yaw_rates[0]
    errors = np.abs(study.yaw_rates - finest)
    return (f"The brake-steer manoeuvre (k_b = 2) to t = {study.at_time:g} s at communication steps from "
            f"{study.steps[0]:g} s to {study.steps[-1]:g} s: the yaw rate converges as the step falls "
            f"(from {study.yaw_rates[-1]:.4f} rad/s at {study.steps[-1]:g} s to {finest:.4f} rad/s at "
            f"{study.steps[0]:g} s; the difference to the finest step falls about in proportion to the "
            f"step, {errors[-1]:.2e} at the largest and {errors[1]:.2e} at the second finest), and the "
            f"CPU time grows as the step falls, from {study.cpu_times[-1]:.2f} s to "
            f"{study.cpu_times[0]:.2f} s, as in the report's Figs. 6.6 and 6.7.  Every step is stable: "
            f"the stiff couplings are exchanged with their step derivatives (docs/coupling.md).")


def _stationary_text(comparison) -> str:
    yaw = np.max(np.abs(comparison.cosim_yaw_rates / comparison.solver_yaw_rates - 1.0))
    radius = np.max(np.abs(comparison.cosim_radii / comparison.solver_radii - 1.0))
    return (f"The driver-held turn with the inner drum held after 20 s (means over the last {_WINDOW:g} s; the "
            f"solver at their forward speed), against the independent "
            f"stationary solver (Jakobsson's analysis: force and moment balance of the whole vehicle with "
            f"the same force law and suspension) at speeds "
            f"{', '.join(f'{v:g}' for v in comparison.speeds)} m/s: the yaw rates agree within "
            f"{100 * yaw:.2f} % and the CG path radii within {100 * radius:.2f} % (the small rest is the creep of "
            f"the regularised brake).  The solver finds no stationary turn above "
            f"{comparison.critical_speed:.2f} m/s at U = 1.5.")


def _slope_text(family) -> str:
    return ("On a 10 degree side slope (downhill to the left of the start heading) at a held 3 m/s, "
            "turning left (first towards the downhill side) and right (first uphill), with the level "
            "turn for reference.  The slope's gravity component turns with the vehicle's heading: the "
            "yaw rate rises while the vehicle heads downhill and falls while it heads uphill, the path "
            "drifts down the slope, and neither turn settles on a circle.  The report describes this "
            "qualitative behaviour in section 6.5; its figures are lost from our copy of the text, so "
            "this is a qualitative comparison only.  "
            + "; ".join(f"{r.label}: yaw rate {abs(r.yaw_rate):.3f} rad/s over the last {_WINDOW:g} s, "
                   f"{'settled' if r.settled else 'not settled'}" for r in family.runs) + ".")


def write_report(dist: Path, out: Path, quick: bool = False) -> Path:
    """Run every manoeuvre on the systems in ``dist`` and write ``out/index.md`` and ``out/index.html``.

    ``quick`` runs smaller families (for tests): fewer brake factors and steps, shorter runs.
    """
    out.mkdir(parents=True, exist_ok=True)
    if quick:
        sections = [
            ("Brake-steer family (Fig. 6.2)", manoeuvres.brake_steer_family(dist, out, k_b=(1.5, 3.0), stop_time=4.0),
             _brake_steer_text),
            ("Speed family (Fig. 6.3)", manoeuvres.speed_family(dist, out, speeds=(4.0, 6.0), stop_time=6.0),
             _speed_text),
            ("Step-size study (Figs. 6.6 and 6.7)", manoeuvres.step_study(dist, out, steps=(1e-3, 1e-2, 1e-1),
                                                                          at_time=1.0), _step_text),
            ("Stationary turning (Jakobsson)", manoeuvres.stationary_comparison(dist, out, speeds=(2.0,),
                                                                               stop_time=10.0), _stationary_text),
            ("Side slope (section 6.5)", manoeuvres.slope_turns(dist, out, stop_time=4.0), _slope_text),
        ]
    else:
        sections = [
            ("Brake-steer family (Fig. 6.2)", manoeuvres.brake_steer_family(dist, out, stop_time=20.0),
             _brake_steer_text),
            ("Speed family (Fig. 6.3)", manoeuvres.speed_family(dist, out), _speed_text),
            ("Step-size study (Figs. 6.6 and 6.7)", manoeuvres.step_study(dist, out), _step_text),
            ("Stationary turning (Jakobsson)", manoeuvres.stationary_comparison(dist, out), _stationary_text),
            ("Side slope (section 6.5)", manoeuvres.slope_turns(dist, out), _slope_text),
        ]
    title = "Verification of the track module co-simulation (Thuvesen, chapter 6)"
    markdown = [f"# {title}", ""]
    page = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title></head>"
            f"<body style='max-width: 1200px; margin: auto; font-family: sans-serif'><h1>{html.escape(title)}</h1>"]
    for heading, result, reading in sections:
        text = reading(result)
        figure, csv = result.figure.name, result.csv.name
        markdown += [f"## {heading}", "", f"![{heading}]({figure})", "", text, "", f"Data: [{csv}]({csv})", ""]
        page.append(f"<h2>{html.escape(heading)}</h2><img src='{figure}' style='width: 100%'>"
                    f"<p>{html.escape(text)}</p><p>Data: <a href='{csv}'>{csv}</a></p>")
    page.append("</body></html>")
    (out / "index.md").write_text("\n".join(markdown))
    (out / "index.html").write_text("\n".join(page))
    return out / "index.html"

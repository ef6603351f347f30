"""The pictures of a sweep, drawn after it from its rows and series (by :mod:`track_cosim.plots`).

``DIR/stability_map.png`` -- the first two grid parameters with more than one
value (speed on the x axis when it is swept), each point coloured settled or
not, with the stationary solver's critical speed of the full-brake turn
(:func:`track_cosim.sweep.point.critical_speed`) drawn over it -- and
``DIR/families.png``: the trajectories, yaw rates and speeds of each family
(one panel per value of the second parameter, coloured by the first).
"""

from __future__ import annotations

import math
from pathlib import Path

from .. import settings, stationary
from ..plots import FIELD_LABELS, family_overlays, stability_map
from ..scenario import Scenario
from .grid import Axis
from .point import critical_speed, vehicle_overrides

MAP = "stability_map.png"
FAMILIES = "families.png"


def plot_axes(axes: list[Axis]) -> tuple[str | None, str | None]:
    """(x, y): the first two swept names with more than one value, speed first when swept."""
    names = [a.name for a in axes if len(a.values) > 1]
    if "speed" in names:
        names.remove("speed")
        names.insert(0, "speed")
    return (names + [None, None])[0], (names + [None, None])[1]


def limit_levels(points: list[dict], axes: list[Axis], scenario: Scenario) -> dict[float, dict]:
    """The vehicle at each value of the map's y (0.0 without a y) whose critical speed the stability map
    draws, of the first point at that value: {value: its ``instance.variable`` overrides}; empty when the
    map draws none (speed is not its x, or the scenario is not a brake-steer one)."""
    x, y = plot_axes(axes)
    if x != "speed" or not scenario.brake_steer:
        return {}
    levels: dict[float, dict] = {}
    for point in points:
        level = point[y] if y else 0.0
        if level not in levels:
            levels[level] = vehicle_overrides(scenario, point)
    return levels


def critical_speed_or_nan(overrides: dict) -> float:
    """:func:`track_cosim.sweep.point.critical_speed` of that vehicle [m/s]; NaN where the stationary
    solver finds no turn."""
    try:
        return critical_speed(overrides)
    except (stationary.NoStationaryTurn, ValueError):
        return math.nan


def axis_labels(names: list[str], scenario: Scenario) -> dict[str, str]:
    """The axis label of each swept name: the name as the grid takes it (``chassis.m``,
    ``tracks.mu_T``), what it is and its unit in brackets (``[-]`` for a ratio), from the FMUs'
    variables (:func:`track_cosim.settings.catalogue`); the scenario fields by their meaning."""
    known = settings.catalogue(scenario.system, scenario)
    labels = {}
    for name in names:
        setting = known.get(settings.canonical(name))
        if name in FIELD_LABELS:
            labels[name] = FIELD_LABELS[name]
        elif setting is not None:
            what = setting.description.split(" (")[0].split(";")[0].split(",")[0]
            unit = setting.unit if setting.unit not in ("", "1") else "-"
            labels[name] = f"{name}: {what[:1].lower()}{what[1:]} [{unit}]" if what else f"{name} [{unit}]"
        else:
            labels[name] = name
    return labels


def draw(rows: list[dict], axes: list[Axis], names: list[str], scenario: Scenario, out: Path,
         known: dict[float, float] | None = None) -> list[Path]:
    """The stability map and the family overlays of ``rows`` (the grid's points stored in ``out``).

    The map's title counts the co-simulations run; points skipped without one
    (``--above-critical skip``: no stationary turn) are counted apart.  The
    critical speeds it draws (:func:`limit_levels`) are taken from ``known``
    ({value of y: critical speed}, computed while the points ran) where it
    has them, else computed here."""
    x, y = plot_axes(axes)
    if x is None or not rows:
        return []
    known = known or {}
    levels = limit_levels([{name: row[name] for name in names} for row in rows], axes, scenario)
    limits = {level: known[level] if level in known else critical_speed_or_nan(overrides)
              for level, overrides in levels.items()} or None
    labels = axis_labels([name for name in (x, y) if name], scenario)
    skipped = sum(1 for row in rows if row["status"] == "no_stationary_turn")
    title = f"Stability map: {scenario.name}, {len(rows) - skipped} co-simulations"
    if skipped:
        title += f", {skipped} point{'s' if skipped > 1 else ''} skipped"
    return [stability_map(rows, x, y, out / MAP, title, limits, labels),
            family_overlays(rows, x, y, out, out / FAMILIES, labels=labels)]

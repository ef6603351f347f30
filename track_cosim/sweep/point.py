"""One point of a sweep: its scenario, its stationary limit, its co-simulation and its figures.

:func:`run_point` runs in a Dask worker: it sets the point's values on the
scenario (:func:`configure`), takes a brake-steer point's torques from the
stationary solver, runs the co-simulation
(:func:`track_cosim.scenario.run_scenario`, which instantiates the FMUs in
the worker: FMU instances cannot cross processes; the worker extracts and
reads the files once, :mod:`cosim.files`) and summarises it with
:mod:`track_cosim.metrics`.

**Above the critical speed** (brake-steer scenarios) the stationary solver
has no full-brake turn to take the engine and brake torques from.  With the
policy ``clamp`` (the default) the point takes the torques of the highest
speed that has a stationary turn (found by bisection to 1 mm/s with the same
solver) and still starts at its own speed: the map then shows what the
vehicle does when driven into the turn too fast.  The record says so:
``stationary_turn = False`` and ``torque_speed`` the speed the torques come
from.  With ``skip`` the point is not simulated and is recorded with
``status = "no_stationary_turn"``.

**Summary figures** of each point (SI units), all from
:mod:`track_cosim.metrics` -- the same definitions as the report's:
``settled`` (:class:`track_cosim.metrics.SettleCriterion`: over the last 2 s
the yaw rate and the CG speed each change by at most 0.5 % of their mean plus
1e-3 rad/s and 1e-2 m/s respectively; a run shorter than 2 s is not settled),
``settle_time`` [s] (from when on it held to the end; empty if not settled),
``yaw_rate_change``, ``speed_change`` (those changes over the last 2 s),
``settled_yaw_rate`` [rad/s], ``settled_speed`` (CG speed),
``settled_forward_speed``, ``settled_lateral_speed`` [m/s] (means over the
last 2 s), ``cg_path_radius`` [m] (:func:`track_cosim.metrics.cg_path_radius`
of those means, sqrt(u^2 + v^2)/|r|: the CG's circle),
``max_lateral_acceleration`` [m/s^2] (largest ``|chassis.a_y|``),
``drum_stop_time`` [s] (:func:`track_cosim.metrics.drum_stop_time`: first
time the left brake drum turns slower than the brake's regularisation speed
``transmission.omega_brake_s`` of the point, i.e. is held; empty if never),
``engine_torque``, ``brake_torque`` [N m] (brake-steer), ``wall_time`` and
``cpu_time`` [s] (of the worker process: below the wall time when other
processes compete for the cores), ``worker``.
"""

from __future__ import annotations

import functools
import math
import os
import re
import socket
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from .. import metrics, settings, stationary
from cosim.master import CosimulationError
from ..metrics import SettleCriterion
from ..scenario import CO_SIMULATION, Interface, Scenario, run_scenario

POLICIES = ("clamp", "skip")
"""What a brake-steer point above the critical speed does (see the module docstring)."""
RECORD = {"status": (str, None), "error": (str, None), "worker": (str, None), "stationary_turn": (bool, None),
          "torque_speed": (float, "m/s"), "engine_torque": (float, "N.m"), "brake_torque": (float, "N.m"),
          "settled": (bool, None), "settle_time": (float, "s"), "yaw_rate_change": (float, "rad/s"),
          "speed_change": (float, "m/s"), "settled_yaw_rate": (float, "rad/s"), "settled_speed": (float, "m/s"),
          "settled_forward_speed": (float, "m/s"), "settled_lateral_speed": (float, "m/s"),
          "cg_path_radius": (float, "m"), "max_lateral_acceleration": (float, "m/s2"),
          "drum_stop_time": (float, "s"), "wall_time": (float, "s"), "cpu_time": (float, "s")}
"""The fields of a point's record (:func:`run_point`; see the module docstring): name -> (type, unit), in the
order of the results table.  A record holds the fields its outcome has (a failed point no figures)."""
FIGURE_UNITS = {name: unit for name, (_, unit) in RECORD.items() if unit}
"""The units of the summary figures (the swept names' come from the FMUs, settings.catalogue)."""


def configure(scenario: Scenario, point: dict[str, float]) -> tuple[Scenario, dict[str, float]]:
    """The scenario of one point and its ``instance.variable`` overrides.

    :func:`track_cosim.settings.apply`: scenario fields replace the
    scenario's; an input (or a name that is one of the scenario's inputs)
    replaces that signal by the constant; any other name is an FMU parameter
    override.  Whole numbers are passed as ``int`` so that Integer variables
    (``track_left.n``) can be swept too.
    """
    return settings.apply(scenario, point, settings.catalogue(scenario.system))


def vehicle_overrides(scenario: Scenario, point: dict) -> dict:
    """The ``instance.variable`` values of a point's vehicle (for the stationary solver)."""
    _, overrides = configure(replace(scenario, brake_steer={}),
                             {k: v for k, v in point.items() if k not in settings.FIELD_NAMES})
    return {**scenario.parameters, **overrides}


# ---- the stationary limit ----------------------------------------------------------------------
@functools.lru_cache(maxsize=256)
def _highest_torque_speed(parameters: tuple) -> float:
    """The highest speed at which :func:`stationary.brake_steer_torques` finds a turn (to 1 mm/s)."""
    overrides = dict(parameters)

    def turns(speed: float) -> bool:
        try:
            stationary.brake_steer_torques(speed, 1.0, overrides)
            return True
        except stationary.NoStationaryTurn:
            return False

    low = 0.5
    if not turns(low):
        raise stationary.NoStationaryTurn(f"no stationary full-brake turn even at {low} m/s")
    high = 2.0 * low
    while turns(high):
        low, high = high, 2.0 * high
        if high > 1e3:
            return math.inf
    while high - low > 1e-3:
        middle = 0.5 * (low + high)
        low, high = (middle, high) if turns(middle) else (low, middle)
    return low


def critical_speed(overrides: dict[str, float] | None = None) -> float:
    """The stationary solver's critical speed of the full-brake Cletrac turn of this vehicle [m/s].

    ``overrides`` are ``instance.variable`` values (as in a scenario); the ratio
    is the full-brake ratio ``(1 + U_p)/(1 - U_p)`` (eq. A.20).  Uses
    :func:`track_cosim.stationary.critical_speed`.
    """
    chassis, track, cletrac = stationary.reference_parameters(overrides or {})
    ratio = (1.0 + cletrac.U_p) / (1.0 - cletrac.U_p)
    return stationary.critical_speed(ratio, chassis, track)


def _brake_steer_inputs(scenario: Scenario, overrides: dict, policy: str) -> tuple[dict, dict] | None:
    """The brake-steer torques as constant inputs and what the row says about them (None: skip)."""
    parameters = {**scenario.parameters, **overrides}
    k_b = float(scenario.brake_steer["k_b"])
    facts = {"stationary_turn": True, "torque_speed": scenario.speed}
    try:
        torques = stationary.brake_steer_torques(scenario.speed, k_b, parameters)
    except stationary.NoStationaryTurn:
        if policy == "skip":
            return None
        limit = _highest_torque_speed(tuple(sorted(parameters.items())))
        if not limit < scenario.speed:
            raise  # no turn here but one above: a solver failure, not the critical speed
        facts = {"stationary_turn": False, "torque_speed": limit}
        torques = stationary.brake_steer_torques(limit, k_b, parameters)
    facts.update(engine_torque=torques.engine, brake_torque=torques.brake)
    inputs = {"transmission.M_engine": torques.engine, "transmission.M_brake_left": torques.brake,
              "transmission.M_brake_right": 0.0}
    return inputs, facts


# ---- the run and its figures -------------------------------------------------------------------
def summarise(columns: list[str], rows: np.ndarray, criterion: SettleCriterion,
              parameters: dict | None = None) -> dict[str, object]:
    """The summary figures of one run (see the module docstring) from its record, by
    :func:`track_cosim.metrics.run_figures`; ``parameters`` are the run's ``instance.variable`` values."""
    figures = metrics.run_figures(lambda name: rows[:, columns.index(name)], columns, parameters, criterion)
    s = figures.settling
    return {"settled": s.settled, "settle_time": s.settle_time, "yaw_rate_change": s.yaw_rate_change,
            "speed_change": s.speed_change, "settled_yaw_rate": s.yaw_rate, "settled_speed": s.speed,
            "settled_forward_speed": s.forward_speed, "settled_lateral_speed": s.lateral_speed,
            "cg_path_radius": s.radius, "max_lateral_acceleration": figures.max_lateral_acceleration,
            "drum_stop_time": figures.drum_stop_time}


_STEP_DERIVATIVE = re.compile(r"^[^.]+\.d\w+_d\w+$")  # dF_L_dv_x, domega_drive_dtau_drive, ...


def _series(result) -> tuple[list[str], np.ndarray, list[str]]:
    """The record to keep: every output except the coupling's step derivatives, with their units."""
    keep = [k for k, name in enumerate(result.columns) if not _STEP_DERIVATIVE.match(name)]
    return [result.columns[k] for k in keep], result.rows[:, keep], [result.unit(result.columns[k]) for k in keep]


def run_point(scenario: Scenario, point: dict[str, float], ssp: str, policy: str = "clamp",
              criterion: SettleCriterion = SettleCriterion(), interface: Interface = CO_SIMULATION) -> dict:
    """One run of the sweep (in a Dask worker), its FMUs in ``interface``: ``{"record": row, "series": data}``.

    ``series`` is ``(columns, rows, units)`` of the run (the rows up to the failure
    for an FMU error) or None.  Every exception of the point is caught and
    recorded as ``status = "failed"`` with its ``error``.
    """
    started, cpu_started = time.perf_counter(), time.process_time()
    record: dict[str, object] = {"status": "ok", "error": None, "worker": f"{socket.gethostname()}:{os.getpid()}"}
    series = None
    try:
        point_scenario, overrides = configure(scenario, point)
        if point_scenario.brake_steer:
            inputs = _brake_steer_inputs(point_scenario, overrides, policy)
            if inputs is None:
                record.update(status="no_stationary_turn", stationary_turn=False,
                              error=f"no stationary full-brake turn at u = {point_scenario.speed} m/s")
                return {"record": record, "series": None}
            signals, facts = inputs
            record.update(facts)
            swept = {key for name in point for key in settings.expand(name)}  # a swept input wins
            point_scenario = replace(point_scenario, brake_steer={}, inputs={
                **{k: v for k, v in signals.items() if k not in swept}, **point_scenario.inputs})
        parameters = {**point_scenario.parameters, **overrides}
        try:
            result = run_scenario(point_scenario, Path(ssp), overrides=overrides, interface=interface)
        except CosimulationError as failure:
            if len(failure.result.rows):
                series = _series(failure.result)
            raise
        series = _series(result)
        record.update(summarise(result.columns, result.rows, criterion, parameters))
    except Exception as failure:  # noqa: BLE001 -- every failure of a point is data, not a crash
        record.update(status="failed", error=f"{type(failure).__name__}: {failure}")
    finally:
        record["wall_time"] = time.perf_counter() - started
        record["cpu_time"] = time.process_time() - cpu_started
    return {"record": record, "series": series}

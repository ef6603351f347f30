"""The summary figures of a run, each defined once: settled, drum-stop time, CG path radius.

The report (:mod:`track_cosim.manoeuvres`, :mod:`track_cosim.report`), the
design sweeps (:mod:`track_cosim.sweep`) and ``track-cosim run`` all take
these figures from here, so that they cannot disagree about the same run.

- :func:`cg_path_radius`: the radius of the circle the centre of gravity
  runs on, ``sqrt(u^2 + v^2)/|r|``.  Not ``u/r``: a tracked vehicle turns
  with side slip ``v`` (about 0.6 m/s at 4 m/s on the full-brake turn), and
  ``u/r`` is then the radius times ``cos(beta)``, 0.3 % short at 4 m/s and
  0.8 % short at 5 m/s -- as large as the differences the report compares.
- :class:`SettleCriterion` and :func:`settling`: whether a run has reached a
  stationary motion, and when.
- :func:`drum_stop_time`: when the inner brake drum is first held.
- :func:`run_figures`: all of them for one recorded run.
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

import numpy as np

from vehicle_fmus.cletrac import CletracParameters


def cg_path_radius(u, v, r):
    """Radius of the path of the centre of gravity, ``sqrt(u^2 + v^2)/|r|`` [m].

    ``u``, ``v`` are the forward and lateral speed of the CG in the body frame
    [m/s], ``r`` the yaw rate [rad/s] (floats or arrays).  In a stationary
    turn the CG runs on a circle with the speed ``sqrt(u^2 + v^2)`` along the
    circle and turns with ``r``: the quotient is that circle's radius, the
    same for a left turn (r > 0) and a right turn (r < 0).  With side slip
    (``v != 0``) it is larger than ``u/|r|`` by ``1/cos(beta)``,
    ``beta = atan(v/u)``.  ``inf`` in straight running (r = 0), ``nan`` at
    standstill (no path) and for non-finite input.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        radius = np.hypot(u, v) / np.abs(r)
    return float(radius) if np.ndim(radius) == 0 else radius


# ---- settled -----------------------------------------------------------------------------------
class SettleCriterion(NamedTuple):
    """When a run counts as settled: it has reached a stationary motion (a circle or a straight line).

    At a time ``t`` the criterion holds when over the window ``[t - window, t]``
    (a whole window of the record: the run must be at least ``window`` long)
    every value is finite and both

    - the yaw rate ``r`` changes (max - min) by at most
      ``yaw_rate_floor + relative * |mean of r|`` and
    - the speed of the CG ``sqrt(u^2 + v^2)`` by at most
      ``speed_floor + relative * mean speed``.

    A run is *settled* when the criterion holds at its end; it *settled at*
    the earliest time from which the criterion holds at every record time up
    to the end (the first time one could have called it, never revoked).

    Why these defaults:

    - ``window = 2 s``: longer than the drum stop and the track's force
      build-up (below 1 s for the brake factors of the report) and several
      times the 10 Hz drive-line mode, so a held drum's transient is over
      before a window can pass; short enough that the 6 s runs of the tests
      and sweeps can settle.  A run shorter than the window cannot show that
      it is stationary and is not settled.
    - ``relative = 0.5 %``: the settled yaw rate and radius are compared with
      the stationary solver to 1 %; a motion that still changes by more than
      half of that within 2 s is not yet the stationary one.  The slow
      quasi-stationary drift of the brake-steer turn (the constant engine
      torque bringing the speed back towards 4 m/s, about 0.45 % in r over
      2 s at t = 6 s) passes; a brake that cannot hold its drum (the speed
      grows 4 to 15 % in 2 s) and the swing about a turn above the critical
      speed (2 to 7 % in r) are refused with a margin of 2 or more.
    - ``yaw_rate_floor = 1e-3 rad/s`` (a heading change of 0.1 degree over
      the window) and ``speed_floor = 1e-2 m/s`` (half the ground contact's
      regularisation speed ``v_s = 0.02 m/s``): the absolute part for
      straight running and standstill, where a relative tolerance is zero.
    """

    window: float = 2.0
    """Length of the window at the end of the run [s]."""
    relative: float = 5e-3
    """Allowed change over the window, as a fraction of the window's mean |value| [-]."""
    yaw_rate_floor: float = 1e-3
    """Allowed change of the yaw rate over the window, absolute part [rad/s]."""
    speed_floor: float = 1e-2
    """Allowed change of the speed over the window, absolute part [m/s]."""

    def yaw_rate_tolerance(self, mean_yaw_rate):
        """Allowed change of the yaw rate over a window with this mean [rad/s]."""
        return self.yaw_rate_floor + self.relative * np.abs(mean_yaw_rate)

    def speed_tolerance(self, mean_speed):
        """Allowed change of the speed over a window with this mean [m/s]."""
        return self.speed_floor + self.relative * np.abs(mean_speed)


class Settling(NamedTuple):
    """The final window of a run: whether it settled, when, and its mean motion."""

    settled: bool
    """The criterion holds at the end of the run."""
    settle_time: float
    """The earliest time from which the criterion holds to the end [s] (nan if not settled)."""
    yaw_rate_change: float
    """max - min of the yaw rate over the final window [rad/s] (nan: non-finite values or no whole window)."""
    speed_change: float
    """max - min of the CG speed over the final window [m/s] (nan as above)."""
    yaw_rate: float
    """Mean yaw rate r over the final window [rad/s]."""
    forward_speed: float
    """Mean forward speed u over the final window [m/s]."""
    lateral_speed: float
    """Mean lateral speed v over the final window [m/s]."""
    speed: float
    """Mean CG speed sqrt(u^2 + v^2) over the final window [m/s]."""
    radius: float
    """:func:`cg_path_radius` of the window's mean u, v and r [m]."""


def _window_extremes(values: np.ndarray, starts: np.ndarray, ends: np.ndarray):
    """(max, min) of ``values[starts[k]:ends[k] + 1]`` for every k (a sparse table: O(n log n))."""
    highs, lows = [values], [values]
    span = 1
    while 2 * span <= len(values):
        highs.append(np.maximum(highs[-1][:-span], highs[-1][span:]))
        lows.append(np.minimum(lows[-1][:-span], lows[-1][span:]))
        span *= 2
    level = np.floor(np.log2(ends - starts + 1)).astype(int)
    high, low = np.empty(len(starts)), np.empty(len(starts))
    for k in np.unique(level):
        chosen = level == k
        first, last = starts[chosen], ends[chosen] - (1 << k) + 1
        high[chosen] = np.maximum(highs[k][first], highs[k][last])
        low[chosen] = np.minimum(lows[k][first], lows[k][last])
    return high, low


def _window_means(values: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    sums = np.concatenate(([0.0], np.cumsum(values)))
    return (sums[ends + 1] - sums[starts]) / (ends - starts + 1)


def settling(time, u, v, r, criterion: SettleCriterion = SettleCriterion()) -> Settling:
    """Whether and when the run with these records settled (:class:`SettleCriterion`), and its final window.

    ``time`` [s], ``u``, ``v`` [m/s] and ``r`` [rad/s] are the record's
    columns (``chassis.u``, ``chassis.v``, ``chassis.r``), in time order.
    """
    time, u, v, r = (np.asarray(x, dtype=float) for x in (time, u, v, r))
    speed = np.hypot(u, v)
    slack = 1e-9 * max(1.0, abs(time[-1]))
    ends = np.flatnonzero(time - time[0] >= criterion.window - slack)  # the ends of whole windows
    last = time >= time[-1] - criterion.window - slack
    means = [float(np.mean(x[last])) for x in (r, u, v, speed)]
    radius = cg_path_radius(means[1], means[2], means[0])
    if not len(ends):
        return Settling(False, math.nan, math.nan, math.nan, *means, radius)
    starts = np.searchsorted(time, time[ends] - criterion.window - slack)
    finite = np.isfinite(r) & np.isfinite(speed)
    all_finite = _window_means(finite.astype(float), starts, ends) == 1.0
    clean_r, clean_speed = np.where(finite, r, 0.0), np.where(finite, speed, 0.0)
    high, low = _window_extremes(clean_r, starts, ends)
    yaw_rate_change = high - low
    high, low = _window_extremes(clean_speed, starts, ends)
    speed_change = high - low
    holds = (all_finite
             & (yaw_rate_change <= criterion.yaw_rate_tolerance(_window_means(clean_r, starts, ends)))
             & (speed_change <= criterion.speed_tolerance(_window_means(clean_speed, starts, ends))))
    settled = bool(holds[-1])
    if settled:
        failures = np.flatnonzero(~holds)
        settle_time = float(time[ends[failures[-1] + 1 if len(failures) else 0]])
    else:
        settle_time = math.nan
    changes = (float(yaw_rate_change[-1]), float(speed_change[-1])) if all_finite[-1] else (math.nan, math.nan)
    return Settling(settled, settle_time, *changes, *means, radius)


# ---- the drum stop -----------------------------------------------------------------------------
def brake_regularisation_speed(parameters: dict | None = None) -> float:
    """``transmission.omega_brake_s`` of a run with these ``instance.variable`` values [rad/s]
    (the Cletrac's default, :class:`vehicle_fmus.cletrac.CletracParameters`, unless set)."""
    return float((parameters or {}).get("transmission.omega_brake_s", CletracParameters().omega_brake_s))


def drum_stop_time(time, drum_speed, omega_brake_s: float) -> float:
    """The first record time at which the brake drum is held: ``|drum_speed| < omega_brake_s`` [s].

    ``drum_speed`` is the drum's angular speed (``transmission.omega_brake_left``
    for the inner drum of a left turn) [rad/s], ``omega_brake_s`` the brake's
    regularisation speed of the run (:func:`brake_regularisation_speed`).
    The brake torque is ``-C omega/max(|omega|, omega_brake_s)``: below that
    speed the brake carries less than its capacity ``C``, i.e. it sticks and
    holds the drum (creeping with it); at or above it it slips at full
    capacity.  So "stopped" is the brake's own stick condition, not a
    threshold of the analysis.  The resolution is the record's (the
    communication step).  ``nan`` if the drum is never held.
    """
    held = np.flatnonzero(np.abs(np.asarray(drum_speed, dtype=float)) < omega_brake_s)
    return float(np.asarray(time, dtype=float)[held[0]]) if len(held) else math.nan


# ---- one run -----------------------------------------------------------------------------------
class RunFigures(NamedTuple):
    """The summary figures of one recorded run."""

    settling: Settling
    drum_stop_time: float
    """:func:`drum_stop_time` of the left (inner) drum [s] (nan if never held or no transmission)."""
    max_lateral_acceleration: float
    """Largest ``|chassis.a_y|`` [m/s^2] (nan if not recorded)."""


def run_figures(column: Callable[[str], np.ndarray], names, parameters: dict | None = None,
                criterion: SettleCriterion = SettleCriterion()) -> RunFigures:
    """The figures of a run from its record: ``column(name)`` gives the column ``name`` of the
    ``names`` recorded (``time``, ``chassis.u``, ...); ``parameters`` are the run's
    ``instance.variable`` values (for ``transmission.omega_brake_s``)."""
    names = set(names)
    time = column("time")
    settled = settling(time, column("chassis.u"), column("chassis.v"), column("chassis.r"), criterion)
    drum = (drum_stop_time(time, column("transmission.omega_brake_left"), brake_regularisation_speed(parameters))
            if "transmission.omega_brake_left" in names else math.nan)
    a_y = float(np.max(np.abs(column("chassis.a_y")))) if "chassis.a_y" in names else math.nan
    return RunFigures(settled, drum, a_y)


def _radius_text(radius: float) -> str:
    """The CG path radius as a run's line states it: none where the mean yaw rate is zero."""
    if math.isfinite(radius):
        return f"CG path radius {radius:.3f} m"
    return "no CG path radius (no mean yaw rate: straight or at rest)"


def describe(figures: RunFigures, criterion: SettleCriterion = SettleCriterion(),
             duration: float | None = None) -> str:
    """One line of a run's figures, as ``track-cosim run`` prints it; ``duration``: the run's length
    [s], to say when it is shorter than the criterion's window."""
    s = figures.settling
    short = duration is not None and duration < criterion.window
    if s.settled:
        state = f"settled at {s.settle_time:.2f} s"
    elif short:
        state = (f"not settled: the run ({duration:g} s) is shorter than the {criterion.window:g}-s window "
                 "the settling criterion looks at")
    elif math.isnan(s.yaw_rate_change):
        state = f"not settled (a value is not finite in every {criterion.window:g}-s window)"
    else:
        state = (f"not settled (over the last {criterion.window:g} s the yaw rate changes by "
                 f"{s.yaw_rate_change:.3g} rad/s, the speed by {s.speed_change:.3g} m/s)")
    drum = (f"drum held from {figures.drum_stop_time:.2f} s" if math.isfinite(figures.drum_stop_time)
            else "drum never held")
    over = f"over the whole {duration:g} s" if short else f"over the last {criterion.window:g} s"
    return (f"{state}; {over}: yaw rate {s.yaw_rate:.4f} rad/s, speed {s.speed:.4f} m/s, "
            f"{_radius_text(s.radius)}; {drum}")

"""Stationary turning of the whole vehicle (Jakobsson's analysis, report section 6.4).

An independent steady-state analysis, built on the same force law as the FMUs
(:class:`track_fmu.track.Track`) and the same chassis geometry and suspension
(:class:`vehicle_fmus.chassis.Chassis`), not on the FMUs.  In a stationary
turn the body velocities ``(u, v, r)``, the belt speeds and the suspension
deflection are constant, so (level ground)::

    sum F_L + m v r = 0                       (no forward acceleration, u' = 0)
    sum F_T - m u r = 0                       (centripetal force, v' = 0)
    sum (M_z + x_t F_T - y_i F_L) = 0         (no yaw acceleration)
    K q = (0, h sum F_T, -h sum F_L)          (static suspension deflection: load transfer)

with each track's forces from its velocities ``v_x = u - r y_i``,
``v_y = v + r x_t``, ``omega_z = r``, its belt speed and its normal load, and the
spin poles following from them (eqs. 3.5-3.6).  The turn is to the left
(r > 0): the left track is the inner one.  Given the forward speed ``u`` and
either the belt-speed ratio ``U = v_belt,outer / v_belt,inner`` (a Cletrac held
on its inner brake: ``U = (1 + U_p)/(1 - U_p)``, eq. A.20) or the turning
radius, the unknowns are the yaw rate, the lateral speed, the belt speeds and
the deflection.  The sprocket torques follow from eq. 3.17, ``tau = F_L D/2``.

At a fixed speed the stationary turns form one curve through the unknowns,
whatever the ratio: :func:`stationary_curve` follows it by pseudo-arclength
continuation from straight running (r -> 0) over the whole range of yaw
rates (up to ``mu_T g / u``) and side slips.  U along it is not monotone: it
has a low-slip hump and, from about 4.1 m/s on (reference vehicle), a second,
large-side-slip hump (at 5.5 m/s: r about 0.96 rad/s, v about -1.3 m/s), so a
ratio can have several turns.  :func:`steady_turns` finds every one (each
crossing of U along the curve, bracketed and refined), labelled ``low-slip``
(the branch from straight running up to the first maximum of U) or
``large-slip`` and numbered by side slip (:func:`curve_branches` labels the
points of the curve alike); :func:`steady_turn` gives the one with the
least side slip.  Above a critical speed the centripetal force
needed exceeds what the tracks can give at the imposed ratio on every branch
and no stationary turn exists (the report's explanation of why Gerbert and
Olsson found no solution above 5 m/s): :func:`critical_speed` is that limit
of existence (5.585 m/s at U = 1.5 for the reference vehicle; the low-slip
branch alone ends at 5.417 m/s).  :func:`stability` says whether a turn is
stable with the speed held: the eigenvalues of the linearised planar
equations of motion about it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, is_dataclass, replace
from functools import lru_cache
from typing import NamedTuple

import numpy as np
from scipy.optimize import brentq, minimize_scalar, root

from track_fmu.track import Track, TrackParameters, TrackResponse

from vehicle_fmus.chassis import Chassis, ChassisParameters
from vehicle_fmus.cletrac import CletracParameters, StationaryTorques, stationary_torques
from .balance import Balance, CurveEquations
from .metrics import cg_path_radius


class NoStationaryTurn(ValueError):
    """The balance equations have no solution for the requested turn.

    ``tightest``: for a turn at a radius (:func:`steady_turn_radius`), the
    least CG path radius a stationary turn at that speed has [m], or None.
    """

    def __init__(self, message: str, tightest: float | None = None):
        super().__init__(message)
        self.tightest = tightest


@dataclass(frozen=True)
class SteadyTurn:
    """A stationary left turn of the whole vehicle."""

    speed: float
    """Forward speed of the CG, u [m/s]."""
    yaw_rate: float
    """r [rad/s]."""
    lateral_speed: float
    """v [m/s] (side-slip of the CG)."""
    radius: float
    """The CG path radius, metrics.cg_path_radius: sqrt(u^2 + v^2)/|r| [m]."""
    belt_speeds: tuple[float, float]
    """(left, right) belt speeds [m/s]."""
    tracks: tuple[TrackResponse, TrackResponse]
    """(left, right) track responses: forces, loads, spin poles."""
    sprocket_torques: tuple[float, float]
    """(left, right) tau = F_L D_drive/2 [N m] (eq. 3.17)."""
    lateral_acceleration: float
    """u r [m/s^2]."""
    deflection: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Static suspension deflection (heave [m], roll [rad], pitch [rad])."""
    branch: str = ""
    """``"low-slip"`` (on the curve of turns from straight running up to the first maximum of U) or
    ``"large-slip"`` (beyond it), see :func:`steady_turns`; empty for the radius entry."""
    index: int = 0
    """Place among the turns at this speed and ratio, 1 = least side slip (0: not numbered)."""

    @property
    def ratio(self) -> float:
        """Outer over inner belt speed."""
        return self.belt_speeds[1] / self.belt_speeds[0]

    @property
    def side_slip_angle(self) -> float:
        """Side-slip angle of the CG, atan2(v, u) [rad] (negative: the CG slides outwards)."""
        return math.atan2(self.lateral_speed, self.speed)


def _balance(speed, r, v, belts, q, vehicle: Balance):
    """Residuals of the stationary balance (scaled to order one) and the (left, right) track responses.

    :meth:`track_cosim.balance.Balance.residuals` (compiled): the planar
    equations of motion (chassis.py) divided by the weight, ``m du/dt``,
    ``m dv/dt`` and ``I_z dr/dt / L``, zero in a stationary turn, and the
    static deflection of the suspension.  :func:`stability` differentiates
    the same residuals.
    """
    residuals, left, right = vehicle.residuals(speed, r, v, belts[0], belts[1], q[0], q[1], q[2])
    return residuals, (left, right)


_RESIDUAL = 1e-9
"""Largest scaled balance residual (force / weight) accepted as a solution."""


def _turn(speed, r, v, belts, q, vehicle: Balance, branch="", index=0) -> SteadyTurn:
    responses = _balance(speed, r, v, belts, q, vehicle)[1]
    sprocket_radius = 0.5 * vehicle.track.parameters.D_drive
    return SteadyTurn(speed, r, v, cg_path_radius(speed, v, r), tuple(belts), responses,
                      tuple(t.F_L * sprocket_radius for t in responses), speed * r, tuple(q), branch, index)


def _solve(speed, unpack, guess, vehicle: Balance, what: str) -> SteadyTurn:
    """Solve the balance for the unknowns ``z``; ``unpack(z)`` gives (r, v, belt speeds, deflection)."""
    solution = root(lambda z: _balance(speed, *unpack(z), vehicle)[0], guess,
                    method="hybr", options={"xtol": 1e-13})
    r, v, belts, q = unpack([float(x) for x in solution.x])
    # hybrd returns the balance at the x it returns (solution.fun): checked without evaluating it again
    if not solution.success or max(abs(x) for x in solution.fun) > _RESIDUAL or not r > 0.0:
        raise NoStationaryTurn(f"no stationary turn at u = {speed!r} m/s with {what}: the balance "
                               f"equations have no solution ({' '.join(solution.message.split())})")
    return _turn(speed, r, v, belts, q, vehicle)


def _models(chassis_parameters, track_parameters) -> Balance:
    return Balance(Chassis(chassis_parameters or ChassisParameters()), Track(track_parameters or TrackParameters()))


# ---- the curve of stationary turns at one speed -------------------------------------------------

MAX_SLIP_ANGLE = math.radians(75.0)
"""The curve of turns is followed up to this side-slip angle of the CG (|atan2(v, u)|)."""


class CurvePoint(NamedTuple):
    """A stationary turn at some belt-speed ratio: a point of the curve :func:`stationary_curve` follows."""

    yaw_rate: float
    lateral_speed: float
    belt_speeds: tuple[float, float]
    deflection: tuple[float, float, float]

    @property
    def ratio(self) -> float:
        """Outer over inner belt speed (inf where the inner belt stands or runs backwards)."""
        inner, outer = self.belt_speeds
        return outer / inner if inner > 0.0 else math.inf


class _Curve:
    """Pseudo-arclength continuation of the stationary turns at a fixed forward speed.

    Unknowns ``x = (r, v, belt_left, belt_right, q)`` (7), equations: the six
    balances of :func:`_balance`, so the turns at one speed form a curve.  It
    starts from straight running (r -> 0, both belts at the forward speed) and
    is followed with a secant predictor and a corrector on the hyperplane
    normal to the secant (in the scaled r, v and belt speeds), which passes
    folds in r, in v and in either belt speed alike.
    """

    def __init__(self, speed, vehicle: Balance, max_slip_angle=MAX_SLIP_ANGLE):
        if not (math.isfinite(speed) and speed > 0.0):
            raise ValueError(f"speed = {speed!r} m/s: the stationary turns need a forward speed > 0")
        self.speed, self.vehicle = speed, vehicle
        p = vehicle.chassis.parameters
        self.r_max = vehicle.track.parameters.mu_T * p.g / speed
        """The largest yaw rate: the tracks' transverse force cannot exceed mu_T m g = m u r."""
        self.max_slip = max_slip_angle
        velocity = max(speed, 0.5 * p.B * self.r_max)
        self.scale = (self.r_max, velocity, velocity, velocity)

    def residuals(self, x):
        return self.vehicle.residuals(self.speed, *x)[0]

    def scaled(self, x):
        return [x[i] / self.scale[i] for i in range(4)]

    def correct(self, predicted, tangent):
        """The curve point on the hyperplane through ``predicted`` normal to ``tangent`` (scaled)."""
        equations = CurveEquations(self.vehicle, self.speed, self.scale, predicted, tangent)
        solution = root(equations, predicted, method="hybr", options={"xtol": 1e-12})
        x = [float(value) for value in solution.x]
        if not all(math.isfinite(value) for value in x):
            return None
        # hybrd returns the equations at the x it returns: the balances there, without evaluating them again
        if max(abs(value) for value in solution.fun[:6]) > _RESIDUAL:
            return None
        return x

    def fixed_yaw_rate(self, r, guess):
        solution = root(lambda z: self.vehicle.residuals(self.speed, r, *z)[0], guess, method="hybr",
                        options={"xtol": 1e-13})
        x = [r] + [float(value) for value in solution.x]
        if max(abs(value) for value in self.residuals(x)) > _RESIDUAL:
            raise NoStationaryTurn(f"no nearly straight stationary turn at u = {self.speed!r} m/s")
        return x

    def points(self, step=0.01, max_step=0.5, min_step=1e-7, max_points=20000):
        """The curve from straight running until r <= 0, r >= r_max or the slip-angle limit.

        The step (scaled arclength) grows up to ``max_step`` where the curve is
        straight and shrinks where it turns (more than 0.05 rad between secants).
        """
        u, half = self.speed, 0.5 * self.vehicle.chassis.parameters.B
        r0 = 1e-3 * self.r_max
        first = self.fixed_yaw_rate(r0, [0.0, u - half * r0, u + half * r0, 0.0, 0.0, 0.0])
        second = self.fixed_yaw_rate(2.0 * r0, first[1:])
        yield first
        yield second
        previous, current, ds = first, second, step
        for _ in range(max_points):
            tangent = _unit([b - a for a, b in zip(self.scaled(previous), self.scaled(current))])
            while True:
                new = self.correct([c + ds * t * s for c, t, s in zip(current, tangent, self.scale)] + current[4:],
                                   tangent)
                if new is not None:
                    moved = [b - a for a, b in zip(self.scaled(current), self.scaled(new))]
                    distance = math.sqrt(_ordered_sum(m * m for m in moved))
                    turning = _ordered_sum(m * t for m, t in zip(moved, tangent)) / distance if distance > 0.0 else -1.0
                    if turning > math.cos(0.05) or (turning > 0.0 and ds <= min_step * 16):
                        break
                ds *= 0.5
                if ds < min_step:
                    raise RuntimeError(f"the continuation of the stationary turns at u = {u!r} m/s stalls "
                                       f"at r = {current[0]!r} rad/s, v = {current[1]!r} m/s")
            yield new
            if not 0.0 < new[0] < self.r_max or abs(math.atan2(new[1], u)) >= self.max_slip:
                return
            if turning > math.cos(0.01):
                ds = min(max_step, 2.0 * ds)
            previous, current = current, new
        raise RuntimeError(f"the continuation of the stationary turns at u = {u!r} m/s did not end "
                           f"within {max_points} points")

    def between(self, a, b, t):
        """The curve point on the hyperplane normal to the chord a -> b at the fraction ``t`` of it."""
        chord = _unit([y - x for x, y in zip(self.scaled(a), self.scaled(b))])
        point = self.correct([x + t * (y - x) for x, y in zip(a, b)], chord)
        if point is None:
            raise RuntimeError(f"the curve of stationary turns at u = {self.speed!r} m/s is lost between "
                               f"r = {a[0]!r} and {b[0]!r} rad/s")
        return point


def _ordered_sum(values) -> float:
    """The floats added one after another from the left, as Python's ``sum()`` did up to 3.11.

    From 3.12 on ``sum()`` of floats compensates the rounding (Neumaier), so
    the same turn came out different in the last digits on 3.11 and 3.12;
    this sum gives the same bits on every Python.
    """
    total = 0.0
    for value in values:
        total += value
    return total


def _unit(vector):
    length = math.sqrt(_ordered_sum(x * x for x in vector))
    return [x / length for x in vector]


def _scan(curve: _Curve, ratio: float, first_only: bool = False):
    """The curve points and the turns at ``ratio`` on it, in the order of the curve.

    A turn is a zero of ``g = belt_right - ratio belt_left`` with the inner
    belt running forward.  Every sign change of g between two curve points is
    refined on the curve (Brent's method along the chord, then the balance
    at the exact ratio); where g has a local extremum between samples within
    2 % of the belt speed of zero, the extremum is refined too, so that two
    turns closer together than the sampling (near the critical speed, where
    they merge at the fold) are found as well.
    """
    scale = curve.scale[1]

    def g(x):
        return (x[3] - ratio * x[2]) / scale

    points, crossings = [], []

    def crossing(a, b, lo, hi, position):
        t = brentq(lambda s: g(curve.between(a, b, s)), lo, hi, xtol=1e-12)
        x = curve.between(a, b, t)
        if x[2] > 0.0:
            crossings.append((position, x))

    for x in curve.points():
        points.append(x)
        here = len(points) - 1
        if here == 0:
            if g(x) == 0.0 and x[2] > 0.0:
                crossings.append((0, x))
        else:
            a = points[-2]
            if g(x) == 0.0:
                if x[2] > 0.0:
                    crossings.append((here, x))
            elif g(a) != 0.0 and (g(a) < 0.0) != (g(x) < 0.0):
                crossing(a, x, 0.0, 1.0, here)
        if here >= 2:
            a, b, c = points[-3:]
            ga, gb, gc = g(a), g(b), g(c)
            if (gb - ga) * (gc - gb) < 0.0 and (ga < 0.0) == (gb < 0.0) == (gc < 0.0) and abs(gb) < 0.02:
                sign = 1.0 if gb < 0.0 else -1.0  # the extremum towards zero
                best = minimize_scalar(lambda s: -sign * g(curve.between(a, c, s)), bounds=(0.0, 1.0),
                                       method="bounded", options={"xatol": 1e-9})
                if (g(curve.between(a, c, best.x)) < 0.0) != (gb < 0.0):
                    crossing(a, c, 0.0, best.x, here - 1)
                    crossing(a, c, best.x, 1.0, here)
        if first_only and crossings:
            break
    return points, crossings


def _first_fold(points) -> int:
    """Index of the first curve point where U = belt_right/belt_left has a local maximum (the end
    of the low-slip branch; U is infinite where the inner belt stands), or len(points)."""
    ratios = [CurvePoint(x[0], x[1], (x[2], x[3]), tuple(x[4:])).ratio for x in points]
    for i in range(1, len(ratios) - 1):
        if ratios[i - 1] < ratios[i] >= ratios[i + 1]:
            return i
    return len(points)


def stationary_curve(speed: float, chassis_parameters: ChassisParameters | None = None,
                     track_parameters: TrackParameters | None = None,
                     max_slip_angle: float = MAX_SLIP_ANGLE) -> list[CurvePoint]:
    """Every stationary left turn at forward speed ``speed``, whatever the belt-speed ratio: the curve.

    Followed by pseudo-arclength continuation (:class:`_Curve`) from straight
    running (r -> 0) until the yaw rate falls back to zero, reaches its
    largest possible value ``mu_T g / u`` (the transverse force of the tracks
    is at most ``mu_T m g = m u r``) or the CG's side-slip angle reaches
    ``max_slip_angle``.  U along it is :attr:`CurvePoint.ratio`.
    """
    return [CurvePoint(x[0], x[1], (x[2], x[3]), tuple(x[4:]))
            for x in _Curve(speed, _models(chassis_parameters, track_parameters), max_slip_angle).points()]


def curve_branches(curve: list[CurvePoint]) -> list[str]:
    """The branch of each point of a :func:`stationary_curve`, as :func:`steady_turns` labels its turns.

    ``"low-slip"`` from straight running up to and including the first
    maximum of U along the curve (or the first point where the inner belt
    stands), ``"large-slip"`` beyond it: a turn between points ``i - 1`` and
    ``i`` has the label of point ``i``.
    """
    fold = _first_fold([[p.yaw_rate, p.lateral_speed, *p.belt_speeds, *p.deflection] for p in curve])
    return ["low-slip" if i <= fold else "large-slip" for i in range(len(curve))]


def steady_turns(speed: float, ratio: float, chassis_parameters: ChassisParameters | None = None,
                 track_parameters: TrackParameters | None = None,
                 max_slip_angle: float = MAX_SLIP_ANGLE, first_only: bool = False) -> list[SteadyTurn]:
    """Every stationary left turn at forward speed ``speed`` with belt-speed ratio ``ratio``.

    At a fixed speed the stationary turns form one curve (:func:`stationary_curve`),
    followed from straight running over the whole range of yaw rates and
    side slips; the turns at ``ratio`` are the points of it where
    ``U = ratio``, each bracketed on the curve and refined on the balance at
    that exact ratio (residuals below 1e-9 of the weight).  U along the curve
    has one hump at low speeds and two from about 4.1 m/s on (reference
    vehicle).  Each turn is labelled (:attr:`SteadyTurn.branch`) ``"low-slip"``
    on the branch from straight running up to the first maximum of U along
    the curve (where the inner belt stands, if it comes first) and
    ``"large-slip"`` beyond it, and numbered in order of side slip
    (:attr:`SteadyTurn.index`, 1 = least).  Along the curve stable and
    unstable turns alternate (:func:`stability`).
    An empty list: no stationary turn exists (above the critical speed).
    ``first_only`` stops at the first turn (the least side slip).

    The turns are memoised for the process (the last :data:`MEMO_SIZE`
    argument sets): every run of a brake-steer scenario asks for the same
    turn, and the answer depends on nothing but the arguments, which are kept
    apart by type too (see :func:`_memo_key`).
    """
    if not ratio > 1.0:
        raise ValueError(f"ratio = {ratio!r}: a left turn needs outer/inner belt speed > 1")
    arguments = (speed, ratio, chassis_parameters or ChassisParameters(), track_parameters or TrackParameters(),
                 max_slip_angle, first_only)
    return list(_steady_turns(*arguments, _memo_key(arguments)))


MEMO_SIZE = 256
"""How many argument sets of :func:`steady_turns` the process keeps the turns of."""


def _memo_key(values) -> tuple:
    """The types of ``values`` and of every field of those that are dataclasses: what a memo adds to its key.

    Equal values of different types (``5`` and ``5.0``, ``n = 5`` and ``n =
    5.0`` in a parameter set) hash alike, and a result computed with one may
    differ from the other's (in its type, so in how it prints).
    """
    return tuple((type(value), tuple(type(getattr(value, f.name)) for f in fields(value)))
                 if is_dataclass(value) else type(value) for value in values)


@lru_cache(maxsize=MEMO_SIZE)
def _steady_turns(speed, ratio, chassis_parameters, track_parameters, max_slip_angle, first_only,
                  types) -> tuple[SteadyTurn, ...]:
    """:func:`steady_turns`, memoised: ``types`` is :func:`_memo_key` of the other arguments."""
    vehicle = _models(chassis_parameters, track_parameters)
    curve = _Curve(speed, vehicle, max_slip_angle)
    points, crossings = _scan(curve, ratio, first_only)
    fold = _first_fold(points)
    turns = []
    for position, x in crossings:
        try:
            turn = _solve(speed, lambda z: (z[0], z[1], (z[2], ratio * z[2]), z[3:]), [x[0], x[1], x[2], *x[4:]],
                          vehicle, f"belt-speed ratio U = {ratio:.6g}")
        except NoStationaryTurn:  # the curve point itself, at the ratio to Brent's tolerance
            turn = _turn(speed, x[0], x[1], (x[2], ratio * x[2]), x[4:], vehicle)
        if any(abs(turn.yaw_rate - t.yaw_rate) < 1e-9 and abs(turn.lateral_speed - t.lateral_speed) < 1e-9
               for t in turns):
            continue
        branch = "low-slip" if position <= fold else "large-slip"
        turns.append(replace(turn, branch=branch, index=len(turns) + 1))
    return tuple(turns)


def largest_ratio(speed: float, chassis_parameters: ChassisParameters | None = None,
                  track_parameters: TrackParameters | None = None,
                  max_slip_angle: float = MAX_SLIP_ANGLE) -> float:
    """The largest belt-speed ratio of any stationary turn at ``speed`` (the top of the highest hump of U).

    The fold of the turns: at ``critical_speed(ratio)`` it equals ``ratio``.
    Infinite where a turn with the inner belt standing exists (low speeds).
    """
    vehicle = _models(chassis_parameters, track_parameters)
    curve = _Curve(speed, vehicle, max_slip_angle)
    points = list(curve.points())
    ratios = [CurvePoint(x[0], x[1], (x[2], x[3]), tuple(x[4:])).ratio for x in points]
    top = max(range(len(points)), key=lambda i: ratios[i])
    if math.isinf(ratios[top]) or top in (0, len(points) - 1):
        return ratios[top]
    a, c = points[top - 1], points[top + 1]

    def ratio_at(s):
        x = curve.between(a, c, s)
        return x[3] / x[2]

    best = minimize_scalar(lambda s: -ratio_at(s), bounds=(0.0, 1.0), method="bounded", options={"xatol": 1e-9})
    return max(ratios[top], ratio_at(best.x))


def steady_turn(speed: float, ratio: float, chassis_parameters: ChassisParameters | None = None,
                track_parameters: TrackParameters | None = None) -> SteadyTurn:
    """The stationary left turn at ``speed`` with belt-speed ratio outer/inner ``ratio`` and the least side slip.

    The first turn of :func:`steady_turns` on the curve from straight
    running: the low-slip turn where it exists (up to 5.42 m/s at U = 1.5 for
    the reference vehicle), above that the first large-slip one.  Raises
    :class:`NoStationaryTurn` when no turn exists (above :func:`critical_speed`).
    """
    turns = steady_turns(speed, ratio, chassis_parameters, track_parameters, first_only=True)
    if not turns:
        raise NoStationaryTurn(f"no stationary turn at u = {speed!r} m/s with belt-speed ratio U = {ratio:.6g}: "
                               f"the balance equations have no solution on any branch")
    return turns[0]


@lru_cache(maxsize=64)
def critical_speed(ratio: float, chassis_parameters: ChassisParameters | None = None,
                   track_parameters: TrackParameters | None = None, tolerance: float = 1e-3,
                   start: float = 0.5, increment: float = 0.5, branch: str | None = None) -> float:
    """The largest forward speed at which a stationary turn with belt-speed ratio ``ratio`` exists [m/s].

    The limit of existence over every branch: the speed is raised from
    ``start`` by ``increment`` until :func:`steady_turns` finds no turn, then
    the limit is bisected to ``tolerance`` on the same test.  At it the top of
    U along the curve of turns (:func:`largest_ratio`) comes down to ``ratio``.
    ``branch = "low-slip"`` asks for the end of that branch alone instead (a
    turn labelled so must exist; 5.417 m/s at U = 1.5 for the reference
    vehicle).  Results are cached (the parameters are frozen dataclasses).
    """
    if branch not in (None, "low-slip"):
        raise ValueError(f"branch = {branch!r}: None (every branch) or 'low-slip'")

    def exists(speed):
        turns = steady_turns(speed, ratio, chassis_parameters, track_parameters, first_only=True)
        return bool(turns) and (branch is None or turns[0].branch == branch)

    if not exists(start):
        raise NoStationaryTurn(f"no stationary turn with belt-speed ratio U = {ratio:.6g} even at {start!r} m/s")
    low = start
    while exists(low + increment):
        low += increment
    high = low + increment
    while high - low > tolerance:
        middle = 0.5 * (low + high)
        if exists(middle):
            low = middle
        else:
            high = middle
    return 0.5 * (low + high)


class Stability(NamedTuple):
    """The linearised speed-held vehicle about a stationary turn (see :func:`stability`)."""

    jacobian: tuple[tuple[float, float], tuple[float, float]]
    """d(dv/dt, dr/dt)/d(v, r) [1/s, m/s, 1/(m s), 1/s]."""
    eigenvalues: tuple[complex, complex]
    """[1/s]."""

    @property
    def stable(self) -> bool:
        """Every eigenvalue in the left half-plane."""
        return all(value.real < 0.0 for value in self.eigenvalues)


def stability(turn: SteadyTurn, chassis_parameters: ChassisParameters | None = None,
              track_parameters: TrackParameters | None = None, step: float = 1e-6) -> Stability:
    """Whether a stationary turn is stable, from the linearised vehicle with the speed held.

    The planar equations of motion of the chassis (``m (dv/dt + u r) = sum F_T``,
    ``I_z dr/dt = sum (M_z + x_t F_T - y_i F_L)``, the residuals of
    :func:`_balance`, on the tracks' force law) in the states ``(v, r)``.
    The speed is held as the speed-held run holds it: the driver sets the
    drive so that ``du/dt = 0``, i.e. at every ``(v, r)`` the inner belt speed
    (the outer one at the turn's ratio: the held drum) is the one that
    balances the longitudinal forces, ``sum F_L + m v r = 0``, with the
    suspension at its static deflection (the chassis's quasi-static mode).
    The Jacobian ``d(dv/dt, dr/dt)/d(v, r)`` is taken by central finite
    differences (steps ``step`` times the velocity scale) and the turn is
    stable when both its eigenvalues have a negative real part.
    """
    vehicle = _models(chassis_parameters, track_parameters)
    p, track = vehicle.chassis.parameters, vehicle.track
    u, ratio = turn.speed, turn.ratio
    weight = p.m * p.g
    guess = [turn.belt_speeds[0], *turn.deflection]

    def accelerations(v, r):
        def held(z):
            residuals = _balance(u, r, v, (z[0], ratio * z[0]), z[1:], vehicle)[0]
            return [residuals[0]] + residuals[3:]

        solution = root(held, guess, method="hybr", options={"xtol": 1e-14})
        z = [float(x) for x in solution.x]
        residuals = _balance(u, r, v, (z[0], ratio * z[0]), z[1:], vehicle)[0]
        if max(abs(x) for x in [residuals[0]] + residuals[3:]) > 1e-11:
            raise RuntimeError(f"the speed cannot be held at v = {v!r} m/s, r = {r!r} rad/s")
        return residuals[1] * weight / p.m, residuals[2] * weight * track.parameters.L / p.I_z

    scales = (max(u, abs(turn.lateral_speed)), max(turn.yaw_rate, u / track.parameters.L))
    columns = []
    for k, scale in enumerate(scales):
        h = step * scale
        plus = [turn.lateral_speed, turn.yaw_rate]
        minus = list(plus)
        plus[k] += h
        minus[k] -= h
        columns.append([(a - b) / (2.0 * h) for a, b in zip(accelerations(*plus), accelerations(*minus))])
    jacobian = ((columns[0][0], columns[1][0]), (columns[0][1], columns[1][1]))
    eigenvalues = tuple(complex(x) for x in np.linalg.eigvals(np.array(jacobian)))
    return Stability(jacobian, eigenvalues)


def tightest_turn(speed: float, chassis_parameters: ChassisParameters | None = None,
                  track_parameters: TrackParameters | None = None,
                  curve: list[CurvePoint] | None = None) -> tuple[float, CurvePoint]:
    """The stationary turn of least CG path radius at forward speed ``speed``: (its radius [m], the turn).

    No closed form gives it: the friction bounds the centripetal force,
    ``u^2/R <= max(mu_L, mu_T) g``, but the yaw moment of the anisotropic
    friction (eqs. 3.12-3.16) must balance as well.  So it is the least
    ``sqrt(u^2 + v^2)/r`` over the curve of every stationary turn at this
    speed (:func:`stationary_curve`, up to its side-slip limit), a fold of
    the radius along the curve (at 4 m/s, reference vehicle: 3.430 m at a
    side slip of 24 degrees, where u^2/(mu_L g) is 2.33 m).  ``curve``: that
    curve if it is at hand.
    """
    curve = curve or stationary_curve(speed, chassis_parameters, track_parameters)
    radii = [cg_path_radius(speed, point.lateral_speed, point.yaw_rate) for point in curve]
    least = min(range(len(curve)), key=radii.__getitem__)
    return radii[least], curve[least]


def steady_turn_radius(speed: float, radius: float, chassis_parameters: ChassisParameters | None = None,
                       track_parameters: TrackParameters | None = None) -> SteadyTurn:
    """The stationary left turn at forward speed ``speed`` on a CG circle of ``radius``.

    Unknowns: lateral speed, both belt speeds, deflection; the yaw rate is
    ``sqrt(u^2 + v^2) / radius``.  Solved from nearly straight running; where
    that fails the turn is looked for on the curve of turns at this speed
    (:func:`tightest_turn`): from the first turn along it (least side slip)
    whose radius reaches ``radius``, or, when no turn is as tight,
    :class:`NoStationaryTurn` says which condition fails and the tightest
    radius there is.
    """
    if not radius > 0.0:
        raise ValueError(f"radius = {radius!r} m: it must be > 0")
    if not (math.isfinite(speed) and speed > 0.0):
        raise ValueError(f"speed = {speed!r} m/s: the speed must be positive")
    vehicle = _models(chassis_parameters, track_parameters)
    p, t = vehicle.chassis.parameters, vehicle.track.parameters
    mu = max(t.mu_L, t.mu_T)

    def unpack(z):
        return math.hypot(speed, z[0]) / radius, z[0], (z[1], z[2]), z[3:]

    def no_turn(why: str, curve: list[CurvePoint] | None = None) -> NoStationaryTurn:
        message = f"no stationary turn at u = {speed:g} m/s with radius {radius:g} m: {why}"
        try:
            tightest, _ = tightest_turn(speed, p, t, curve)
        except (RuntimeError, NoStationaryTurn):  # the curve cannot be followed: nothing more to say
            return NoStationaryTurn(message)
        return NoStationaryTurn(f"{message}; the tightest stationary turn at this speed has a CG path radius of "
                                f"{math.ceil(tightest * 1e4) / 1e4:.4f} m", tightest)

    if speed ** 2 / radius > mu * p.g:  # the ground's friction cannot hold the circle: no root to look for
        raise no_turn(f"it needs a centripetal acceleration u^2/R = {speed ** 2 / radius:.4g} m/s2, more than the "
                      f"friction can give, max(mu_L, mu_T) g = {mu * p.g:.4g} m/s2")
    half_tread = 0.5 * p.B
    yaw_rate = speed / radius
    guess = [0.0, speed - half_tread * yaw_rate, speed + half_tread * yaw_rate, 0.0, 0.0, 0.0]
    try:
        return _solve(speed, unpack, guess, vehicle, f"radius {radius!r} m")
    except NoStationaryTurn:
        pass
    curve = stationary_curve(speed, p, t)
    reaching = [point for point in curve if cg_path_radius(speed, point.lateral_speed, point.yaw_rate) <= radius]
    if not reaching:
        raise no_turn("the balance of forces and yaw moment has no solution that tight at this speed (the "
                      "tracks' friction cannot give the centripetal force and hold the yaw moment at once)", curve)
    first = reaching[0]
    return _solve(speed, unpack, [first.lateral_speed, *first.belt_speeds, *first.deflection], vehicle,
                  f"radius {radius!r} m")


def reference_parameters(overrides: dict | None = None):
    """(ChassisParameters, TrackParameters, CletracParameters) with ``instance.name`` overrides.

    The stationary analysis must see the vehicle the co-simulation runs: a
    scenario's or the command line's ``chassis.m = ...``, ``track_left.mu_T = ...``
    or ``transmission.U_p = ...`` apply here too.  The two tracks must be alike.
    """
    overrides = overrides or {}

    def pick(cls, *instances):
        names = {f.name for f in fields(cls)}
        chosen = {}
        for instance in instances:
            for key, value in overrides.items():
                prefix, _, name = key.partition(".")
                if prefix == instance and name in names:
                    if name in chosen and chosen[name] != value:
                        raise ValueError(f"the stationary analysis needs equal tracks: {key} = {value!r} "
                                         f"differs from the other track's {chosen[name]!r}")
                    chosen[name] = value
        return cls(**chosen)

    return (pick(ChassisParameters, "chassis"), pick(TrackParameters, "track_left", "track_right"),
            pick(CletracParameters, "transmission"))


def brake_steer_torques(speed: float, k_b: float, overrides: dict | None = None) -> StationaryTorques:
    """Engine torque of the stationary full-brake turn at ``speed`` and ``k_b`` times its brake torque.

    The Gerbert & Olsson manoeuvre (report section 6.2): the inner (left) drum
    held gives the belt-speed ratio ``(1 + U_p)/(1 - U_p)`` (eq. A.20); the
    stationary turn at that ratio gives the sprocket torques, and eqs.
    A.22-A.24 the engine torque and the stationary brake torque M_bs.  The turn
    is :func:`steady_turn`'s: the least side slip (low-slip where it exists).
    """
    chassis, track, cletrac = reference_parameters(overrides)
    turn = steady_turn(speed, (1.0 + cletrac.U_p) / (1.0 - cletrac.U_p), chassis, track)
    stationary = stationary_torques(cletrac, *turn.sprocket_torques, held="left")
    return StationaryTorques(stationary.engine, k_b * stationary.brake)


def _stability_text(stability: Stability | None) -> str:
    if stability is None:
        return ""
    return "stable" if stability.stable else "unstable"


def summary(turns: list[SteadyTurn], stabilities: list[Stability | None], cletrac: CletracParameters,
            mirrored: bool = False) -> str:
    """One row per stationary turn: branch, motion, CG path radius, side slip, Cletrac torques, track loads, stability.

    ``mirrored``: the right turn on the right brake (yaw rate, lateral speed and slip angle change sign).
    """
    sign = -1.0 if mirrored else 1.0
    side = "right" if mirrored else "left"
    header = (f"{'#':>2} {'branch':10s} {'r [rad/s]':>10s} {'v [m/s]':>9s} {'CG path radius [m]':>19s} "
              f"{'side-slip [deg]':>15s} {'engine [N m]':>12s} {'brake [N m]':>11s} "
              f"{'load inner [N]':>14s} {'load outer [N]':>14s}  stability")
    lines = [f"stationary {side} turns at u = {turns[0].speed:.4g} m/s, belt-speed ratio "
             f"{turns[0].ratio:.5g} (outer/inner; brake torque on the held {side} drum)", header]
    for turn, stability in zip(turns, stabilities):
        torques = stationary_torques(cletrac, *turn.sprocket_torques, held="left")
        inner, outer = (_ordered_sum(t.wheel_loads) for t in turn.tracks)
        lines.append(f"{turn.index or 1:>2} {turn.branch or '-':10s} {sign * turn.yaw_rate:10.5f} "
                     f"{sign * turn.lateral_speed:9.5f} {turn.radius:19.4f} "
                     f"{math.degrees(sign * turn.side_slip_angle):15.3f} {torques.engine:12.2f} "
                     f"{torques.brake:11.2f} {inner:14.1f} {outer:14.1f}  {_stability_text(stability)}")
    return "\n".join(lines)


def describe(turn: SteadyTurn, cletrac: CletracParameters, mirrored: bool = False,
             stability: Stability | None = None) -> str:
    """A table of a stationary turn: motion, spin poles, forces, loads and the Cletrac torques.

    ``mirrored`` shows the mirror image, the right turn on the right brake:
    sides swapped, yaw rate, lateral speed, transverse forces, yaw moments and
    e_y change sign.  ``stability`` (from :func:`stability`) adds its eigenvalues.
    """
    torques = stationary_torques(cletrac, *turn.sprocket_torques, held="left")
    sign = -1.0 if mirrored else 1.0
    sides = (1, 0) if mirrored else (0, 1)
    names = ("left (inner)", "right (outer)") if not mirrored else ("left (outer)", "right (inner)")
    lines = [
        f"stationary {'right' if mirrored else 'left'} turn at u = {turn.speed:.4g} m/s"
        + (f", turn {turn.index} ({turn.branch})" if turn.index else ""),
        f"  yaw rate            {sign * turn.yaw_rate:12.5f} rad/s",
        f"  lateral speed v     {sign * turn.lateral_speed:12.5f} m/s",
        f"  side-slip angle     {math.degrees(sign * turn.side_slip_angle):12.4f} deg",
        f"  CG path radius      {turn.radius:12.4f} m (sqrt(u^2 + v^2)/|r|)",
        f"  lateral accel. u r  {sign * turn.lateral_acceleration:12.4f} m/s^2",
        f"  belt-speed ratio    {turn.ratio:12.5f} (outer/inner)",
        f"  engine torque       {torques.engine:12.2f} N m",
        f"  brake torque M_bs   {torques.brake:12.2f} N m (held {'right' if mirrored else 'left'} drum)",
        f"  {'':20s}{names[0]:>16s}{names[1]:>16s}",
    ]
    rows = (("belt speed [m/s]", lambda k: turn.belt_speeds[k]),
            ("F_L [N]", lambda k: turn.tracks[k].F_L), ("F_T [N]", lambda k: sign * turn.tracks[k].F_T),
            ("M_z [N m]", lambda k: sign * turn.tracks[k].M_z),
            ("spin pole e_x [m]", lambda k: turn.tracks[k].e_x),
            ("spin pole e_y [m]", lambda k: sign * turn.tracks[k].e_y),
            ("normal load G [N]", lambda k: _ordered_sum(turn.tracks[k].wheel_loads)),
            ("load centre x_G [m]", lambda k: turn.tracks[k].x_G),
            ("sprocket torque [N m]", lambda k: turn.sprocket_torques[k]))
    for label, value in rows:
        lines.append(f"  {label:20s}{value(sides[0]):16.4f}{value(sides[1]):16.4f}")
    if stability is not None:
        values = ", ".join(f"{z.real:.4g}{z.imag:+.4g}j" if z.imag else f"{z.real:.4g}" for z in stability.eigenvalues)
        lines.append(f"  {_stability_text(stability)} with the speed held: eigenvalues of d(v', r')/d(v, r) "
                     f"{values} 1/s")
    return "\n".join(lines)

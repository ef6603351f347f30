"""The Cletrac controlled differential with its drive shafts (report Appendix A): physics only, no FMI.

Shafts (report Fig. A.6): the planet carrier c, driven from the engine through
the engine-side ratio, ``M_c = U_m M_engine`` (eq. A.27, engine speed
``U_m omega_c``); the output shafts 2 (left) and 4 (right), which drive the
sprockets through the final drives, sprocket torque = ``U_t`` x shaft torque
and sprocket speed = shaft speed / ``U_t`` (eqs. A.28, A.30); the brake drums
5 (left, ``omega_bL``) and 6 (right, ``omega_bR``).

Kinematics (eqs. A.16-A.19).  The differential gives
``(omega_4 - omega_c)/(omega_2 - omega_c) = -1`` (A.17), the planetary set
``(omega_2 - omega_c)/(omega_5 - omega_c) = U_p`` (A.18), and the mean speed
stays ``omega_2 + omega_4 = 2 omega_c`` (A.19); for the drums likewise
``omega_bL + omega_bR = 2 omega_c``.  Two degrees of freedom remain; with the
steering coordinate ``delta = omega_bL - omega_c``::

    omega_bL = omega_c + delta        omega_2 = omega_c + U_p delta
    omega_bR = omega_c - delta        omega_4 = omega_c - U_p delta

Straight running is ``delta = 0`` (A.16: all speeds equal ``omega_c``).  The
left drum held, ``omega_bL = 0``, means ``delta = -omega_c`` and the
outer/inner speed ratio ``U = omega_4/omega_2 = (1 + U_p)/(1 - U_p)`` (A.20;
1.5 for U_p = 0.2).

Torques.  As in the report (A.22), ``M_k`` is the external torque on the
transmission at shaft k, positive in the sense of its speed: ``M_c``;
``M_2 = -tau_L/U_t`` and ``M_4 = -tau_R/U_t``, the reactions of the drive
shafts whose torques on the sprockets are ``tau_L, tau_R`` (the report's
``M_i, M_u``, eq. A.28); ``M_5, M_6`` the brake torques on the drums.

Equations of motion by virtual power.  The power of the external torques is::

    P = M_c omega_c + M_2 omega_2 + M_4 omega_4 + M_5 omega_bL + M_6 omega_bR
      = Q_c omega_c + Q_delta delta,
    Q_c     = M_c + M_2 + M_4 + M_5 + M_6
    Q_delta = U_p (M_2 - M_4) + M_5 - M_6

so ``Q_c, Q_delta`` are the generalised forces on ``omega_c, delta``.  The
kinetic energy is ``T = J_c omega_c^2/2 + J_b delta^2/2``: in a left/right
symmetric gear train the drums, ``I_d [(omega_c + delta)^2 + (omega_c - delta)^2]/2``,
and the output shafts, ``I_s [(omega_c + U_p delta)^2 + (omega_c - U_p delta)^2]/2``,
have no ``omega_c delta`` term, which gives ``J_c = U_m^2 I_engine + I_carrier
+ 2 I_d + 2 I_s`` and ``J_b = 2 I_d + 2 U_p^2 I_s`` (the report's inertias
reduced to the carrier and to the brake shaft).  Lagrange's equations give::

    J_c d(omega_c)/dt = Q_c          (A.25, with the right brake M_6 added)
    J_b d(delta)/dt   = Q_delta      (A.26)

In the stationary case ``Q_c = 0`` is the torque balance A.22 and
``Q_delta = 0`` is A.24, ``(M_2 - M_4) U_p + M_5 = 0`` with one brake; the
rolling power relative to the carrier (A.23), ``sum M_k (omega_k - omega_c)``,
is ``Q_delta delta``.  Unlike the report's J_c, J_b these inertias hold the
engine and the transmission only: the tracks' inertia is in the track FMUs and
the vehicle's mass in the chassis FMU.  In the report's quantities
(A.29): ``tau_R + tau_L = U_t (U_m M_engine + M_5 + M_6 - J_c d(omega_c)/dt)``.

Brakes: friction elements of capacity ``C >= 0``, regularised like the ground
contact (docs/model.md section 4) with the speed ``omega_brake_s``::

    M_5 = -C_L omega_bL / max(|omega_bL|, omega_brake_s)

so ``|M_5| <= C_L``, and a drum is held (``|omega_bL| < omega_brake_s``) as long as
the stationary brake torque it must carry is below its capacity.

Drive shafts: a torsional spring-damper per side between the output shaft
(through the final drive) and the sprocket of the track FMU::

    tau_L = K_shaft theta_L + c_shaft (omega_2/U_t - omega_dL),   theta_L' = omega_2/U_t - omega_dL

and likewise on the right with ``omega_4``.  :func:`step` integrates the four
states ``omega_c, delta, theta_L, theta_R`` over one step by backward Euler.

Coupling to the track FMUs (docs/coupling.md; :func:`coupling`,
:func:`advance`).  Over a communication step the track holds the torque it
read at the communication point, and its sprocket speed at the step end
responds to that torque with ``g = domega_drive_dtau_drive``.  So that the
torque the track holds is the one the transmission's implicit step uses
(action equals reaction over every step), the torque handed to the track is
the shaft torque at the END of the coming step: the backward-Euler solve is
made at the communication point with the inputs just set, the sprocket
modelled as ``omega_d1 = omega_d0 + g (tau - tau_ref)`` with ``tau_ref`` the
torque the track held over the previous step (under which the sprocket is
taken to keep its speed), and the step size of the last step; the step itself
makes the same solve with its own size.  Before the first step the torque is
the spring-damper torque of the start state.  Handing over instead the
spring-damper torque at the start of the step (the sprocket then integrates
the damper and spring explicitly while the transmission takes them
implicitly) is unstable above about 0.03 s against a free 50 kg m^2 sprocket,
and at 0.1 s even against a sprocket damped by 1e4 N m s/rad of sliding
ground contact; this scheme is stable at every step (tests/test_cletrac.py).
A stationary state stays exact for every step: the increments vanish.

Model Exchange (:func:`rates`): the host's solver integrates the four states
with the equations of motion above, the shaft torques the spring-dampers'
at that instant.  Each brake law is taken on one of its three pieces, the
drum's mode (:func:`brake_mode`), which switches only at a state event:
its indicators (:func:`brake_mode_indicators`) cross zero where the drum
leaves its piece by ``HYSTERESIS omega_brake_s``, so the law seen between
events is smooth (linear) and a drum held near the edge of its band does not
switch back and forth; the law is continuous across the pieces, so the
margin changes the torque by at most ``HYSTERESIS`` of the capacity.

With the torques the transmission hands over their slopes against the two
sprocket speeds it solved with, ``S_ij = d(tau_i)/d(omega_dj0)`` (:func:`step`),
and those speeds (:func:`coupling`), so that a track can take its torque
again at the sprocket speeds the drive line steps with,
``tau_i + sum_j S_ij (omega_j - omega_j,ref)`` (the linearisation of this
solve, exact on its brake pieces).  Where the speeds the transmission saw
are the current ones (a master that sets them before it reads the torques)
that adds nothing; where they are one step old (a Jacobi master, which reads
every output before it sets any input) it gives the torques of the current
speeds, to first order (docs/coupling.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple


@dataclass(frozen=True)
class CletracParameters:
    """Parameters of the transmission; plausible M113-class values (docs/model.md sections 7, 9).

    - ``U_p = 0.2``: the reference vehicle's basic planetary ratio (full-brake
      speed ratio 1.5, docs/model.md section 9).
    - ``U_t = 4``: final drive.  With the 0.3 m sprocket radius, 4 m/s is
      13.3 rad/s at the sprocket and 53 rad/s at the carrier.
    - ``U_m = 3``: engine to carrier in the gear used for the 4-6 m/s
      manoeuvres: the engine (M113: Detroit Diesel 6V53, about 160 kW at
      2800 rpm, 290 rad/s; peak torque about 670 N m) turns at 160 rad/s
      (1530 rpm) at 4 m/s and 240 rad/s (2290 rpm) at 6 m/s.  Full engine
      torque then gives 2 x 4000 N m at the sprockets, 27 kN of tractive
      force, 23 % of the vehicle weight.
    - ``J_c = 20 kg m^2``: engine flywheel, crank and converter (about
      2 kg m^2 at the engine, times ``U_m^2 = 9``) plus gears, differential
      and drums (about 2 kg m^2).  For comparison, the two track belts reduce
      to ``2 x 50/U_t^2 = 6.25 kg m^2`` at the carrier, the vehicle mass to
      ``m r^2/U_t^2 = 67.5 kg m^2``.
    - ``J_b = 2 kg m^2``: ``2 I_d + 2 U_p^2 I_s`` with a brake drum of about
      20 kg at 0.2 m radius plus its gears (``I_d`` about 1 kg m^2) and the
      output shafts (``I_s`` about 0.5 kg m^2).
    - ``omega_brake_s = 0.05 rad/s``: 0.1 % of the drum speed at 4 m/s, as
      ``v_s = 0.02 m/s`` is a small fraction of the ground speed.
    - ``K_shaft = 2e5 N m/rad`` at the sprocket: with the 50 kg m^2 of
      sprocket and belt a 10 Hz drive-line mode (63 rad/s), the usual range
      of a vehicle's lowest drive-line mode; it lumps drive shaft, final drive
      and track compliance.
    - ``c_shaft = 6300 N m s/rad``: ``2 sqrt(K_shaft 50 kg m^2) = 6325``,
      critical damping against the sprocket and belt alone.
    """

    U_p: float = 0.2
    """Basic speed ratio of the planetary gear (eq. A.18) [-]."""
    U_t: float = 4.0
    """Final drive ratio, output shaft speed over sprocket speed (eq. A.30) [-]."""
    U_m: float = 3.0
    """Engine-side ratio, engine speed over carrier speed; M_c = U_m M_engine (eq. A.27) [-]."""
    J_c: float = 20.0
    """Engine and transmission inertia reduced to the carrier (eq. A.25) [kg m^2]."""
    J_b: float = 2.0
    """Transmission inertia reduced to the brake shaft (eq. A.26) [kg m^2]."""
    omega_brake_s: float = 0.05
    """Brake regularisation speed [rad/s]."""
    K_shaft: float = 2.0e5
    """Drive-shaft torsional stiffness at the sprocket [N m/rad]."""
    c_shaft: float = 6300.0
    """Drive-shaft torsional damping at the sprocket [N m s/rad]."""

    def problems(self) -> list[str]:
        """Every parameter out of its range, each named with its value (empty if valid)."""
        found = []

        def check(ok: bool, name: str, value, rule: str) -> None:
            if not ok:
                found.append(f"parameter {name} = {value!r} is out of range: {rule}")

        finite = math.isfinite
        check(finite(self.U_p) and 0.0 < self.U_p < 1.0, "U_p", self.U_p, "need 0 < U_p < 1")
        for name, unit in (("U_t", ""), ("U_m", ""), ("J_c", " kg m^2"), ("J_b", " kg m^2"),
                           ("omega_brake_s", " rad/s"), ("K_shaft", " N m/rad")):
            value = getattr(self, name)
            check(finite(value) and value > 0.0, name, value, f"need {name} > 0{unit}")
        check(finite(self.c_shaft) and self.c_shaft >= 0.0, "c_shaft", self.c_shaft,
              "need c_shaft >= 0 N m s/rad")
        return found


class Speeds(NamedTuple):
    """Drum and output-shaft speeds of one kinematic state [rad/s]."""

    omega_brake_left: float
    omega_brake_right: float
    omega_shaft_left: float
    """omega_2; the sprocket side of the final drive turns at omega_2 / U_t."""
    omega_shaft_right: float
    """omega_4."""


def speeds(U_p: float, omega_c: float, delta: float) -> Speeds:
    """Drum and output-shaft speeds from the carrier speed and ``delta = omega_bL - omega_c`` (A.16-A.19)."""
    return Speeds._make(speed_values(U_p, omega_c, delta))


def speed_values(U_p: float, omega_c: float, delta: float) -> tuple[float, float, float, float]:
    """:func:`speeds` as a plain tuple, in the order of :class:`Speeds` (unboxed in compiled code, no
    interpreted ``Speeds._make`` from the shell)."""
    return omega_c + delta, omega_c - delta, omega_c + U_p * delta, omega_c - U_p * delta


def generalized_forces(U_p: float, M_c: float, M_2: float, M_4: float, M_5: float,
                       M_6: float) -> tuple[float, float]:
    """``(Q_c, Q_delta)``, the generalised forces on ``omega_c`` and ``delta`` (eqs. A.25-A.26).

    Torques on the transmission, positive in the sense of the shaft speeds
    (the report's convention of eq. A.22).
    """
    return M_c + M_2 + M_4 + M_5 + M_6, U_p * (M_2 - M_4) + M_5 - M_6


class StationaryTorques(NamedTuple):
    """Engine and brake torque that hold a stationary turn (eqs. A.22-A.24)."""

    engine: float
    """M_engine [N m]."""
    brake: float
    """M_bs, the torque the held drum's brake carries, positive retarding (the report's M_b) [N m]."""


def stationary_torques(p: CletracParameters, tau_left: float, tau_right: float,
                       held: str = "left") -> StationaryTorques:
    """Engine and brake torque of a stationary turn with one drum held, from the sprocket torques.

    With the drum on the ``held`` side stopped and the other brake free,
    ``Q_delta = 0`` (A.24) gives the brake torque and ``Q_c = 0`` (A.22) the
    carrier torque ``M_c = U_m M_engine``: with ``M_2 = -tau_L/U_t``,
    ``M_4 = -tau_R/U_t``, ``M_5 = -U_p (M_2 - M_4)`` (left held) or
    ``M_6 = U_p (M_2 - M_4)`` (right held), and ``M_c = -(M_2 + M_4 + M_5 + M_6)``.
    """
    M_2, M_4 = -tau_left / p.U_t, -tau_right / p.U_t
    if held == "left":
        M_5, M_6 = -p.U_p * (M_2 - M_4), 0.0
        brake = -M_5
    elif held == "right":
        M_5, M_6 = 0.0, p.U_p * (M_2 - M_4)
        brake = -M_6
    else:
        raise ValueError(f"held = {held!r}: the held drum is 'left' or 'right'")
    M_c = -(M_2 + M_4 + M_5 + M_6)
    return StationaryTorques(M_c / p.U_m, brake)


def brake_torque(capacity: float, omega_drum: float, omega_s: float) -> float:
    """Torque of a brake of ``capacity >= 0`` on its drum, regularised below ``omega_s``."""
    return -capacity * omega_drum / max(abs(omega_drum), omega_s)


def shaft_torque(p: CletracParameters, twist: float, omega_shaft: float, omega_drive: float) -> float:
    """Torque of a drive shaft on its sprocket, ``K theta + c (omega_shaft/U_t - omega_drive)``."""
    return p.K_shaft * twist + p.c_shaft * (omega_shaft / p.U_t - omega_drive)


class TransmissionState(NamedTuple):
    """The states that :func:`step` integrates."""

    omega_c: float
    """Carrier speed [rad/s]."""
    delta: float
    """Steering coordinate omega_bL - omega_c [rad/s]."""
    twist_left: float
    """Left drive-shaft twist at the sprocket [rad]."""
    twist_right: float
    """Right drive-shaft twist at the sprocket [rad]."""


class Sprocket(NamedTuple):
    """What the transmission knows of one sprocket for a step (docs/coupling.md)."""

    omega: float
    """Sprocket speed at the start of the step [rad/s]."""
    admittance: float
    """domega_drive_dtau_drive >= 0: response of the speed at the step end to the torque [rad/(N m s)]."""
    reference_torque: float
    """The torque under which the sprocket keeps its speed over the step [N m]."""


class StepResult(NamedTuple):
    """The states at the end of a step, the drive-shaft torques there and their slopes against the sprockets."""

    state: TransmissionState
    tau_left: float
    tau_right: float
    dtau_left_domega_left: float
    """d(tau_left)/d(omega_d0) of the left sprocket, < 0 [N m s/rad] (:func:`step`)."""
    dtau_right_domega_right: float
    dtau_cross: float
    """d(tau_left)/d(omega_d0) of the right sprocket, equal to d(tau_right)/d(omega_d0) of the left [N m s/rad]."""


_PIECES = tuple((left, right) for left in (-1, 0, 1) for right in (-1, 0, 1))
"""Pieces of the two brake laws: -1 drum slipping backward, 0 held (|omega| <= omega_s), 1 forward."""


def _brake_piece(capacity: float, omega_s: float, piece: int) -> tuple[float, float]:
    """``(m, n)`` of the brake law ``M = m + n omega`` on one of its pieces."""
    if piece == 0:
        return 0.0, -capacity / omega_s
    return -piece * capacity, 0.0


def _violation(capacity: float, omega_s: float, piece: int, omega: float) -> float:
    """How far ``omega`` lies outside the piece (0 inside; a brake without capacity has one piece)."""
    if capacity == 0.0:
        return 0.0
    if piece == 0:
        return max(abs(omega) - omega_s, 0.0)
    return max(omega_s - piece * omega, 0.0)


def _piece(omega: float, omega_s: float) -> int:
    return 0 if abs(omega) <= omega_s else (1 if omega > 0.0 else -1)


HYSTERESIS = 1e-4
"""How far past a piece's edge, as a fraction of omega_brake_s, a drum goes before its mode switches."""


def brake_mode(mode: int, omega: float, omega_s: float, started: bool) -> int:
    """The piece of the brake law a drum at ``omega`` is in, for Model Exchange.

    At the start (``started`` False) the piece of its speed; afterwards it
    stays in ``mode`` until it has passed the piece's edge by half the
    margin of :func:`brake_mode_indicators` (where the event is located).
    """
    if started:
        half_margin = 0.5 * HYSTERESIS * omega_s
        if mode == 0 and abs(omega) <= omega_s + half_margin:
            return 0
        if mode != 0 and mode * omega >= omega_s - half_margin:
            return mode
    return _piece(omega, omega_s)


def brake_mode_indicators(mode: int, omega: float, omega_s: float) -> tuple[float, float]:
    """Two event indicators of a drum in ``mode``: positive while it stays there, one crosses 0 where it leaves."""
    margin = HYSTERESIS * omega_s
    if mode == 0:
        return omega_s + margin - omega, omega + omega_s + margin
    return mode * omega - (omega_s - margin), 1.0


def piece_brake_torque(capacity: float, omega_s: float, piece: int, omega: float) -> float:
    """The brake law on one of its pieces: :func:`brake_torque` where ``omega`` lies in the piece."""
    m, n = _brake_piece(capacity, omega_s, piece)
    return m + n * omega


def step(p: CletracParameters, state: TransmissionState, M_engine: float, brake_left: float,
         brake_right: float, left: Sprocket, right: Sprocket, h: float) -> StepResult:
    """One backward-Euler step of length ``h`` of the transmission with its drive shafts.

    Brake capacities ``brake_left, brake_right >= 0`` [N m].  The sprockets
    belong to the track FMUs; over the step their speed is modelled as
    ``omega_d1 = omega_d0 + g (tau_1 - tau_ref)`` (``left``, ``right``;
    docs/coupling.md), where ``g`` is the track's ``domega_drive_dtau_drive``.
    The equations, at the step end (index 1) and per side::

        J_c (omega_c1 - omega_c0)/h = Q_c(1),   J_b (delta_1 - delta_0)/h = Q_delta(1)
        theta_1 = theta_0 + h (omega_shaft1/U_t - omega_d1)
        tau_1   = K theta_1 + c (omega_shaft1/U_t - omega_d1)

    The shafts are linear: with ``E = K h + c`` and ``D = 1 + E g`` each
    torque is ``tau_1 = [K theta_0 + E (omega_shaft1/U_t - omega_d0 + g tau_ref)]/D``,
    linear in ``omega_shaft1`` with slope ``E/(U_t D) >= 0``.  Each brake law
    is linear on three pieces (slipping backward, held, slipping forward), so
    the two equations in ``(omega_c1, delta_1)`` are piecewise linear, and
    they are the gradient of a strictly convex function (the shafts and
    inertias give a positive definite quadratic, each brake the convex
    ``C phi(omega_b)``, ``phi' = omega_b/max(|omega_b|, omega_s)``): the root
    is unique.  Newton's method on a piecewise-linear system solves the linear
    system of the piece it is in; it starts in the pieces of the current drum
    speeds (a step that stays in its pieces, a stationary one in particular,
    takes one linear solve) and goes on from the pieces of its result.  Newton
    can cycle between pieces; it is safeguarded by trying the remaining
    pieces, of which one holds the root, so at most nine 2x2 solves are made.
    If round-off puts every candidate a hair outside its piece (a root on a
    piece boundary), the least outside one is taken.

    The step also gives the slopes of the end torques against the sprockets'
    start speeds ``omega_d0``, on the brake pieces of the solution (where
    the step is linear in them): with ``p_i = E/D_i`` the slope of the
    shaft torque at fixed output shaft, ``u_L = (1, U_p)``, ``u_R = (1, -U_p)``
    the shafts' directions in ``(omega_c, delta)`` and ``A`` the equations'
    matrix (:class:`_BrakedSystem`)::

        S_ij = d(tau_i1)/d(omega_dj0) = -delta_ij p_i + p_i p_j u_i^T A^-1 u_j / U_t^2

    a symmetric matrix: the shaft gives way by ``p_i`` directly, and the
    drive line follows and takes back part of it (``S_ii < 0``); through the
    differential the other sprocket's speed acts too (docs/coupling.md).

    A stationary state (all speeds constant, ``omega_d`` equal to the
    sprocket-side shaft speed, ``tau_ref`` equal to the shaft torque) is a
    fixed point for every ``h``: the increments vanish and the equations are
    the stationary balances A.22-A.24.

    A step so short that the inertias ``J_c/h, J_b/h`` overflow the equations'
    determinant (``h`` below about 1e-150 s, down to the least double 5e-324)
    is their limit ``h -> 0``: the drums keep their speeds, ``A^-1 = 0``, and
    the end torques are those of the shafts alone.
    """
    U_p, U_t, omega_s = p.U_p, p.U_t, p.omega_brake_s
    omega_c0, delta0, twist_left0, twist_right0 = state
    now = speed_values(U_p, omega_c0, delta0)  # the Speeds order: brake left, brake right, shaft left, shaft right
    E = p.K_shaft * h + p.c_shaft
    tau_left0, q_left = _shaft_end_torque(p.K_shaft, U_t, E, twist_left0, now[2], left)
    tau_right0, q_right = _shaft_end_torque(p.K_shaft, U_t, E, twist_right0, now[3], right)
    # Residuals R_c = J_c (omega_c1 - omega_c0)/h - Q_c, R_delta = J_b (delta_1 - delta_0)/h - Q_delta
    # at the start of the step, without the brakes; and their slopes without the brakes.
    system = _BrakedSystem(
        U_p, omega_s, omega_c0, delta0, brake_left, brake_right, now[0], now[1],
        (tau_left0 + tau_right0) / U_t - p.U_m * M_engine, U_p * (tau_left0 - tau_right0) / U_t,
        U_t, p.J_c / h, p.J_b / h, q_left, q_right)

    tried: dict[tuple[int, int], tuple[float, tuple[float, float]]] = {}
    pieces: tuple[int, int] | None = system.pieces_of((0.0, 0.0))
    solved = (0, 0)
    while pieces is not None:
        solved = pieces
        increments = system.solve(pieces)
        outside = system.violation(pieces, increments)
        if outside == 0.0:
            break
        tried[pieces] = (outside, increments)
        pieces = system.pieces_of(increments)  # Newton's next piece, unless it cycles
        if pieces in tried:
            pieces = next((other for other in _PIECES if other not in tried), None)
    else:
        solved = min(tried, key=tried.__getitem__)
        increments = tried[solved][1]

    d_omega_c, d_delta = increments
    omega_c1, delta1 = omega_c0 + d_omega_c, delta0 + d_delta
    tau_left1 = tau_left0 + q_left * (d_omega_c + U_p * d_delta)
    tau_right1 = tau_right0 + q_right * (d_omega_c - U_p * d_delta)
    end = speed_values(U_p, omega_c1, delta1)
    p_left, p_right = q_left * U_t, q_right * U_t  # E/D: d(tau_0)/d(omega_d0) is -p
    mixing = 1.0 / (U_t * U_t)
    return StepResult(
        TransmissionState(omega_c1, delta1, twist_left0 + h * (end[2] / U_t - _sprocket_end_speed(left, tau_left1)),
                          twist_right0 + h * (end[3] / U_t - _sprocket_end_speed(right, tau_right1))),
        tau_left1, tau_right1,
        -p_left + p_left * p_left * mixing * system.form(solved, 1.0, 1.0),
        -p_right + p_right * p_right * mixing * system.form(solved, -1.0, -1.0),
        p_left * p_right * mixing * system.form(solved, 1.0, -1.0))


def _shaft_end_torque(K_shaft: float, U_t: float, E: float, twist0: float, omega_shaft: float,
                      sprocket: Sprocket) -> tuple[float, float]:
    """A drive shaft's torque at the step end for ``omega_shaft``, and its slope d(tau)/d(omega_shaft) (step)."""
    D = 1.0 + E * sprocket.admittance
    tau = (K_shaft * twist0 + E * (omega_shaft / U_t - sprocket.omega
                                   + sprocket.admittance * sprocket.reference_torque)) / D
    return tau, E / (U_t * D)


def _sprocket_end_speed(sprocket: Sprocket, tau: float) -> float:
    """The sprocket's speed at the step end under the shaft torque ``tau``, as :func:`step` models it."""
    return sprocket.omega + sprocket.admittance * (tau - sprocket.reference_torque)


class _BrakedSystem:
    """The two equations of :func:`step` in the increments ``(d omega_c, d delta)``, one piece at a time.

    Without the brakes they are linear: residuals ``shafts_c, shafts_delta``
    at zero increments; slopes from the inertias ``J_c/h, J_b/h`` and from
    each shaft's ``q/U_t`` (``q = d(tau_1)/d(omega_shaft1)``), along
    ``(1, U_p)`` (left) and ``(1, -U_p)`` (right); each brake adds its law
    ``m + n omega`` on the piece its drum is in.
    """

    def __init__(self, U_p: float, omega_s: float, omega_c0: float, delta0: float, brake_left: float,
                 brake_right: float, drum_left0: float, drum_right0: float, shafts_c: float,
                 shafts_delta: float, U_t: float, inertia_c: float, inertia_delta: float, q_left: float,
                 q_right: float):
        self.U_p, self.omega_s, self.omega_c0, self.delta0 = U_p, omega_s, omega_c0, delta0
        self.brake_left, self.brake_right = brake_left, brake_right
        self.drum_left0, self.drum_right0 = drum_left0, drum_right0
        self.shafts_c, self.shafts_delta = shafts_c, shafts_delta
        self.U_t, self.inertia_c, self.inertia_delta = U_t, inertia_c, inertia_delta
        self.q_left, self.q_right = q_left, q_right

    def matrix(self, pieces: tuple[int, int], q_left: float, q_right: float) -> tuple[float, float, float]:
        """``(a_cc, a_cd, a_dd)`` of the equations on ``pieces`` with the shaft slopes ``q_left, q_right``."""
        n_left = _brake_piece(self.brake_left, self.omega_s, pieces[0])[1]
        n_right = _brake_piece(self.brake_right, self.omega_s, pieces[1])[1]
        U_p, U_t = self.U_p, self.U_t
        return (self.inertia_c + (q_left + q_right) / U_t - n_left - n_right,
                U_p * (q_left - q_right) / U_t - n_left + n_right,
                self.inertia_delta + U_p * U_p * (q_left + q_right) / U_t - n_left - n_right)

    def solve(self, pieces: tuple[int, int]) -> tuple[float, float]:
        """Increments (d omega_c, d delta) that solve the equations on the given brake pieces."""
        m_left, n_left = _brake_piece(self.brake_left, self.omega_s, pieces[0])
        m_right, n_right = _brake_piece(self.brake_right, self.omega_s, pieces[1])
        brake_l = m_left + n_left * self.drum_left0
        brake_r = m_right + n_right * self.drum_right0
        r_c = self.shafts_c - brake_l - brake_r
        r_d = self.shafts_delta - brake_l + brake_r
        a_cc, a_cd, a_dd = self.matrix(pieces, self.q_left, self.q_right)
        det = a_cc * a_dd - a_cd * a_cd
        if det == math.inf:  # a step so short that J/h overflows it: the limit h -> 0, no increment
            return 0.0, 0.0
        return (a_cd * r_d - a_dd * r_c) / det, (a_cd * r_c - a_cc * r_d) / det

    def form(self, pieces: tuple[int, int], sign_a: float, sign_b: float) -> float:
        """``u_a^T A^-1 u_b`` for ``u = (1, sign U_p)`` and the equations' matrix ``A`` on ``pieces``."""
        a_cc, a_cd, a_dd = self.matrix(pieces, self.q_left, self.q_right)
        a, b = sign_a * self.U_p, sign_b * self.U_p
        det = a_cc * a_dd - a_cd * a_cd
        if det == math.inf:  # the limit h -> 0 (solve): A^-1 = 0
            return 0.0
        return (a_dd - (a + b) * a_cd + a * b * a_cc) / det

    def pieces_of(self, increments: tuple[float, float]) -> tuple[int, int]:
        """The brake pieces the drums are in after ``increments``."""
        drums = speed_values(self.U_p, self.omega_c0 + increments[0], self.delta0 + increments[1])
        return _piece(drums[0], self.omega_s), _piece(drums[1], self.omega_s)

    def violation(self, pieces: tuple[int, int], increments: tuple[float, float]) -> float:
        """How far the drums after ``increments`` lie outside ``pieces`` (0: the root of those pieces)."""
        drums = speed_values(self.U_p, self.omega_c0 + increments[0], self.delta0 + increments[1])
        return (_violation(self.brake_left, self.omega_s, pieces[0], drums[0])
                + _violation(self.brake_right, self.omega_s, pieces[1], drums[1]))


def rates(p: CletracParameters, s: "DriveLine", u: "Inputs", pieces: tuple[int, int]) -> tuple[float, float, float, float]:
    """``d(omega_c, delta, twist_left, twist_right)/dt``: eqs. A.25-A.26 and the shafts, for Model Exchange.

    The shaft torques are the spring-dampers' at the sprocket speeds set now
    (:func:`shaft_torque`), the brakes are on the pieces ``pieces`` (left,
    right; :func:`brake_mode`).
    """
    U_p, U_t = p.U_p, p.U_t
    now = speed_values(U_p, s.omega_c, s.delta)
    tau_left = shaft_torque(p, s.twist_left, now[2], u.omega_drive_left)
    tau_right = shaft_torque(p, s.twist_right, now[3], u.omega_drive_right)
    M_5 = piece_brake_torque(u.M_brake_left, p.omega_brake_s, pieces[0], now[0])
    M_6 = piece_brake_torque(u.M_brake_right, p.omega_brake_s, pieces[1], now[1])
    Q_c, Q_delta = generalized_forces(U_p, p.U_m * u.M_engine, -tau_left / U_t, -tau_right / U_t, M_5, M_6)
    return (Q_c / p.J_c, Q_delta / p.J_b, now[2] / U_t - u.omega_drive_left, now[3] / U_t - u.omega_drive_right)


class Inputs(NamedTuple):
    """The inputs held over a communication step (the FMU's inputs)."""

    M_engine: float
    """Engine torque [N m]."""
    M_brake_left: float
    """Left brake capacity >= 0 [N m]."""
    M_brake_right: float
    """Right brake capacity >= 0 [N m]."""
    omega_drive_left: float
    """Left sprocket speed at the communication point [rad/s]."""
    omega_drive_right: float
    """Right sprocket speed at the communication point [rad/s]."""
    domega_drive_dtau_drive_left: float
    """Left sprocket's step response to its torque >= 0 [rad/(N m s)]."""
    domega_drive_dtau_drive_right: float
    """Right sprocket's step response to its torque >= 0 [rad/(N m s)]."""


class DriveLine(NamedTuple):
    """The transmission's states and what the coupling remembers of the last step."""

    omega_c: float
    delta: float
    twist_left: float
    twist_right: float
    tau_held_left: float
    """Torque the left sprocket held over the last step [N m]."""
    tau_held_right: float
    last_step: float
    """Size of the last step [s]; 0 before the first."""


def start(omega_carrier_start: float) -> DriveLine:
    """Straight running at ``omega_carrier_start``, shafts untwisted, before the first step."""
    return DriveLine(omega_carrier_start, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def _step(p: CletracParameters, s: DriveLine, u: Inputs, h: float) -> StepResult:
    return step(p, TransmissionState(s.omega_c, s.delta, s.twist_left, s.twist_right), u.M_engine,
                u.M_brake_left, u.M_brake_right,
                Sprocket(u.omega_drive_left, u.domega_drive_dtau_drive_left, s.tau_held_left),
                Sprocket(u.omega_drive_right, u.domega_drive_dtau_drive_right, s.tau_held_right), h)


def coupled_step(p: CletracParameters, s: DriveLine, u: Inputs) -> StepResult | None:
    """The solve at the communication point that gives the torques of the coming step (module docstring).

    It is the step over the last step's size with the inputs set now; None
    before the first step.
    """
    return _step(p, s, u, s.last_step) if s.last_step > 0.0 else None


class Coupling(NamedTuple):
    """What the transmission hands the tracks for the coming step (module docstring)."""

    tau_left: float
    """Torque on the left sprocket at the end of the coming step [N m]."""
    tau_right: float
    dtau_left_domega_left: float
    """Slope of tau_left against the left sprocket's speed it was made for [N m s/rad]."""
    dtau_right_domega_right: float
    dtau_left_domega_right: float
    """Slope of tau_left against the right sprocket's speed it was made for [N m s/rad]."""
    dtau_right_domega_left: float
    omega_left: float
    """The left sprocket's speed the torques were made for [rad/s]."""
    omega_right: float


def coupling(p: CletracParameters, s: DriveLine, u: Inputs, solved: StepResult | None = None) -> Coupling:
    """The torques of the coming step, their slopes and the sprocket speeds they are for (module docstring).

    ``solved`` is :func:`coupled_step` for the same ``p, s, u`` if already made.
    Before the first step: the spring-damper torques of the start state, with
    the slope ``-c_shaft`` of its damper.
    """
    result = solved if solved is not None else coupled_step(p, s, u)
    if result is not None:
        return Coupling(result.tau_left, result.tau_right, result.dtau_left_domega_left,
                        result.dtau_right_domega_right, result.dtau_cross, result.dtau_cross,
                        u.omega_drive_left, u.omega_drive_right)
    now = speed_values(p.U_p, s.omega_c, s.delta)
    return Coupling(shaft_torque(p, s.twist_left, now[2], u.omega_drive_left),
                    shaft_torque(p, s.twist_right, now[3], u.omega_drive_right), -p.c_shaft, -p.c_shaft, 0.0, 0.0,
                    u.omega_drive_left, u.omega_drive_right)


def coupled_torques(p: CletracParameters, s: DriveLine, u: Inputs,
                    solved: StepResult | None = None) -> tuple[float, float]:
    """The torques ``(tau_L, tau_R)`` the sprockets hold over the coming step (:func:`coupling`)."""
    handed = coupling(p, s, u, solved)
    return handed.tau_left, handed.tau_right


def advance(p: CletracParameters, s: DriveLine, u: Inputs, h: float,
            solved: StepResult | None = None) -> DriveLine:
    """The drive line after a communication step of length ``h`` with the inputs ``u`` held.

    ``solved`` is :func:`coupled_step` for the same ``p, s, u`` if already made
    (at the communication point): at a fixed step it is the step's own solve.
    """
    if s.last_step == h:  # a fixed step: the step's solve is the one that gave the held torques
        result = solved if solved is not None else _step(p, s, u, h)
        return DriveLine(*result.state, result.tau_left, result.tau_right, h)
    held = coupled_torques(p, s, u, solved)
    if s.last_step == 0.0:
        s = s._replace(tau_held_left=held[0], tau_held_right=held[1])
    end = _step(p, s, u, h).state
    return DriveLine(*end, *held, h)

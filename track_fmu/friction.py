"""Ground friction on the track: anisotropic Coulomb friction, regularised.

Kinematics (report eq. 3.4): the pad under road wheel q, at ``x_q`` from the
track mid-point C, slides over the ground with::

    s_L = v_x - v_belt,        s_T = v_y + omega_z x_q

where ``v_x, v_y, omega_z`` are the absolute velocity of C and the yaw rate in
the track frame and ``v_belt`` is the pad speed relative to the track assembly
(positive when driving forward: pads move rearward relative to C).

Friction (eq. 3.3, Micklethwait's anisotropic model; regularised as in
chapter 4, Fig. 4.1): each component takes the same fraction of its own
maximum as the sliding velocity has of its magnitude, and the utilised
friction grows linearly with sliding speed up to ``v_s``::

    F_Lq = -mu_L G_q s_L / max(|s_q|, v_s)
    F_Tq = -mu_T G_q s_T / max(|s_q|, v_s)
    F_L = sum F_Lq,   F_T = sum F_Tq,   M_z = sum x_q F_Tq

This is eqs. 3.12-3.16 written per contact point instead of through the spin
pole: it needs no division by omega_z, so straight running (eq. 4.2) is no
special case.  The spin pole itself (eqs. 3.5-3.6) is reported by
:func:`spin_pole`.
"""

from __future__ import annotations

import math
from typing import Final, NamedTuple, Sequence

from .load_distribution import LoadRun

SPIN_POLE_LIMIT: Final = 1.0e6
"""|e_x|, |e_y| are clamped to this many metres when omega_z is (nearly) zero."""

_SQUARE_LIMIT: Final = 1.0e300
"""Below this, s_L^2 + s_T^2 has not overflowed and its square root is the slip speed."""


def _slip_speed(s_L: float, s_T: float, square: float) -> float:
    """``|s| = sqrt(s_L^2 + s_T^2)`` from ``square = s_L^2 + s_T^2``; math.hypot where that overflowed.

    math.sqrt compiles to one C call (``setup.py``), math.hypot to a Python call.
    """
    return math.sqrt(square) if square < _SQUARE_LIMIT else math.hypot(s_L, s_T)


class ForceJacobian(NamedTuple):
    """Partial derivatives of (F_L, F_T, M_z) at fixed wheel loads.

    Rows F_L, F_T, M_z; columns v_x, v_y, omega_z.  The derivative with
    respect to ``v_belt`` is minus the ``v_x`` column (slip is v_x - v_belt).
    Units: N s/m, N s/rad, N m s/m, N m s/rad.
    """

    dFL_dvx: float
    dFL_dvy: float
    dFL_dwz: float
    dFT_dvx: float
    dFT_dvy: float
    dFT_dwz: float
    dMz_dvx: float
    dMz_dvy: float
    dMz_dwz: float


def ground_forces(
    positions: tuple[float, ...],
    loads: Sequence[float],
    v_x: float,
    v_y: float,
    omega_z: float,
    v_belt: float,
    mu_L: float,
    mu_T: float,
    v_s: float,
) -> tuple[float, float, float]:
    """``(F_L, F_T, M_z)`` at C: the sum of the per-contact-point friction forces (eqs. 3.3, 3.4, 3.12-3.16)."""
    s_L = v_x - v_belt
    s_L_sq = s_L * s_L
    v_s_sq = v_s * v_s
    sums = (0.0, 0.0, 0.0)
    for q in range(len(positions)):  # index loops: native floats in compiled code, no iterator
        sums = _contact(sums, positions[q], loads[q], s_L, s_L_sq, v_y, omega_z, v_s, v_s_sq)
    return _resultant(sums, s_L, mu_L, mu_T)


def run_forces(
    positions: tuple[float, ...],
    run: LoadRun,
    v_x: float,
    v_y: float,
    omega_z: float,
    v_belt: float,
    mu_L: float,
    mu_T: float,
    v_s: float,
) -> tuple[float, float, float]:
    """:func:`ground_forces` for the wheel loads of ``run`` (:data:`track_fmu.load_distribution.LoadRun`).

    The same sums over the same contact points in the same order (the wheels
    outside the run carry nothing and add nothing), with no list of loads.
    """
    first, last, mean, mean_load, slope, load_first, load_last = run
    s_L = v_x - v_belt
    s_L_sq = s_L * s_L
    v_s_sq = v_s * v_s
    sums = (0.0, 0.0, 0.0)
    if first < last:
        sums = _contact(sums, positions[first], load_first, s_L, s_L_sq, v_y, omega_z, v_s, v_s_sq)
        for q in range(first + 1, last):
            x = positions[q]
            sums = _contact(sums, x, mean_load + slope * (x - mean), s_L, s_L_sq, v_y, omega_z, v_s, v_s_sq)
    sums = _contact(sums, positions[last], load_last, s_L, s_L_sq, v_y, omega_z, v_s, v_s_sq)
    return _resultant(sums, s_L, mu_L, mu_T)


def _contact(sums: tuple[float, float, float], x: float, g: float, s_L: float, s_L_sq: float, v_y: float,
             omega_z: float, v_s: float, v_s_sq: float) -> tuple[float, float, float]:
    """The sums ``(sum G_q/d_q, sum G_q s_T/d_q, sum x_q G_q s_T/d_q)`` with the point at ``x_q`` added.

    ``d_q = max(|s_q|, v_s)`` (eqs. 3.3-3.4); a point without load adds nothing.
    """
    if g == 0.0:
        return sums
    s_T = v_y + omega_z * x
    square = s_L_sq + s_T * s_T
    d = _slip_speed(s_L, s_T, square) if square > v_s_sq else v_s
    w = g / d
    w_T = w * s_T
    return sums[0] + w, sums[1] + w_T, sums[2] + w_T * x


def _resultant(sums: tuple[float, float, float], s_L: float, mu_L: float, mu_T: float
               ) -> tuple[float, float, float]:
    """``(F_L, F_T, M_z) = (-mu_L s_L, -mu_T, -mu_T)`` times the sums of :func:`_contact`."""
    return -mu_L * s_L * sums[0], -mu_T * sums[1], -mu_T * sums[2]


def longitudinal_force(
    positions: tuple[float, ...],
    loads: list[float],
    s_L: float,
    v_y: float,
    omega_z: float,
    mu_L: float,
    v_s: float,
) -> tuple[float, float]:
    """``(F_L, dF_L/ds_L)`` for the longitudinal slip ``s_L = v_x - v_belt``, in one pass.

    The same law as :func:`ground_forces` (its first component) and its
    tangent, for the belt's Newton iteration, which needs nothing else.
    """
    v_s_sq = v_s * v_s
    force = stiffness = 0.0
    for x, g in zip(positions, loads):
        if g == 0.0:
            continue
        s_T = v_y + omega_z * x
        square = s_L * s_L + s_T * s_T
        if square > v_s_sq:
            d = _slip_speed(s_L, s_T, square)
            w = g / d
            u_T = s_T / d
            stiffness += w * u_T * u_T
        else:
            w = g / v_s
            stiffness += w
        force += w
    return -mu_L * s_L * force, -mu_L * stiffness


def force_jacobian(
    positions: tuple[float, ...],
    loads: Sequence[float],
    v_x: float,
    v_y: float,
    omega_z: float,
    v_belt: float,
    mu_L: float,
    mu_T: float,
    v_s: float,
) -> ForceJacobian:
    """Analytic derivatives of :func:`ground_forces` with respect to v_x, v_y, omega_z.

    In the regularised zone (|s_q| < v_s) each point acts as a linear damper
    ``-mu G_q s / v_s``; outside it, ``d(s_i/|s|)/ds_j = (delta_ij |s|^2 - s_i s_j)/|s|^3``.
    """
    s_L = v_x - v_belt
    a_LL = a_LT = a_TT = 0.0  # per-point sums of d(s_L/d)/ds_L, d(s_L/d)/ds_T, d(s_T/d)/ds_T
    b_LT = b_TT = c_TT = 0.0  # the same weighted by x_q (and x_q^2)
    for x, g in zip(positions, loads):
        if g == 0.0:
            continue
        s_T = v_y + omega_z * x
        square = s_L * s_L + s_T * s_T
        if square > v_s * v_s:
            d = _slip_speed(s_L, s_T, square)
            u_L, u_T = s_L / d, s_T / d  # unit sliding direction: no overflow
            w = g / d
            k_LL = w * u_T * u_T
            k_LT = -w * u_L * u_T
            k_TT = w * u_L * u_L
        else:
            k_LL = k_TT = g / v_s
            k_LT = 0.0
        a_LL += k_LL
        a_LT += k_LT
        a_TT += k_TT
        b_LT += k_LT * x
        b_TT += k_TT * x
        c_TT += k_TT * x * x
    # F_L = -mu_L sum G_q s_L/d_q:  d/dv_x -> a_LL, d/dv_y -> a_LT, d/domega -> b_LT
    # F_T = -mu_T sum G_q s_T/d_q:  d/dv_x -> a_LT, d/dv_y -> a_TT, d/domega -> b_TT
    # M_z = -mu_T sum x_q G_q s_T/d_q: d/dv_x -> b_LT, d/dv_y -> b_TT, d/domega -> c_TT
    return ForceJacobian(
        -mu_L * a_LL, -mu_L * a_LT, -mu_L * b_LT,
        -mu_T * a_LT, -mu_T * a_TT, -mu_T * b_TT,
        -mu_T * b_LT, -mu_T * b_TT, -mu_T * c_TT,
    )


def damping_matrix(
    positions: tuple[float, ...],
    loads: Sequence[float],
    v_x: float,
    v_y: float,
    omega_z: float,
    v_belt: float,
    mu_L: float,
    mu_T: float,
    v_s: float,
) -> ForceJacobian:
    """The friction law as a damper: secant derivatives of (F_L, F_T, M_z).

    Each contact point acts as ``F_q = -C_q s_q`` with the anisotropic damping
    ``C_q = diag(mu_L, mu_T) G_q / max(|s_q|, v_s)`` frozen at the current slip.
    In the regularised zone this is the exact derivative; when sliding it keeps
    the full damping ``mu G_q / |s_q|`` where the tangent along the slip
    direction is zero.  A linearly implicit step with it is always dissipative
    (the matrix is symmetric negative semi-definite for mu_L = mu_T), which is
    what the coupling needs (docs/coupling.md): with the tangent, sliding
    transients at steps above about 9 ms jump back and forth across the
    regularisation band instead of settling.
    """
    s_L = v_x - v_belt
    v_s_sq = v_s * v_s
    total = moment = inertia = 0.0  # sum G_q/d_q, sum x_q G_q/d_q, sum x_q^2 G_q/d_q
    for x, g in zip(positions, loads):
        if g == 0.0:
            continue
        s_T = v_y + omega_z * x
        square = s_L * s_L + s_T * s_T
        d = _slip_speed(s_L, s_T, square) if square > v_s_sq else v_s
        w = g / d
        total += w
        moment += w * x
        inertia += w * x * x
    return ForceJacobian(
        -mu_L * total, 0.0, 0.0,
        0.0, -mu_T * total, -mu_T * moment,
        0.0, -mu_T * moment, -mu_T * inertia,
    )


def _clamped_ratio(numerator: float, denominator: float) -> float:
    """numerator / denominator, clamped to +-SPIN_POLE_LIMIT (also for 0/0)."""
    if abs(numerator) < SPIN_POLE_LIMIT * abs(denominator):
        return numerator / denominator
    sign = math.copysign(1.0, numerator) * math.copysign(1.0, denominator)
    return sign * SPIN_POLE_LIMIT


def spin_pole(v_x: float, v_y: float, omega_z: float, v_belt: float) -> tuple[float, float]:
    """Spin pole S in the track frame: ``e_x = -v_y/omega_z``, ``e_y = (v_x - v_belt)/omega_z``.

    Eqs. 3.5 and 3.6.  The pole is at infinity when omega_z = 0 (straight
    running or pure translation); both coordinates are then clamped to
    +-SPIN_POLE_LIMIT so that an FMI output is always finite.
    """
    return _clamped_ratio(-v_y, omega_z), _clamped_ratio(v_x - v_belt, omega_z)

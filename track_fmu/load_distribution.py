"""Normal load under the road wheels (report section 3.1.1, "Vertical forces").

The track carries its total normal load ``G`` as concentrated forces under the
``n`` road wheels.  Wheel ``q = 1`` is the front wheel, ``q = n`` the rear one;
they sit at ``x_q = L/2 - (q-1) L/(n-1)`` in the track frame (x forward).

The load profile is linear along the track (eq. 3.1, derived in Appendix A,
eqs. A.9-A.15)::

    k_q = (1/n) [1 - 3 (C_G - 1)(n - 2q + 1)/(n + 1)],     G_q = k_q G

with the non-dimensional load centre ``C_G = 1 - 2 x_G / L``.  Written as a
least-squares line through the wheel positions, the same profile is
``G_q = G/n + G x_G (x_q - x_mean) / S`` with ``S = sum (x_q - x_mean)^2``;
that form also holds for any subset of wheels, which is what the lift-off
refit needs.

Track tension (eq. 3.2) unloads the leading and trailing road wheel by
``dG = |F_L| sin(alpha)``.  To keep total load and its position, the linear
profile ``p`` is made steeper (the report's "steeper shape of the linear
profile"): it carries ``G + 2 dG`` with the moment ``G x_G + dG (x_1 + x_n)``,
and ``dG`` is then taken off wheels 1 and n, which leaves ``sum G_q = G`` and
``sum G_q x_q = G x_G``.

Lift-off (section 3.1.1: "the road wheel could be totally unloaded and
thereby lift off the ground").  A wheel whose load would come out negative
carries nothing, and a new linear profile over the wheels still in contact
carries the same resultant ``G`` and the same moment ``G x_G``; this is
repeated until no load is negative.  A lifted wheel's negative load is not
passed on to its neighbour: the loads in contact are linear in ``x_q``.

Tension and lift-off together.  The unloading ``dG`` of eq. 3.2 belongs to
the leading and the trailing road wheel, q = 1 and q = n, where the free track
span meets the ground; it is taken off that wheel only while the wheel is in
contact, and it is not handed on to the next wheel when the end wheel lifts.
A lifted end wheel has been unloaded completely: the track has risen off it,
the span now reaches the ground at the next wheel at an angle that starts from
zero when the end wheel lifts, and the project, which does not model the track
geometry, takes that angle as zero.  So the loads are

    G_q = max(0, p(x_q) - d_q),   d_1 = d_n = dG, d_q = 0 otherwise,

with one linear ``p`` fixed by ``sum G_q = G`` and ``sum G_q x_q = G x_G``:
the wheels in contact carry ``p`` (less ``dG`` at wheel 1 or n if it is among
them), and each lifted wheel has ``p(x_q) <= d_q``.  Without tension this is
the plain refit.  The loads are the gradient of the strictly convex
``sum_q max(0, p(x_q) - d_q)^2 / 2`` over the two coefficients of ``p``, so
they are unique and continuous in ``G``, ``x_G`` and ``dG``: a wheel lifts off
and touches down without a jump, which the tension iteration of
:mod:`track_fmu.track` and the stationary solver need for their roots.
(Handing ``dG`` on to the new end wheel would make the loads jump where a
wheel lifts: the profile carries ``G + dG`` over the remaining wheels before
and ``G + 2 dG`` after.)

Since ``p`` is linear and only the end wheels are lowered, the wheels in
contact form one run ``first..last``: with ``p`` rising forward it is
``1..k`` or ``2..k`` (wheel 1 can be lifted by the tension alone), and
mirrored.  :func:`wheel_loads` tries the whole set first (no lift-off, the
common case), then these runs, and takes the one whose loads are
non-negative and whose lifted wheels satisfy ``p(x_q) <= d_q``; a greedy
"drop the most negative end" refit is not enough under tension, since it can
drop the tension-unloaded front wheel where the rear wheels must lift.

When the load centre lies outside the wheels, ``x_G > x_1`` or ``x_G < x_n``,
no non-negative load has the moment ``G x_G``: the whole load goes to the
outermost wheel on that side, the resultant stays ``G``, its moment becomes
``G x_1`` (or ``G x_n``), and :func:`load_centre` reports where the load
really sits.

Plain Python floats throughout: for n = 2..20 they are several times faster
than numpy, whose per-call overhead dominates at these sizes.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Final, TypeAlias

if TYPE_CHECKING:  # for the compiler only: i64 is a native 64-bit int compiled, an int interpreted
    from mypy_extensions import i64

_LIFT_TOLERANCE: Final = 1e-13
"""Relative slack (of the profile's total) on ``p(x_q) <= d_q`` at a lifted wheel, for rounding."""


def contact_positions(length: float, n_wheels: int) -> tuple[float, ...]:
    """Positions ``x_q`` of the road wheels, front (q = 1) to rear (q = n).

    ``x_q = L/2 - (q-1) L/(n-1)``, the report's eq. 3.7 measured from C.
    """
    if n_wheels < 2:
        raise ValueError(f"n must be at least 2 road wheels, got n = {n_wheels}")
    pitch = length / (n_wheels - 1)
    return tuple(0.5 * length - q * pitch for q in range(n_wheels))


LoadRun: TypeAlias = "tuple[i64, i64, float, float, float, float, float]"
"""Wheel loads as the run of wheels in contact: ``(first, last, mean, mean_load, slope, load_first, load_last)``.

The wheels ``first..last`` carry load (module docstring), the others none;
wheel ``first`` carries ``load_first``, wheel ``last`` ``load_last`` (that
one where ``first == last``), and the wheels between them the linear profile
``mean_load + slope (x_q - mean)``.  A tuple of native values: compiled, it
is passed by value, with no object and no list of boxed floats made for it
(:func:`run_loads`, :func:`track_fmu.friction.run_forces`), its wheel
indices ``i64`` (no tagged-int checks); a string, since ``i64`` is a name
for the compiler only.
"""


def _refused() -> LoadRun:
    """No run: ``first`` < 0 says that the run tried is not the solution (:func:`_fill`)."""
    return -1, 0, 0.0, 0.0, 0.0, 0.0, 0.0


def wheel_loads(
    positions: tuple[float, ...],
    total_load: float,
    pitch_moment: float,
    end_unloading: float = 0.0,
) -> list[float]:
    """Wheel loads ``G_q`` for total load ``G`` and pitch moment ``M_pitch = G x_G``.

    ``positions`` are evenly spaced, front to rear, as :func:`contact_positions`
    gives them.  ``end_unloading`` is ``dG = |F_L| sin(alpha)`` of eq. 3.2,
    taken off wheel 1 and wheel n while they are in contact (module
    docstring).  The loads are never negative; they sum to ``G``; while the
    load centre lies within the wheels, their moment about C is ``M_pitch`` and
    they are linear over the wheels in contact apart from ``dG`` at wheels 1
    and n.  Beyond the front (rear) wheel the whole load is on it.  ``G <= 0``
    means the track is off the ground: every load is zero.
    """
    return run_loads(positions, load_run(positions, total_load, pitch_moment, end_unloading))


def load_run(positions: tuple[float, ...], total_load: float, pitch_moment: float,
             end_unloading: float) -> LoadRun:
    """The loads of :func:`wheel_loads` as the run of wheels in contact (:data:`LoadRun`)."""
    n: i64 = len(positions)
    if not total_load > 0.0:
        return 0, 0, 0.0, 0.0, 0.0, 0.0, 0.0
    x_front = positions[0]
    if pitch_moment >= total_load * x_front:
        return 0, 0, 0.0, 0.0, 0.0, total_load, total_load
    x_rear = positions[n - 1]
    if pitch_moment <= total_load * x_rear:
        return n - 1, n - 1, 0.0, 0.0, 0.0, total_load, total_load
    # First exactly, then with a rounding slack on the loads in contact (clipped at 0), so that
    # where a wheel lifts a load of -1e-17 N cannot leave every run refused.
    slack = _LIFT_TOLERANCE * (total_load + 2.0 * end_unloading)
    pitch = x_front - positions[1]
    run = _contact_run(positions, pitch, x_front, x_rear, total_load, pitch_moment, end_unloading, 0.0, slack)
    if run[0] >= 0:
        return run
    run = _contact_run(positions, pitch, x_front, x_rear, total_load, pitch_moment, end_unloading, slack, slack)
    if run[0] >= 0:
        return run
    # Not reached (the solution exists and is unique): the lever rule between the two wheels
    # that bracket x_G still gives non-negative loads with the resultant and the moment.
    q = 0
    while q < n - 2 and pitch_moment < total_load * positions[q + 1]:
        q += 1
    share = (pitch_moment - total_load * positions[q + 1]) / (positions[q] - positions[q + 1])
    return q, q + 1, 0.0, 0.0, 0.0, share, total_load - share


def run_loads(positions: tuple[float, ...], run: LoadRun) -> list[float]:
    """Every wheel's load in the run ``run``, front to rear."""
    first, last, mean, mean_load, slope, load_first, load_last = run
    loads = [0.0] * len(positions)
    for q in range(first + 1, last):
        loads[q] = mean_load + slope * (positions[q] - mean)
    loads[first] = load_first
    loads[last] = load_last
    return loads


def _contact_run(positions: tuple[float, ...], pitch: float, x_front: float, x_rear: float, total_load: float,
                 pitch_moment: float, end_unloading: float, tolerance: float, slack: float) -> LoadRun:
    """The run of wheels in contact: every wheel, else the runs of lift-off (``first`` < 0: none passed).

    ``pitch = x_1 - x_2`` is the wheels' spacing, ``x_front = x_1`` and ``x_rear = x_n``.
    """
    n: i64 = len(positions)
    run = _fill(positions, pitch, total_load, pitch_moment, end_unloading, 0, n - 1, x_front, x_rear, tolerance,
                slack)
    if run[0] >= 0:
        return run  # every wheel in contact: the common case
    # Lift-off: try the side the load leans to first (only a matter of speed).
    if pitch_moment >= 0.0:
        run = _front_runs(positions, pitch, total_load, pitch_moment, end_unloading, tolerance, slack)
        if run[0] >= 0:
            return run
        return _rear_runs(positions, pitch, total_load, pitch_moment, end_unloading, tolerance, slack)
    run = _rear_runs(positions, pitch, total_load, pitch_moment, end_unloading, tolerance, slack)
    if run[0] >= 0:
        return run
    return _front_runs(positions, pitch, total_load, pitch_moment, end_unloading, tolerance, slack)


def _front_runs(positions: tuple[float, ...], pitch: float, total_load: float, pitch_moment: float,
                end_unloading: float, tolerance: float, slack: float) -> LoadRun:
    """Runs that keep the front, 1..k and 2..k, for p rising forward: the longest first."""
    for last in range(len(positions) - 2, 0, -1):
        for first in range(2):
            if first < last:
                run = _fill(positions, pitch, total_load, pitch_moment, end_unloading, first, last, positions[first],
                            positions[last], tolerance, slack)
                if run[0] >= 0:
                    return run
    return _refused()


def _rear_runs(positions: tuple[float, ...], pitch: float, total_load: float, pitch_moment: float,
               end_unloading: float, tolerance: float, slack: float) -> LoadRun:
    """Runs that keep the rear, k..n and k..n-1, for p falling forward: the longest first."""
    n = len(positions)
    for first in range(1, n - 1):
        for last in range(n - 1, n - 3, -1):
            if first < last:
                run = _fill(positions, pitch, total_load, pitch_moment, end_unloading, first, last, positions[first],
                            positions[last], tolerance, slack)
                if run[0] >= 0:
                    return run
    return _refused()


def _fill(positions: tuple[float, ...], pitch: float, total_load: float, pitch_moment: float, end_unloading: float,
          first: i64, last: i64, x_first: float, x_last: float, tolerance: float, slack: float) -> LoadRun:
    """Try the wheels ``first..last`` (at ``x_first``, ``x_last``) in contact: their run if it is the solution.

    Else a run with ``first`` < 0.  The profile ``p`` over the run carries ``G`` plus the unloading of wheel 1
    or n where the run holds it, with the moment that leaves ``G x_G`` once
    the unloading is taken off (eq. 3.2).  It is the solution if the run's
    loads are non-negative (their smallest are at the run's ends: ``p`` is
    linear and only the end wheels are lowered) and no lifted wheel would
    carry load, ``p(x_q) <= d_q`` up to ``slack``: between the run and wheel 1
    (n), ``p`` is linear, so the wheel next to the run, wheel 2 (n-1) and
    wheel 1 (n) itself bound it.  ``tolerance`` lets end loads down to
    ``-tolerance`` pass, clipped to 0.
    """
    n: i64 = len(positions)
    front = end_unloading if first == 0 else 0.0
    rear = end_unloading if last == n - 1 else 0.0
    mean, mean_load, slope = _profile(pitch, first, last, x_first, x_last, total_load + front + rear,
                                      pitch_moment + front * x_first + rear * x_last)
    load_first = mean_load + slope * (x_first - mean) - front
    load_last = mean_load + slope * (x_last - mean) - rear
    if load_first < -tolerance or load_last < -tolerance:
        return _refused()
    if first > 0:
        if mean_load + slope * (positions[0] - mean) - end_unloading > slack:
            return _refused()
        if first > 1 and mean_load + slope * (positions[first - 1] - mean) > slack:
            return _refused()
        if first > 1 and mean_load + slope * (positions[1] - mean) > slack:
            return _refused()
    if last < n - 1:
        if mean_load + slope * (positions[n - 1] - mean) - end_unloading > slack:
            return _refused()
        if last < n - 2 and mean_load + slope * (positions[last + 1] - mean) > slack:
            return _refused()
        if last < n - 2 and mean_load + slope * (positions[n - 2] - mean) > slack:
            return _refused()
    return first, last, mean, mean_load, slope, max(load_first, 0.0), max(load_last, 0.0)


def _profile(pitch: float, first: i64, last: i64, x_first: float, x_last: float, carried: float,
             moment: float) -> tuple[float, float, float]:
    """The linear profile over the wheels ``first..last`` that carries ``carried`` with ``moment`` about C.

    Returns ``(mean, mean_load, slope)`` of ``p(x) = mean_load + slope (x - mean)``:
    the least-squares line of the module docstring, ``mean`` the run's mean
    position; ``pitch = x_1 - x_2`` is the wheels' spacing, ``x_first`` and
    ``x_last`` are the run's end positions.  Linear in ``(carried, moment)``.
    """
    count = last - first + 1
    mean = 0.5 * (x_first + x_last)
    # sum (x_q - mean)^2 over the run; float(count) is what float * int does with an int
    spread = pitch * pitch * float(count) * float(count * count - 1) / 12.0
    return mean, carried / float(count), (moment - carried * mean) / spread


def load_derivatives(positions: tuple[float, ...], loads: list[float]
                     ) -> tuple[list[float], list[float], list[float]]:
    """Derivatives of :func:`wheel_loads` at the loads it gave: d G_q/dG, d G_q/dM_pitch, d G_q/d(dG).

    The wheels carrying load are one run ``first..last`` (module docstring);
    on it the loads are the profile of :func:`_profile` less ``dG`` at wheel 1
    and n, linear in ``(G, M_pitch, dG)``, and the profile's coefficients for
    unit ``G``, ``M_pitch`` and ``dG`` are the derivatives.  A lone wheel in
    contact (the load centre beyond it) carries ``G`` whatever ``M_pitch`` and
    ``dG``; without contact (``G <= 0``) nothing changes.  Where a wheel lifts
    off or touches down the loads have a kink: these are then the derivatives
    on the side where the wheels carrying load now stay in contact.
    """
    n = len(positions)
    d_total, d_moment, d_unloading = [0.0] * n, [0.0] * n, [0.0] * n
    contact = [q for q in range(n) if loads[q] > 0.0]
    if not contact:
        return d_total, d_moment, d_unloading
    first, last = contact[0], contact[-1]
    if first == last:
        d_total[first] = 1.0
        return d_total, d_moment, d_unloading
    front = 1.0 if first == 0 else 0.0
    rear = 1.0 if last == n - 1 else 0.0
    for derivative, carried, moment in ((d_total, 1.0, 0.0), (d_moment, 0.0, 1.0),
                                        (d_unloading, front + rear,
                                         front * positions[first] + rear * positions[last])):
        mean, mean_load, slope = _profile(positions[0] - positions[1], first, last, positions[first],
                                          positions[last], carried, moment)
        for q in range(first, last + 1):
            derivative[q] = mean_load + slope * (positions[q] - mean)
    d_unloading[first] -= front
    d_unloading[last] -= rear
    return d_total, d_moment, d_unloading


def load_centre(positions: tuple[float, ...], loads: list[float]) -> float:
    """Where the normal load really acts, ``x_G = sum G_q x_q / sum G_q`` (0 if unloaded)."""
    total = moment = 0.0
    for q in range(len(loads)):  # an index loop: unboxed floats in compiled code
        g = loads[q]
        total += g
        moment += g * positions[q]
    if total <= 0.0:
        return 0.0
    return moment / total


def load_centre_parameter(x_load: float, length: float) -> float:
    """The report's non-dimensional load centre ``C_G = 1 - 2 x_G / L`` (Fig. 3.8)."""
    return 1.0 - 2.0 * x_load / length

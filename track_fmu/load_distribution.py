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

Track tension (eq. 3.2) unloads the leading and trailing wheel by
``dG = |F_L| sin(alpha)``.  To keep total load and its position, the linear
profile is made steeper: it carries ``G + 2 dG`` with the same moment, and
``dG`` is then taken off both end wheels.

A wheel whose load would come out negative lifts off: it carries nothing and
the profile is refitted over the wheels still in contact (an active-set
iteration).  The end wheels that the tension unloads are the outermost wheels
still in contact; the part of the unloading a lifted wheel could not take
passes to the next wheel, which keeps the loads continuous (a jump there would
leave the stationary solver without a root).  When the load centre lies beyond the outermost wheel in
contact, the whole load ends on that wheel and the load really sits there (see
:func:`load_centre`).

Plain Python floats throughout: for n = 2..20 they are several times faster
than numpy, whose per-call overhead dominates at these sizes.
"""

from __future__ import annotations


def contact_positions(length: float, n_wheels: int) -> tuple[float, ...]:
    """Positions ``x_q`` of the road wheels, front (q = 1) to rear (q = n).

    ``x_q = L/2 - (q-1) L/(n-1)``, the report's eq. 3.7 measured from C.
    """
    if n_wheels < 2:
        raise ValueError(f"n must be at least 2 road wheels, got n = {n_wheels}")
    pitch = length / (n_wheels - 1)
    return tuple(0.5 * length - q * pitch for q in range(n_wheels))


def wheel_loads(
    positions: tuple[float, ...],
    total_load: float,
    pitch_moment: float,
    end_unloading: float = 0.0,
) -> list[float]:
    """Wheel loads ``G_q`` for total load ``G`` and pitch moment ``M_pitch = G x_G``.

    ``positions`` are evenly spaced, front to rear, as :func:`contact_positions`
    gives them.  ``end_unloading`` is ``dG = |F_L| sin(alpha)`` of eq. 3.2,
    taken off the two outermost wheels in contact.  The loads are never
    negative; they sum to ``G`` and, while the load centre lies within the
    wheels in contact, their moment about C is ``M_pitch``.  ``G <= 0`` means
    the track is off the ground: every load is zero.

    A linear profile has its smallest value at one end, and the unloading only
    lowers the ends, so the wheels in contact always form one run
    ``first..last``: each refit drops the more negative end wheel.  The part of
    an end's unloading that the dropped wheel could not take passes to the new
    end wheel, so the loads change continuously as a wheel lifts off.
    """
    n = len(positions)
    loads = [0.0] * n
    if not total_load > 0.0:
        return loads
    pitch = positions[0] - positions[1]
    first, last = 0, n - 1
    front = rear = end_unloading  # unloading of the current first and last wheel
    while first < last:
        count = last - first + 1
        x_first, x_last = positions[first], positions[last]
        mean = 0.5 * (x_first + x_last)
        spread = pitch * pitch * count * (count * count - 1) / 12.0  # sum (x_q - mean)^2
        # The profile carries G plus both unloadings; taking them off the end
        # wheels must leave the moment at M_pitch, so the profile's moment includes them.
        carried = total_load + front + rear
        moment = pitch_moment + front * x_first + rear * x_last
        mean_load = carried / count
        slope = (moment - carried * mean) / spread
        load_first = mean_load + slope * (x_first - mean) - front
        load_last = mean_load + slope * (x_last - mean) - rear
        if load_first >= 0.0 and load_last >= 0.0:
            for q in range(first + 1, last):
                loads[q] = mean_load + slope * (positions[q] - mean)
            loads[first] = load_first
            loads[last] = load_last
            return loads
        if load_first < load_last:
            first += 1
            front = -load_first  # what the lifted wheel could not take
        else:
            last -= 1
            rear = -load_last
    loads[first] = total_load
    return loads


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

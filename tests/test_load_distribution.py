"""Normal load distribution (report eqs. 3.1, 3.2 and Appendix A.4) against closed forms."""

import math
import random
from fractions import Fraction

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from track_fmu.load_distribution import contact_positions, load_centre, load_derivatives, wheel_loads

L, G = 2.67, 58860.0


def report_load_factors(centre, n):
    """Eq. 3.1 exactly as printed: k_q = (1/n)[1 - 3 (C_G - 1)(n - 2q + 1)/(n + 1)]."""
    return [(1.0 - 3.0 * (centre - 1.0) * (n - 2 * q + 1) / (n + 1)) / n for q in range(1, n + 1)]


@pytest.mark.parametrize("n", [2, 3, 5, 7, 20])
def test_positions_span_the_contact_length_front_to_rear(n):
    x = contact_positions(L, n)
    assert x[0] == pytest.approx(L / 2) and x[-1] == pytest.approx(-L / 2)
    assert all(a > b for a, b in zip(x, x[1:]))
    steps = {round(a - b, 12) for a, b in zip(x, x[1:])}
    assert steps == {round(L / (n - 1), 12)}


@pytest.mark.parametrize("n", [2, 3, 5, 6, 11])
@pytest.mark.parametrize("x_load", [0.0, 0.2, -0.35, 0.5])
def test_linear_profile_is_equation_3_1(n, x_load):
    centre = 1.0 - 2.0 * x_load / L
    expected = [k * G for k in report_load_factors(centre, n)]
    assert min(expected) >= 0.0  # inside eq. A.15's range: no lift-off
    loads = wheel_loads(contact_positions(L, n), G, G * x_load)
    assert loads == pytest.approx(expected, rel=1e-12, abs=1e-9)


def test_eq_3_1_validity_limit_is_where_the_rear_wheel_lifts():
    n = 5
    limit = 1.0 + (n + 1) / (3.0 * (n - 1))  # eq. A.15: C_G < 1 + (n+1)/(3(n-1))
    x_limit = (1.0 - limit) * L / 2.0  # rearward load centre
    x = contact_positions(L, n)
    just_inside = wheel_loads(x, G, G * x_limit * 0.999)
    just_beyond = wheel_loads(x, G, G * x_limit * 1.001)
    assert min(just_inside) > 0.0
    assert just_beyond[0] == 0.0 and all(g > 0.0 for g in just_beyond[1:])


def _random_cases(count, seed):
    rng = random.Random(seed)
    for _ in range(count):
        n = rng.randint(2, 20)
        x_load = rng.uniform(-0.7, 0.7) * L
        unloading = rng.choice([0.0, rng.uniform(0.0, 0.3) * G, rng.uniform(0.0, 2.0) * G])
        yield n, x_load, unloading


@pytest.mark.parametrize("n,x_load,unloading", list(_random_cases(300, seed=1)))
def test_loads_sum_to_G_and_keep_the_moment_with_tension_and_lift_off(n, x_load, unloading):
    x = contact_positions(L, n)
    loads = wheel_loads(x, G, G * x_load, unloading)
    assert min(loads) >= 0.0
    assert math.fsum(loads) == pytest.approx(G, rel=1e-12)
    in_contact = [q for q, g in enumerate(loads) if g > 0.0]
    assert in_contact == list(range(in_contact[0], in_contact[-1] + 1))  # one run of wheels
    if x[in_contact[-1]] <= x_load <= x[in_contact[0]] and len(in_contact) > 1:
        moment = math.fsum(g * xq for g, xq in zip(loads, x))
        assert moment == pytest.approx(G * x_load, rel=1e-9, abs=1e-6 * G * L)
    else:  # the load lies beyond the wheels in contact: all of it on the outermost one
        assert len(in_contact) == 1
        assert load_centre(x, loads) == pytest.approx(x[in_contact[0]], rel=1e-12)


def test_tension_unloads_both_end_wheels_and_steepens_the_profile():
    x = contact_positions(L, 5)
    plain = wheel_loads(x, G, 0.1 * G * L)
    unloading = 0.05 * G
    tensioned = wheel_loads(x, G, 0.1 * G * L, unloading)
    # Interior wheels carry the extra 2 dG, spread linearly.
    assert sum(tensioned[1:-1]) - sum(plain[1:-1]) == pytest.approx(2 * unloading * 3 / 5, rel=1e-12)
    assert tensioned[0] < plain[0] and tensioned[-1] < plain[-1]


def test_load_beyond_the_front_wheel_goes_all_to_it():
    x = contact_positions(L, 5)
    loads = wheel_loads(x, G, G * 2.0 * L)
    assert loads == [G, 0.0, 0.0, 0.0, 0.0]
    assert load_centre(x, loads) == pytest.approx(L / 2)


@pytest.mark.parametrize("total", [0.0, -100.0])
def test_track_off_the_ground_carries_nothing(total):
    assert wheel_loads(contact_positions(L, 5), total, 123.0, 10.0) == [0.0] * 5
    assert load_centre(contact_positions(L, 5), [0.0] * 5) == 0.0


@pytest.mark.parametrize("unloading", [0.0, 0.05 * G, 0.3 * G])
def test_loads_change_continuously_as_wheels_lift_off(unloading):
    """Sweep the load centre from front to rear: no jump, also where a wheel lifts under tension."""
    x = contact_positions(L, 20)
    previous = None
    for k in range(4001):
        x_load = -0.8 * L + 1.6 * L * k / 4000
        loads = wheel_loads(x, G, G * x_load, unloading)
        if previous is not None:
            assert max(abs(a - b) for a, b in zip(loads, previous)) < 0.01 * G
        previous = loads


# Lift-off as a linear refit (section 3.1.1 with eqs. 3.1-3.2).  The expected loads come from the
# definition, in exact rational arithmetic: over the wheels in contact the loads are
# G_q = a + b x_q - d_q (d_1 = d_n = dG while wheel 1, n is in contact, else 0) with
# sum G_q = G and sum G_q x_q = G x_G; a lifted wheel has a + b x_q <= d_q.


def exact_positions(n):
    """x_q = L/2 - (q-1) L/(n-1) as exact fractions of L = 2.67 m."""
    length = Fraction("2.67")
    return [length / 2 - q * length / (n - 1) for q in range(n)]


def unloading_at(q, n, unloading):
    """d_q: eq. 3.2's dG at the leading and the trailing road wheel only."""
    return unloading if q in (0, n - 1) else Fraction(0)


def refit(n, contact, total, moment, unloading):
    """(a, b) of the profile a + b x over the wheels ``contact``: the 2x2 normal equations solved.

    sum_c (a + b x_q - d_q) = G and sum_c (a + b x_q - d_q) x_q = M, by Cramer's rule.
    """
    x = exact_positions(n)
    m = len(contact)
    sx = sum(x[q] for q in contact)
    sxx = sum(x[q] ** 2 for q in contact)
    rhs_0 = total + sum(unloading_at(q, n, unloading) for q in contact)
    rhs_1 = moment + sum(unloading_at(q, n, unloading) * x[q] for q in contact)
    det = m * sxx - sx * sx
    return (rhs_0 * sxx - sx * rhs_1) / det, (m * rhs_1 - sx * rhs_0) / det


def refit_loads(n, lifted, total, moment, unloading):
    """The loads of the refit with the wheels ``lifted`` (0-based) off the ground, exact.

    Also checks that this lifted set is the definition's: every wheel in contact
    carries a load >= 0 and every lifted one would not (a + b x_q <= d_q).
    """
    total, moment, unloading = Fraction(total), Fraction(moment), Fraction(unloading)
    contact = [q for q in range(n) if q not in lifted]
    a, b = refit(n, contact, total, moment, unloading)
    x = exact_positions(n)
    loads = [a + b * x[q] - unloading_at(q, n, unloading) if q in contact else Fraction(0) for q in range(n)]
    assert min(loads) >= 0, "a wheel in contact would pull"
    assert all(a + b * x[q] <= unloading_at(q, n, unloading) for q in lifted), "a lifted wheel would carry load"
    assert sum(loads) == total and sum(g * xq for g, xq in zip(loads, x)) == moment
    return [float(g) for g in loads]


def test_the_refit_of_two_lifted_wheels_is_linear_over_the_other_three():
    """n = 5, x_G = -0.9 m: wheels 1 and 2 lift; 3-5 carry a straight line, G = 1, moment -0.9."""
    expected = refit_loads(5, {0, 1}, 1.0, -0.9, 0.0)
    assert [round(g, 5) for g in expected] == [0.0, 0.0, 0.15918, 0.33333, 0.50749]
    loads = wheel_loads(contact_positions(2.67, 5), 1.0, -0.9)
    assert loads == pytest.approx(expected, rel=0, abs=1e-12)
    assert loads[2] - 2 * loads[3] + loads[4] == pytest.approx(0.0, abs=1e-12)  # equal steps


# (n, x_G / m, dG / G, lifted wheels, 1 = front)
REFIT_CASES = [
    (5, -0.8, 0.0, {1}),
    (5, -0.9, 0.0, {1, 2}),
    (5, 0.9, 0.0, {4, 5}),
    (7, -0.8, 0.0, {1, 2}),
    (7, -1.0, 0.0, {1, 2, 3}),
    (20, 0.9, 0.0, set(range(12, 21))),
    # with tension: wheel 1 or n lifts by its unloading; the unloading is not handed on
    (5, -0.6, 0.05, {1}),
    (5, -0.9, 0.05, {1, 2}),
    (5, 0.3, 0.3, {5}),
    (5, 0.9, 0.4, {4, 5}),
    (5, 0.1, 0.35, {5}),  # the load leans forward and the rear wheel lifts
    (5, 0.0, 0.4, {1, 5}),  # tension alone lifts both end wheels: three equal loads
    (7, -1.0, 0.2, {1, 2, 3, 4}),
    (7, -1.2, 2.5, {1, 2, 3, 4, 5}),  # dG > G is no real track: the run is found all the same
]


@pytest.mark.parametrize("n,x_load,unloading,lifted", REFIT_CASES)
@pytest.mark.parametrize("total", [1.0, 58860.0])
def test_lift_off_is_the_linear_refit_over_the_wheels_in_contact(n, x_load, unloading, lifted, total):
    moment, dG = total * x_load, total * unloading
    expected = refit_loads(n, {q - 1 for q in lifted}, total, moment, dG)
    loads = wheel_loads(contact_positions(2.67, n), total, moment, dG)
    assert loads == pytest.approx(expected, rel=0, abs=1e-12 * total)
    assert [q + 1 for q in range(n) if loads[q] == 0.0] == sorted(lifted)


def test_tension_alone_can_lift_both_end_wheels():
    """Equal loads G/3 over wheels 2-4 once tension lifts wheels 1 and 5 (x_G = 0, dG = 0.4 G)."""
    assert wheel_loads(contact_positions(2.67, 5), 3.0, 0.0, 1.2) == pytest.approx(
        [0.0, 1.0, 1.0, 1.0, 0.0], rel=0, abs=1e-12)


@pytest.mark.parametrize("unloading", [0.0, 0.1 * G, 2.0 * G])
@pytest.mark.parametrize("n", [2, 5, 9])
def test_a_load_centre_beyond_the_wheels_puts_the_whole_load_on_the_end_wheel(n, unloading):
    """No non-negative load has a moment beyond G x_1: all of G on wheel 1 (n), x_G reported there."""
    x = contact_positions(L, n)
    for beyond in (1.0 + 1e-9, 1.5, 10.0):
        front = wheel_loads(x, G, G * x[0] * beyond, unloading)
        rear = wheel_loads(x, G, G * x[-1] * beyond, unloading)
        assert front == [G] + [0.0] * (n - 1) and rear == [0.0] * (n - 1) + [G]
        assert load_centre(x, front) == pytest.approx(x[0], rel=1e-15)
        assert load_centre(x, rear) == pytest.approx(x[-1], rel=1e-15)
    # ... and the refit reaches it continuously: the last two wheels hold G by the lever rule
    inside = wheel_loads(x, G, G * (x[0] - 1e-6), unloading)
    assert inside[0] == pytest.approx(G * (1 - 1e-6 / (x[0] - x[1])), rel=1e-9)
    assert sum(inside[2:]) == 0.0


def test_at_the_eq_3_1_validity_limit_the_front_wheel_just_reaches_zero():
    """C_G = 1 + (n+1)/(3(n-1)) exactly (eq. A.15, load rearward): the full profile and the refit meet."""
    n = 5
    x_limit = -(n + 1) / (3.0 * (n - 1)) * L / 2.0
    loads = wheel_loads(contact_positions(L, n), G, G * x_limit)
    expected = [k * G for k in report_load_factors(1.0 - 2.0 * x_limit / L, n)]
    assert loads == pytest.approx(expected, rel=0, abs=1e-12 * G)
    assert abs(loads[0]) <= 1e-12 * G


def reference_loads(x, total, moment, unloading):
    """The definition solved by brute force: every run of wheels, the one that is consistent.

    Floats here (the hypothesis cases are floats); runs are tried in no particular order.
    The loads are unique, but where a wheel carries exactly 0 two runs give them.
    """
    n = len(x)
    found = []
    for first in range(n):
        for last in range(first + 1, n):
            contact = range(first, last + 1)
            d = [unloading if q in (0, n - 1) else 0.0 for q in range(n)]
            m, sx = len(contact), math.fsum(x[q] for q in contact)
            sxx = math.fsum(x[q] ** 2 for q in contact)
            rhs_0 = total + math.fsum(d[q] for q in contact)
            rhs_1 = moment + math.fsum(d[q] * x[q] for q in contact)
            det = m * sxx - sx * sx
            a, b = (rhs_0 * sxx - sx * rhs_1) / det, (m * rhs_1 - sx * rhs_0) / det
            slack = 1e-13 * (total + 2 * unloading)
            if all(a + b * x[q] - d[q] >= -slack for q in contact) and all(
                    a + b * x[q] - d[q] <= slack for q in range(n) if q not in contact):
                found.append([a + b * x[q] - d[q] if q in contact else 0.0 for q in range(n)])
    return found


@settings(max_examples=600, deadline=None, derandomize=True, database=None)
@given(n=st.integers(2, 20), centre=st.floats(-0.6, 0.6), tension=st.floats(0.0, 1.0),
       total=st.floats(1.0, 1e6), with_tension=st.booleans())
def test_lift_off_properties(n, centre, tension, total, with_tension):
    """Non-negative, sum G, moment G x_G, linear over the run in contact, lifted wheels consistent."""
    x = contact_positions(L, n)
    x_load = centre * L
    unloading = tension * total if with_tension else 0.0
    loads = wheel_loads(x, total, total * x_load, unloading)
    tol = 1e-12 * total
    assert min(loads) >= 0.0
    assert math.fsum(loads) == pytest.approx(total, rel=1e-12)
    contact = [q for q in range(n) if loads[q] > 0.0]
    assert contact == list(range(contact[0], contact[-1] + 1))
    if not x[-1] < x_load < x[0]:
        assert len(contact) == 1 and loads[contact[0]] == total
        assert contact[0] == (0 if x_load >= x[0] else n - 1)
        return
    assert math.fsum(g * xq for g, xq in zip(loads, x)) == pytest.approx(total * x_load, rel=0, abs=tol * L)
    # the profile p = G_q + d_q over the wheels in contact is a straight line ...
    d = [unloading if q in (0, n - 1) else 0.0 for q in range(n)]
    p = {q: loads[q] + d[q] for q in contact}
    first, last = contact[0], contact[-1]
    slope = (p[first] - p[last]) / (x[first] - x[last]) if last > first else 0.0
    line = [p[first] + slope * (x[q] - x[first]) for q in range(n)]
    assert all(abs(p[q] - line[q]) <= tol for q in contact)
    # ... below d_q where the wheels are lifted (a lifted wheel would not carry load)
    assert all(line[q] - d[q] <= tol for q in range(n) if q not in contact)
    # and the brute-force solution of the definition is this one
    references = reference_loads(x, total, total * x_load, unloading)
    assert references
    for reference in references:
        assert loads == pytest.approx(reference, rel=0, abs=tol)


@pytest.mark.parametrize("n,x_load,unloading", list(_random_cases(300, seed=2)))
def test_load_derivatives_are_the_slopes_of_the_loads(n, x_load, unloading):
    """d G_q/d(G, M_pitch, dG) against differences of wheel_loads, with tension and lift-off.

    The loads are piecewise linear, so within the run in contact a difference
    is exact up to rounding (none of these cases has a wheel lifting within
    the step); at dG = 0, which cannot go lower, it is a forward difference.
    """
    x = contact_positions(L, n)
    point = [G, G * x_load, unloading]
    derivatives = load_derivatives(x, wheel_loads(x, *point))
    for j, h in enumerate((1e-6 * G, 1e-6 * G * L, 1e-6 * G)):
        above, below = list(point), list(point)
        above[j] += h
        below[j] = max(below[j] - h, 0.0) if j == 2 else below[j] - h
        up, down = wheel_loads(x, *above), wheel_loads(x, *below)
        slopes = [(a - b) / (above[j] - below[j]) for a, b in zip(up, down)]
        assert derivatives[j] == pytest.approx(slopes, rel=1e-6, abs=1e-6)
    assert math.fsum(derivatives[0]) == pytest.approx(1.0, rel=1e-12)  # the loads sum to G ...
    assert abs(math.fsum(derivatives[1])) <= 1e-12 and abs(math.fsum(derivatives[2])) <= 1e-12  # ... always

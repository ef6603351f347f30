"""Lift-off through the built TrackModule FMU (fmpy): the G_wheel outputs are the linear refit.

A pitch moment that puts the load centre behind the rear wheels' share lifts the
front wheels (report section 3.1.1, eqs. 3.1-3.2).  The loads still in contact
must lie on one straight line (less eq. 3.2's dG at the rear wheel under
tension), carry the resultant G and the moment M_pitch, and the lifted wheels
must be the ones the straight line would not load.  The expected loads are
computed here from that definition (the normal equations of the line through
the wheels in contact), not from the library.
"""

from __future__ import annotations

import math

import pytest

G = 58860.0
L = 2.67


@pytest.fixture
def instances(instantiate, track_fmu):
    return lambda name="track", **start_values: instantiate(track_fmu, name, **start_values)


def positions(n):
    return [L / 2 - q * L / (n - 1) for q in range(n)]


def refit(n, contact, total, moment, unloading):
    """Loads a + b x_q - d_q over ``contact`` (d at wheel 1 and n), sum G and moment M."""
    x = positions(n)
    d = [unloading if q in (0, n - 1) else 0.0 for q in range(n)]
    m = len(contact)
    sx = math.fsum(x[q] for q in contact)
    sxx = math.fsum(x[q] ** 2 for q in contact)
    rhs_0 = total + math.fsum(d[q] for q in contact)
    rhs_1 = moment + math.fsum(d[q] * x[q] for q in contact)
    det = m * sxx - sx * sx
    a, b = (rhs_0 * sxx - sx * rhs_1) / det, (m * rhs_1 - sx * rhs_0) / det
    loads = [a + b * x[q] - d[q] if q in contact else 0.0 for q in range(n)]
    # the lifted set is the definition's: loads in contact >= 0, the line at a lifted wheel <= d_q
    assert min(loads) >= 0.0
    assert all(a + b * x[q] - d[q] <= 1e-12 * total for q in range(n) if q not in contact)
    return loads


def wheel_outputs(track, n):
    loads = track.get(*(f"G_wheel[{q}]" for q in range(1, n + 1)))
    return loads


def check_linear_refit(loads, n, total, moment, unloading):
    x = positions(n)
    tol = 1e-12 * total
    contact = [q for q in range(n) if loads[q] > 0.0]
    assert math.fsum(loads) == pytest.approx(total, rel=1e-12)
    assert math.fsum(g * xq for g, xq in zip(loads, x)) == pytest.approx(moment, rel=0, abs=tol * L)
    profile = [loads[q] + (unloading if q in (0, n - 1) else 0.0) for q in contact]
    steps = [a - b for a, b in zip(profile, profile[1:])]
    assert max(steps) - min(steps) <= tol  # equal steps: a straight line over the wheels in contact
    return contact


# (n, x_G [m], front wheels lifted)
CASES = [(5, -0.8, 1), (5, -0.9, 2), (7, -1.0, 3), (20, -0.9, 9)]


@pytest.mark.parametrize("n,x_load,lifted", CASES)
def test_pitch_moment_lifts_the_front_wheels_and_the_rest_carry_a_straight_line(instances, n, x_load, lifted):
    track = instances(n=n, alpha=0.0)
    track.initialize()
    moment = G * x_load
    track.set(v_x=2.0, v_y=0.1, omega_z=0.2, G=G, M_pitch=moment)
    loads = wheel_outputs(track, n)
    contact = check_linear_refit(loads, n, G, moment, 0.0)
    assert contact == list(range(lifted, n))
    assert loads == pytest.approx(refit(n, contact, G, moment, 0.0), rel=0, abs=1e-12 * G)
    assert track.get("n_contact") == [n - lifted]
    assert track.get("x_G")[0] == pytest.approx(x_load, rel=1e-12)  # the load is where M_pitch puts it


@pytest.mark.parametrize("n,x_load,lifted", [(5, -0.6, 1), (5, -0.9, 2), (7, -1.0, 4)])
def test_under_tension_the_rear_wheel_keeps_its_unloading_and_the_profile_stays_linear(
        instances, n, x_load, lifted):
    """Full sliding (belt 1 m/s slower than the ground): F_L = -mu_L G, so dG = mu_L G sin(alpha)."""
    alpha = 0.2
    track = instances(n=n, alpha=alpha, v_belt_start=3.0)
    track.initialize()
    moment = G * x_load
    track.set(v_x=4.0, G=G, M_pitch=moment)
    F_L, = track.get("F_L")
    assert F_L == pytest.approx(-0.7 * G, rel=1e-12)
    unloading = abs(F_L) * math.sin(alpha)
    loads = wheel_outputs(track, n)
    contact = check_linear_refit(loads, n, G, moment, unloading)
    assert contact == list(range(lifted, n))
    assert loads == pytest.approx(refit(n, contact, G, moment, unloading), rel=0, abs=1e-12 * G)


@pytest.mark.parametrize("alpha", [0.0, 0.2])
def test_a_load_centre_behind_the_rear_wheel_puts_all_of_it_there(instances, alpha):
    track = instances(alpha=alpha, v_belt_start=3.0)
    track.initialize()
    track.set(v_x=4.0, G=G, M_pitch=-2.0 * G)
    assert wheel_outputs(track, 5) == [0.0, 0.0, 0.0, 0.0, G]
    assert track.get("n_contact") == [1]
    assert track.get("x_G")[0] == pytest.approx(-L / 2, rel=1e-15)  # where the load really is

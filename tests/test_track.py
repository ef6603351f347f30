"""The combined force law: tension consistency (eq. 3.2), parameters, and the drive (eq. 3.17)."""

import math
import random

import pytest

from track_fmu.drive import drive_torque, step_derivatives, step_torque_driven
from track_fmu.track import DRIVE_TORQUE, DRIVE_VELOCITY, Track, TrackParameters

G = 58860.0


@pytest.fixture
def track():
    return Track(TrackParameters())


@pytest.mark.parametrize("seed", range(30))
def test_tension_unloading_is_consistent_with_the_longitudinal_force(seed):
    rng = random.Random(seed)
    track = Track(TrackParameters(alpha=rng.uniform(0.0, 0.5), n=rng.randint(2, 10)))
    v_x, v_y, omega_z = rng.uniform(-5, 5), rng.uniform(-1, 1), rng.uniform(-1, 1)
    pitch_moment = rng.uniform(-0.3, 0.3) * G
    v_belt = v_x + rng.uniform(-1, 1)
    r = track.respond(v_x, v_y, omega_z, G, pitch_moment, v_belt)
    assert r.end_unloading == pytest.approx(abs(r.F_L) * math.sin(track.parameters.alpha), abs=1e-9 * G)
    assert math.fsum(r.wheel_loads) == pytest.approx(G, rel=1e-12)
    # The reported forces are those of the reported loads (the friction law at the same motion).
    again = track.friction(list(r.wheel_loads), v_x, v_y, omega_z, v_belt)
    assert (r.F_L, r.F_T, r.M_z) == pytest.approx(tuple(again), rel=1e-12, abs=1e-9 * G)
    assert r.n_contact == sum(1 for g in r.wheel_loads if g > 0)


def test_tension_moves_load_from_the_end_wheels_to_the_middle(track):
    straight = Track(TrackParameters(alpha=0.0)).respond(4.0, 0.0, 0.0, G, 0.0, 3.0)
    tensioned = track.respond(4.0, 0.0, 0.0, G, 0.0, 3.0)
    assert straight.wheel_loads == pytest.approx([G / 5] * 5)
    assert tensioned.wheel_loads[0] < G / 5 and tensioned.wheel_loads[2] > G / 5
    assert tensioned.x_G == pytest.approx(0.0, abs=1e-12)
    assert abs(tensioned.F_L) == pytest.approx(0.7 * G)  # full sliding: mu_L G whatever the loads


@pytest.mark.parametrize("alpha", [0.05, 0.1, 0.2])  # every wheel in contact: dG < G / (n - 2)
@pytest.mark.parametrize("n", [2, 5, 9])
def test_full_sliding_unloads_the_end_wheels_by_mu_L_G_sin_alpha(alpha, n):
    """Straight, belt far faster than the ground (full sliding): |F_L| = mu_L G whatever the loads, so
    eq. 3.2 gives dG = mu_L G sin(alpha) in closed form.  With no pitch moment the linear part of the
    loads is uniform: every wheel carries (G + 2 dG)/n, wheels 1 and n dG less."""
    parameters = TrackParameters(alpha=alpha, n=n)
    r = Track(parameters).respond(4.0, 0.0, 0.0, G, 0.0, 40.0)
    dG = parameters.mu_L * G * math.sin(alpha)
    assert r.F_L == pytest.approx(parameters.mu_L * G, rel=1e-6)
    assert r.end_unloading == pytest.approx(dG, rel=1e-6)
    middle = (G + 2.0 * dG) / n
    assert r.wheel_loads == pytest.approx([middle - dG] + [middle] * (n - 2) + [middle - dG], rel=1e-6)
    assert r.x_G == pytest.approx(0.0, abs=1e-9)


def test_responses_compare_hash_and_show_by_their_values(track):
    same = [track.respond(4.0, 0.1, 0.3, G, 0.1 * G, 3.9) for _ in range(2)]
    other = track.respond(4.0, 0.1, 0.3, G, 0.1 * G, 3.8)
    assert same[0] == same[1] and hash(same[0]) == hash(same[1])
    assert same[0] != other and not same[0] == other and same[0] != tuple(same[0].wheel_loads)
    shown = repr(same[0])
    assert shown.startswith(f"TrackResponse(F_L={same[0].F_L!r}, F_T={same[0].F_T!r}, ")
    assert shown.endswith(f"n_contact=5, end_unloading={same[0].end_unloading!r})")


def test_off_the_ground_gives_zero_forces(track):
    r = track.respond(4.0, 1.0, 0.5, -10.0, 300.0, 0.0)
    assert (r.F_L, r.F_T, r.M_z, r.n_contact) == (0.0, 0.0, 0.0, 0)
    assert r.wheel_loads == (0.0,) * 5


def test_load_centre_outputs(track):
    r = track.respond(0.0, 0.0, 0.0, G, 0.2 * G, 0.0)
    assert r.x_G == pytest.approx(0.2)
    assert r.C_G == pytest.approx(1.0 - 2.0 * 0.2 / 2.67)


@pytest.mark.parametrize("name,value", [("n", 1), ("L", 0.0), ("L", -1.0), ("mu_L", -0.1),
                                        ("mu_T", float("nan")), ("v_s", 0.0), ("D_drive", 0.0),
                                        ("J_drive", 0.0), ("alpha", -0.1)])
def test_bad_parameters_are_named_with_their_value(name, value):
    problems = TrackParameters(**{name: value}).problems(DRIVE_TORQUE)
    assert len(problems) == 1 and f"{name} = {value!r}" in problems[0]


def test_inertia_does_not_matter_in_velocity_mode_but_drive_mode_must_be_known():
    assert TrackParameters(J_drive=0.0).problems(DRIVE_VELOCITY) == []
    assert "drive_mode = 7" in TrackParameters().problems(7)[0]


# ---- drive (eq. 3.17) ----------------------------------------------------------------------

@pytest.mark.parametrize("step", [1e-4, 1e-3, 1e-2, 0.1])
@pytest.mark.parametrize("torque", [800.0, -2500.0])
def test_belt_settles_at_the_quasi_static_torque_balance_for_every_step(track, step, torque):
    radius = 0.3
    omega = 4.0 / radius
    history = []
    for _ in range(int(round(0.5 / step)) + 5):
        omega = step_torque_driven(track, 4.0, 0.0, 0.0, G, 0.0, omega, torque, step)
        history.append(omega)
    F_L = track.respond(4.0, 0.0, 0.0, G, 0.0, omega * radius).F_L
    assert F_L * radius == pytest.approx(torque, rel=1e-9)  # eq. 3.17: tau = F_L D/2
    # Stable: no overshoot growth, monotone approach (to solver round-off) after the first step.
    tail = [abs(w - omega) for w in history[1:]]
    assert all(b <= a + 1e-9 * abs(omega) for a, b in zip(tail, tail[1:]))


def test_torque_beyond_the_friction_limit_accelerates_the_belt(track):
    radius = 0.3
    limit = 0.7 * G * radius
    torque = 1.5 * limit
    step = 1e-3
    omega = 0.0
    for _ in range(100):
        omega = step_torque_driven(track, 0.0, 0.0, 0.0, G, 0.0, omega, torque, step)
    # The belt spins up with (tau - mu_L G r)/J once it slides.
    expected_rate = (torque - limit) / track.parameters.J_drive
    nxt = step_torque_driven(track, 0.0, 0.0, 0.0, G, 0.0, omega, torque, step)
    assert (nxt - omega) / step == pytest.approx(expected_rate, rel=1e-6)


def test_belt_spins_freely_off_the_ground(track):
    omega = step_torque_driven(track, 4.0, 0.0, 0.0, 0.0, 0.0, 10.0, 100.0, 0.1)
    assert omega == pytest.approx(10.0 + 0.1 * 100.0 / track.parameters.J_drive)


def test_backward_euler_step_is_exact_for_its_own_equation(track):
    omega0, torque, step = 12.0, 1500.0, 0.05
    omega1 = step_torque_driven(track, 4.0, 0.2, 0.1, G, 0.05 * G, omega0, torque, step)
    r = track.respond(4.0, 0.2, 0.1, G, 0.05 * G, omega1 * 0.3)
    J = track.parameters.J_drive
    assert J * (omega1 - omega0) / step == pytest.approx(torque - r.F_L * 0.3, abs=1e-6 * torque)


@pytest.mark.parametrize("step", [1e-4, 1e-2, 0.1])
@pytest.mark.parametrize("motion", [(4.0, 0.0, 0.0, 1500.0), (4.0, 0.002, 0.006, 1000.0),
                                    (1.0, -0.003, -0.004, -900.0)])
def test_step_derivatives_are_those_of_the_belt_step_composed_with_the_force_law(step, motion):
    """Finite differences of F(v, omega_1(v)) and omega_1(tau) through the real belt step.

    Every contact point slips less than v_s here, where the damper form of the
    friction is its exact derivative.
    """
    track = Track(TrackParameters(alpha=0.0))  # fixed loads: the derivatives are at fixed loads
    v_x, v_y, omega_z, torque = motion
    loads = track.loads(G, 0.0)
    radius = 0.3
    omega = v_x / radius
    for _ in range(200):  # settle the belt: the linearisation point is a fixed point of the step
        omega = step_torque_driven(track, v_x, v_y, omega_z, G, 0.0, omega, torque, step)

    def end_of_step(v, tau=torque):
        w = step_torque_driven(track, *v, G, 0.0, omega, tau, step)
        return track.friction(loads, *v, w * radius), w

    derivatives, admittance = step_derivatives(track, loads, v_x, v_y, omega_z, omega * radius, step, True)
    base = [v_x, v_y, omega_z]
    h = 1e-6
    for j in range(3):
        up, down = list(base), list(base)
        up[j] += h
        down[j] -= h
        numeric = [(a - b) / (2 * h) for a, b in zip(end_of_step(up)[0], end_of_step(down)[0])]
        analytic = [derivatives[3 * i + j] for i in range(3)]
        assert analytic == pytest.approx(numeric, rel=1e-4, abs=1e-3 * 0.7 * G)
    d_tau = 1.0  # N m: large enough that the belt solver's tolerance does not show
    numeric_admittance = (end_of_step(base, torque + d_tau)[1] - end_of_step(base, torque - d_tau)[1]) / (2 * d_tau)
    assert admittance == pytest.approx(numeric_admittance, rel=1e-5)


def test_step_derivatives_velocity_driven_are_the_frozen_damper(track):
    loads = track.loads(G, 0.0)
    derivatives, admittance = step_derivatives(track, loads, 4.0, 0.1, 0.2, 3.9, 0.01, False)
    assert tuple(derivatives) == tuple(track.damping(loads, 4.0, 0.1, 0.2, 3.9)) and admittance == 0.0


@pytest.mark.parametrize("step", [1e-4, 1e-2, 0.1])
def test_step_derivatives_torque_driven_add_the_belt_inertia_when_sliding(track, step):
    """Sliding along the track, the belt's response leaves J/(r^2 h) of the damping in series."""
    loads = track.loads(G, 0.0)
    derivatives, admittance = step_derivatives(track, loads, 4.0, 0.0, 0.0, 3.0, step, True)
    damping = 0.7 * G / 1.0  # mu_L G / |s| for a slip of 1 m/s at every wheel
    belt = track.parameters.J_drive / (0.09 * step)  # the belt inertia as damping over the step
    assert derivatives.dFL_dvx == pytest.approx(-damping * belt / (damping + belt), rel=1e-12)
    assert admittance == pytest.approx(1.0 / (track.parameters.J_drive / step + 0.09 * damping), rel=1e-12)
    assert derivatives.dFT_dvy == pytest.approx(-0.6 * G, rel=1e-12)  # lateral: the frozen damper


@pytest.mark.parametrize("speeds", [(13.0, 13.0, 20.0, 20.0), (-4.0, -4.0, 1e5, 1e5), (0.0, 0.0, 0.0, 0.0)])
def test_the_drive_torque_at_the_speeds_it_was_solved_for_is_tau_drive_bit_for_bit(speeds):
    """A Gauss-Seidel master hands the torque for the current speeds: taking it again changes nothing."""
    omega, omega_ref, other, other_ref = speeds
    for tau in (1500.0, -2.5e4, 0.0):
        assert drive_torque(tau, -7000.0, 1200.0, omega, omega_ref, other, other_ref) == tau
        assert drive_torque(tau, 0.0, 0.0, omega + 3.0, omega_ref, other - 1.0, other_ref) == tau  # no slopes


"""The track module's force law: one planar track on hard ground (report chapter 3).

:class:`Track` combines the normal load distribution (eqs. 3.1-3.2, with
lift-off) and the regularised anisotropic Coulomb friction (eqs. 3.3-3.6,
3.12-3.16) into the response of one track to its mid-point velocities, its
normal load and its belt speed.  It is the one implementation of the force law:
the TrackModule FMU, the drive integrator, the stationary solver and the tests
all call it.

Track tension couples the two halves: the leading and trailing road wheels
are unloaded by ``dG = |F_L| sin(alpha)`` (eq. 3.2; while they are in
contact, :mod:`track_fmu.load_distribution`) while F_L depends on the wheel
loads.  The loads are continuous in dG, also where a wheel lifts off.  The
pair is solved consistently by a secant iteration on dG (it converges in a few
evaluations for the small alpha of real tracks; the plain fixed point
contracts with factor about ``2 mu_L sin(alpha)``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final, Sequence, final

from .friction import ForceJacobian, damping_matrix, force_jacobian, ground_forces, run_forces, spin_pole
from .load_distribution import (LoadRun, contact_positions, load_centre, load_centre_parameter, load_run, run_loads,
                                wheel_loads)

DRIVE_TORQUE = 0
"""drive_mode 0: the sprocket torque is the input, the belt speed a state (eq. 3.17 dynamic)."""
DRIVE_VELOCITY = 1
"""drive_mode 1: the belt speed is prescribed, the sprocket reaction torque an output."""

_TENSION_TOLERANCE: Final = 1e-12
"""Relative tolerance (of G) on the end-wheel unloading dG in the tension iteration."""
_TENSION_MAX_ITERATIONS: Final = 50



@dataclass(frozen=True)
class TrackParameters:
    """Parameters of one track; defaults are the reference vehicle (docs/model.md section 9).

    ``alpha`` (0.2 rad, about 11 degrees) and ``J_drive`` (50 kg m^2: a track
    belt of about 550 kg moving at the sprocket pitch radius of 0.3 m) are
    plausible M113-class values chosen by this project; ``alpha = 0`` switches
    the tension unloading off.
    """

    L: float = 2.67
    """Ground contact length [m]."""
    n: int = 5
    """Number of road wheels (contact points)."""
    mu_L: float = 0.7
    """Friction coefficient along the track [-]."""
    mu_T: float = 0.6
    """Friction coefficient across the track [-]."""
    v_s: float = 0.02
    """Friction regularisation speed [m/s] (Fig. 4.1)."""
    alpha: float = 0.2
    """Angle between ground and free track span at the ends [rad] (eq. 3.2)."""
    D_drive: float = 0.6
    """Virtual drive-wheel diameter, link height included [m] (eq. 3.17)."""
    J_drive: float = 50.0
    """Inertia of sprocket and track belt about the sprocket axis [kg m^2]."""

    def problems(self, drive_mode: int = DRIVE_TORQUE) -> list[str]:
        """Every parameter out of its range, each named with its value (empty if valid)."""
        found = []

        def check(ok: bool, name: str, value, rule: str) -> None:
            if not ok:
                found.append(f"parameter {name} = {value!r} is out of range: {rule}")

        finite = math.isfinite
        check(isinstance(self.n, int) and self.n >= 2, "n", self.n, "need n >= 2 road wheels")
        check(finite(self.L) and self.L > 0.0, "L", self.L, "need L > 0 m")
        check(finite(self.mu_L) and self.mu_L >= 0.0, "mu_L", self.mu_L, "need mu_L >= 0")
        check(finite(self.mu_T) and self.mu_T >= 0.0, "mu_T", self.mu_T, "need mu_T >= 0")
        check(finite(self.v_s) and self.v_s > 0.0, "v_s", self.v_s, "need v_s > 0 m/s")
        check(finite(self.D_drive) and self.D_drive > 0.0, "D_drive", self.D_drive, "need D_drive > 0 m")
        check(
            finite(self.alpha) and 0.0 <= self.alpha < 0.5 * math.pi,
            "alpha", self.alpha, "need 0 <= alpha < pi/2 rad",
        )
        check(drive_mode in (DRIVE_TORQUE, DRIVE_VELOCITY), "drive_mode", drive_mode,
              "need 0 (torque-driven) or 1 (velocity-driven)")
        if drive_mode == DRIVE_TORQUE:
            check(finite(self.J_drive) and self.J_drive > 0.0, "J_drive", self.J_drive,
                  "need J_drive > 0 kg m^2 in torque-driven mode")
        return found


@final
class TrackResponse:
    """Everything the track module reports for one set of inputs.

    A class that mypyc compiles to a native one: made in C with its floats
    unboxed (a NamedTuple is made through an interpreted ``__new__`` or
    ``tuple.__new__``, with every float boxed); read from Python, a float
    attribute is boxed when it is read.  Compared, hashed and shown by its
    values, as a NamedTuple of them was.
    """

    F_L: float
    """Longitudinal ground force on the track at C [N] (forward positive)."""
    F_T: float
    """Transverse ground force on the track at C [N] (left positive)."""
    M_z: float
    """Yaw moment of the ground forces about C [N m]."""
    wheel_loads: tuple[float, ...]
    """Normal load G_q under each road wheel, front to rear [N]."""
    x_G: float
    """Where the normal load really acts, forward of C [m]."""
    C_G: float
    """The report's non-dimensional load centre 1 - 2 x_G/L (1: centred)."""
    e_x: float
    """Spin pole along the track [m] (eq. 3.5, clamped when omega_z = 0)."""
    e_y: float
    """Spin pole across the track [m] (eq. 3.6, clamped when omega_z = 0)."""
    n_contact: int
    """Road wheels carrying load."""
    end_unloading: float
    """dG = |F_L| sin(alpha) taken off wheel 1 and wheel n while they are in contact [N] (eq. 3.2)."""

    def __init__(self, F_L: float, F_T: float, M_z: float, wheel_loads: tuple[float, ...], x_G: float,
                 C_G: float, e_x: float, e_y: float, n_contact: int, end_unloading: float) -> None:
        self.F_L = F_L
        self.F_T = F_T
        self.M_z = M_z
        self.wheel_loads = wheel_loads
        self.x_G = x_G
        self.C_G = C_G
        self.e_x = e_x
        self.e_y = e_y
        self.n_contact = n_contact
        self.end_unloading = end_unloading

    def _values(self) -> tuple[float, float, float, tuple[float, ...], float, float, float, float, int, float]:
        return (self.F_L, self.F_T, self.M_z, self.wheel_loads, self.x_G, self.C_G, self.e_x, self.e_y,
                self.n_contact, self.end_unloading)

    def __eq__(self, other: object) -> bool:
        """Equal responses have equal values (a stationary turn compares its tracks' responses)."""
        return isinstance(other, TrackResponse) and self._values() == other._values()

    def __hash__(self) -> int:
        return hash(self._values())

    def __repr__(self) -> str:
        return ("TrackResponse(F_L={!r}, F_T={!r}, M_z={!r}, wheel_loads={!r}, x_G={!r}, C_G={!r}, e_x={!r}, "
                "e_y={!r}, n_contact={!r}, end_unloading={!r})").format(*self._values())


class Track:
    """The force law of one track with fixed parameters (precomputed geometry)."""

    def __init__(self, parameters: TrackParameters):
        self.parameters = parameters
        self.positions = contact_positions(parameters.L, parameters.n)
        self.sin_alpha = math.sin(parameters.alpha)

    def loads(self, total_load: float, pitch_moment: float, end_unloading: float = 0.0) -> list[float]:
        """Wheel loads for G, M_pitch and the tension unloading dG (eqs. 3.1-3.2)."""
        return wheel_loads(self.positions, total_load, pitch_moment, end_unloading)

    def friction(self, loads: Sequence[float], v_x: float, v_y: float, omega_z: float, v_belt: float
                 ) -> tuple[float, float, float]:
        """Ground forces (F_L, F_T, M_z) for given wheel loads (eqs. 3.3-3.4, 3.12-3.16)."""
        p = self.parameters
        return ground_forces(self.positions, loads, v_x, v_y, omega_z, v_belt, p.mu_L, p.mu_T, p.v_s)

    def jacobian(self, loads: Sequence[float], v_x: float, v_y: float, omega_z: float, v_belt: float
                 ) -> ForceJacobian:
        """d(F_L, F_T, M_z)/d(v_x, v_y, omega_z) at fixed wheel loads."""
        p = self.parameters
        return force_jacobian(self.positions, loads, v_x, v_y, omega_z, v_belt, p.mu_L, p.mu_T, p.v_s)

    def damping(self, loads: Sequence[float], v_x: float, v_y: float, omega_z: float, v_belt: float
                ) -> ForceJacobian:
        """Secant derivatives of (F_L, F_T, M_z): the friction law as a frozen damper."""
        p = self.parameters
        return damping_matrix(self.positions, loads, v_x, v_y, omega_z, v_belt, p.mu_L, p.mu_T, p.v_s)

    def consistent_loads(self, v_x: float, v_y: float, omega_z: float, total_load: float,
                         pitch_moment: float, v_belt: float, guess: float = 0.0
                         ) -> tuple[list[float], tuple[float, float, float], float]:
        """Wheel loads, forces (F_L, F_T, M_z) and dG solved together so that dG = |F_L| sin(alpha).

        Secant iteration on the residual ``r(dG) = |F_L(dG)| sin(alpha) - dG``,
        started from ``dG = guess`` and its fixed-point successor; a guess
        within tolerance (e.g. from the belt's own solve) costs one evaluation.
        """
        run, forces, dG = self._consistent_run(v_x, v_y, omega_z, total_load, pitch_moment, v_belt, guess)
        return run_loads(self.positions, run), forces, dG

    def _consistent_run(self, v_x: float, v_y: float, omega_z: float, total_load: float, pitch_moment: float,
                        v_belt: float, guess: float) -> tuple[LoadRun, tuple[float, float, float], float]:
        """:meth:`consistent_loads` with the loads as their run (:data:`track_fmu.load_distribution.LoadRun`)."""
        positions, p, sin_alpha = self.positions, self.parameters, self.sin_alpha
        mu_L, mu_T, v_s = p.mu_L, p.mu_T, p.v_s
        dG = guess if sin_alpha != 0.0 else 0.0
        run = load_run(positions, total_load, pitch_moment, dG)
        forces = run_forces(positions, run, v_x, v_y, omega_z, v_belt, mu_L, mu_T, v_s)
        if sin_alpha == 0.0 or not total_load > 0.0:
            return run, forces, dG
        tolerance = _TENSION_TOLERANCE * total_load
        residual = abs(forces[0]) * sin_alpha - dG
        if abs(residual) <= tolerance:
            return run, forces, dG
        prev_dG, prev_residual = dG, residual
        dG = max(dG + residual, 0.0)
        for _ in range(_TENSION_MAX_ITERATIONS):
            run = load_run(positions, total_load, pitch_moment, dG)
            forces = run_forces(positions, run, v_x, v_y, omega_z, v_belt, mu_L, mu_T, v_s)
            residual = abs(forces[0]) * sin_alpha - dG
            if abs(residual) <= tolerance:
                break
            slope = (residual - prev_residual) / (dG - prev_dG) if dG != prev_dG else -1.0
            prev_dG, prev_residual = dG, residual
            # The residual falls with slope about -1; a secant slope of the wrong
            # sign (a kink of the active set) falls back to a fixed-point step.
            dG = dG - residual / slope if slope < 0.0 else dG + residual
            dG = max(dG, 0.0)
        return run, forces, dG

    def respond(self, v_x: float, v_y: float, omega_z: float, total_load: float,
                pitch_moment: float, v_belt: float, unloading_guess: float = 0.0) -> TrackResponse:
        """The track's full response to its inputs at belt speed ``v_belt``.

        ``unloading_guess`` starts the tension iteration (:meth:`consistent_loads`).
        """
        run, forces, dG = self._consistent_run(v_x, v_y, omega_z, total_load, pitch_moment, v_belt,
                                               unloading_guess)
        loads = run_loads(self.positions, run)
        x_load = load_centre(self.positions, loads)
        e_x, e_y = spin_pole(v_x, v_y, omega_z, v_belt)
        return TrackResponse(forces[0], forces[1], forces[2], tuple(loads), x_load,
                             load_centre_parameter(x_load, self.parameters.L), e_x, e_y, _in_contact(loads), dG)


def _in_contact(loads: list[float]) -> int:
    """How many wheels carry load."""
    count = 0
    for g in loads:
        if g > 0.0:
            count += 1
    return count

"""Partial derivatives of the track module's response with respect to its inputs, at one communication point.

What fmi2GetDirectionalDerivative of the TrackModule FMU gives for the ground
forces, the belt and the wheel loads: the derivatives of the outputs as the
FMU computes them at a communication point (the step-derivative outputs of
docs/coupling.md are another thing: the friction as a frozen damper, at fixed
wheel loads).  They are composed of three derivatives the physics already has:

- the tangent of the force law at fixed wheel loads and belt speed,
  :func:`track_fmu.friction.force_jacobian` (eqs. 3.3-3.4, 3.12-3.16);
- the force law's dependence on the wheel loads, which is linear: the change
  of the forces for a change ``dG_q`` of the loads is the force law evaluated
  with the loads ``dG_q`` (:meth:`track_fmu.track.Track.friction`), and the
  loads' derivatives with respect to ``G``, ``M_pitch`` and the end unloading
  ``dG`` are :func:`track_fmu.load_distribution.load_derivatives` (eqs. 3.1-3.2);
- the closing of track tension and belt step, :func:`track_fmu.drive.coupled_response`.

At a point where the force law or the loads have a kink (a contact point
crossing the edge of the regularisation zone, a wheel lifting off, ``F_L = 0``
with tension) these are one of the one-sided derivatives.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

from .drive import coupled_response
from .load_distribution import load_derivatives
from .track import Track

KNOWNS = ("v_x", "v_y", "omega_z", "G", "M_pitch", "v_belt_cmd")
"""The inputs the derivatives are taken with respect to (the TrackModule FMU's names)."""


class InputDerivative(NamedTuple):
    """The response to a unit change of one input."""

    F_L: float
    F_T: float
    M_z: float
    v_belt: float
    wheel_loads: tuple[float, ...]


def input_derivatives(track: Track, loads: Sequence[float], v_x: float, v_y: float, omega_z: float,
                      v_belt: float, F_L: float, impulse: float, belt_commanded: bool
                      ) -> dict[str, InputDerivative]:
    """The derivatives of forces, belt speed and wheel loads with respect to each of :data:`KNOWNS`.

    The point is the response the FMU computed: wheel ``loads``, belt speed
    ``v_belt`` and longitudinal force ``F_L`` for the velocities ``v_x, v_y,
    omega_z``.  ``impulse = h/J_drive`` when the belt speed ends a
    backward-Euler step of length ``h`` (torque-driven, after a step), 0 when
    it is held; ``belt_commanded`` when it is the input ``v_belt_cmd``
    (velocity-driven; otherwise that input changes nothing).
    """
    p = track.parameters
    radius = 0.5 * p.D_drive
    loads = list(loads)
    n = len(loads)
    tangent = track.jacobian(loads, v_x, v_y, omega_z, v_belt)
    d_total, d_moment, d_unloading = load_derivatives(track.positions, loads)

    def forces_of_loads(change: list[float]) -> tuple[float, float, float]:
        """The change of the forces for the change ``change`` of the wheel loads (the law is linear in them)."""
        return tuple(track.friction(change, v_x, v_y, omega_z, v_belt))

    belt = (-tangent.dFL_dvx, -tangent.dFT_dvx, -tangent.dMz_dvx)  # slip is v_x - v_belt
    tension = forces_of_loads(d_unloading)
    gain = track.sin_alpha * math.copysign(1.0, F_L) if F_L != 0.0 else 0.0
    no_load_change = [0.0] * n
    # per input: the forces' change at fixed belt speed and end unloading, the belt speed's own change
    # (v_belt_cmd velocity-driven), the loads' change at fixed end unloading
    direct = {
        "v_x": ((tangent.dFL_dvx, tangent.dFT_dvx, tangent.dMz_dvx), 0.0, no_load_change),
        "v_y": ((tangent.dFL_dvy, tangent.dFT_dvy, tangent.dMz_dvy), 0.0, no_load_change),
        "omega_z": ((tangent.dFL_dwz, tangent.dFT_dwz, tangent.dMz_dwz), 0.0, no_load_change),
        "G": (forces_of_loads(d_total), 0.0, d_total),
        "M_pitch": (forces_of_loads(d_moment), 0.0, d_moment),
        "v_belt_cmd": (belt, 1.0, no_load_change) if belt_commanded else ((0.0, 0.0, 0.0), 0.0, no_load_change),
    }
    derivatives = {}
    for known, (forces, belt_change, load_change) in direct.items():
        dF_L, dF_T, dM_z, d_belt, d_unloaded = coupled_response(forces, belt, tension, gain, radius, impulse)
        wheel_loads = tuple(load_change[q] + d_unloaded * d_unloading[q] for q in range(n))
        derivatives[known] = InputDerivative(dF_L, dF_T, dM_z, belt_change + d_belt, wheel_loads)
    return derivatives

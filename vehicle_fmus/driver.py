"""The driver: an engine-torque controller holding the forward speed (docs/model.md section 8).

The speed family of the report (Fig. 6.3) holds the vehicle at 4, 5 or 6 m/s
while the inner drum is braked; without that feedback a constant engine torque
would bring every run to the same speed.  The controller is part of the
co-simulated system (a Driver FMU), not of the master.

A PI controller on the forward speed ``u`` with a feed-forward torque and
limits, with conditional integration (the integrator stops while the output is
saturated in the direction of the error, so it does not wind up)::

    e = v_ref - u
    M_engine = clamp(M_feedforward + K_p e + K_i I, M_min, M_max),   dI/dt = e

Gains for the reference vehicle: at the sprockets the engine torque gives a
tractive force ``U_t U_m M_engine / r = 40 M_engine`` (N per N m), so
``K_p = 300 N m s/m`` closes the speed loop with a time constant of about
``m / (40 K_p) = 1 s``; ``K_i = 150 N m/m`` removes the steady error within a
few seconds; the limits are the M113 engine's peak torque (about 670 N m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class DriverParameters:
    """Speed controller parameters (defaults: the reference vehicle, see the module docstring)."""

    v_ref: float = 4.0
    """Forward speed to hold [m/s]."""
    K_p: float = 300.0
    """Proportional gain [N m s/m]."""
    K_i: float = 150.0
    """Integral gain [N m/m]."""
    M_feedforward: float = 0.0
    """Torque at zero error [N m]."""
    M_min: float = -670.0
    """Smallest engine torque (engine braking) [N m]."""
    M_max: float = 670.0
    """Largest engine torque [N m]."""

    def problems(self) -> list[str]:
        """Every parameter out of its range, each named with its value (empty if valid)."""
        found = [f"parameter {name} = {getattr(self, name)!r} is out of range: need a finite number"
                 for name in self.__dataclass_fields__ if not math.isfinite(getattr(self, name))]
        for name in ("K_p", "K_i"):
            if getattr(self, name) < 0.0:
                found.append(f"parameter {name} = {getattr(self, name)!r} is out of range: need {name} >= 0")
        if not self.M_min < self.M_max:
            found.append(f"parameter M_max = {self.M_max!r} is out of range: need M_min < M_max "
                         f"(M_min = {self.M_min!r})")
        return found


def engine_torque(p: DriverParameters, speed: float, integral: float) -> float:
    """The controller output for the forward speed ``speed`` and integrator state ``integral``."""
    demand = p.M_feedforward + p.K_p * (p.v_ref - speed) + p.K_i * integral
    return min(max(demand, p.M_min), p.M_max)


def integrate(p: DriverParameters, speed: float, integral: float, step: float) -> float:
    """The integrator after one step with the speed held, stopped while the output is saturated."""
    error = p.v_ref - speed
    output = engine_torque(p, speed, integral)
    if (output >= p.M_max and error > 0.0) or (output <= p.M_min and error < 0.0):
        return integral
    return integral + step * error

"""The Chassis FMU: a thin FMI shell over :class:`vehicle_fmus.chassis.Chassis`.

One instance per vehicle.  It gives each track (suffix ``_left``, ``_right``)
its motion in the track frame (``v_x, v_y, omega_z``) and its normal load
(``G``, ``M_pitch``), and takes back the track's ground forces
(``F_L, F_T, M_z``) with their nine step derivatives (docs/coupling.md), which
its linearly implicit step uses so that the stiff ground contact is stable at
any communication step.  Equations, frames and signs: the module docstring of
:mod:`vehicle_fmus.chassis` (docs/model.md sections 2 and 6).

In Co-Simulation every output is a function of the states only (the
accelerations ``a_x, a_y`` and, with ``quasi_static = 1``, the loads are those
of the last step): no output that a track reads depends directly on an input,
so a Gauss-Seidel master reads the chassis first, and setting the forces
recomputes no output (``MODEL_EXCHANGE_FEEDTHROUGH``).  ``a_x, a_y`` are 0 before
the first step.  In Model Exchange the continuous states are X, Y, psi, u, v,
r, heave, roll, pitch (outputs) and the vertical rates ``heave_rate,
roll_rate, pitch_rate`` (locals), integrated by the host under the forces at
that instant (:meth:`vehicle_fmus.chassis.Chassis.rates`); ``a_x, a_y`` are
those of the forces set now, the only outputs that depend on inputs (the
forces), as ModelStructure declares; ``quasi_static = 1`` is refused there.  A step whose
implicit matrix is singular (track-force derivatives that cancel the body's
inertia) is refused with fmi2Error and the state kept.

Every parameter and input declares the range the model computes with (the
last columns of the tables below; ``min``/``max`` in the model description):
bounds no real vehicle leaves (up to 10 000 t, 1 km/s, forces of 1e9 N), an
input outside them is refused at fmi2SetReal, a parameter at
fmi2ExitInitializationMode, each with fmi2Error naming it and its value.
"""

from __future__ import annotations

import math
import operator

from fmu_kit.slave import FmuSlave
from fmu_kit.variables import (INPUT, INTEGER, OUTPUT, PARAMETER, ContinuousState, Variable, within,
                               with_continuous_states)
from pythonfmu import DefaultExperiment

from .chassis import QUASI_STATIC, SIDES, Chassis, ChassisParameters, ChassisState, TrackForces

_defaults = ChassisParameters()

LENGTH = (1e-3, 1e3)
"""Lengths h, B [m]."""
SPEED = 1e3
"""Speeds |u|, |v| [m/s]."""
POSITION = 1e8
"""|X|, |Y| [m]: beyond the Earth's circumference."""

PARAMETERS = (
    ("m", "Vehicle mass", "kg", (1.0, 1e7)),
    ("I_x", "Roll inertia about the CG", "kg.m2", (1e-2, 1e10)),
    ("I_y", "Pitch inertia about the CG", "kg.m2", (1e-2, 1e10)),
    ("I_z", "Yaw inertia about the CG", "kg.m2", (1e-2, 1e10)),
    ("h", "CG height above the ground", "m", LENGTH),
    ("B", "Tread: distance between the track centres", "m", LENGTH),
    ("x_t", "Track mid-points C ahead of the CG", "m", (-1e3, 1e3)),
    ("k_z", "Vertical suspension stiffness per track", "N/m", (1.0, 1e12)),
    ("c_z", "Vertical suspension damping per track", "N.s/m", (0.0, 1e10)),
    ("k_theta", "Pitch stiffness between track and chassis, per track", "N.m/rad", (1.0, 1e12)),
    ("c_theta", "Pitch damping between track and chassis, per track", "N.m.s/rad", (0.0, 1e10)),
    ("g", "Gravitational acceleration", "m/s2", (1e-2, 1e3)),
    ("slope_angle", "Inclination of the ground plane", "rad", (0.0, 1.5)),
    ("slope_direction", "Earth-frame direction of steepest descent, from X towards Y", "rad", (-1e3, 1e3)),
)
"""The Real parameters of :class:`ChassisParameters`: name, description, unit, declared range."""

START_STATE = (
    ("u_start", "u", "Forward speed at the start (body frame)", "m/s", SPEED),
    ("v_start", "v", "Lateral speed at the start, left positive (body frame)", "m/s", SPEED),
    ("r_start", "r", "Yaw rate at the start", "rad/s", 1e3),
    ("X_start", "X", "Earth-frame position X at the start", "m", POSITION),
    ("Y_start", "Y", "Earth-frame position Y at the start", "m", POSITION),
    ("psi_start", "psi", "Heading at the start, from X towards Y", "rad", 1e6),
)
"""Start-value parameter, the state it sets, description, unit, bound of its magnitude."""

FORCES = (("F_L", "Longitudinal ground force on the track at C, forward positive", "N", 1e9),
          ("F_T", "Transverse ground force on the track at C, left positive", "N", 1e9),
          ("M_z", "Yaw moment of the ground forces about C", "N.m", 1e10))
"""Per-track force inputs: name, description, unit, bound of the magnitude."""

STEP_DERIVATIVES = (
    ("F_L", "v_x", "N.s/m"), ("F_L", "v_y", "N.s/m"), ("F_L", "omega_z", "N.s/rad"),
    ("F_T", "v_x", "N.s/m"), ("F_T", "v_y", "N.s/m"), ("F_T", "omega_z", "N.s/rad"),
    ("M_z", "v_x", "N.s"), ("M_z", "v_y", "N.s"), ("M_z", "omega_z", "N.m.s/rad"),
)
"""The step derivatives, in the order of :class:`vehicle_fmus.chassis.TrackForces`."""

DERIVATIVE_BOUNDS = {"N.s/m": 1e12, "N.s/rad": 1e13, "N.s": 1e13, "N.m.s/rad": 1e14}
"""Bound of a step derivative's magnitude, by unit: a load of 1e9 N over a regularisation speed of
1e-3 m/s (the reference track's is 2e6 N s/m), times a lever of 10 m per rad or m."""

TRACK_OUTPUTS = (
    ("v_x", "Velocity of the track's C along the track (track frame)", "m/s"),
    ("v_y", "Velocity of the track's C across the track, left positive", "m/s"),
    ("omega_z", "Yaw rate of the track", "rad/s"),
    ("G", "Normal load on the track", "N"),
    ("M_pitch", "Pitch moment of the normal load about the track's C, positive nose down "
     "(x_G = M_pitch/G forward)", "N.m"),
)
"""Per-track outputs, in the order of :class:`vehicle_fmus.chassis.TrackInputs`."""

BODY_OUTPUTS = (
    ("X", "Earth-frame position of the CG in the ground plane", "m"),
    ("Y", "Earth-frame position of the CG in the ground plane", "m"),
    ("psi", "Heading, from X towards Y", "rad"),
    ("u", "Forward speed of the CG (body frame)", "m/s"),
    ("v", "Lateral speed of the CG, left positive (body frame)", "m/s"),
    ("r", "Yaw rate", "rad/s"),
    ("a_x", "Longitudinal acceleration of the last step, du/dt - v r (body frame)", "m/s2"),
    ("a_y", "Lateral acceleration of the last step, dv/dt + u r (body frame)", "m/s2"),
    ("speed", "Speed of the CG, sqrt(u^2 + v^2)", "m/s"),
    ("roll", "Roll angle about +x, left side up positive", "rad"),
    ("pitch", "Pitch angle about +y, nose down positive", "rad"),
    ("heave", "Vertical displacement of the CG from its static position, up positive", "m"),
)

ACCELERATION_INPUTS = tuple(f"{name}_{side}" for side in SIDES for name in ("F_L", "F_T", "M_z"))
"""What a_x and a_y depend on directly in Model Exchange: the ground forces set now."""

VARIABLES = (
    tuple(Variable(name, PARAMETER, text, unit, getattr(_defaults, name), minimum=low, maximum=high)
          for name, text, unit, (low, high) in PARAMETERS)
    + (Variable("quasi_static", PARAMETER, "0: heave, roll and pitch are states; 1: quasi-static load "
                "transfer from the ground forces of the last step", None, _defaults.quasi_static, INTEGER,
                minimum=0, maximum=QUASI_STATIC),)
    + tuple(Variable(name, PARAMETER, text, unit, **within(bound)) for name, _, text, unit, bound in START_STATE)
    + tuple(Variable(f"{name}_{side}", INPUT, f"{text} ({side} track)", unit, **within(bound))
            for side in SIDES for name, text, unit, bound in FORCES)
    + tuple(Variable(f"d{force}_d{velocity}_{side}", INPUT, f"Derivative of {force} with respect to "
                     f"{velocity} over one step ({side} track; docs/coupling.md)", unit,
                     **within(DERIVATIVE_BOUNDS[unit]))
            for side in SIDES for force, velocity, unit in STEP_DERIVATIVES)
    + tuple(Variable(f"{name}_{side}", OUTPUT, f"{text} ({side} track)", unit)
            for side in SIDES for name, text, unit in TRACK_OUTPUTS)
    + tuple(Variable(name, OUTPUT, text, unit, depends_on=ACCELERATION_INPUTS if name in ("a_x", "a_y") else ())
            for name, text, unit in BODY_OUTPUTS)
)

CONTINUOUS_STATES = tuple(ContinuousState(name, text, unit, nominal) for name, text, unit, nominal in (
    ("X", "", "m", 1.0), ("Y", "", "m", 1.0), ("psi", "", "rad", 1.0), ("u", "", "m/s", 1.0),
    ("v", "", "m/s", 1.0), ("r", "", "rad/s", 1.0), ("heave", "", "m", 0.01), ("roll", "", "rad", 0.01),
    ("pitch", "", "rad", 0.01),
    ("heave_rate", "Heave rate, a continuous state of Model Exchange", "m/s", 0.1),
    ("roll_rate", "Roll rate, a continuous state of Model Exchange", "rad/s", 0.1),
    ("pitch_rate", "Pitch rate, a continuous state of Model Exchange", "rad/s", 0.1)))
"""The states of Model Exchange: the first twelve fields of :class:`ChassisState`, in its order."""
VARIABLES = with_continuous_states(VARIABLES, CONTINUOUS_STATES)


class ChassisSlave(FmuSlave):
    """FMI shell of the chassis (see the module docstring)."""

    VARIABLES = VARIABLES
    STATE = ChassisState
    CONTINUOUS_STATES = CONTINUOUS_STATES
    MODEL_EXCHANGE_FEEDTHROUGH = frozenset({"a_x", "a_y"})  # those of the last step in Co-Simulation
    description = "Rigid-body chassis of a tracked vehicle on two track modules (Thuvesen 1997, Fig. 5.1)"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=1e-3)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        vr = self.vr
        names = TrackForces._fields
        self._track_forces = tuple(operator.itemgetter(*(vr[f"{name}_{side}"] for name in names)) for side in SIDES)

    def build_model(self):
        value = self.value
        parameters = ChassisParameters(**{name: value(name) for name, _, _, _ in PARAMETERS},
                                       quasi_static=value("quasi_static"))
        problems = parameters.problems()
        if self.model_exchange and parameters.quasi_static == QUASI_STATIC:
            problems.append(f"parameter quasi_static = {QUASI_STATIC} is for Co-Simulation only: its loads follow the "
                            "ground forces directly, an algebraic loop with the tracks in Model Exchange "
                            "(need quasi_static = 0)")
        if problems:
            return problems
        self.model = Chassis(parameters)
        return []

    def start_states(self):
        self.state = self.model.initial_state(**{state: self.value(name) for name, state, _, _, _ in START_STATE})

    def compute_outputs(self):
        s = self.state
        left, right = self.model.track_inputs(s)
        X, Y, psi, u, v, r, heave, roll, pitch, _, _, _, a_x, a_y = s  # (one unpacking: a field read is a call)
        if self.model_exchange:  # those of the forces now: du/dt - v r, dv/dt + u r
            rates = self.model.rates(s, self._forces())
            a_x, a_y = rates[3] - v * r, rates[4] + u * r
        return left + right + (X, Y, psi, u, v, r, a_x, a_y, math.hypot(u, v), roll, pitch, heave)

    def _forces(self) -> list[TrackForces]:
        values, (left, right) = self.values, self._track_forces
        return [tuple.__new__(TrackForces, left(values)), tuple.__new__(TrackForces, right(values))]  # (in C)

    def continuous_states(self):
        return self.state[:12]

    def state_with(self, states):
        s = self.state
        return ChassisState(*states, s.a_x, s.a_y)

    def state_derivatives(self, outputs):
        return self.model.rates(self.state, self._forces())

    def advance(self, step):
        self.state = self.model.step(self.state, self._forces(), step)

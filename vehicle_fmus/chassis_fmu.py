"""The Chassis FMU: a thin FMI shell over :class:`vehicle_fmus.chassis.Chassis`.

One instance per vehicle.  It gives each track (suffix ``_left``, ``_right``)
its motion in the track frame (``v_x, v_y, omega_z``) and its normal load
(``G``, ``M_pitch``), and takes back the track's ground forces
(``F_L, F_T, M_z``) with their nine step derivatives (docs/coupling.md), which
its linearly implicit step uses so that the stiff ground contact is stable at
any communication step.  Equations, frames and signs: the module docstring of
:mod:`vehicle_fmus.chassis` (DESIGN.md sections 2 and 6).

Every output is a function of the states only (the accelerations ``a_x, a_y``
and, with ``quasi_static = 1``, the loads are those of the last step): no
output depends directly on an input, so a Gauss-Seidel master reads the
chassis first.  ``a_x, a_y`` are 0 before the first step.  A step whose
implicit matrix is singular (track-force derivatives that cancel the body's
inertia) is refused with fmi2Error and the state kept.
"""

from __future__ import annotations

import math
import operator

from fmu_kit.slave import FmuSlave
from fmu_kit.variables import INPUT, INTEGER, OUTPUT, PARAMETER, Variable
from pythonfmu import DefaultExperiment

from .chassis import QUASI_STATIC, SIDES, Chassis, ChassisParameters, ChassisState, TrackForces

_defaults = ChassisParameters()

PARAMETERS = (
    ("m", "Vehicle mass", "kg"),
    ("I_x", "Roll inertia about the CG", "kg.m2"),
    ("I_y", "Pitch inertia about the CG", "kg.m2"),
    ("I_z", "Yaw inertia about the CG", "kg.m2"),
    ("h", "CG height above the ground", "m"),
    ("B", "Tread: distance between the track centres", "m"),
    ("x_t", "Track mid-points C ahead of the CG", "m"),
    ("k_z", "Vertical suspension stiffness per track", "N/m"),
    ("c_z", "Vertical suspension damping per track", "N.s/m"),
    ("k_theta", "Pitch stiffness between track and chassis, per track", "N.m/rad"),
    ("c_theta", "Pitch damping between track and chassis, per track", "N.m.s/rad"),
    ("g", "Gravitational acceleration", "m/s2"),
    ("slope_angle", "Inclination of the ground plane", "rad"),
    ("slope_direction", "Earth-frame direction of steepest descent, from X towards Y", "rad"),
)
"""The Real parameters of :class:`ChassisParameters`: name, description, unit."""

START_STATE = (
    ("u_start", "u", "Forward speed at the start (body frame)", "m/s"),
    ("v_start", "v", "Lateral speed at the start, left positive (body frame)", "m/s"),
    ("r_start", "r", "Yaw rate at the start", "rad/s"),
    ("X_start", "X", "Earth-frame position X at the start", "m"),
    ("Y_start", "Y", "Earth-frame position Y at the start", "m"),
    ("psi_start", "psi", "Heading at the start, from X towards Y", "rad"),
)
"""Start-value parameter, the state it sets, description, unit."""

FORCES = (("F_L", "Longitudinal ground force on the track at C, forward positive", "N"),
          ("F_T", "Transverse ground force on the track at C, left positive", "N"),
          ("M_z", "Yaw moment of the ground forces about C", "N.m"))

STEP_DERIVATIVES = (
    ("F_L", "v_x", "N.s/m"), ("F_L", "v_y", "N.s/m"), ("F_L", "omega_z", "N.s/rad"),
    ("F_T", "v_x", "N.s/m"), ("F_T", "v_y", "N.s/m"), ("F_T", "omega_z", "N.s/rad"),
    ("M_z", "v_x", "N.s"), ("M_z", "v_y", "N.s"), ("M_z", "omega_z", "N.m.s/rad"),
)
"""The step derivatives, in the order of :class:`vehicle_fmus.chassis.TrackForces`."""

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

VARIABLES = (
    tuple(Variable(name, PARAMETER, text, unit, getattr(_defaults, name)) for name, text, unit in PARAMETERS)
    + (Variable("quasi_static", PARAMETER, "0: heave, roll and pitch are states; 1: quasi-static load "
                "transfer from the ground forces of the last step", None, _defaults.quasi_static, INTEGER,
                minimum=0, maximum=QUASI_STATIC),)
    + tuple(Variable(name, PARAMETER, text, unit) for name, _, text, unit in START_STATE)
    + tuple(Variable(f"{name}_{side}", INPUT, f"{text} ({side} track)", unit)
            for side in SIDES for name, text, unit in FORCES)
    + tuple(Variable(f"d{force}_d{velocity}_{side}", INPUT, f"Derivative of {force} with respect to "
                     f"{velocity} over one step ({side} track; docs/coupling.md)", unit)
            for side in SIDES for force, velocity, unit in STEP_DERIVATIVES)
    + tuple(Variable(f"{name}_{side}", OUTPUT, f"{text} ({side} track)", unit)
            for side in SIDES for name, text, unit in TRACK_OUTPUTS)
    + tuple(Variable(name, OUTPUT, text, unit) for name, text, unit in BODY_OUTPUTS)
)


class ChassisSlave(FmuSlave):
    """FMI shell of the chassis (see the module docstring)."""

    VARIABLES = VARIABLES
    STATE = ChassisState
    description = "Rigid-body chassis of a tracked vehicle on two track modules (Thuvesen 1997, Fig. 5.1)"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=1e-3)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        vr = self.vr
        names = TrackForces._fields
        self._track_forces = tuple(operator.itemgetter(*(vr[f"{name}_{side}"] for name in names)) for side in SIDES)

    def build_model(self):
        value = self.value
        parameters = ChassisParameters(**{name: value(name) for name, _, _ in PARAMETERS},
                                       quasi_static=value("quasi_static"))
        problems = parameters.problems()
        if problems:
            return problems
        self.model = Chassis(parameters)
        return []

    def start_states(self):
        self.state = self.model.initial_state(**{state: self.value(name) for name, state, _, _ in START_STATE})

    def compute_outputs(self):
        s = self.state
        tracks = self.model.track_inputs(s)
        return (tracks[0] + tracks[1]
                + (s.X, s.Y, s.psi, s.u, s.v, s.r, s.a_x, s.a_y, math.hypot(s.u, s.v),
                   s.roll, s.pitch, s.heave))

    def advance(self, step):
        values = self.values
        forces = [TrackForces._make(inputs_of(values)) for inputs_of in self._track_forces]
        self.state = self.model.step(self.state, forces, step)

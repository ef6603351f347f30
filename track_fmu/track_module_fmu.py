"""The TrackModule FMU: a thin FMI shell over :class:`track_fmu.track.Track`.

One FMU, instantiated once per track.  Its interface mirrors the report's
ADAMS/DADS track module (section 3.1): the chassis gives the velocities of the
track mid-point C and the normal load with its pitch moment, the drive line
gives the sprocket torque (or the belt speed); the module returns the ground
forces at C and where the normal load sits.  Frames and signs: docs/model.md
section 2 (track frame at C, x forward, y left, z up).

Drive modes (parameter ``drive_mode``):

- 0, torque-driven (default): ``tau_drive`` drives the belt state
  ``omega_drive``, integrated implicitly (:mod:`track_fmu.drive`); the
  torque held over a step is ``tau_drive`` taken at the sprocket speeds the
  drive line steps with, with its slopes against them
  (``dtau_drive_domega_drive``, ``dtau_drive_domega_other``;
  ``omega_drive_ref``, ``omega_other_ref`` the speeds it was solved for,
  ``omega_drive_now``, ``omega_other_now`` those of this communication
  point: this track's and the other track's ``omega_drive`` as the master
  hands them on; :func:`track_fmu.drive.drive_torque`, docs/coupling.md),
  ``tau_drive`` itself with the default slopes 0 (the four speeds matter
  only with the slopes: wire all six or none);
- 1, velocity-driven: ``v_belt_cmd`` sets the belt speed.

In both, ``tau_reaction = F_L D_drive/2`` is the ground's torque on the
sprocket (eq. 3.17).  Beside the forces the FMU outputs their derivatives
over one step with respect to the velocities, and the sprocket speed's
response to the drive torque, for the stable coupling of docs/coupling.md.
``e_x, e_y`` (eqs. 3.5-3.6) are clamped to
+-1e6 m when omega_z = 0.  ``G <= 0`` means the track is off the ground and
all ground forces are zero.  Per-wheel loads are the outputs ``G_wheel[q]``
for q = 1..20 (front to rear); wheels beyond ``n`` report 0.

Model Exchange: the one continuous state is the sprocket speed
``omega_sprocket`` (a local variable), torque-driven
``J_drive d(omega_sprocket)/dt = tau_drive - F_L D_drive/2``, the dynamic form
of eq. 3.17; every output is a function of it and of the inputs at that
instant (the belt speed is ``omega_sprocket D_drive/2``, nothing is
integrated inside), and ``tau_drive`` is taken as it is set (the host's
solver couples the drive line: the slopes and the four speeds are not used).
Velocity-driven the belt follows ``v_belt_cmd`` and the state is unused
(its derivative 0).  The step derivatives are those of a step of
``jacobian_step``.  No event indicators.

fmi2GetDirectionalDerivative gives the partial derivatives of the outputs
with respect to the inputs at the communication point, the belt step and the
track tension included: analytic for the forces, the sprocket and belt speed,
the reaction torque and the wheel loads (:mod:`track_fmu.partials`, from the
force law's own tangent), central differences for the others
(:mod:`fmu_kit.jacobian`).

Every parameter and input declares the range the model computes with (the
constants below; ``min``/``max`` in the model description): an input outside
it is refused at fmi2SetReal, a parameter at fmi2ExitInitializationMode, each
with fmi2Error naming it and its value.
"""

from __future__ import annotations

import operator
from typing import NamedTuple

from fmu_kit.slave import FmuSlave
from fmu_kit.variables import (INPUT, INTEGER, OUTPUT, PARAMETER, ContinuousState, Variable, within,
                               with_continuous_states)
from pythonfmu import DefaultExperiment

from .drive import drive_torque, step_derivatives, step_torque_driven
from .partials import KNOWNS, input_derivatives
from .track import DRIVE_TORQUE, DRIVE_VELOCITY, Track, TrackParameters

MAX_WHEELS = 20
"""Largest n the FMU accepts: the number of G_wheel[q] outputs."""

DEFAULT_STEP = 1e-3
"""[s] The DefaultExperiment's step, and the start value of jacobian_step that goes with it."""

_defaults = TrackParameters()
_HALF_REFERENCE_WEIGHT = 12000.0 * 9.81 / 2.0  # N: one track of the reference vehicle at rest
_NOMINAL_PITCH_MOMENT = 0.1 * _HALF_REFERENCE_WEIGHT  # N m: that load 0.1 m off C (the nominal of M_pitch)

# Declared ranges (fmu_kit.variables.Variable): bounds a real track never leaves, orders of magnitude
# beyond the reference vehicle (2.67 m, 0.6 m sprocket, 50 kg m^2, 59 kN, 4 m/s).
LENGTH = (1e-3, 1e3)
"""Lengths L and D_drive [m]."""
SPEED = 1e3
"""Speeds |v| [m/s] (Mach 3)."""
YAW_RATE = 1e3
"""|omega_z| [rad/s]."""
LOAD = 1e9
"""|G| [N]: the weight of 100 000 t."""
MOMENT = 1e10
"""|M_pitch| [N m]: the largest load with a lever of 10 m."""
TORQUE = 1e9
"""|tau_drive| [N m]."""
TORQUE_SLOPE = 1e15
"""|dtau_drive_domega_drive|, |dtau_drive_domega_other| [N m s/rad]: a shaft of 1e12 N m/rad over 1000 s."""
SPROCKET_SPEED = SPEED / (0.5 * LENGTH[0])
"""|omega_drive_ref|, |omega_drive_now| ... [rad/s]: the largest belt speed on the smallest sprocket."""

# Which inputs each output depends on directly, for some parameters (the ModelStructure: exactly where
# fmi2GetDirectionalDerivative may be non-zero).  Torque-driven, the belt speed ends a step solved with the
# load set now, so the belt speed and all that depends on it depend on the load too; velocity-driven, on
# v_belt_cmd.  The load centre is M_pitch/G (the loads keep resultant and moment), the spin pole's
# e_x = -v_y/omega_z has no belt speed in it, and the sprocket's step response is 0 velocity-driven.
_LOAD_AND_MOTION = ("v_x", "v_y", "omega_z", "G", "M_pitch", "v_belt_cmd")
_TORQUE_DRIVEN = ("v_x", "v_y", "omega_z", "G", "M_pitch")
_LOAD = ("G", "M_pitch")
_YAW = ("v_y", "omega_z")

STEP_DERIVATIVES = (
    ("F_L", "v_x", "N.s/m"), ("F_L", "v_y", "N.s/m"), ("F_L", "omega_z", "N.s/rad"),
    ("F_T", "v_x", "N.s/m"), ("F_T", "v_y", "N.s/m"), ("F_T", "omega_z", "N.s/rad"),
    ("M_z", "v_x", "N.s"), ("M_z", "v_y", "N.s"), ("M_z", "omega_z", "N.m.s/rad"),
)
"""The step derivatives, in the order of :class:`track_fmu.friction.ForceJacobian`."""

UNCOUPLED = {("F_L", "v_y"), ("F_L", "omega_z"), ("F_T", "v_x"), ("M_z", "v_x")}
"""The step derivatives that are 0 whatever the inputs: the damper form of the friction couples no
longitudinal with lateral motion (:func:`track_fmu.friction.damping_matrix`), and the belt responds to
the longitudinal force only (:func:`track_fmu.drive.step_derivatives`).  They declare the dependencies
of the other step derivatives all the same, the only declared dependencies whose partial derivative is
always 0: a Gauss-Seidel master then reads a track's coupling outputs together, once per step (with no
dependencies they would sort before the forces, and each track would be read twice)."""

VARIABLES = (
    # parameters
    Variable("L", PARAMETER, "Ground contact length", "m", _defaults.L, minimum=LENGTH[0], maximum=LENGTH[1]),
    Variable("n", PARAMETER, "Number of road wheels (contact points)", None, _defaults.n, INTEGER,
             minimum=2, maximum=MAX_WHEELS),
    Variable("mu_L", PARAMETER, "Friction coefficient along the track", "1", _defaults.mu_L, minimum=0.0,
             maximum=100.0),
    Variable("mu_T", PARAMETER, "Friction coefficient across the track", "1", _defaults.mu_T, minimum=0.0,
             maximum=100.0),
    Variable("v_s", PARAMETER, "Friction regularisation speed (report Fig. 4.1)", "m/s", _defaults.v_s,
             minimum=1e-6, maximum=SPEED),
    Variable("D_drive", PARAMETER, "Virtual drive wheel diameter, link height included", "m",
             _defaults.D_drive, minimum=LENGTH[0], maximum=LENGTH[1]),
    Variable("alpha", PARAMETER, "Angle between ground and free track span at the ends (eq. 3.2); "
             "0 switches the tension unloading off", "rad", _defaults.alpha, minimum=0.0, maximum=1.5),
    Variable("J_drive", PARAMETER, "Inertia of sprocket and track belt about the sprocket axis",
             "kg.m2", _defaults.J_drive, minimum=1e-3, maximum=1e6),
    Variable("drive_mode", PARAMETER, "0: torque-driven (tau_drive input), 1: velocity-driven "
             "(v_belt_cmd input)", None, DRIVE_TORQUE, INTEGER, minimum=0, maximum=1),
    Variable("v_belt_start", PARAMETER, "Belt speed at the start (torque-driven mode)", "m/s", 0.0,
             **within(SPEED)),
    Variable("jacobian_step", PARAMETER, "Step for the step derivatives until the first doStep (then "
             "each doStep's size is used); see docs/coupling.md", "s", DEFAULT_STEP, minimum=1e-9, maximum=1e3),
    # inputs
    Variable("v_x", INPUT, "Velocity of track mid-point C along the track (track frame)", "m/s",
             **within(SPEED)),
    Variable("v_y", INPUT, "Velocity of track mid-point C across the track, left positive", "m/s",
             **within(SPEED)),
    Variable("omega_z", INPUT, "Yaw rate of the track", "rad/s", **within(YAW_RATE)),
    Variable("G", INPUT, "Total normal load on the track (<= 0: off the ground)", "N",
             _HALF_REFERENCE_WEIGHT, **within(LOAD), nominal=_HALF_REFERENCE_WEIGHT),
    Variable("M_pitch", INPUT, "Pitch moment of the normal load about C, positive nose down "
             "(x_G = M_pitch/G forward)", "N.m", **within(MOMENT), nominal=_NOMINAL_PITCH_MOMENT),
    Variable("tau_drive", INPUT, "Drive torque on the sprocket (torque-driven mode)", "N.m",
             **within(TORQUE)),
    Variable("dtau_drive_domega_drive", INPUT, "Slope of tau_drive against this sprocket's speed it was "
             "solved for (0: tau_drive held; docs/coupling.md)", "N.m.s/rad", **within(TORQUE_SLOPE)),
    Variable("dtau_drive_domega_other", INPUT, "Slope of tau_drive against the other sprocket's speed it was "
             "solved for (the other track of the differential)", "N.m.s/rad", **within(TORQUE_SLOPE)),
    Variable("omega_drive_ref", INPUT, "This sprocket's speed tau_drive was solved for", "rad/s",
             **within(SPROCKET_SPEED)),
    Variable("omega_other_ref", INPUT, "The other sprocket's speed tau_drive was solved for", "rad/s",
             **within(SPROCKET_SPEED)),
    Variable("omega_drive_now", INPUT, "This sprocket's speed at this communication point as the drive line "
             "gets it (this track's omega_drive, connected back)", "rad/s", **within(SPROCKET_SPEED)),
    Variable("omega_other_now", INPUT, "The other sprocket's speed at this communication point (the other "
             "track's omega_drive)", "rad/s", **within(SPROCKET_SPEED)),
    Variable("v_belt_cmd", INPUT, "Prescribed belt speed (velocity-driven mode)", "m/s",
             **within(SPEED)),
    # outputs
    Variable("F_L", OUTPUT, "Longitudinal ground force on the track at C, forward positive", "N",
             depends_on=_LOAD_AND_MOTION),
    Variable("F_T", OUTPUT, "Transverse ground force on the track at C, left positive", "N",
             depends_on=_LOAD_AND_MOTION),
    Variable("M_z", OUTPUT, "Yaw moment of the ground forces about C", "N.m", depends_on=_LOAD_AND_MOTION),
    Variable("x_G", OUTPUT, "Where the normal load acts, forward of C", "m", depends_on=_LOAD),
    Variable("C_G", OUTPUT, "Non-dimensional load centre 1 - 2 x_G/L (1: centred)", "1", depends_on=_LOAD),
    Variable("omega_drive", OUTPUT, "Sprocket angular speed", "rad/s", depends_on=_LOAD_AND_MOTION),
    Variable("v_belt", OUTPUT, "Belt (pad) speed relative to the track assembly, forward driving "
             "positive", "m/s", depends_on=_LOAD_AND_MOTION),
    Variable("tau_reaction", OUTPUT, "Ground reaction torque on the sprocket, F_L D_drive/2", "N.m",
             depends_on=_LOAD_AND_MOTION),
    Variable("e_x", OUTPUT, "Spin pole along the track (eq. 3.5; +-1e6 m when omega_z = 0)", "m",
             depends_on=_YAW),
    Variable("e_y", OUTPUT, "Spin pole across the track (eq. 3.6; +-1e6 m when omega_z = 0)", "m",
             depends_on=_LOAD_AND_MOTION),
) + tuple(
    Variable(f"d{force}_d{velocity}", OUTPUT, f"Derivative of {force} with respect to {velocity} over one "
             "step, belt response included (docs/coupling.md)", unit, depends_on=_LOAD_AND_MOTION)
    for force, velocity, unit in STEP_DERIVATIVES
) + (
    Variable("domega_drive_dtau_drive", OUTPUT, "Response of the sprocket speed at the end of a step to "
             "the drive torque (0 velocity-driven; docs/coupling.md)", "rad/(N.m.s)",
             depends_on=_TORQUE_DRIVEN),
) + tuple(
    Variable(f"G_wheel[{q}]", OUTPUT, f"Normal load under road wheel {q} (1: front); 0 beyond n", "N",
             depends_on=_LOAD_AND_MOTION)
    for q in range(1, MAX_WHEELS + 1)
) + (
    # the Integer output last: the Real outputs are consecutive, read as one slice
    Variable("n_contact", OUTPUT, "Road wheels in contact (carrying load)", None, 0, INTEGER,
             depends_on=_LOAD_AND_MOTION),
)


CONTINUOUS_STATES = (
    ContinuousState("omega_sprocket", "Sprocket speed, the continuous state of Model Exchange (torque-driven; "
                    "velocity-driven unused)", "rad/s", nominal=10.0),
)
VARIABLES = with_continuous_states(VARIABLES, CONTINUOUS_STATES)


class BeltStep(NamedTuple):
    """The internal states: the belt's step from the last communication point (torque-driven)."""

    omega_step_start: float = 0.0
    """Sprocket speed at the last communication point [rad/s]; in Model Exchange the sprocket speed now."""
    tau_held: float = 0.0
    """Drive torque held over the step since then [N m]."""
    derivative_step: float = 0.0
    """Length of that step, or jacobian_step before the first doStep [s]."""
    stepped: int = 0
    """1 once a doStep was taken (before it, the belt speed is the start value)."""


class TrackModuleSlave(FmuSlave):
    """FMI shell of the track module (see the module docstring)."""

    VARIABLES = VARIABLES
    STATE = BeltStep
    CONTINUOUS_STATES = CONTINUOUS_STATES
    description = "Track module for tracked-vehicle steering on hard ground (Thuvesen 1997)"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=DEFAULT_STEP)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        vr = self.vr
        self._inputs = tuple(vr[name] for name in ("v_x", "v_y", "omega_z", "G", "M_pitch"))
        self._input_values = operator.itemgetter(*self._inputs)  # (the values of the inputs in one C call)
        self._drive = operator.itemgetter(*(vr[name] for name in ("tau_drive", "dtau_drive_domega_drive",
                                                                  "dtau_drive_domega_other", "omega_drive_now",
                                                                  "omega_drive_ref", "omega_other_now",
                                                                  "omega_other_ref")))
        self._v_belt_cmd = vr["v_belt_cmd"]
        self._tau_drive = vr["tau_drive"]
        self._omega_drive = vr["omega_drive"]
        self._F_L = self._output_position[vr["F_L"]]

    def build_model(self):
        value = self.value
        parameters = TrackParameters(
            L=value("L"), n=value("n"), mu_L=value("mu_L"), mu_T=value("mu_T"), v_s=value("v_s"),
            alpha=value("alpha"), D_drive=value("D_drive"), J_drive=value("J_drive"),
        )
        problems = parameters.problems(value("drive_mode"))  # (the declared ranges are checked before)
        if problems:
            return problems
        self.model = Track(parameters)
        self.drive_mode = value("drive_mode")
        self.radius = 0.5 * parameters.D_drive
        self._no_wheels = (0.0,) * (MAX_WHEELS - parameters.n)  # the loads of the wheels beyond n
        # what every step reads, bound once (an attribute of a compiled object is boxed at each read)
        self._torque_driven = self.drive_mode == DRIVE_TORQUE
        self._J_drive, self._sin_alpha = parameters.J_drive, self.model.sin_alpha
        return []

    def start_states(self):
        self.state = BeltStep(self.value("v_belt_start") / self.radius, 0.0, self.value("jacobian_step"), 0)

    def _belt_speed(self, v_x, v_y, omega_z, load, pitch_moment) -> tuple[float, float]:
        """Belt speed at this communication point, for the inputs set now, and the end unloading it implies.

        Torque-driven, it ends the backward-Euler step from the last
        communication point with the drive torque held over that step and the
        velocities and load set now (the end of the step): the belt is implicit
        in the chassis motion, as the chassis's step assumes (docs/coupling.md).
        The belt equation then gives F_L, hence the tension unloading
        ``|F_L| sin(alpha)`` (eq. 3.2) that starts the force law's tension
        iteration (0 where it is not known).
        """
        if not self._torque_driven:
            return self.values[self._v_belt_cmd], 0.0
        omega_start, tau_held, step, stepped = self.state  # (one unpacking: a field read is a Python call)
        radius = self.radius
        if not stepped:
            return omega_start * radius, 0.0
        omega = step_torque_driven(self.model, v_x, v_y, omega_z, load, pitch_moment, omega_start, tau_held, step)
        force = (tau_held - self._J_drive * (omega - omega_start) / step) / radius
        return omega * radius, abs(force) * self._sin_alpha

    def compute_outputs(self):
        v_x, v_y, omega_z, load, pitch_moment = self._input_values(self.values)
        model, radius = self.model, self.radius
        v_belt, unloading = self._belt_speed(v_x, v_y, omega_z, load, pitch_moment)
        F_L, F_T, M_z, wheel_loads, x_G, C_G, e_x, e_y, n_contact, _ = model.respond(
            v_x, v_y, omega_z, load, pitch_moment, v_belt, unloading)._values()  # (read from Python in one call)
        derivatives, sprocket_admittance = step_derivatives(model, wheel_loads, v_x, v_y, omega_z, v_belt,
                                                            self.state.derivative_step, self._torque_driven)
        return [F_L, F_T, M_z, x_G, C_G, v_belt / radius, v_belt, F_L * radius, e_x, e_y,
                *derivatives, sprocket_admittance, *wheel_loads, *self._no_wheels, n_contact]

    def analytic_derivatives(self):
        """Forces, sprocket and belt speed, reaction torque and wheel loads (:mod:`track_fmu.partials`).

        The others (x_G, C_G, e_x, e_y, the step derivatives and
        domega_drive_dtau_drive) are central differences.  In Model Exchange
        also those with respect to the state ``omega_sprocket`` (the belt-speed
        column of the force law, times D_drive/2) and those of its derivative
        ``(tau_drive - F_L D_drive/2)/J_drive``.
        """
        current, s, p = self.current, self.state, self.model.parameters
        v_x, v_y, omega_z = (self.values[i] for i in self._inputs[:3])
        loads = [current(f"G_wheel[{q}]") for q in range(1, p.n + 1)]
        impulse = s.derivative_step / p.J_drive if self.drive_mode == DRIVE_TORQUE and s.stepped else 0.0
        columns = input_derivatives(self.model, loads, v_x, v_y, omega_z, current("v_belt"), current("F_L"),
                                    impulse, self.drive_mode == DRIVE_VELOCITY)
        derivatives = {}
        for known in KNOWNS:
            d = columns[known]
            derivatives.update({("F_L", known): d.F_L, ("F_T", known): d.F_T, ("M_z", known): d.M_z,
                                ("v_belt", known): d.v_belt, ("omega_drive", known): d.v_belt / self.radius,
                                ("tau_reaction", known): d.F_L * self.radius})
            derivatives.update({(f"G_wheel[{q}]", known): d.wheel_loads[q - 1] for q in range(1, p.n + 1)})
        if self.model_exchange:
            derivatives.update(self._state_partials(columns, loads, v_x, v_y, omega_z))
        return derivatives

    def _state_partials(self, columns, loads, v_x, v_y, omega_z) -> dict:
        """The partials of Model Exchange with respect to omega_sprocket, and those of its derivative."""
        state, rate, r, p = "omega_sprocket", "der(omega_sprocket)", self.radius, self.model.parameters
        names = ("F_L", "F_T", "M_z", "omega_drive", "v_belt", "tau_reaction") + tuple(
            f"G_wheel[{q}]" for q in range(1, p.n + 1))
        if self.drive_mode == DRIVE_VELOCITY:  # the state is unused: nothing depends on it, its rate is 0
            return {**{(name, state): 0.0 for name in names + (rate,)},
                    **{(rate, known): 0.0 for known in KNOWNS + ("tau_drive",)}}
        belt = input_derivatives(self.model, loads, v_x, v_y, omega_z, self.current("v_belt"), self.current("F_L"),
                                 0.0, True)["v_belt_cmd"]  # d/d(v_belt), v_belt = r omega
        partials = {("F_L", state): belt.F_L * r, ("F_T", state): belt.F_T * r, ("M_z", state): belt.M_z * r,
                    ("omega_drive", state): 1.0, ("v_belt", state): r, ("tau_reaction", state): belt.F_L * r * r,
                    (rate, state): -belt.F_L * r * r / p.J_drive, (rate, "tau_drive"): 1.0 / p.J_drive}
        partials.update({(f"G_wheel[{q}]", state): belt.wheel_loads[q - 1] * r for q in range(1, p.n + 1)})
        partials.update({(rate, known): -columns[known].F_L * r / p.J_drive for known in KNOWNS})
        return partials

    def continuous_states(self):
        """The sprocket speed (in Co-Simulation: at this communication point)."""
        return (self.state.omega_step_start if self.model_exchange else self.current("omega_drive"),)

    def state_with(self, states):
        return self.state._replace(omega_step_start=states[0])

    def state_derivatives(self, outputs):
        """``(tau_drive - F_L D_drive/2) / J_drive`` torque-driven (eq. 3.17 dynamic), 0 velocity-driven."""
        if self.drive_mode == DRIVE_VELOCITY:
            return (0.0,)
        return ((self.values[self._tau_drive] - outputs[self._F_L] * self.radius) / self.model.parameters.J_drive,)

    def advance(self, step):
        """Start a new step: the belt speed now is its start, the drive torque at the drive line's speeds is held."""
        values = self.values  # the outputs are those of the inputs set now (do_step refreshed them)
        self.state = tuple.__new__(BeltStep, (values[self._omega_drive], drive_torque(*self._drive(values)), step, 1))

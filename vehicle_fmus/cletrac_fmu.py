"""The CletracTransmission FMU: a thin FMI shell over :mod:`vehicle_fmus.cletrac`.

The transmission of the vehicle (docs/model.md section 7, report Appendix A): the
engine torque ``M_engine`` drives the carrier, the steering brakes of capacity
``M_brake_left/right`` act on the drums, and a drive-shaft spring-damper per
side connects the output shaft (through the final drive) with the sprocket of
a TrackModule instance: sprocket speed ``omega_drive_*`` in, sprocket torque
``tau_drive_*`` out.  Internal states: carrier speed, steering coordinate
``delta = omega_bL - omega_c`` and the two shaft twists, integrated by
backward Euler over each communication step (:func:`vehicle_fmus.cletrac.step`).
The start is straight running at ``omega_carrier_start`` (``delta = 0``) with
untwisted shafts: for a vehicle starting at speed u0 set
``omega_carrier_start = u0 U_t / r`` (``r = D_drive/2`` of the tracks; 53.3 rad/s
for 4 m/s) and the tracks' ``v_belt_start = u0``; with no engine and brake
torque that is a stationary state on hard ground.

The drive-shaft coupling (docs/coupling.md, :mod:`vehicle_fmus.cletrac`):
``tau_drive_*`` is the shaft torque at the END of the coming step, solved at
the communication point with the inputs just set and the size of the last
doStep, so that the torque the track holds over the step is the one the
transmission's implicit step uses; before the first doStep it is the
spring-damper torque of the start state.  This makes the spring-sprocket loop
stable at every step in a master that sets the sprocket speeds before it
reads the torque.  With the torques come their slopes against the two
sprocket speeds they were solved with, ``dtau_drive_domega_drive_*`` (own
sprocket) and ``dtau_drive_domega_other_*`` (the other one, through the
differential), and those speeds, ``omega_drive_ref_*``: a track takes its
torque again at the sprocket speeds it has when it starts the step, which
adds nothing in a master that sets the speeds before it reads the torques
and corrects the one-step-old speeds of a master that reads every output
before it sets any input (Jacobi; docs/coupling.md).  All of them depend
directly on every input: a master must set all inputs
(``domega_drive_dtau_drive_*``, ``M_engine`` and the brakes too) before
reading them, as the declared dependencies tell a sorting master.  At a
change of the step size they were computed for the previous size (first
order, like the coupling itself).

Model Exchange: the continuous states are ``omega_carrier`` (an output),
``delta``, ``twist_left`` and ``twist_right`` (locals), integrated by the
host (:func:`vehicle_fmus.cletrac.rates`); ``tau_drive_*`` is the shaft
spring-damper torque at that instant, with its slope ``-c_shaft`` against
the own sprocket and 0 against the other.  Each brake drum is in one of three
modes (slipping backward, held, slipping forward), switched at state events:
four event indicators, two per drum (:func:`vehicle_fmus.cletrac.brake_mode_indicators`).

Signs: ``tau_drive_*`` is the torque on the sprocket, positive driving
forward; ``M_brake_torque_*`` is the brake torque acting, the report's
``M_b = -M_5`` (eq. A.27), positive when it retards a drum turning forward,
never above the capacity; ``omega_shaft_*`` are the output shafts omega_2,
omega_4 before the final drive (the sprocket side turns at ``omega_shaft/U_t``).
Every parameter and input declares the range the model computes with
(``min``/``max`` in the model description): an input outside it is refused at
fmi2SetReal with an error naming the input and the value (the old value
stays), a parameter at fmi2ExitInitializationMode.  The brake capacities and
the step responses ``domega_drive_dtau_drive_*`` are bounded below by 0: a
negative capacity would make the brake a motor, a negative response a
negative inertia.
"""

from __future__ import annotations

import operator

from fmu_kit.slave import FmuSlave
from fmu_kit.variables import (INPUT, OUTPUT, PARAMETER, ContinuousState, Variable, within,
                               with_continuous_states)
from pythonfmu import DefaultExperiment

from .cletrac import (CletracParameters, DriveLine, Inputs, advance, brake_mode, brake_mode_indicators, brake_torque,
                      coupled_step, coupling, piece_brake_torque, rates, speed_values, start)

_defaults = CletracParameters()

INPUT_NAMES = Inputs._fields

TORQUE = 1e9
"""Bound of the engine torque and the brake capacities [N m] (the reference engine gives 670 N m)."""
SPROCKET_SPEED = 1e5
"""Bound of the sprocket speeds [rad/s]: 1 km/s on a sprocket of 2 cm radius."""
RATIO = (1e-2, 1e3)
"""Gear ratios U_t, U_m."""
INERTIA = (1e-4, 1e6)
"""Inertias J_c, J_b [kg m^2]."""
ADMITTANCE = 1e-5
"""Nominal sprocket step response [rad/(N m s)]: the reference track's at 10 ms steps, gripping (2e-4 free)."""

VARIABLES = (
    # parameters
    Variable("U_p", PARAMETER, "Basic speed ratio of the planetary gear (eq. A.18; 0 < U_p < 1)", "1",
             _defaults.U_p, minimum=1e-3, maximum=0.999),
    Variable("U_t", PARAMETER, "Final drive ratio, output shaft speed over sprocket speed (eq. A.30)", "1",
             _defaults.U_t, minimum=RATIO[0], maximum=RATIO[1]),
    Variable("U_m", PARAMETER, "Engine-side ratio, engine speed over carrier speed (eq. A.27)", "1",
             _defaults.U_m, minimum=RATIO[0], maximum=RATIO[1]),
    Variable("J_c", PARAMETER, "Engine and transmission inertia reduced to the carrier (eq. A.25; tracks "
             "and vehicle excluded)", "kg.m2", _defaults.J_c,
             minimum=INERTIA[0], maximum=INERTIA[1]),
    Variable("J_b", PARAMETER, "Transmission inertia reduced to the brake shaft (eq. A.26)", "kg.m2",
             _defaults.J_b, minimum=INERTIA[0], maximum=INERTIA[1]),
    Variable("omega_brake_s", PARAMETER, "Brake regularisation speed", "rad/s", _defaults.omega_brake_s,
             minimum=1e-6, maximum=1e3),
    Variable("K_shaft", PARAMETER, "Drive-shaft torsional stiffness at the sprocket", "N.m/rad",
             _defaults.K_shaft, minimum=1.0, maximum=1e12),
    Variable("c_shaft", PARAMETER, "Drive-shaft torsional damping at the sprocket", "N.m.s/rad",
             _defaults.c_shaft, minimum=0.0, maximum=1e10),
    Variable("omega_carrier_start", PARAMETER, "Carrier speed at the start, straight running (u0 U_t / r "
             "for a vehicle at speed u0)", "rad/s", 0.0,
             **within(SPROCKET_SPEED * RATIO[1])),
    # inputs
    Variable("M_engine", INPUT, "Engine torque (carrier torque U_m M_engine)", "N.m", **within(TORQUE)),
    Variable("M_brake_left", INPUT, "Capacity of the left steering brake (>= 0)", "N.m", minimum=0.0,
             maximum=TORQUE),
    Variable("M_brake_right", INPUT, "Capacity of the right steering brake (>= 0)", "N.m", minimum=0.0,
             maximum=TORQUE),
    Variable("omega_drive_left", INPUT, "Speed of the left sprocket (left track's omega_drive)", "rad/s",
             **within(SPROCKET_SPEED)),
    Variable("omega_drive_right", INPUT, "Speed of the right sprocket (right track's omega_drive)", "rad/s",
             **within(SPROCKET_SPEED)),
    Variable("domega_drive_dtau_drive_left", INPUT, "Step response of the left sprocket speed to its torque "
             "(left track's domega_drive_dtau_drive, >= 0)", "rad/(N.m.s)", minimum=0.0, maximum=1e6,
             nominal=ADMITTANCE),
    Variable("domega_drive_dtau_drive_right", INPUT, "Step response of the right sprocket speed to its "
             "torque (right track's domega_drive_dtau_drive, >= 0)", "rad/(N.m.s)", minimum=0.0, maximum=1e6,
             nominal=ADMITTANCE),
    # outputs
    Variable("tau_drive_left", OUTPUT, "Drive-shaft torque on the left sprocket over the coming step (its "
             "value at the step end, backward Euler)", "N.m", depends_on=INPUT_NAMES),
    Variable("tau_drive_right", OUTPUT, "Drive-shaft torque on the right sprocket over the coming step (its "
             "value at the step end, backward Euler)", "N.m", depends_on=INPUT_NAMES),
) + tuple(
    Variable(f"dtau_drive_domega_drive_{side}", OUTPUT, f"Slope of tau_drive_{side} against the {side} "
             f"sprocket speed it was solved with (omega_drive_ref_{side})", "N.m.s/rad", depends_on=INPUT_NAMES)
    for side in ("left", "right")
) + tuple(
    Variable(f"dtau_drive_domega_other_{side}", OUTPUT, f"Slope of tau_drive_{side} against the {other} "
             f"sprocket speed it was solved with (omega_drive_ref_{other})", "N.m.s/rad", depends_on=INPUT_NAMES)
    for side, other in (("left", "right"), ("right", "left"))
) + tuple(
    Variable(f"omega_drive_ref_{side}", OUTPUT, f"The {side} sprocket speed the torques were solved with "
             f"(the input omega_drive_{side})", "rad/s", depends_on=(f"omega_drive_{side}",))
    for side in ("left", "right")
) + (
    Variable("omega_carrier", OUTPUT, "Carrier speed omega_c", "rad/s"),
    Variable("omega_brake_left", OUTPUT, "Left brake drum speed omega_5", "rad/s"),
    Variable("omega_brake_right", OUTPUT, "Right brake drum speed omega_6", "rad/s"),
    Variable("omega_shaft_left", OUTPUT, "Left output shaft speed omega_2 (sprocket side: omega_2/U_t)",
             "rad/s"),
    Variable("omega_shaft_right", OUTPUT, "Right output shaft speed omega_4 (sprocket side: omega_4/U_t)",
             "rad/s"),
    Variable("M_brake_torque_left", OUTPUT, "Left brake torque acting, M_b = -M_5 (positive retarding a "
             "drum turning forward)", "N.m", depends_on=("M_brake_left",)),
    Variable("M_brake_torque_right", OUTPUT, "Right brake torque acting, -M_6 (positive retarding a drum "
             "turning forward)", "N.m", depends_on=("M_brake_right",)),
)


CONTINUOUS_STATES = (
    ContinuousState("omega_carrier", "", "rad/s", nominal=50.0),
    ContinuousState("delta", "Steering coordinate omega_bL - omega_c, a continuous state of Model Exchange",
                    "rad/s", nominal=10.0),
    ContinuousState("twist_left", "Left drive-shaft twist at the sprocket, a continuous state of Model Exchange",
                    "rad", nominal=0.01),
    ContinuousState("twist_right", "Right drive-shaft twist at the sprocket, a continuous state of Model "
                    "Exchange", "rad", nominal=0.01),
)
"""The states of Model Exchange: the first four fields of :class:`vehicle_fmus.cletrac.DriveLine`."""
VARIABLES = with_continuous_states(VARIABLES, CONTINUOUS_STATES)


class CletracTransmissionSlave(FmuSlave):
    """FMI shell of the Cletrac transmission (see the module docstring)."""

    VARIABLES = VARIABLES
    STATE = DriveLine
    CONTINUOUS_STATES = CONTINUOUS_STATES
    EVENT_INDICATORS = 4
    description = ("Cletrac controlled differential with steering brakes and drive shafts "
                   "(Thuvesen 1997, Appendix A)")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=1e-3)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._solved = (None, None, None)  # (state, inputs, coupled_step) of the last communication point
        self._inputs = operator.itemgetter(*(self.vr[name] for name in INPUT_NAMES))

    def _input_values(self) -> Inputs:
        return tuple.__new__(Inputs, self._inputs(self.values))  # (in C, not through the interpreted _make)

    def build_model(self):
        value = self.value
        parameters = CletracParameters(
            U_p=value("U_p"), U_t=value("U_t"), U_m=value("U_m"), J_c=value("J_c"), J_b=value("J_b"),
            omega_brake_s=value("omega_brake_s"), K_shaft=value("K_shaft"), c_shaft=value("c_shaft"),
        )
        problems = parameters.problems()
        if not problems:
            self.model = parameters
            self._U_p, self._omega_s = parameters.U_p, parameters.omega_brake_s  # (read at every step)
        return problems

    def start_states(self):
        self.state = start(self.value("omega_carrier_start"))

    def compute_outputs(self):
        p, u, s = self.model, self._input_values(), self.state
        omega_c = s.omega_c
        now = speed_values(self._U_p, omega_c, s.delta)  # (a plain tuple, in the order of cletrac.Speeds)
        solved = coupled_step(p, s, u)
        self._solved = (s, u, solved)
        handed = coupling(p, s, u, solved)
        M_brake_left, M_brake_right = u[1:3]
        if self.model_exchange:
            pieces = self._pieces()
            brakes = (-piece_brake_torque(M_brake_left, self._omega_s, pieces[0], now[0]),
                      -piece_brake_torque(M_brake_right, self._omega_s, pieces[1], now[1]))
        else:
            brakes = (-brake_torque(M_brake_left, now[0], self._omega_s),
                      -brake_torque(M_brake_right, now[1], self._omega_s))
        return [*handed, omega_c, *now, *brakes]

    def _pieces(self) -> tuple[int, int]:
        """The drums' modes (before the first choice, the pieces of their speeds)."""
        return self.modes if self.modes else self.select_modes()

    def continuous_states(self):
        return self.state[:4]

    def state_with(self, states):
        return self.state._replace(omega_c=states[0], delta=states[1], twist_left=states[2], twist_right=states[3])

    def state_derivatives(self, outputs):
        return rates(self.model, self.state, self._input_values(), self._pieces())

    def _drums(self) -> tuple[float, float]:
        s = self.state
        return speed_values(self._U_p, s.omega_c, s.delta)[:2]

    def select_modes(self):
        omega_s, started = self.model.omega_brake_s, bool(self.modes)
        current = self.modes if started else (0, 0)
        return tuple(brake_mode(mode, omega, omega_s, started) for mode, omega in zip(current, self._drums()))

    def event_indicators(self, outputs):
        omega_s = self.model.omega_brake_s
        return tuple(z for mode, omega in zip(self._pieces(), self._drums())
                     for z in brake_mode_indicators(mode, omega, omega_s))

    def advance(self, step_size):
        s = self.state
        known_state, u, solved = self._solved  # the communication point's solve, made once if it is this one
        if known_state is not s or u != self._inputs(self.values):
            u, solved = self._input_values(), None
        self.state = advance(self.model, s, u, step_size, solved)

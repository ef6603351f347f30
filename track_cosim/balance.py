"""The residuals of the stationary balance (report section 6.4), compiled by mypyc.

:mod:`track_cosim.stationary` solves these equations some thousand times
per curve of turns, so they are straight-line typed code: the two tracks'
motion and loads from :meth:`vehicle_fmus.chassis.Chassis.track_inputs`,
their responses from :meth:`track_fmu.track.Track.respond`, then the sums of
forces and moments over the tracks and the suspension's static deflection,
each sum added from the left starting from 0.0, as
:func:`track_cosim.stationary._ordered_sum` adds (the same bits on every
Python).  Without a compiler it runs interpreted, with the same results
(``tests/test_compiled.py``).
"""

from __future__ import annotations

from typing import Any, Sequence

from track_fmu.track import Track, TrackResponse
from vehicle_fmus.chassis import Chassis, ChassisState


class Balance:
    """The stationary balance of a vehicle: a chassis and its two (equal) tracks.

    The parameters the residuals need are read once, here, into this
    object's own fields: mypyc compiles each package into a library of its
    own, and it cannot compile a native read of a float field of a class of
    another library, so such fields are read through Python (``Any`` below):
    the parameters once, here, and the forces of the two track responses at
    each evaluation.
    """

    def __init__(self, chassis: Chassis, track: Track) -> None:
        self.chassis = chassis
        self.track = track
        c: Any = chassis
        p: Any = c.parameters
        t: Any = track
        self.m: float = p.m
        self.weight: float = p.m * p.g
        self.x_t: float = p.x_t
        self.h: float = p.h
        self.length: float = t.parameters.L
        self.y_left: float = c.track_y[0]
        self.y_right: float = c.track_y[1]
        K = c.stiffness
        self.K_00: float = K[0][0]
        self.K_01: float = K[0][1]
        self.K_02: float = K[0][2]
        self.K_10: float = K[1][0]
        self.K_11: float = K[1][1]
        self.K_12: float = K[1][2]
        self.K_20: float = K[2][0]
        self.K_21: float = K[2][1]
        self.K_22: float = K[2][2]

    def residuals(self, speed: float, r: float, v: float, belt_left: float, belt_right: float, heave: float,
                  roll: float, pitch: float) -> tuple[list[float], TrackResponse, TrackResponse]:
        """Residuals of the stationary balance (scaled to order one) and the (left, right) track responses.

        With the suspension at rest in deflection ``q = (heave, roll,
        pitch)``, level ground::

            (sum F_L + m v r) / (m g)                        no forward acceleration
            (sum F_T - m u r) / (m g)                        centripetal force
            sum (M_z + x_t F_T - y_i F_L) / (m g L)          no yaw acceleration
            (K q - (0, h sum F_T, -h sum F_L)) / (m g)       static deflection: load transfer

        The first three are the planar equations of motion (chassis.py)
        divided by the weight: ``m du/dt``, ``m dv/dt`` and ``I_z dr/dt / L``;
        zero in a stationary turn.
        """
        state = ChassisState(0.0, 0.0, 0.0, speed, v, r, heave, roll, pitch, 0.0, 0.0, 0.0, 0.0, 0.0)
        inputs_left, inputs_right = self.chassis.track_inputs(state)
        track = self.track
        left = track.respond(inputs_left[0], inputs_left[1], inputs_left[2], inputs_left[3], inputs_left[4],
                             belt_left)
        right = track.respond(inputs_right[0], inputs_right[1], inputs_right[2], inputs_right[3], inputs_right[4],
                              belt_right)
        a: Any = left
        b: Any = right
        F_L_left: float = a.F_L
        F_T_left: float = a.F_T
        M_z_left: float = a.M_z
        F_L_right: float = b.F_L
        F_T_right: float = b.F_T
        M_z_right: float = b.M_z
        x_t = self.x_t
        sum_L = 0.0 + F_L_left + F_L_right
        sum_T = 0.0 + F_T_left + F_T_right
        yaw = (0.0 + (M_z_left + x_t * F_T_left - self.y_left * F_L_left)
               + (M_z_right + x_t * F_T_right - self.y_right * F_L_right))
        load_roll = self.h * sum_T
        load_pitch = -self.h * sum_L
        deflection_heave = 0.0 + self.K_00 * heave + self.K_01 * roll + self.K_02 * pitch - 0.0
        deflection_roll = 0.0 + self.K_10 * heave + self.K_11 * roll + self.K_12 * pitch - load_roll
        deflection_pitch = 0.0 + self.K_20 * heave + self.K_21 * roll + self.K_22 * pitch - load_pitch
        weight = self.weight
        residuals = [(sum_L + self.m * v * r) / weight, (sum_T - self.m * speed * r) / weight,
                     yaw / (weight * self.length),
                     deflection_heave / weight, deflection_roll / weight, deflection_pitch / weight]
        return residuals, left, right


class CurveEquations:
    """The corrector's equations of the continuation (``track_cosim.stationary._Curve.correct``).

    The six balances of :meth:`Balance.residuals` in ``x = (r, v,
    belt_left, belt_right, heave, roll, pitch)`` and a seventh, the offset
    from the hyperplane through ``predicted`` normal to ``tangent``, both in
    the scaled ``(r, v, belt_left, belt_right)`` (each divided by its
    ``scale``)::

        sum_i (x_i / s_i - predicted_i / s_i) tangent_i = 0

    scipy's root evaluates them at its starting point twice, once for their
    shape and once as MINPACK's first evaluation: the second answer is the
    first one's, where the second ``x`` has the first one's bytes.
    """

    def __init__(self, balance: Balance, speed: float, scale: Sequence[float], predicted: Sequence[float],
                 tangent: Sequence[float]) -> None:
        self.balance = balance
        self.speed = speed
        self.s_0 = scale[0]
        self.s_1 = scale[1]
        self.s_2 = scale[2]
        self.s_3 = scale[3]
        self.o_0 = predicted[0] / scale[0]
        self.o_1 = predicted[1] / scale[1]
        self.o_2 = predicted[2] / scale[2]
        self.o_3 = predicted[3] / scale[3]
        self.t_0 = tangent[0]
        self.t_1 = tangent[1]
        self.t_2 = tangent[2]
        self.t_3 = tangent[3]
        self.calls = 0
        self.first_x = b""
        self.first_equations: list[float] = []

    def __call__(self, x: Any) -> list[float]:
        """The seven equations at ``x``, the float64 array scipy's root passes."""
        self.calls += 1
        if self.calls == 1:
            self.first_x = x.tobytes()
            self.first_equations = self.evaluate(x)
            return list(self.first_equations)
        if self.calls == 2 and x.tobytes() == self.first_x:
            return self.first_equations
        return self.evaluate(x)

    def evaluate(self, x: Any) -> list[float]:
        """The seven equations at ``x`` (an array, read as floats in one call)."""
        values: list[float] = x.tolist()
        r, v, belt_left, belt_right = values[0], values[1], values[2], values[3]
        residuals = self.balance.residuals(self.speed, r, v, belt_left, belt_right, values[4], values[5],
                                           values[6])[0]
        residuals.append(0.0 + (r / self.s_0 - self.o_0) * self.t_0 + (v / self.s_1 - self.o_1) * self.t_1
                         + (belt_left / self.s_2 - self.o_2) * self.t_2
                         + (belt_right / self.s_3 - self.o_3) * self.t_3)
        return residuals

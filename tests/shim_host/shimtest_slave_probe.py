"""Test slave for the fmi2 shim tests (tests/test_shim.py).

Real input ``u``, Real output ``y = 2 u`` (computed by a getter), Integer
parameter ``fail_mode``.  It reports problems through ``self.log`` with an
error/discard status instead of raising, which is exactly what the shim turns
into fmi2Error / fmi2Discard return values.  It imports the standard library
only, as an FMU must: in a C host the shim's isolated interpreter has no
site-packages.
"""
import math

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status


class ShimtestSlaveProbe(Fmi2Slave):
    author = "fmu_kit tests"
    description = "Probe slave for the fmi2 shim"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.fail_mode = 0
        self.register_variable(Real("u", causality=Fmi2Causality.input,
                                    setter=self._set_u))
        self.register_variable(Real("y", causality=Fmi2Causality.output,
                                    getter=lambda: 2.0 * self.u))
        self.register_variable(Integer("fail_mode", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.fixed))

    def _set_u(self, value):
        if not math.isfinite(value):
            # '%' on purpose: the shim must forward it literally, not as a format.
            self.log(f"u = {value} is not finite (100% invalid); keeping u = {self.u}",
                     Fmi2Status.error)
            return
        self.u = value

    def exit_initialization_mode(self):
        if self.fail_mode == 1:
            self.log(f"parameter fail_mode = {self.fail_mode} out of range (must be 0)",
                     Fmi2Status.error)

    def do_step(self, current_time, step_size):
        if self.u > 100:
            self.log(f"u = {self.u} > 100 at t = {current_time}: cannot step",
                     Fmi2Status.error)
            return False
        if self.u < -100:
            self.log(f"u = {self.u} < -100 at t = {current_time}: step discarded",
                     Fmi2Status.discard)
            return False
        self.log(f"step t = {current_time} ok", Fmi2Status.ok)
        return True

"""FaultInjector: an FMU that fails by itself at a time given as a parameter (a test double).

Built with :func:`fmu_build.packaging.build_fmu` exactly as the real FMUs, so it
runs through the same C shim and pythonfmu.  It integrates its input
(``y = integral of u dt``) and reports its own time ``t``; the first
``fmi2DoStep`` from a communication point ``t >= fail_time`` fails, in one of
three ways (parameter ``fail_mode``):

- 0: the step raises an exception (an FMU bug): fmi2Error, state kept;
- 1: the step makes an internal state NaN (a diverging model): fmi2Error;
- 2: the step succeeds but leaves the output ``y`` non-finite, which the
  next fmi2GetReal refuses with fmi2Error.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from fmu_kit.slave import FmuSlave
from fmu_kit.variables import INPUT, INTEGER, OUTPUT, PARAMETER, Variable
from pythonfmu import DefaultExperiment

VARIABLES = (
    Variable("fail_time", PARAMETER, "Time from which a step fails", "s", 0.5),
    Variable("fail_mode", PARAMETER, "0: exception in the step, 1: NaN state, 2: non-finite output", None,
             0, INTEGER, minimum=0, maximum=2),
    Variable("u", INPUT, "Signal integrated into y", "1"),
    Variable("t", OUTPUT, "The FMU's own time (end of the last step)", "s"),
    Variable("y", OUTPUT, "Integral of u over time", "s", depends_on=()),
)


class FaultState(NamedTuple):
    time: float = 0.0
    integral: float = 0.0
    poisoned: int = 0


class FaultInjectorSlave(FmuSlave):
    VARIABLES = VARIABLES
    STATE = FaultState
    description = "Test double that fails at fail_time"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=0.01)

    def build_model(self):
        problems = []
        if self.value("fail_mode") not in (0, 1, 2):
            problems.append(f"parameter fail_mode = {self.value('fail_mode')!r} is out of range: need 0, 1 or 2")
        if not problems:
            self.model = True
        return problems

    def start_states(self):
        self.state = FaultState()

    def compute_outputs(self):
        s = self.state
        return (s.time, math.inf if s.poisoned else s.integral)

    def advance(self, step):
        s = self.state
        if s.time >= self.value("fail_time") - 1e-9:
            mode = self.value("fail_mode")
            if mode == 0:
                raise RuntimeError(f"injected fault at t = {s.time:.6g} s (fail_time = "
                                   f"{self.value('fail_time')!r} s)")
            if mode == 1:
                self.state = s._replace(integral=math.nan)
                return
            s = s._replace(poisoned=1)
        self.state = s._replace(integral=s.integral + self.value("u") * step, time=s.time + step)

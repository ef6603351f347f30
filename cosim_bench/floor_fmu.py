"""FMUs without physics for the benchmark: the FMI floor and the vehicle's interface alone.

Built the same way as the project's FMUs (fmu_kit, pythonfmu, the shim):

- :class:`FloorSlave`, six inputs and six outputs: a system of four of them
  driven by the same master shows what the FMI exchange itself costs per
  step.  Each output is the matching input at the start of the last step (a
  one-step delay), so a ring of them has no algebraic loop.
- the hollow FMUs (:class:`HollowTrackModule`, :class:`HollowChassis`,
  :class:`HollowCletracTransmission`) have the variables, units and
  dependencies of the real ones and no physics (every output stays 0): wired
  as the vehicle, they make exactly the vehicle's FMI calls with the same
  values, so they show what its exchange costs apart from the physics.
"""

from __future__ import annotations

from typing import NamedTuple

from fmu_kit.slave import FmuSlave, type_zero
from fmu_kit.variables import INPUT, OUTPUT, Variable
from pythonfmu import DefaultExperiment
from track_fmu import track_module_fmu

from vehicle_fmus import chassis_fmu, cletrac_fmu

SIGNALS = 6

VARIABLES = tuple(Variable(f"u{k}", INPUT, f"Input {k}", "1") for k in range(1, SIGNALS + 1)) + tuple(
    Variable(f"y{k}", OUTPUT, f"Input {k} at the start of the last step", "1") for k in range(1, SIGNALS + 1))


class Held(NamedTuple):
    """The inputs at the start of the last step."""

    held1: float = 0.0
    held2: float = 0.0
    held3: float = 0.0
    held4: float = 0.0
    held5: float = 0.0
    held6: float = 0.0


class FloorSlave(FmuSlave):
    """Outputs = inputs one step late."""

    VARIABLES = VARIABLES
    STATE = Held
    description = "Trivial FMU (six inputs, six outputs) for the FMI-floor benchmark"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=1e-2)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._inputs = tuple(self.vr[f"u{k}"] for k in range(1, SIGNALS + 1))

    def build_model(self):
        self.model = True
        return []

    def start_states(self):
        pass

    def compute_outputs(self):
        return self.state

    def advance(self, step):
        values = self.values
        self.state = Held(*(values[vr] for vr in self._inputs))


class _Hollow(FmuSlave):
    """A project FMU's interface without its physics: outputs stay 0, nothing is integrated."""

    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=1e-2)

    def build_model(self):
        self.model = True
        return []

    def start_states(self):
        pass

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._zeros = tuple(type_zero(v) for v in self.VARIABLES if v.causality == OUTPUT)

    def compute_outputs(self):
        return self._zeros

    def advance(self, step):
        pass


class HollowTrackModule(_Hollow):
    VARIABLES = track_module_fmu.VARIABLES
    description = "The TrackModule FMU's interface without physics (benchmark)"


class HollowChassis(_Hollow):
    VARIABLES = chassis_fmu.VARIABLES
    description = "The Chassis FMU's interface without physics (benchmark)"


class HollowCletracTransmission(_Hollow):
    VARIABLES = cletrac_fmu.VARIABLES
    description = "The CletracTransmission FMU's interface without physics (benchmark)"

"""Scenarios as data: one TOML file per manoeuvre in ``track_cosim/scenarios/``.

A scenario file holds::

    description = "what the manoeuvre shows"
    system = "TrackedVehicle" # the SSP system it runs on (track_cosim.vehicle.SYSTEMS; optional)
    stop_time = 10.0          # s
    step = 0.01               # s, the communication step
    speed = 4.0               # m/s, straight running at the start (system.running_start)

    [parameters]              # "instance.variable" = value, set before initialisation
    "track_left.drive_mode" = 1

    [inputs]                  # "instance.variable" = signal, set at every communication point
    "transmission.M_engine" = 850.0                                    # constant
    "transmission.M_brake_left" = { table = [[0, 0], [1, 0], [1, 9000]] }  # linear in time

    [brake_steer]             # the Gerbert & Olsson manoeuvre: from t = 0 the engine torque of
    k_b = 2.0                 # the stationary full-brake turn at `speed` and k_b times its brake
                              # torque on the left (inner) brake, from track_cosim.stationary

A table is interpolated linearly and held constant beyond its ends; two
points at the same time make a step.  :func:`run_scenario` is the Python API
behind ``track-cosim run``; its :class:`Interface` says how the FMUs run:
as co-simulation FMUs stepped by the own master (the default), or as Model
Exchange FMUs of the system's physical twin integrated as one ODE
(:mod:`cosim.model_exchange`), where the scenario's step is the spacing of
the record and the tables' times are time events
(:meth:`Scenario.breakpoints`).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np

from cosim.master import Master
from cosim.results import Result
from cosim.ssp import instance_variables
from .stationary import brake_steer_torques
from .vehicle import SYSTEM_NAME, physical_system, running_start

if TYPE_CHECKING:  # imported where a Model Exchange run needs it: a co-simulation run never loads it
    from cosim.model_exchange import ModelExchange

SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"
DEFAULT_RTOL = 1e-4
"""The relative tolerance of a Model Exchange run that names none (``track-cosim --rtol``)."""


@dataclass
class Scenario:
    """A manoeuvre: initial motion, parameters and input signals."""

    name: str
    description: str
    stop_time: float
    step: float
    speed: float = 0.0
    parameters: dict[str, float] = field(default_factory=dict)
    inputs: dict[str, object] = field(default_factory=dict)
    brake_steer: dict[str, float] = field(default_factory=dict)
    system: str = SYSTEM_NAME

    def signals(self, overrides: dict | None = None) -> dict[str, Callable[[float], float]]:
        """The inputs as functions of time (the brake-steer torques from the stationary solver)."""
        inputs = dict(self.inputs)
        if self.brake_steer:  # the stationary turn's torques, unless the scenario gives an input itself
            torques = brake_steer_torques(self.speed, float(self.brake_steer["k_b"]),
                                          {**self.parameters, **(overrides or {})})
            inputs = {"transmission.M_engine": torques.engine, "transmission.M_brake_left": torques.brake,
                      "transmission.M_brake_right": 0.0, **inputs}
        return {key: signal(key, spec) for key, spec in inputs.items()}

    def breakpoints(self) -> list[float]:
        """The times at which the input signals step or kink [s]: every time of every table."""
        return sorted({float(row[0]) for spec in self.inputs.values() if isinstance(spec, dict)
                       for row in spec["table"]})


INTERFACES = ("co-simulation", "model-exchange")
"""The FMI interfaces a scenario runs the FMUs in (``track-cosim run --interface``)."""


@dataclass(frozen=True)
class Interface:
    """How the FMUs run a scenario: ``name`` one of :data:`INTERFACES`.

    ``co-simulation``: the system's co-simulation FMUs stepped by
    :class:`cosim.master.Master`.  ``model-exchange``: the Model Exchange FMUs
    of the system's physical twin (:func:`track_cosim.vehicle.physical_system`)
    integrated by :class:`cosim.model_exchange.ModelExchange` with the relative
    tolerance ``rtol``.
    """

    name: str = "co-simulation"
    rtol: float = DEFAULT_RTOL

    def __post_init__(self):
        if self.name not in INTERFACES:
            raise ValueError(f"interface {self.name!r}: one of {', '.join(INTERFACES)}")
        if not (0.0 < self.rtol < 1.0):
            raise ValueError(f"relative tolerance {self.rtol!r}: a number between 0 and 1")

    @property
    def model_exchange(self) -> bool:
        return self.name == "model-exchange"

    def system(self, name: str) -> str:
        """The SSP system (the file ``<name>.ssp``) a scenario of the system ``name`` runs on."""
        return physical_system(name) if self.model_exchange else name

    def master(self, ssp: Path) -> Master | ModelExchange:
        """The master of the SSP file ``ssp`` for this interface (a context manager)."""
        if self.model_exchange:
            from cosim.model_exchange import ModelExchange

            return ModelExchange(ssp, rtol=self.rtol)
        return Master(ssp)

    def set_inputs(self, master: Master | ModelExchange, scenario: "Scenario", overrides: dict | None) -> None:
        """Give ``master`` the scenario's input signals (and, in Model Exchange, their breakpoints)."""
        if self.model_exchange:
            master.set_inputs(scenario.signals(overrides), scenario.breakpoints())
        else:
            master.set_inputs(scenario.signals(overrides))


CO_SIMULATION = Interface()
"""The default: the co-simulation FMUs and the own master."""


def signal(name: str, spec) -> Callable[[float], float]:
    """A constant (a number) or a linearly interpolated ``{table = [[t, value], ...]}``."""
    if isinstance(spec, (int, float)):
        value = float(spec)
        return lambda time: value
    if isinstance(spec, dict) and set(spec) == {"table"}:
        table = np.array(spec["table"], dtype=float)
        if table.ndim != 2 or table.shape[1] != 2 or len(table) < 1 or np.any(np.diff(table[:, 0]) < 0):
            raise ValueError(f"input {name}: a table is a list of [time, value] pairs in time order")
        times, values = table[:, 0].tolist(), table[:, 1].tolist()

        def interpolate(time: float) -> float:
            # the last pair at or before `time` (so a repeated time is a step)
            k = max((i for i, t in enumerate(times) if t <= time), default=0)
            if k + 1 >= len(times) or time < times[0]:
                return values[k]
            t0, t1 = times[k], times[k + 1]
            return values[k] + (values[k + 1] - values[k]) * (time - t0) / (t1 - t0)

        return interpolate
    raise ValueError(f"input {name}: a signal is a number or {{table = [[t, value], ...]}}, not {spec!r}")


def available() -> dict[str, Path]:
    """Scenario name -> file, for every scenario shipped with the project."""
    return {path.stem: path for path in sorted(SCENARIO_DIR.glob("*.toml"))}


def load(name_or_path: str | Path) -> Scenario:
    """A shipped scenario by name, or a scenario file by path."""
    path = available().get(str(name_or_path), Path(name_or_path))
    if not path.is_file():
        raise FileNotFoundError(f"no scenario {name_or_path!r}; known: {', '.join(available())}")
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError) as problem:
        raise ValueError(f"scenario {path}: cannot be read ({problem})") from None
    except tomllib.TOMLDecodeError as problem:
        raise ValueError(f"scenario {path}: not valid TOML ({problem})") from None
    unknown = set(data) - {"description", "system", "stop_time", "step", "speed", "parameters", "inputs",
                           "brake_steer"}
    if unknown:
        raise ValueError(f"scenario {path}: unknown keys {sorted(unknown)}")
    missing = [key for key in ("stop_time", "step") if key not in data]
    if missing:
        raise ValueError(f"scenario {path}: no {' and no '.join(missing)}")
    tables = {key: data.get(key, {}) for key in ("parameters", "inputs", "brake_steer")}
    wrong = [key for key, table in tables.items() if not isinstance(table, dict)]
    if wrong:
        raise ValueError(f"scenario {path}: {', '.join(wrong)} must be a table ([{wrong[0]}])")
    if tables["brake_steer"] and "k_b" not in tables["brake_steer"]:
        raise ValueError(f"scenario {path}: [brake_steer] needs k_b")
    try:
        return Scenario(path.stem, str(data.get("description", "")), float(data["stop_time"]),
                        float(data["step"]), float(data.get("speed", 0.0)), dict(tables["parameters"]),
                        dict(tables["inputs"]), dict(tables["brake_steer"]), str(data.get("system", SYSTEM_NAME)))
    except (TypeError, ValueError) as problem:
        raise ValueError(f"scenario {path}: stop_time, step and speed are numbers ({problem})") from None


def start_values(scenario: Scenario, step: float, overrides: dict | None,
                 fmu_starts: dict[str, dict[str, object]]) -> dict[str, float]:
    """The values every master sets before initialising a scenario, by ``instance.variable``.

    Straight running at the scenario's speed with the tracks' step derivatives
    for ``step`` (:func:`track_cosim.vehicle.running_start`), then the
    scenario's parameters and ``overrides``.  ``fmu_starts`` maps each instance
    to its FMU's start values (for the parameters the scenario leaves alone).
    """
    parameters = {**scenario.parameters, **(overrides or {})}

    def parameter(key: str) -> float:
        if key in parameters:
            return float(parameters[key])
        instance, _, variable = key.partition(".")
        return float(fmu_starts[instance][variable])

    return {**running_start(scenario.speed, step, parameter, fmu_starts), **parameters}


def run_scenario(scenario: Scenario | str, ssp: Path, step: float | None = None,
                 stop_time: float | None = None, overrides: dict[str, float] | None = None,
                 output_interval: float | None = None, progress=None, outputs=None, keep=(),
                 interface: Interface = CO_SIMULATION) -> Result:
    """Run a scenario on the SSP system; ``overrides`` are extra ``instance.variable`` values.

    ``output_interval``, ``outputs`` and ``keep`` choose what is recorded
    (:meth:`cosim.master.Master.run`); ``interface`` how the FMUs run (the SSP
    file is the one of ``interface.system``).  Raises
    :class:`cosim.master.CosimulationError` (with the rows so far) when an FMU call fails.
    """
    return run_scenarios([scenario], ssp, step, stop_time, overrides, output_interval, progress, outputs, keep,
                         interface)[0]


def run_scenarios(scenarios, ssp: Path, step: float | None = None, stop_time: float | None = None,
                  overrides: dict[str, float] | None = None, output_interval: float | None = None,
                  progress=None, outputs=None, keep=(), interface: Interface = CO_SIMULATION) -> list[Result]:
    """Run several scenarios on one SSP system, one after the other on the same FMU instances.

    Between runs the instances are reset (fmi2Reset) instead of instantiated
    again, which is most of the set-up of a run after the process's first.  ``step``
    and ``stop_time`` default to each scenario's own.
    """
    scenarios = [s if isinstance(s, Scenario) else load(s) for s in scenarios]
    results = []
    with interface.master(ssp) as master:
        for k, scenario in enumerate(scenarios):
            if k:
                master.reset()
            results.append(run_on(master, scenario, interface, step, stop_time, overrides, output_interval,
                                  progress, outputs, keep))
    return results


def run_on(master: Master | ModelExchange, scenario: Scenario, interface: Interface = CO_SIMULATION,
           step: float | None = None, stop_time: float | None = None, overrides: dict[str, float] | None = None,
           output_interval: float | None = None, progress=None, outputs=None, keep=()) -> Result:
    """Run one scenario on the instances of ``master`` (as ``interface.master`` made it, fresh or reset).

    What :func:`run_scenarios` does for each scenario: the input signals, the
    start values, the run; for a caller that needs the master afterwards (its
    :attr:`cosim.model_exchange.ModelExchange.statistics`).
    """
    fmu_starts = {name: {v.name: v.start for v in instance.fmu.variables.values()}
                  for name, instance in master.instances.items()}
    run_step = scenario.step if step is None else step
    interface.set_inputs(master, scenario, overrides)
    master.set_start_values(start_values(scenario, run_step, overrides, fmu_starts))
    return master.run(scenario.stop_time if stop_time is None else stop_time, run_step,
                      output_interval=output_interval, progress=progress, outputs=outputs, keep=keep)


def scenario_setup(scenario: "Scenario | str", ssp: Path, step: float | None = None,
                   overrides: dict[str, float] | None = None
                   ) -> tuple[dict[str, float], dict[str, Callable[[float], float]]]:
    """Start values and input signals of a scenario, as ``run_scenario`` gives them to the own master.

    Returns ``(start_values, inputs)``: ``start_values`` maps
    ``"instance.variable"`` to the parameter and input values to set before
    initialisation (straight running at the scenario's speed, the tracks' step
    derivatives for ``step``, the scenario's parameters and ``overrides``);
    ``inputs`` maps ``"instance.variable"`` of unconnected inputs to functions
    of time [s].  FMU start values not overridden are read from the FMUs in the
    SSP package.
    """
    if not isinstance(scenario, Scenario):
        scenario = load(scenario)
    step = scenario.step if step is None else step
    starts = {instance: {v.name: v.start for v in variables if v.start is not None}
              for instance, variables in instance_variables(ssp).items()}
    return start_values(scenario, step, overrides, starts), scenario.signals(overrides)

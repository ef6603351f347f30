"""Run FMUs side by side in one fmpy process and print what each gave, as JSON.

    python tests/fmu_probe.py [--import-project ROOT] FMU[:NAME=VALUE,...] ...

instantiates every FMU given, in the order given, all before any is
initialised (so that each FMU's Python modules are imported while the
previous ones' are in ``sys.modules``), sets the Real inputs listed after
the colon, steps each instance ten times by 0.01 s, interleaved, and prints
one JSON list: for each FMU its Real output values by name (or the error
that stopped it) and the Python modules its slave's class comes from
(``[module name, file]`` along the class's MRO, pythonfmu's and fmu_kit's
base classes included), and the extension modules loaded from the FMU.
With ``--import-project ROOT`` the process first imports the project's own
``fmu_kit``, ``track_fmu`` and ``pythonfmu`` from ``ROOT``, as a test process
or a script using the installed project has them.  Used by
``tests/test_isolation.py`` and ``tests/test_compiled.py``.
"""

from __future__ import annotations

import importlib.machinery
import json
import os
import sys
from pathlib import Path


def _parse(argument: str) -> tuple[str, dict[str, float]]:
    path, _, assignments = argument.partition(":")
    inputs = {}
    for assignment in filter(None, assignments.split(",")):
        name, _, value = assignment.partition("=")
        inputs[name] = float(value)
    return path, inputs


def _slave_modules(unzip_dir: str) -> list[list[str]]:
    """``[module, file]`` along the MRO of the slave class in the FMU's entry module."""
    entry = Path(unzip_dir, "resources", "slavemodule.txt").read_text().splitlines()[0].strip()
    module = sys.modules[entry]
    classes = [value for value in vars(module).values() if isinstance(value, type)
               and any(base.__name__ == "Fmi2Slave" for base in value.__mro__)]
    deepest = max(classes, key=lambda cls: len(cls.__mro__))
    return [[cls.__module__, str(getattr(sys.modules[cls.__module__], "__file__", ""))]
            for cls in deepest.__mro__ if cls.__module__ not in ("builtins", "abc")]


def main(argv: list[str]) -> None:
    if argv[:1] == ["--import-project"]:
        sys.path.insert(0, argv[1])
        import fmu_kit.slave  # noqa: F401
        import pythonfmu  # noqa: F401
        import track_fmu.track_module_fmu  # noqa: F401
        argv = argv[2:]
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    suffixes = tuple(importlib.machinery.EXTENSION_SUFFIXES)
    runs = []
    for argument in argv:
        path, inputs = _parse(argument)
        description = read_model_description(path)
        unzip_dir = extract(path)
        refs = {v.name: v.valueReference for v in description.modelVariables if v.type == "Real"}
        outputs = [v.name for v in description.modelVariables if v.causality == "output" and v.type == "Real"]
        slave = FMU2Slave(guid=description.guid, unzipDirectory=unzip_dir,
                          modelIdentifier=description.coSimulation.modelIdentifier,
                          instanceName=f"probe{len(runs)}")
        run = {"fmu": path, "slave": slave, "refs": refs, "inputs": inputs, "outputs": outputs,
               "unzip_dir": unzip_dir}
        try:
            slave.instantiate()
        except Exception as exc:  # reported, not raised: the other FMUs still run
            run["error"] = f"instantiate: {exc}"
        runs.append(run)
    for run in runs:
        if "error" not in run:
            run["slave"].setupExperiment(startTime=0.0)
            run["slave"].enterInitializationMode()
            run["slave"].exitInitializationMode()
            if run["inputs"]:
                run["slave"].setReal([run["refs"][n] for n in run["inputs"]], list(run["inputs"].values()))
    for step in range(10):
        for run in runs:
            if "error" not in run:
                run["slave"].doStep(currentCommunicationPoint=step * 0.01, communicationStepSize=0.01)
    report = []
    for run in runs:
        entry = {"fmu": run["fmu"], "unzip_dir": os.path.realpath(run["unzip_dir"])}
        if "error" in run:
            entry["error"] = run["error"]
        else:
            values = run["slave"].getReal([run["refs"][n] for n in run["outputs"]])
            entry["outputs"] = dict(zip(run["outputs"], values))
            entry["slave_modules"] = _slave_modules(run["unzip_dir"])
            root = os.path.realpath(run["unzip_dir"]) + os.sep
            entry["extensions"] = sorted(
                name for name, module in list(sys.modules.items())
                if str(getattr(module, "__file__", None) or "").endswith(suffixes)
                and os.path.realpath(module.__file__).startswith(root))
        report.append(entry)
    for run in runs:
        if "error" not in run:
            run["slave"].terminate()
            run["slave"].freeInstance()
    print(json.dumps(report))


if __name__ == "__main__":
    main(sys.argv[1:])

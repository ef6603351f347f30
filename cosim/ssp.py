"""A system as an SSP 1.0 package (``SystemStructure.ssd`` plus the FMUs).

:func:`write_ssp` turns a :class:`cosim.system.System` into ``<name>.ssp``:
one ``ssd:Component`` per instance (its FMU under ``resources/``, stored:
deflating a zip again saves a quarter of its size and costs every reader an
inflation of all of it), a connector with its unit for every input and
output of the FMU, every connection, the units and a default experiment.  :func:`read_system` reads a package back with
fmpy's SSP reader, which validates the SSD against the SSP 1.0 schema: the
master gets its wiring from the file and from nowhere else.
:func:`instance_descriptions` reads the model descriptions of its FMUs.  Each
file is read (and extracted) once per process (:mod:`cosim.files`).
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import NamedTuple

from fmpy import read_model_description
from fmpy.ssp.ssd import read_ssd

from .files import extract, read_once
from .system import Connection, System

SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"

DEFAULT_STOP_TIME = 10.0
_BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


def _ssd(tag: str) -> str:
    return f"{{{SSD}}}{tag}"


def _ssc(tag: str) -> str:
    return f"{{{SSC}}}{tag}"


def write_ssp(path: Path, fmu_paths: dict[str, Path], name: str, system: System) -> Path:
    """Write ``system`` under the name ``name`` as the SSP package ``path``.

    ``fmu_paths`` maps the model identifiers of the system's instances to the
    built FMU files.
    """
    # the XML writers are imported here: a process that only reads packages (every run) never needs them
    from xml.dom import minidom
    from xml.etree.ElementTree import Element, SubElement, register_namespace, tostring

    register_namespace("ssd", SSD)
    register_namespace("ssc", SSC)
    instances, wiring = system
    root = Element(_ssd("SystemStructureDescription"), {"version": "1.0", "name": name})
    system = SubElement(root, _ssd("System"), {"name": name})
    elements = SubElement(system, _ssd("Elements"))
    units = {}
    for instance, identifier in instances.items():
        md = read_model_description(str(fmu_paths[identifier]))
        units.update({u.name: u for u in md.unitDefinitions})
        component = SubElement(elements, _ssd("Component"), {
            "name": instance, "type": "application/x-fmu-sharedlibrary",
            "source": f"resources/{identifier}.fmu"})
        connectors = SubElement(component, _ssd("Connectors"))
        for v in md.modelVariables:
            if v.causality not in ("input", "output"):
                continue
            connector = SubElement(connectors, _ssd("Connector"), {"name": v.name, "kind": v.causality})
            type_attributes = {"unit": v.unit} if v.type == "Real" and v.unit else {}
            SubElement(connector, _ssc(v.type), type_attributes)
    wires = SubElement(system, _ssd("Connections"))
    for c in wiring:
        SubElement(wires, _ssd("Connection"), {"startElement": c.source, "startConnector": c.output,
                                               "endElement": c.target, "endConnector": c.input})
    unit_list = SubElement(root, _ssd("Units"))
    for name in sorted(units):
        unit = SubElement(unit_list, _ssc("Unit"), {"name": name})
        base = units[name].baseUnit
        exponents = {key: str(getattr(base, key)) for key in _BASE_UNITS
                     if base is not None and getattr(base, key, 0)}
        SubElement(unit, _ssc("BaseUnit"), exponents)
    SubElement(root, _ssd("DefaultExperiment"), {"startTime": "0.0", "stopTime": repr(DEFAULT_STOP_TIME)})

    xml = minidom.parseString(tostring(root, encoding="unicode")).toprettyxml(indent="  ", encoding="UTF-8")
    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as package:
        package.writestr("SystemStructure.ssd", xml)
        for identifier in sorted(set(instances.values())):  # an FMU is a zip already: stored as it is
            package.write(fmu_paths[identifier], f"resources/{identifier}.fmu", zipfile.ZIP_STORED)
    return path


class SystemFile(NamedTuple):
    """What a master needs from an SSP package: instances and wiring."""

    name: str
    components: dict[str, str]
    """Instance name -> path of its FMU inside the package (``resources/X.fmu``)."""
    connections: list[Connection]


def read_system(path: Path) -> SystemFile:
    """Read an SSP package with fmpy's (schema-validating) SSD reader, once per process and file."""
    system = read_once(path, _read_system)
    return SystemFile(system.name, dict(system.components), list(system.connections))


def _read_system(path: str) -> SystemFile:
    system = read_ssd(path).system
    return SystemFile(
        system.name,
        {element.name: element.source for element in system.elements},
        [Connection(c.startElement, c.startConnector, c.endElement, c.endConnector)
         for c in system.connections],
    )


def instance_descriptions(path: Path) -> dict:
    """Instance name -> the model description (fmpy's) of its FMU, read from the SSP package ``path``.

    The descriptions are the process's (:func:`cosim.files.read_once`): read them, do not change them.
    """
    system = read_system(Path(path))
    with extract(path) as package:
        return {instance: read_once(Path(package.folder, source), read_model_description)
                for instance, source in system.components.items()}


def instance_variables(path: Path) -> dict:
    """Instance name -> the model variables (fmpy's) of its FMU, read from the SSP package ``path``."""
    return {instance: md.modelVariables for instance, md in instance_descriptions(path).items()}

"""Build every FMU of the project into dist/.

    python build.py [--dest DIR]

Writes dist/TrackModule.fmu (the track module, instantiated once per track),
dist/Chassis.fmu, dist/CletracTransmission.fmu, dist/Driver.fmu and the
systems that wire them (SSP 1.0): dist/TrackedVehicle.ssp (engine torque as
an input) and dist/TrackedVehicleWithDriver.ssp (speed held by the driver).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT))

import setup  # noqa: E402  (the project's setup.py: which modules mypyc compiles)
from fmu_kit.packaging import build_fmu  # noqa: E402
from vehicle_fmus.ssp import write_ssp  # noqa: E402
from vehicle_fmus.crosscheck import write_all as write_cross_check_files  # noqa: E402
from vehicle_fmus.system import SYSTEMS  # noqa: E402

FMUS = (
    # (model identifier, shell class, project packages it bundles: of these and pythonfmu,
    # the FMU carries the modules its shell imports, fmu_kit.packaging.plan_bundle)
    ("TrackModule", "track_fmu.track_module_fmu:TrackModuleSlave", ("track_fmu", "fmu_kit")),
    ("Chassis", "vehicle_fmus.chassis_fmu:ChassisSlave", ("vehicle_fmus", "fmu_kit")),
    ("Driver", "vehicle_fmus.driver_fmu:DriverSlave", ("vehicle_fmus", "fmu_kit")),
    ("CletracTransmission", "vehicle_fmus.cletrac_fmu:CletracTransmissionSlave", ("vehicle_fmus", "fmu_kit")),
)

COMPILED = tuple(path.removesuffix(".py").replace("/", ".") for paths in setup.COMPILED.values() for path in paths)
"""The modules mypyc compiles (``setup.py``), by module name: compiled in every FMU that bundles them."""


def build_all(dest_dir: Path) -> list[Path]:
    """Build every FMU in :data:`FMUS` and the SSP system into ``dest_dir``; returns their paths."""
    fmus = {identifier: build_fmu(shell, identifier, [ROOT / p for p in packages], dest_dir, COMPILED)
            for identifier, shell, packages in FMUS}
    write_cross_check_files(fmus.values())  # <model>_ref.csv, _in.csv, _ref.opt beside each FMU
    return list(fmus.values()) + [write_ssp(dest_dir / f"{name}.ssp", fmus, name) for name in SYSTEMS]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dest", type=Path, default=ROOT / "dist", help="output folder (default: dist/)")
    args = parser.parse_args(argv)
    for path in build_all(args.dest):
        print(f"built {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

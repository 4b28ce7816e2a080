"""``hhbus fmu``: the plant as an FMI 2.0 co-simulation FMU (docs/fmu.md).

    ./hhbus fmu export [--plant-model dynamic|quasi_static] [--out FILE.fmu] [--maps DIR] [--rate HZ]
    ./hhbus fmu check FILE.fmu [--fmu-map MAP.yaml]

``export`` builds the plant (pythonfmu) with the contract's inputs and outputs as FMU variables (with
units), the main parameters as FMU parameters and the plant's step as its only communication step;
``check`` runs what ``./hhbus run --plant fmu:FILE.fmu`` checks before any step, then fmpy's own
validation. Both print one line per result; a bad FMU is one ``hhbus: error:`` line, exit 2.
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path

from hhbus_common.errors import ArgumentError

from hhbus_bringup.commands import add_maps_argument, data_directory

NAME = "fmu"


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(NAME, help="the plant as an FMI 2.0 co-simulation FMU: export, check",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="fmu_command", metavar="export|check")
    sub.required = True
    e = sub.add_parser("export", help="build the plant as an FMU (pythonfmu)")
    e.add_argument("--plant-model", default="dynamic", choices=("dynamic", "quasi_static"),
                   help="the plant inside the FMU (default %(default)s)")
    e.add_argument("--out", type=Path, default=None, metavar="FILE.fmu",
                   help="where to write it (default hhbus_plant_<model>.fmu in the current directory)")
    e.add_argument("--rate", type=float, default=100.0, metavar="HZ",
                   help="the plant's step rate: the FMU's step_size is 1/HZ (default %(default)g; a "
                        "fixed parameter of the FMU, settable before the first step)")
    add_maps_argument(e)
    c = sub.add_parser("check", help="what --plant fmu:FILE.fmu checks, then fmpy's validation")
    c.add_argument("fmu", type=Path, metavar="FILE.fmu")
    c.add_argument("--fmu-map", type=Path, default=None, metavar="MAP.yaml",
                   help="which FMU variables are the contract's (default: our export's names)")
    return p


def plant_choice(args) -> tuple[str, dict]:
    """``--plant`` of ``./hhbus run`` -> (RunConfig.plant, the plant node's FMU parameters). For
    ``fmu:FILE.fmu`` the FMU and ``--fmu-map`` are checked now, before any node starts (FmuError)."""
    plant = str(args.plant)
    fmu_map = getattr(args, "fmu_map", None)
    if not plant.startswith("fmu:"):
        if plant not in ("model", "can"):
            raise ArgumentError(f"argument --plant: {plant!r} is not model, can or fmu:FILE.fmu")
        if fmu_map is not None:
            raise ArgumentError("argument --fmu-map: only with --plant fmu:FILE.fmu")
        return plant, {}
    path = Path(plant[len("fmu:"):]).expanduser()
    if not str(path):
        raise ArgumentError("argument --plant fmu:FILE.fmu: no file given")
    if getattr(args, "transmission", "hst") != "hst" or getattr(args, "plant_model", ""):
        raise ArgumentError("argument --plant fmu: the FMU is its own plant (leave out --transmission and --plant-model)")
    from hhbus_plant.fmu.fmu_plant import check_fmu, load_fmu_map  # deferred: fmpy, numpy (CLI startup)

    check_fmu(path, load_fmu_map(fmu_map))
    return "fmu", {"fmu_path": str(path.resolve()), "fmu_map": str(Path(fmu_map).resolve()) if fmu_map else ""}


def run(args) -> int:
    if args.fmu_command == "export":
        from hhbus_plant.fmu.export import export_fmu  # deferred: pythonfmu, numpy (CLI startup)

        if not (math.isfinite(args.rate) and 10.0 <= args.rate <= 1000.0):
            raise ArgumentError(f"argument --rate: {args.rate:g} Hz is outside 10..1000 Hz")
        out = args.out or Path(f"hhbus_plant_{args.plant_model}.fmu")
        path = export_fmu(out, args.plant_model, data_directory(args), dt=1.0 / args.rate)
        print(f"wrote {path} (FMI 2.0 co-simulation, {args.plant_model} plant, step {1.0 / args.rate:g} s)")
        return 0
    # deferred (./hhbus --help): fmpy, numpy
    from fmpy.validation import validate_fmu

    from hhbus_plant.fmu.fmu_plant import FmuError, check_fmu, load_fmu_map

    interface = check_fmu(args.fmu, load_fmu_map(args.fmu_map))
    problems = validate_fmu(str(args.fmu))
    if problems:
        raise FmuError(f"FMU {args.fmu}: fmpy validation: {problems[0]}"
                       + (f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""))
    md = interface.description
    print(f"{args.fmu}: FMI {md.fmiVersion} co-simulation '{md.modelName}', {len(interface.inputs)} contract "
          f"inputs, {sum(v is not None for _f, v in interface.outputs)} of {len(interface.outputs)} state "
          f"outputs mapped; fmpy validation passed")
    return 0

"""Build the plant as an FMI 2.0 co-simulation FMU with pythonfmu (`./hhbus fmu export`, docs/fmu.md).

The FMU holds (besides pythonfmu's binary and its own Python files):

- ``resources/hhbus_plant_fmu.py``: the slave (`hhbus_plant.fmu.slave`);
- ``resources/hhbus_fmu.json``: the plant model, the step, the contract's variables with units
  (`hhbus_plant.fmu.contract`), the parameters' start values and ranges, the hash of the sources;
- ``resources/python/{hhbus_common,hhbus_plant}``: the pure-Python sources of the plant (no node
  module: no ROS);
- ``resources/maps``: the data directory's input files (parameter YAMLs, dynamics.yaml, ...).

No rclpy here; the file is written through a temporary file and `os.replace` (nothing half-written).
"""
from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

import hhbus_common
import hhbus_plant
from hhbus_common.data_directory import INPUT_FILES, DataDirectory
from hhbus_common.errors import ArgumentError
from hhbus_plant import params as p
from hhbus_plant.dynamic_plant import make_plant
from hhbus_plant.fmu import contract
from hhbus_plant.fmu.slave import CONFIG_FILE, PACKAGES, tree_hash
from hhbus_plant.params import load_parameters

SLAVE_MODULE = "hhbus_plant_fmu"  # the script's name inside the FMU (pythonfmu's slavemodule.txt)
MODEL_IDENTIFIER = "HhbusPlant"   # the slave class: the FMU's modelIdentifier and binary's name


def _package_root() -> Path:
    return Path(hhbus_plant.__file__).resolve().parent.parent


def source_files(root: Path) -> list[str]:
    """The bundled sources: every .py of hhbus_common and hhbus_plant under `root`, except the node
    modules (rclpy), relative paths in a fixed order."""
    out = []
    for package in PACKAGES:
        base = root / package
        if not base.is_dir():  # hhbus_common may sit in a sibling source tree
            continue
        for path in sorted(base.rglob("*.py")):
            rel = path.relative_to(root).as_posix()
            if "__pycache__" in rel or path.name.endswith("_node.py"):
                continue
            out.append(rel)
    return out


def _package_dirs() -> dict[str, Path]:
    return {"hhbus_common": Path(hhbus_common.__file__).resolve().parent,
            "hhbus_plant": Path(hhbus_plant.__file__).resolve().parent}


def message_units() -> dict[str, dict[str, tuple[str, str]]]:
    """group -> field -> (unit, description) from the hhbus_msgs .msg files (installed share/, else
    the source tree); empty when neither is found (the FMU then has no units)."""
    names = {"driver": "DriverCommand.msg", "hst": "HstCommand.msg", "reference": "CycleReference.msg",
             "state": "PlantState.msg"}
    # the ament prefixes (what ament_index looks through), then the source tree
    candidates = [Path(prefix) / "share" / "hhbus_msgs" / "msg"
                  for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if prefix]
    candidates.append(_package_dirs()["hhbus_plant"].parent.parent / "hhbus_msgs" / "msg")
    for directory in candidates:
        if all((directory / f).is_file() for f in names.values()):
            return {g: contract.units_from_msg((directory / f).read_text()) for g, f in names.items()}
    return {}


def _parameter_table(params) -> dict:
    ranges = {**{f"vehicle.{k}": v for k, v in p._VEHICLE_KEYS.items()}}
    table = {}
    for name, (_section, _field, unit, text) in contract.PARAMETERS.items():
        entry = {"unit": unit, "description": text}
        if name in ranges:
            factor, low, high = ranges[name]
            entry.update(min=low * factor, max=high * factor)
        table[name] = entry
    table[contract.STEP_SIZE] = {"unit": "s", "description": "the plant's step dt, the FMU's only "
                                 "communication step", "min": 1e-4, "max": 0.1}
    return table


def export_fmu(out: str | os.PathLike, plant_model: str = "dynamic", data: str | DataDirectory | None = None,
               dt: float = 0.01) -> Path:
    """Write the plant (`plant_model`: dynamic | quasi_static; parameters from the data directory
    `data`; step `dt` s) as an FMI 2.0 co-simulation FMU to `out`; returns its path."""
    from pythonfmu import FmuBuilder  # deferred: pythonfmu's builder, only for an export

    data = DataDirectory.resolve(data)
    params = load_parameters(data)
    make_plant(params, dt, plant_model)  # ParameterError / ValueError now, not inside the FMU
    out = Path(out)
    if out.suffix != ".fmu":
        raise ArgumentError(f"argument --out: {out} does not end in .fmu")
    dirs = _package_dirs()
    with tempfile.TemporaryDirectory(prefix="hhbus_fmu_") as tmp:
        stage = Path(tmp) / "stage"
        python = stage / "python"
        for package, directory in dirs.items():
            shutil.copytree(directory, python / package,
                            ignore=lambda d, names: [n for n in names if n == "__pycache__" or n.endswith("_node.py")
                                                     or n.endswith((".pyc", ".nbi", ".nbc"))])
        maps = stage / "maps"
        maps.mkdir(parents=True)
        for name in INPUT_FILES:
            shutil.copy2(data.root / name, maps / name)
        files = source_files(python)
        values = contract.parameter_values(params)
        values[contract.STEP_SIZE] = float(dt)
        config = {"plant_model": plant_model, "step_size": float(dt),
                  "variables": contract.contract_variables(message_units()),
                  "parameter_table": _parameter_table(params), "parameters": values,
                  "source_files": files,
                  "source_hashes": {name: tree_hash(python, [f for f in files if f.split("/", 1)[0] == name])
                                    for name in PACKAGES},
                  "parameter_source_hash": params.source_hash}
        (stage / CONFIG_FILE).write_text(json.dumps(config, indent=1, sort_keys=True))
        script = stage / f"{SLAVE_MODULE}.py"
        shutil.copy2(Path(__file__).with_name("slave.py"), script)
        target = Path(tmp) / f"{MODEL_IDENTIFIER}.fmu"
        path_before = list(sys.path)
        try:
            FmuBuilder.build_FMU(script, dest=target, project_files=[stage / CONFIG_FILE, python, maps],
                                 canHandleVariableCommunicationStepSize=False)
        finally:
            sys.path[:] = path_before
            sys.modules.pop(SLAVE_MODULE, None)
        out.parent.mkdir(parents=True, exist_ok=True)
        partial = out.with_name(f".{out.name}.tmp-{os.getpid()}")
        shutil.copyfile(target, partial)
        os.replace(partial, out)
    return out


__all__ = ["export_fmu", "message_units", "source_files", "MODEL_IDENTIFIER", "SLAVE_MODULE"]

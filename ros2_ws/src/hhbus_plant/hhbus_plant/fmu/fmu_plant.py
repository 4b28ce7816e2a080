"""Any FMI 2.0 co-simulation FMU as the plant, stepped through fmpy (docs/fmu.md).

`FmuPlant` has the plant's interface (``initial_state()``, ``step(driver, hst, road_grade)`` ->
`PlantStateSample`), so `hhbus_plant.fmu_node` puts it in the plant node's place in the graph and the
in-process code can drive it like `Plant`. One plant step is one ``fmi2DoStep(t_k = k dt, dt)``.

The map (YAML, `load_fmu_map`) says which FMU variables are the contract's
(`hhbus_plant.fmu.contract`); without one every contract name is its own FMU name (our export's):

    variables:                   # contract name: FMU variable (null: the FMU has none)
      driver.accelerator_pedal: Driver.accel
      state.vehicle_speed: Vehicle.v
    parameters:                  # FMU parameters set before the first step (FMU name: SI value)
      Vehicle.m: 6000.0
    step_size: step_size         # the FMU parameter that is the step dt (null: none)

`check_fmu` refuses, before anything is instantiated, what cannot be the plant (an `FmuError` naming
it): not a zip, no modelDescription.xml, not FMI 2.0, model exchange only, no binary for this
platform, a map key that is no contract name, a contract variable the FMU lacks, or one of the wrong
causality (inputs must be inputs, outputs outputs, parameters parameters). No rclpy here.
"""
from __future__ import annotations

import math
import shutil
import zipfile
from dataclasses import dataclass, fields
from pathlib import Path

from hhbus_common.errors import HhbusError
from hhbus_common.signals import PlantStateSample, check_fields, from_fields
from hhbus_plant.fmu.contract import INPUT_FIELDS, STEP_SIZE, contract_variables


class FmuError(HhbusError):
    """An FMU (or its map) that cannot be the plant; the message names the file and what is wrong."""


_PY = {"Real": float, "Integer": int, "Enumeration": int, "Boolean": bool}
_STATE_TYPES = {f.name: f.type if isinstance(f.type, str) else f.type.__name__ for f in fields(PlantStateSample)}
_NONE = {"float": math.nan, "int": 0, "bool": False}


def load_fmu_map(path: str | Path | None) -> dict:
    """The map YAML at `path` (None: the default map) as {"variables", "parameters", "step_size"}."""
    if path is None or str(path) == "":
        return {"variables": {}, "parameters": {}, "step_size": STEP_SIZE}
    import yaml

    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise FmuError(f"{path}: cannot read the FMU map ({exc.strerror})") from None
    except yaml.YAMLError as exc:
        raise FmuError(f"{path}: not YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise FmuError(f"{path}: the FMU map must be a mapping with 'variables', 'parameters', 'step_size'")
    unknown = sorted(set(data) - {"variables", "parameters", "step_size"})
    if unknown:
        raise FmuError(f"{path}: unknown key {unknown[0]!r} (known: variables, parameters, step_size)")
    variables = data.get("variables") or {}
    parameters = data.get("parameters") or {}
    if not isinstance(variables, dict) or not isinstance(parameters, dict):
        raise FmuError(f"{path}: 'variables' and 'parameters' must be mappings")
    names = {v["name"] for v in contract_variables()}
    for key, value in variables.items():
        if key not in names:
            raise FmuError(f"{path}: variables.{key}: not a contract variable (driver.*, hst.*, "
                           f"reference.road_grade, state.*; docs/fmu.md)")
        if value is not None and not isinstance(value, str):
            raise FmuError(f"{path}: variables.{key}: {value!r} is not an FMU variable name (or null)")
    for key, value in parameters.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise FmuError(f"{path}: parameters.{key}: {value!r} is not a finite number")
    step = data.get("step_size", STEP_SIZE)
    if step is not None and not isinstance(step, str):
        raise FmuError(f"{path}: step_size: {step!r} is not an FMU parameter name (or null)")
    return {"variables": dict(variables), "parameters": {k: float(v) for k, v in parameters.items()},
            "step_size": step}


@dataclass
class FmuInterface:
    """What `check_fmu` found: the model description and the contract's FMU variables."""
    path: Path
    description: object           # fmpy's ModelDescription
    inputs: list                  # (contract name, fmpy variable)
    outputs: list                 # (state field, fmpy variable or None)
    parameters: list              # (fmpy variable, value)


def check_fmu(path: str | Path, fmu_map: dict | None = None) -> FmuInterface:
    """Everything that can be checked before a step (see the module docstring); `FmuError` if not."""
    from fmpy import read_model_description, supported_platforms
    from fmpy import platform as this_platform

    path = Path(path)
    fmu_map = fmu_map or load_fmu_map(None)
    where = f"FMU {path}"
    if not path.is_file():
        raise FmuError(f"{where}: file not found")
    if not zipfile.is_zipfile(path):
        raise FmuError(f"{where}: not a zip archive (an FMU is a zip with modelDescription.xml)")
    with zipfile.ZipFile(path) as z:
        if "modelDescription.xml" not in z.namelist():
            raise FmuError(f"{where}: no modelDescription.xml in the archive")
        from xml.etree import ElementTree
        try:
            version = ElementTree.fromstring(z.read("modelDescription.xml")).get("fmiVersion", "(none)")
        except ElementTree.ParseError as exc:
            raise FmuError(f"{where}: modelDescription.xml is not XML ({exc})") from None
    if version != "2.0":
        raise FmuError(f"{where}: FMI {version}, not FMI 2.0")
    try:
        md = read_model_description(str(path), validate=False)
    except Exception as exc:  # noqa: BLE001 (fmpy raises plain exceptions for a bad description)
        raise FmuError(f"{where}: unreadable modelDescription.xml ({str(exc).splitlines()[0]})") from None
    if md.fmiVersion != "2.0":
        raise FmuError(f"{where}: FMI {md.fmiVersion}, not FMI 2.0")
    if md.coSimulation is None:
        offer = "model exchange only" if md.modelExchange is not None else "no co-simulation interface"
        raise FmuError(f"{where}: {offer}; the plant needs an FMI 2.0 co-simulation FMU")
    if this_platform not in supported_platforms(str(path)):
        raise FmuError(f"{where}: no binary for {this_platform} (it has: "
                       f"{', '.join(supported_platforms(str(path))) or 'none'})")
    by_name = {v.name: v for v in md.modelVariables}
    mapped = fmu_map["variables"]

    def lookup(contract_name: str, causality: str):
        name = mapped.get(contract_name, contract_name)
        if name is None:
            return None
        var = by_name.get(name)
        if var is None:
            via = "" if name == contract_name else f" (the map's name for {contract_name})"
            raise FmuError(f"{where}: no variable {name!r}{via}")
        if var.causality != causality:
            raise FmuError(f"{where}: variable {name!r} has causality {var.causality!r}, the contract's "
                           f"{contract_name} needs {causality!r}")
        if var.type not in _PY:
            raise FmuError(f"{where}: variable {name!r} is of type {var.type}, not Real, Integer or Boolean")
        return var

    inputs, outputs = [], []
    for v in contract_variables():
        var = lookup(v["name"], v["causality"])
        if v["causality"] == "input":
            if var is not None:
                inputs.append((v["name"], var))
        else:
            outputs.append((v["field"], var))
    if not inputs:
        raise FmuError(f"{where}: none of the contract's inputs is mapped (driver.*, hst.*)")
    parameters = []
    for name, value in fmu_map["parameters"].items():
        var = by_name.get(name)
        if var is None:
            raise FmuError(f"{where}: no parameter {name!r} (the map's parameters)")
        if var.causality != "parameter" or var.type not in ("Real", "Integer"):
            raise FmuError(f"{where}: {name!r} is not a Real or Integer parameter (causality {var.causality!r})")
        parameters.append((var, value))
    step = fmu_map.get("step_size")
    if step is not None and step in by_name:
        if by_name[step].causality != "parameter":
            raise FmuError(f"{where}: step_size variable {step!r} has causality {by_name[step].causality!r}, "
                           f"not 'parameter'")
        parameters.append((by_name[step], None))  # None: the run's dt
    elif step is not None and step != STEP_SIZE:
        raise FmuError(f"{where}: no variable {step!r} (the map's step_size)")
    return FmuInterface(path, md, inputs, outputs, parameters)


def input_signals(driver_commands, hst_commands, references, dt: float):
    """Recorded commands (step k at t_k = k dt) as fmpy's input signal for our FMU's names: a numpy
    structured array with ``time`` and one column per contract input (``fmpy.simulate_fmu(input=...)``)."""
    import numpy as np

    kinds = {"valve_mode": np.int32, "emotor_enabled": np.bool_}
    names = [(g, f) for g, fs in INPUT_FIELDS.items() for f in fs]
    n = len(driver_commands)
    signal = np.zeros(n, dtype=[("time", np.float64)] + [(f"{g}.{f}", kinds.get(f, np.float64)) for g, f in names])
    signal["time"] = np.arange(n) * dt
    sources = {"driver": driver_commands, "hst": hst_commands, "reference": references}
    for g, f in names:
        signal[f"{g}.{f}"] = [getattr(x, f) for x in sources[g]]
    return signal


class FmuPlant:
    """The plant behind an FMI 2.0 co-simulation FMU (fmpy's FMU2Slave); see the module docstring."""

    model = "fmu"

    def __init__(self, path: str | Path, dt: float, fmu_map: dict | str | Path | None = None,
                 instance_name: str = "plant"):
        from fmpy import extract
        from fmpy.fmi2 import FMU2Slave

        if not isinstance(fmu_map, dict):
            fmu_map = load_fmu_map(fmu_map)
        self.interface = check_fmu(path, fmu_map)
        self.dt = float(dt)
        md = self.interface.description
        experiment_step = md.defaultExperiment.stepSize if md.defaultExperiment is not None else None
        has_step_parameter = any(value is None for _var, value in self.interface.parameters)
        if experiment_step is not None and not has_step_parameter and abs(float(experiment_step) - self.dt) > 1e-12:
            raise FmuError(f"FMU {path}: its step is {float(experiment_step):g} s, the run's {self.dt:g} s "
                           f"(and it has no step_size parameter)")
        self._unzipped = extract(str(path))
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=self._unzipped,
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName=instance_name)
        self._live = False
        try:
            self.fmu.instantiate()
            self._live = True
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
            for var, value in self.interface.parameters:
                value = self.dt if value is None else value
                if var.type == "Real":
                    self.fmu.setReal([var.valueReference], [float(value)])
                else:
                    self.fmu.setInteger([var.valueReference], [int(value)])
            self.fmu.exitInitializationMode()
        except Exception as exc:
            self.close()
            raise FmuError(f"FMU {path}: initialisation failed ({exc})") from None
        self._plan_io()
        self.k = 0
        self._state = self._read()

    def _plan_io(self) -> None:
        """One get/set call per FMI type and step: the value references, the converters."""
        self._set = {"Real": ([], []), "Integer": ([], []), "Boolean": ([], [])}
        for name, var in self.interface.inputs:
            kind = "Integer" if var.type == "Enumeration" else var.type
            group, field = name.split(".", 1)
            self._set[kind][0].append(var.valueReference)
            self._set[kind][1].append((group, field))
        self._get = {"Real": ([], []), "Integer": ([], []), "Boolean": ([], [])}
        self._fixed = {}
        for field, var in self.interface.outputs:
            if var is None:
                self._fixed[field] = _NONE[_STATE_TYPES[field]]
                continue
            kind = "Integer" if var.type == "Enumeration" else var.type
            self._get[kind][0].append(var.valueReference)
            self._get[kind][1].append(field)
        self._casts = {f: {"float": float, "int": int, "bool": bool}[t] for f, t in _STATE_TYPES.items()}
        self._getters = {"Real": self.fmu.getReal, "Integer": self.fmu.getInteger, "Boolean": self.fmu.getBoolean}
        self._setters = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger, "Boolean": self.fmu.setBoolean}
        self._checked = False
        self._last_set: dict[str, list] = {}

    def _read(self) -> PlantStateSample:
        values = dict(self._fixed)
        if "step" in self._fixed:
            values["step"] = self.k
        if "time" in self._fixed:
            values["time"] = self.k * self.dt
        casts = self._casts
        for kind, (vrs, names) in self._get.items():
            if vrs:
                for name, value in zip(names, self._getters[kind](vrs)):
                    values[name] = casts[name](value)
        if not self._checked:
            check_fields(PlantStateSample, values)
            self._checked = True
        return from_fields(PlantStateSample, values)

    def initial_state(self) -> PlantStateSample:
        return self._state

    def step(self, driver, hst, road_grade: float = 0.0) -> PlantStateSample:
        """state k -> k+1: the commands on the FMU's inputs, one fmi2DoStep(k dt, dt), its outputs."""
        sources = {"driver": driver, "hst": hst}
        for kind, (vrs, names) in self._set.items():
            if vrs:
                cast = _PY[kind]
                values = [cast(road_grade if g == "reference" else getattr(sources[g], f)) for g, f in names]
                if kind == "Real" or values != self._last_set.get(kind):
                    # the discrete inputs (valve mode, inverter on) rarely change: set when they do
                    # (an FMU input keeps its value); each FMI call costs ~50 us through pythonfmu
                    self._setters[kind](vrs, values)
                    self._last_set[kind] = values
        self.fmu.doStep(currentCommunicationPoint=self.k * self.dt, communicationStepSize=self.dt)
        self.k += 1
        self._state = self._read()
        return self._state

    def close(self) -> None:
        if getattr(self, "_live", False):
            try:
                self.fmu.terminate()
            except Exception:  # noqa: BLE001 (terminate after a failed init may refuse)
                pass
            self.fmu.freeInstance()
            self._live = False
        if getattr(self, "_unzipped", None):
            shutil.rmtree(self._unzipped, ignore_errors=True)
            self._unzipped = None


__all__ = ["FmuError", "FmuInterface", "FmuPlant", "check_fmu", "input_signals", "load_fmu_map"]

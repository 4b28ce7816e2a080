"""The FMU's slave: the plant (`hhbus_plant.dynamic_plant.make_plant`, dynamic or quasi-static) behind
pythonfmu's FMI 2.0 co-simulation interface. `hhbus_plant.fmu.export` copies this file into the FMU
as its main script (``resources/hhbus_plant_fmu.py``); pythonfmu's binary (``binaries/linux64``)
imports it into the host's Python and calls it.

Where the plant's code comes from (docs/fmu.md): the FMU carries the pure-Python sources of
``hhbus_plant`` and ``hhbus_common`` (``resources/python``) and the data directory
(``resources/maps``). A host Python whose own ``hhbus_plant``/``hhbus_common`` are the same sources
(the hash in ``resources/hhbus_fmu.json``) uses its own, with their compiled numba cache; any other
puts the bundled copy first on ``sys.path``. The host Python needs numpy, PyYAML and numba.

One FMI step is one plant step (``step_size``, the plant's dt; another communication step is an
fmi2Error): inputs ``driver.*``, ``hst.*``, ``reference.road_grade`` set before ``fmi2DoStep(t_k, dt)``
give state k+1 on the outputs ``state.*``; before the first step the outputs are state 0.
"""
from __future__ import annotations

import hashlib
import importlib.util
import json
import math
import sys
from pathlib import Path

from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status

CONFIG_FILE = "hhbus_fmu.json"
PACKAGES = ("hhbus_common", "hhbus_plant")


def tree_hash(root: Path, files: list[str]) -> str:
    """sha256 over the relative paths and bytes of `files` under `root` ("" when one is missing)."""
    h = hashlib.sha256()
    for rel in files:
        path = root / rel
        if not path.is_file():
            return ""
        h.update(rel.encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def _files_of(config: dict, package: str) -> list[str]:
    return [f for f in config["source_files"] if f.split("/", 1)[0] == package]


def _use_sources(resources: Path, config: dict) -> str:
    """Make ``import hhbus_plant`` find the FMU's code: the host's own when it is the same, else the
    bundled copy. Returns which ("host" | "bundled" | "host, differs: ...")."""
    bundled = resources / "python"
    if any(name in sys.modules for name in PACKAGES):
        return "host (already imported)"
    specs = {name: importlib.util.find_spec(name) for name in PACKAGES}
    if all(s is not None and s.origin for s in specs.values()):
        same = all(tree_hash(Path(s.origin).parent.parent, _files_of(config, name)) == config["source_hashes"][name]
                   for name, s in specs.items())
        if same:
            return "host"
    if str(bundled) not in sys.path:
        sys.path.insert(0, str(bundled))
    return "bundled"


class _Unit:
    """A Real with a unit (pythonfmu's Real has none): adds ``unit`` to the <Real> element."""

    def __init__(self, unit: str, minimum=None, maximum=None):
        self.unit, self.minimum, self.maximum = unit, minimum, maximum

    def apply(self, element):
        real = element.find("Real")
        if self.unit:
            real.set("unit", self.unit)
        if self.minimum is not None:
            real.set("min", f"{self.minimum:.16g}")
        if self.maximum is not None:
            real.set("max", f"{self.maximum:.16g}")


class HhbusPlant(Fmi2Slave):
    author = "hhbus"
    description = ("Vehicle + hydrostatic transmission plant of an electric city bus (hhbus, the plant "
                   "contract of docs/plant_contract.md); one FMI step is one plant step")
    license = "see the hhbus repository"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.resource_dir = Path(self.resources)
        self.config = json.loads((self.resource_dir / CONFIG_FILE).read_text())
        self.source = _use_sources(self.resource_dir, self.config)
        # deferred (this whole file): this is the FMU's script; hhbus_plant is imported only after
        # _use_sources chose the host's sources or put the bundled copy first on sys.path
        from hhbus_plant.params import load_parameters

        self.version = self.config.get("version", "")
        self.dt = float(self.config["step_size"])
        self.plant_model = str(self.config["plant_model"])
        self.default_experiment = DefaultExperiment(start_time=0.0, step_size=self.dt)
        self.base_params = load_parameters(self.resource_dir / "maps")
        self.parameters = dict(self.config["parameters"])  # name -> SI value (FMU start values)
        self.inputs: dict[str, object] = {}
        self.units: dict[int, _Unit] = {}
        for var in self.config["variables"]:
            self._register(var)
        for name, spec in self.config["parameter_table"].items():
            self._register_parameter(name, spec)
        self._build()
        # which code runs the plant (a host whose own hhbus differs but was imported first runs its own)
        self.log(f"plant code: {self.source} ({sys.modules['hhbus_plant'].__file__})")

    # ---------------------------------------------------------------- variables
    def _register(self, var: dict) -> None:
        name, kind, causality = var["name"], var["type"], var["causality"]
        cls = {"Real": Real, "Integer": Integer, "Boolean": Boolean}[kind]
        if causality == "input":
            start = {"Real": 0.0, "Integer": 0, "Boolean": True}[kind]
            if var["field"] == "reference_emotor_speed":
                start = 0.0
            self.inputs[name] = start
            v = cls(name, start=start, causality=Fmi2Causality.input,
                    variability=Fmi2Variability.continuous if kind == "Real" else Fmi2Variability.discrete,
                    description=var["description"] or None,
                    getter=lambda n=name: self.inputs[n], setter=lambda value, n=name: self._set_input(n, value))
        else:
            field = var["field"]
            v = cls(name, causality=Fmi2Causality.output,
                    variability=Fmi2Variability.continuous if kind == "Real" else Fmi2Variability.discrete,
                    description=var["description"] or None, getter=lambda f=field: getattr(self.state, f))
        self.register_variable(v, nested=False)
        if kind == "Real":
            self.units[v.value_reference] = _Unit(var["unit"])

    def _register_parameter(self, name: str, spec: dict) -> None:
        v = Real(name, start=self.parameters[name], causality=Fmi2Causality.parameter,
                 variability=Fmi2Variability.fixed, initial=Fmi2Initial.exact,
                 description=spec["description"], getter=lambda n=name: self.parameters[n],
                 setter=lambda value, n=name: self._set_parameter(n, value))
        self.register_variable(v, nested=False)
        self.units[v.value_reference] = _Unit(spec["unit"], spec.get("min"), spec.get("max"))

    def _set_input(self, name: str, value) -> None:
        self.inputs[name] = value

    def _set_parameter(self, name: str, value) -> None:
        self.parameters[name] = float(value)
        self.dirty = True

    def to_xml(self, model_options=None):
        from xml.etree.ElementTree import Element, SubElement

        root = super().to_xml(model_options or {})
        variables = root.find("ModelVariables")
        for vr, element in enumerate(variables):
            if vr in self.units:
                self.units[vr].apply(element)
        units = sorted({u.unit for u in self.units.values() if u.unit})
        definitions = Element("UnitDefinitions")
        for unit in units:
            SubElement(definitions, "Unit", {"name": unit})
        position = list(root).index(root.find("CoSimulation")) + 1
        root.insert(position, definitions)
        # FMI 2.0 section 2.2.8: every output with initial "calculated" (the default) is an initial unknown
        structure = root.find("ModelStructure")
        outputs = structure.find("Outputs")
        if outputs is not None:
            initial = SubElement(structure, "InitialUnknowns")
            for unknown in outputs:
                SubElement(initial, "Unknown", {"index": unknown.get("index")})
        return root

    # ---------------------------------------------------------------- the plant
    def _build(self) -> None:
        # deferred: the plant's code after _use_sources (see __init__)
        from hhbus_plant.dynamic_plant import make_plant
        from hhbus_plant.fmu.contract import STEP_SIZE, with_parameters

        values = {n: v for n, v in self.parameters.items() if n != STEP_SIZE}
        bad = [n for n, v in self.parameters.items() if not (math.isfinite(v) and v > 0.0)]
        if bad:
            raise ValueError(f"parameter {bad[0]} = {self.parameters[bad[0]]!r}: must be finite and > 0")
        self.dt = float(self.parameters.get(STEP_SIZE, self.dt))
        params = with_parameters(self.base_params, values)
        self.plant = make_plant(params, self.dt, self.plant_model)
        self.state = self.plant.initial_state()
        self.k = int(self.state.step)
        self.dirty = False

    def exit_initialization_mode(self):
        if self.dirty:
            self._build()

    def do_step(self, current_time: float, step_size: float) -> bool:
        if abs(step_size - self.dt) > 1e-9 * self.dt:
            # pythonfmu's statuses: True ok, False fmi2Discard, an exception fmi2Fatal. A refused step
            # is fmi2Discard with the reason logged as an error: the state stays at t_k (the master may
            # retry with step_size); the instance stays usable (fatal would end it)
            self.log(f"communication step {step_size!r} s refused: this FMU steps only its fixed "
                     f"step_size {self.dt!r} s (the plant's dt); state unchanged at step {self.k}",
                     Fmi2Status.error)
            return False
        from hhbus_common.signals import DriverCommandSample, HstCommandSample  # deferred: after _use_sources

        i, k = self.inputs, self.k
        driver = DriverCommandSample(step=k, accelerator_pedal=float(i["driver.accelerator_pedal"]),
                                     brake_pedal=float(i["driver.brake_pedal"]),
                                     pedal_compression=float(i["driver.pedal_compression"]))
        hst = HstCommandSample(step=k, motor_displacement_fraction=float(i["hst.motor_displacement_fraction"]),
                               pump_displacement_fraction=float(i["hst.pump_displacement_fraction"]),
                               reference_emotor_speed=float(i["hst.reference_emotor_speed"]),
                               valve_mode=int(i["hst.valve_mode"]), emotor_enabled=bool(i["hst.emotor_enabled"]))
        self.state = self.plant.step(driver, hst, float(i["reference.road_grade"]))
        self.k = int(self.state.step)
        return True

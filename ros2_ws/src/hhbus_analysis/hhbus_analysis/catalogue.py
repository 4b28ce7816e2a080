"""The component catalogue (issue 16): real hydraulic motors, pumps and e-motors from makers'
datasheets (maps/catalogue/*.yaml), each value with its source, and the parameter set of a bus
built with any of them (thesis section 6: "compare at the same time many options of hydraulic
components").

A value the datasheets did not give is written ``derive`` and derived here from the file's
reference unit (the calibrated unit of maps/hydrostatic_transmission.yaml or maps/emotor.yaml):

- hydraulic units, size laws of geometrically similar axial-piston units (Ivantysyn &
  Ivantysynova, "Hydrostatic Pumps and Motors", 2001), lambda = (V / V_ref)^(1/3): speed
  ~ lambda^-1, pressure ~ lambda^0, rated torque ~ V p, power ~ lambda^2 p / p_ref, mass ~ lambda^3,
  inertia ~ lambda^5; Wilson coefficients C_s, C_v, C_f (eq. 5.4-5.7, dimensionless, referred to
  the unit's own maximum displacement) equal, constant drag T_c ~ lambda^3;
- e-motors, stack-length scaling with k = T_max / T_max,ref: power, mass, inertia, iron and
  windage loss ~ k, copper loss coefficient ~ 1 / k, inverter loss and max speed equal.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

from hhbus_common.errors import HhbusError
from hhbus_common.files import read_yaml_mapping
from hhbus_plant.params import BAR, CC_PER_REV, RPM, BusParameters, default_parameter_directory

DERIVE = "derive"
FILES = {"motor": "motors.yaml", "pump": "pumps.yaml", "emotor": "emotors.yaml"}
HYDRAULIC_KEYS = {  # key: (factor to SI, low, high) in file units
    "displacement_cc_per_rev": (CC_PER_REV, 1.0, 2000.0),
    "max_speed_rpm": (RPM, 100.0, 20000.0),
    "nominal_pressure_bar": (BAR, 10.0, 700.0),
    "rated_torque_nm": (1.0, 1.0, 20000.0),
    "rated_power_kw": (1e3, 1.0, 2000.0),
    "mass_kg": (1.0, 0.1, 2000.0),
    "inertia_kg_m2": (1.0, 0.0, 10.0),
    "min_displacement_fraction": (1.0, 0.01, 0.9),
}
EMOTOR_KEYS = {
    "max_torque_nm": (1.0, 1.0, 5000.0),
    "max_power_kw": (1e3, 1.0, 2000.0),
    "max_speed_rpm": (RPM, 100.0, 40000.0),
    "mass_kg": (1.0, 0.1, 2000.0),
    "inertia_kg_m2": (1.0, 0.0, 10.0),
}
KEYS = {"motor": HYDRAULIC_KEYS, "pump": HYDRAULIC_KEYS, "emotor": EMOTOR_KEYS}
# the reference values as the parameter files give them (the calibrated units)
_REFERENCE_FIELDS = {
    "displacement_cc_per_rev": "displacement", "max_speed_rpm": "max_speed", "nominal_pressure_bar": "nominal_pressure",
    "rated_torque_nm": "rated_torque", "rated_power_kw": "rated_power", "mass_kg": "mass", "inertia_kg_m2": "inertia",
    "min_displacement_fraction": "min_displacement_fraction", "max_torque_nm": "max_torque", "max_power_kw": "max_power",
}


class CatalogueError(HhbusError):
    """A catalogue file is malformed, names an unknown key or unit, or a value has no source."""


@dataclass(frozen=True)
class CatalogueUnit:
    """One catalogue unit: SI values (the parameter dataclasses' units) and each value's source."""
    kind: str                 # "motor", "pump", "emotor"
    id: str
    maker: str
    model: str
    values: dict              # key of KEYS[kind] -> SI value
    sources: dict             # key -> source text ("derived: ..." for derived values)
    reference: bool = False   # the calibrated unit the others are scaled from

    @property
    def label(self) -> str:
        return f"{self.maker} {self.model}"

    def file_value(self, key: str) -> float:
        """The value in the file's unit (e.g. rpm, bar, kW)."""
        return self.values[key] / KEYS[self.kind][key][0]

    def as_dict(self) -> dict:
        return {"kind": self.kind, "id": self.id, "maker": self.maker, "model": self.model,
                "reference": self.reference, "values": {k: self.file_value(k) for k in self.values},
                "sources": dict(self.sources)}


@dataclass(frozen=True)
class Catalogue:
    motors: dict = field(default_factory=dict)   # id -> CatalogueUnit
    pumps: dict = field(default_factory=dict)
    emotors: dict = field(default_factory=dict)

    def of_kind(self, kind: str) -> dict:
        return {"motor": self.motors, "pump": self.pumps, "emotor": self.emotors}[kind]

    def unit(self, kind: str, unit_id: str) -> CatalogueUnit:
        units = self.of_kind(kind)
        if unit_id not in units:
            raise CatalogueError(f"unknown {kind} {unit_id!r} (catalogue has: {', '.join(units)})")
        return units[unit_id]

    def reference(self, kind: str) -> CatalogueUnit:
        return next(u for u in self.of_kind(kind).values() if u.reference)


def default_catalogue_directory() -> Path:
    return Path(default_parameter_directory()) / "catalogue"


def _derive_hydraulic(key: str, ref: dict, values: dict) -> tuple[float, str]:
    lam = (values["displacement_cc_per_rev"] / ref["displacement_cc_per_rev"]) ** (1.0 / 3.0)
    p_ratio = values.get("nominal_pressure_bar", ref["nominal_pressure_bar"]) / ref["nominal_pressure_bar"]
    law = {
        "max_speed_rpm": (ref["max_speed_rpm"] / lam, "n ~ lambda^-1"),
        "nominal_pressure_bar": (ref["nominal_pressure_bar"], "p ~ lambda^0"),
        "rated_torque_nm": (ref["rated_torque_nm"] * lam**3 * p_ratio, "T ~ V p"),
        "rated_power_kw": (ref["rated_power_kw"] * lam**2 * p_ratio, "P ~ lambda^2 p"),
        "mass_kg": (ref["mass_kg"] * lam**3, "m ~ lambda^3"),
        "inertia_kg_m2": (ref["inertia_kg_m2"] * lam**5, "J ~ lambda^5"),
        "min_displacement_fraction": (ref["min_displacement_fraction"], "the reference's"),
    }
    if key not in law:
        raise KeyError(key)
    value, rule = law[key]
    return value, f"derived: size law {rule}, lambda = {lam:.3f} (Ivantysyn & Ivantysynova 2001)"


def _derive_emotor(key: str, ref: dict, values: dict) -> tuple[float, str]:
    k = values["max_torque_nm"] / ref["max_torque_nm"]
    law = {
        "max_power_kw": (ref["max_power_kw"] * k, "P ~ k"),
        "max_speed_rpm": (ref["max_speed_rpm"], "n_max equal"),
        "mass_kg": (ref["mass_kg"] * k, "m ~ k"),
        "inertia_kg_m2": (ref["inertia_kg_m2"] * k, "J ~ k"),
    }
    if key not in law:
        raise KeyError(key)
    value, rule = law[key]
    return value, f"derived: stack-length scaling {rule}, k = T/T_ref = {k:.3f}"


def _load_file(path: Path, kind: str) -> dict:
    data = read_yaml_mapping(path, CatalogueError, "catalogue file")
    if data.get("kind") != kind or not isinstance(data.get("units"), dict):
        raise CatalogueError(f"{path}: expected 'kind: {kind}', 'reference: ID' and a mapping 'units'")
    ref_id = data.get("reference")
    if ref_id not in data["units"]:
        raise CatalogueError(f"{path}: key 'reference' = {ref_id!r} is not one of the units")
    schema = KEYS[kind]
    raw_units = {}
    for unit_id, entry in data["units"].items():
        where = f"{path}: unit '{unit_id}'"
        if not isinstance(entry, dict):
            raise CatalogueError(f"{where} must be a mapping")
        unknown = sorted(set(entry) - set(schema) - {"maker", "model", "sources"})
        if unknown:
            raise CatalogueError(f"{where}: unknown key '{unknown[0]}' (allowed: {', '.join(schema)}, maker, model, sources)")
        sources = entry.get("sources") or {}
        if not isinstance(sources, dict):
            raise CatalogueError(f"{where}: 'sources' must map keys to their source")
        values, given = {}, {}
        for key, (_factor, low, high) in schema.items():
            if key not in entry:
                raise CatalogueError(f"{where}: key '{key}' is missing (a number, or 'derive')")
            value = entry[key]
            if value == DERIVE:
                if unit_id == ref_id:
                    raise CatalogueError(f"{where}: the reference unit cannot derive '{key}'")
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise CatalogueError(f"{where}: key '{key}' must be a number or 'derive', got {value!r}")
            if not low <= float(value) <= high:
                raise CatalogueError(f"{where}: key '{key}' = {value:g} is outside the physical range [{low:g}, {high:g}]")
            source = sources.get(key, sources.get("all"))
            if not isinstance(source, str) or not source.strip():
                raise CatalogueError(f"{where}: key '{key}' has no source (add sources.{key})")
            values[key] = float(value)
            given[key] = source
        raw_units[unit_id] = (entry, values, given)
    return {"reference": ref_id, "units": raw_units}


def load_catalogue(directory=None) -> Catalogue:
    """Read and validate maps/catalogue/{motors,pumps,emotors}.yaml; derived values filled in."""
    directory = Path(directory) if directory is not None else default_catalogue_directory()
    out = {}
    for kind, name in FILES.items():
        path = directory / name
        data = _load_file(path, kind)
        ref_entry, ref_values, _ = data["units"][data["reference"]]
        derive = _derive_emotor if kind == "emotor" else _derive_hydraulic
        units = {}
        for unit_id, (entry, values, sources) in data["units"].items():
            for key in KEYS[kind]:
                if key not in values:
                    values[key], sources[key] = derive(key, ref_values, values)
            schema = KEYS[kind]
            units[unit_id] = CatalogueUnit(
                kind=kind, id=unit_id, maker=str(entry.get("maker", "?")), model=str(entry.get("model", unit_id)),
                values={k: values[k] * schema[k][0] for k in schema}, sources=sources,
                reference=unit_id == data["reference"])
        out[kind] = units
    return Catalogue(motors=out["motor"], pumps=out["pump"], emotors=out["emotor"])


def _scaled_hydraulic(base, unit: CatalogueUnit, reference: CatalogueUnit):
    """The calibrated unit `base` (HydraulicUnitParameters) made into `unit` (size laws above)."""
    v, r = unit.values, reference.values
    lam3 = v["displacement_cc_per_rev"] / r["displacement_cc_per_rev"]
    return replace(base, displacement=v["displacement_cc_per_rev"], max_speed=v["max_speed_rpm"],
                   nominal_pressure=v["nominal_pressure_bar"], rated_torque=v["rated_torque_nm"],
                   rated_power=v["rated_power_kw"], inertia=v["inertia_kg_m2"], mass=v["mass_kg"],
                   min_displacement_fraction=v["min_displacement_fraction"],
                   constant_torque_loss=base.constant_torque_loss * lam3)


def _scaled_emotor(base, unit: CatalogueUnit, reference: CatalogueUnit):
    v = unit.values
    k = v["max_torque_nm"] / reference.values["max_torque_nm"]
    return replace(base, max_torque=v["max_torque_nm"], max_power=v["max_power_kw"], max_speed=v["max_speed_rpm"],
                   inertia=v["inertia_kg_m2"], mass=v["mass_kg"],
                   copper_loss_coefficient=base.copper_loss_coefficient / k,
                   iron_loss_coefficient=base.iron_loss_coefficient * k,
                   windage_loss_coefficient=base.windage_loss_coefficient * k)


def with_components(params: BusParameters, catalogue: Catalogue, motor: str | None = None, pump: str | None = None,
                    emotor: str | None = None) -> BusParameters:
    """`params` with the named catalogue units in place of the calibrated ones (None keeps the unit).
    The relief valve is set to the lower unit rating (as maps/hydrostatic_transmission.yaml does),
    and the accumulator's maximum pressure is held below it."""
    out = params
    if motor is not None:
        out = replace(out, motor=_scaled_hydraulic(params.motor, catalogue.unit("motor", motor),
                                                   catalogue.reference("motor")))
    if pump is not None:
        out = replace(out, pump=_scaled_hydraulic(params.pump, catalogue.unit("pump", pump),
                                                  catalogue.reference("pump")))
    if emotor is not None:
        out = replace(out, emotor=_scaled_emotor(params.emotor, catalogue.unit("emotor", emotor),
                                                 catalogue.reference("emotor")))
    if motor is not None or pump is not None:
        relief = min(out.pump.nominal_pressure, out.motor.nominal_pressure)
        accumulator = out.accumulator
        if accumulator.max_pressure > relief:
            accumulator = replace(accumulator, max_pressure=relief)
        out = replace(out, transmission=replace(out.transmission, relief_pressure=relief), accumulator=accumulator)
    return out


def component_mass(params: BusParameters) -> float:
    """Pump + motor + e-motor mass (kg): the Pareto front's cost axis."""
    return params.pump.mass + params.motor.mass + params.emotor.mass

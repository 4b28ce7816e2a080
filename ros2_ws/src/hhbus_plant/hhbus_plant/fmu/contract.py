"""The plant contract (docs/plant_contract.md) as FMI 2.0 variables: one table for the exporter
(`hhbus_plant.fmu.export`), the FMU's slave (`hhbus_plant.fmu.slave`) and the importer
(`hhbus_plant.fmu.fmu_plant`).

Names are structured (FMI ``variableNamingConvention="structured"``):

- inputs ``driver.<field>`` (DriverCommand: pedals), ``hst.<field>`` (HstCommand: displacements,
  valve mode, inverter on/off) and ``reference.road_grade`` (CycleReference);
- outputs ``state.<field>``, every PlantState field;
- parameters ``vehicle.<field>`` and ``transmission.<field>`` (the main `BusParameters` values,
  SI units as in `hhbus_plant.params`) and ``step_size`` (s, the plant's dt: the FMU's only
  communication step).

Units come from the message files' comments (``float64 vehicle_speed  # m/s``), read by the
exporter (`units_from_msg`) and stored in the FMU's resources with the rest of the table, so the
slave needs neither the message package nor ROS. No rclpy here.
"""
from __future__ import annotations

import re
from dataclasses import fields

from hhbus_common.signals import CycleReferenceSample, DriverCommandSample, HstCommandSample, PlantStateSample

#: contract group -> its sample type (the message's fields); `step` is the FMU's own (state.step)
GROUPS = {"driver": DriverCommandSample, "hst": HstCommandSample, "reference": CycleReferenceSample,
          "state": PlantStateSample}
#: the inputs a plant reads of each command message (the step index comes from the plant itself)
INPUT_FIELDS = {
    "driver": ("accelerator_pedal", "brake_pedal", "pedal_compression"),
    "hst": ("motor_displacement_fraction", "pump_displacement_fraction", "reference_emotor_speed",
            "valve_mode", "emotor_enabled"),
    "reference": ("road_grade",),
}
#: FMU parameter name -> (BusParameters section, field, unit, description); fixed before the first step
PARAMETERS = {
    "vehicle.mass": ("vehicle", "mass", "kg", "gross vehicle mass (table 6.1)"),
    "vehicle.air_density": ("vehicle", "air_density", "kg/m3", "air density (Bogota ~0.91)"),
    "vehicle.drag_coefficient": ("vehicle", "drag_coefficient", "1", "aerodynamic drag coefficient (eq. 5.10)"),
    "vehicle.frontal_area": ("vehicle", "frontal_area", "m2", "frontal area (eq. 5.10)"),
    "vehicle.rolling_resistance_coefficient": ("vehicle", "rolling_resistance_coefficient", "1",
                                               "rolling resistance coefficient (eq. 5.10)"),
    "vehicle.wheel_radius": ("vehicle", "wheel_radius", "m", "loaded tyre radius (eq. 5.11)"),
    "vehicle.wheel_inertia": ("vehicle", "wheel_inertia", "kg.m2", "inertia of all wheels (eq. 5.14)"),
    "vehicle.differential_ratio": ("vehicle", "differential_ratio", "1", "differential ratio (table 6.1)"),
    "vehicle.brake_friction_coefficient": ("vehicle", "brake_friction_coefficient", "1",
                                           "tyre-road friction for the friction brake (section 7.3)"),
    "transmission.relief_pressure": ("transmission", "relief_pressure", "Pa", "relief valve setting"),
    "transmission.gear_ratio": ("transmission", "gear_ratio", "1", "e-motor / pump gear ratio (eq. 5.19)"),
}
STEP_SIZE = "step_size"  # the parameter that is the plant's dt (s)

#: FMI 2.0 unit names for the message comments' units (FMI unit names are free text; these follow
#: the Modelica convention: m3 for m^3, N.m for N*m)
_UNIT_NAMES = {"m^3/s": "m3/s", "m/s^2": "m/s2", "N*m": "N.m", "m^3/rad": "m3/rad", "kg*m^2": "kg.m2"}
_KNOWN_UNITS = {"1", "s", "m", "m/s", "m/s^2", "rad", "rad/s", "N", "N*m", "Pa", "m^3/s", "W", "J", "K",
                "V", "A", "1/s", "kg"}
_FIELD = re.compile(r"^\s*(float(?:32|64)|u?int(?:8|16|32|64)|bool)\s+(\w+)(?:\s+\S+)?\s*#\s*(.*)$")


def fmi_type(python_type) -> str:
    """The FMI 2.0 type of a sample field: Real, Integer or Boolean."""
    name = python_type if isinstance(python_type, str) else python_type.__name__
    return {"float": "Real", "int": "Integer", "bool": "Boolean"}[name]


def units_from_msg(text: str) -> dict[str, tuple[str, str]]:
    """field -> (FMI unit, description) from a .msg file's comments: the first word of the comment
    when it is a unit (``# m/s``, ``# Pa, high-side pressure``), else no unit."""
    out = {}
    for line in text.splitlines():
        m = _FIELD.match(line)
        if not m:
            continue
        comment = m.group(3).strip()
        head = re.split(r"[,\s(]", comment, maxsplit=1)[0]
        unit = _UNIT_NAMES.get(head, head) if head in _KNOWN_UNITS else ""
        text = comment[len(head):].lstrip(" ,") if unit else comment  # the unit is the variable's own attribute
        out[m.group(2)] = (unit, text)
    return out


def contract_variables(units: dict[str, dict[str, tuple[str, str]]] | None = None) -> list[dict]:
    """The contract's inputs and outputs, in value-reference order: dicts with ``name``, ``group``,
    ``field``, ``type`` (Real | Integer | Boolean), ``causality`` (input | output), ``unit`` and
    ``description``. `units`: group -> `units_from_msg` of its message (empty: no units)."""
    units = units or {}
    out = []
    for group, names in INPUT_FIELDS.items():
        types = {f.name: f.type for f in fields(GROUPS[group])}
        for name in names:
            unit, text = units.get(group, {}).get(name, ("", ""))
            out.append({"name": f"{group}.{name}", "group": group, "field": name, "type": fmi_type(types[name]),
                        "causality": "input", "unit": unit, "description": text})
    for f in fields(PlantStateSample):
        unit, text = units.get("state", {}).get(f.name, ("", ""))
        out.append({"name": f"state.{f.name}", "group": "state", "field": f.name, "type": fmi_type(f.type),
                    "causality": "output", "unit": unit, "description": text})
    return out


def parameter_values(params) -> dict[str, float]:
    """The FMU parameters' values in a `BusParameters`."""
    return {name: float(getattr(getattr(params, section), field))
            for name, (section, field, _unit, _text) in PARAMETERS.items()}


def with_parameters(params, values: dict[str, float]):
    """`params` with the FMU parameters `values` (name -> SI value) applied."""
    from dataclasses import replace

    sections: dict[str, dict] = {}
    for name, value in values.items():
        section, field, _unit, _text = PARAMETERS[name]
        sections.setdefault(section, {})[field] = float(value)
    changes = {s: replace(getattr(params, s), **c) for s, c in sections.items()}
    return replace(params, **changes) if changes else params


__all__ = ["GROUPS", "INPUT_FIELDS", "PARAMETERS", "STEP_SIZE", "contract_variables", "fmi_type",
           "parameter_values", "units_from_msg", "with_parameters"]

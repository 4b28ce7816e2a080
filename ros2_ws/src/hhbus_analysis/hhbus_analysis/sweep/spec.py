"""A sweep's spec (issue 16): the sweepable parameters, kernels and designs, and the YAML spec
validated whole before anything runs (`load_spec`: unknown parameter, value out of range, empty
grid -> `SweepSpecError`, naming the file and key). See maps/studies/sensitivity.yaml, docs/studies.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from hhbus_analysis.catalogue import load_catalogue, read_yaml_mapping
from hhbus_analysis.variants import SWEEP_VARIANTS, variant
from hhbus_common.errors import HhbusError
from hhbus_driver.cycles import load_cycle

KERNELS = ("ideal", "closed_loop")
DESIGNS = ("one_at_a_time", "grid", "latin_hypercube")


# the sweep's named strategies (hhbus_analysis.variants; +regen: regenerative braking into the accumulator);
# any other strategy of the registry (a plugin, path/to/file.py:Class) is accepted too
STRATEGIES = SWEEP_VARIANTS


class SweepSpecError(HhbusError):
    """A sweep spec names an unknown parameter, a value out of range, or an empty design."""


@dataclass(frozen=True)
class Parameter:
    """One sweepable parameter: its type, its physical range (inclusive) and what it changes."""
    name: str
    kind: str            # "float", "unit:motor", "unit:pump", "unit:emotor", "choice"
    low: float = -math.inf
    high: float = math.inf
    choices: tuple = ()
    doc: str = ""
    kernels: tuple = KERNELS


PARAMETERS = {p.name: p for p in (
    Parameter("gear_ratio", "float", 1.0, 8.0, doc="e-motor/pump gear omega_EM/omega_pump (eq. 5.19)"),
    Parameter("vehicle_mass_kg", "float", 500.0, 40000.0, doc="gross vehicle mass (table 6.1)"),
    Parameter("passenger_load_kg", "float", 0.0, 10000.0, doc="added to the vehicle mass"),
    Parameter("grade_pct", "float", -30.0, 30.0, doc="constant road grade added to the cycle's (%)"),
    Parameter("air_density", "float", 0.5, 1.4, doc="kg/m^3 (Bogota 0.91, sea level 1.2)"),
    Parameter("accumulator_volume_l", "float", 1.0, 1000.0, doc="gas volume at precharge (eq. 5.8)"),
    Parameter("accumulator_precharge_bar", "float", 5.0, 400.0, doc="nitrogen precharge"),
    Parameter("emotor_iron_loss_scale", "float", 0.0, 10.0, doc="x the e-motor's iron loss coefficient"),
    Parameter("emotor_copper_loss_scale", "float", 0.0, 10.0, doc="x the e-motor's copper loss coefficient"),
    Parameter("oil_viscosity_scale", "float", 0.1, 10.0, doc="x the oil's dynamic viscosity (both units)"),
    Parameter("leakage_scale", "float", 0.0, 10.0, doc="x the slip coefficient C_s of both units (eq. 5.5)"),
    Parameter("friction_scale", "float", 0.0, 3.0, doc="x the friction coefficient C_f of both units"),
    Parameter("motor", "unit:motor", doc="catalogue motor id (maps/catalogue/motors.yaml)"),
    Parameter("pump", "unit:pump", doc="catalogue pump id"),
    Parameter("emotor", "unit:emotor", doc="catalogue e-motor id"),
    Parameter("cycle", "choice", doc="built-in cycle name or CSV path"),
    Parameter("strategy", "choice", choices=STRATEGIES, kernels=("closed_loop",), doc="displacement strategy"),
    Parameter("plant_model", "choice", choices=("quasi_static", "dynamic"), kernels=("closed_loop",),
              doc="the plant model (maps/dynamics.yaml)"),
)}


SETTINGS = {  # kernel settings: (low, high)
    "dt": (0.005, 1.0),
    "mesh": (5, 200),
    "grid": (5, 201),
}


DEFAULT_SETTINGS = {"dt": 0.1, "mesh": [30, 30], "grid": [31, 31]}


@dataclass
class SweepSpec:
    name: str
    path: str
    kernel: str
    design: str
    settings: dict
    cycles: list
    base: dict
    parameters: dict          # name -> list of values (one_at_a_time, grid) or [low, high] (latin_hypercube)
    samples: int = 0
    seed: int = 0


def _err(path, key, what) -> SweepSpecError:
    return SweepSpecError(f"{path}: key '{key}' {what}")


def check_value(name: str, value, path="spec", key=None, catalogue=None, kernel="ideal"):
    """`value` checked against parameter `name`'s type and range; returns it normalised."""
    key = key or name
    if name not in PARAMETERS:
        raise _err(path, key, f"names an unknown parameter {name!r} (known: {', '.join(PARAMETERS)})")
    p = PARAMETERS[name]
    if kernel not in p.kernels:
        raise _err(path, key, f"parameter {name!r} applies to kernel {', '.join(p.kernels)} only, not {kernel!r}")
    if p.kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise _err(path, key, f"must be a number, got {value!r}")
        if not p.low <= float(value) <= p.high:
            raise _err(path, key, f"= {value:g} is out of range for {name} [{p.low:g}, {p.high:g}]")
        return float(value)
    if not isinstance(value, str) or not value:
        raise _err(path, key, f"must be a name, got {value!r}")
    if p.kind.startswith("unit:"):
        kind = p.kind.split(":")[1]
        if catalogue is not None and value not in catalogue.of_kind(kind):
            raise _err(path, key, f"= {value!r} is not a catalogue {kind} (known: {', '.join(catalogue.of_kind(kind))})")
    elif name == "strategy" and value not in p.choices:
        try:
            if not variant(value).drives_hst:
                raise HhbusError("the sweep runs the HST")
        except HhbusError as exc:
            raise _err(path, key, f"= {value!r} is not one of {', '.join(p.choices)} nor a strategy plugin: {exc}") from None
    elif p.choices and value not in p.choices:
        raise _err(path, key, f"= {value!r} is not one of {', '.join(p.choices)}")
    elif name == "cycle":
        try:
            load_cycle(value)
        except HhbusError as exc:
            raise _err(path, key, f"= {value!r} is not a cycle: {exc}") from None
    return value


def load_spec(path, catalogue=None) -> SweepSpec:
    """Read and validate a sweep spec; every error names the file and key. Nothing is written."""
    path = Path(path)
    data = read_yaml_mapping(path, SweepSpecError, "sweep spec")
    allowed = {"name", "description", "kernel", "design", "settings", "cycles", "base", "parameters", "samples", "seed"}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise _err(path, unknown[0], f"is unknown (allowed: {', '.join(sorted(allowed))})")
    if catalogue is None:
        catalogue = load_catalogue()
    kernel = data.get("kernel", "ideal")
    if kernel not in KERNELS:
        raise _err(path, "kernel", f"= {kernel!r} is not one of {', '.join(KERNELS)}")
    design = data.get("design", "grid")
    if design not in DESIGNS:
        raise _err(path, "design", f"= {design!r} is not one of {', '.join(DESIGNS)}")
    settings = dict(DEFAULT_SETTINGS)
    raw_settings = data.get("settings") or {}
    if not isinstance(raw_settings, dict):
        raise _err(path, "settings", "must be a mapping")
    for key, value in raw_settings.items():
        if key not in SETTINGS:
            raise _err(path, f"settings.{key}", f"is unknown (allowed: {', '.join(SETTINGS)})")
        low, high = SETTINGS[key]
        items = value if key in ("mesh", "grid") else [value]
        if key in ("mesh", "grid") and (not isinstance(value, list) or len(value) != 2):
            raise _err(path, f"settings.{key}", f"must be [n, n], got {value!r}")
        for v in items:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not low <= v <= high:
                raise _err(path, f"settings.{key}", f"= {value!r} is out of range [{low:g}, {high:g}]")
        settings[key] = [int(v) for v in value] if key in ("mesh", "grid") else float(value)
    cycles = data.get("cycles", ["bogota_urban"])
    if not isinstance(cycles, list) or not cycles:
        raise _err(path, "cycles", "must be a non-empty list of cycle names or CSV paths")
    cycles = [check_value("cycle", c, path, "cycles", catalogue, kernel) for c in cycles]
    base = data.get("base") or {}
    if not isinstance(base, dict):
        raise _err(path, "base", "must map parameter names to values")
    base = {k: check_value(k, v, path, f"base.{k}", catalogue, kernel) for k, v in base.items()}
    params = data.get("parameters")
    if not isinstance(params, dict) or not params:
        raise _err(path, "parameters", "is an empty design: give at least one parameter with values")
    out = {}
    samples, seed = 0, 0
    for name, values in params.items():
        key = f"parameters.{name}"
        if name not in PARAMETERS:
            raise _err(path, key, f"names an unknown parameter {name!r} (known: {', '.join(PARAMETERS)})")
        if name == "cycle":
            raise _err(path, key, "is given by the top-level key 'cycles'")
        if not isinstance(values, list) or not values:
            raise _err(path, key, "is an empty grid: give a non-empty list of values")
        if design == "latin_hypercube":
            if PARAMETERS[name].kind != "float" or len(values) != 2:
                raise _err(path, key, "must be a numeric range [low, high] for a latin_hypercube")
            lo, hi = (check_value(name, v, path, key, catalogue, kernel) for v in values)
            if not lo < hi:
                raise _err(path, key, f"range [{lo:g}, {hi:g}] is empty")
            out[name] = [lo, hi]
        else:
            out[name] = [check_value(name, v, path, key, catalogue, kernel) for v in values]
    if design == "latin_hypercube":
        samples, seed = data.get("samples"), data.get("seed", 0)
        if isinstance(samples, bool) or not isinstance(samples, int) or not 1 <= samples <= 1_000_000:
            raise _err(path, "samples", f"must be an integer in [1, 1000000], got {samples!r}")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise _err(path, "seed", f"must be a non-negative integer, got {seed!r}")
    return SweepSpec(name=str(data.get("name", path.stem)), path=str(path), kernel=kernel, design=design,
                     settings=settings, cycles=cycles, base=base, parameters=out, samples=samples or 0, seed=seed)

"""Design studies at scale on Dask (issue 16): grids, one-at-a-time and Latin hypercube samples over
the bus's parameters, catalogue combinations, strategies, cycles and the plant model.

A spec (YAML, see maps/studies/sensitivity.yaml and docs/studies.md) is validated whole before
anything runs (`load_spec`: unknown parameter, value out of range, empty grid -> `SweepSpecError`).
It expands to runs (`expand`), each a plain configuration dict with a content hash. Each run is one
call of `run_one`: the in-process loop of the thesis' method, either
- kernel `ideal`: the batch kernel, the backward solution (eq. 5.12-5.20) of the cycle with the
  coarse optimal map's displacement schedule (section 7.1) against Dm = Dp = 1 (the ideal saving of
  section 8.3, `map_studies.ideal_saving`), or
- kernel `closed_loop`: `simulation.run_closed_loop` (fuzzy driver, a strategy, the plant) against
  the same loop with the `fixed` strategy.
`execute` runs them on dask.distributed (a LocalCluster on 127.0.0.1 sized to the cores, or the
cluster at `--scheduler`); `ResultStore` keeps one row per run, appended as rows arrive (a part
file per batch under DIR/results.parts/, compacted into DIR/results.parquet at the end), so an
interrupted sweep resumes with only the missing runs.
"""
from __future__ import annotations

import functools
import hashlib
import itertools
import json
import math
import os
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

from hhbus_analysis.variants import SWEEP_VARIANTS, variant
from hhbus_common.errors import HhbusError

KERNELS = ("ideal", "closed_loop")
DESIGNS = ("one_at_a_time", "grid", "latin_hypercube")
# the sweep's named strategies (hhbus_analysis.variants; +regen: regenerative braking into the accumulator);
# any other strategy of the registry (a plugin, path/to/file.py:Class) is accepted too
STRATEGIES = SWEEP_VARIANTS
RESULTS_FILE = "results.parquet"


class SweepSpecError(HhbusError):
    """A sweep spec names an unknown parameter, a value out of range, or an empty design."""


class CodeMismatchError(HhbusError):
    """A Dask worker computes with other model code than the sweep's runs name (their stamp's
    code_hash, the provenance hash of hhbus_plant.maps.provenance.CODE_MODULES): refused."""


class SchedulerLostError(HhbusError):
    """The Dask scheduler went away mid-sweep; the rows that arrived are stored, a rerun resumes."""


@functools.lru_cache(maxsize=1)
def local_code_hash() -> str:
    """This process's model-code hash, as `context_stamp` writes it into every run (computed once)."""
    from hhbus_plant.maps.provenance import code_hashes, combined_hash
    return combined_hash(code_hashes())[:24]


def _where() -> str:
    try:
        from distributed import get_worker
        return f"dask worker {get_worker().address}"
    except (ImportError, ValueError):
        return f"process {os.getpid()}"


def check_code(run: dict) -> None:
    """Refuse a run whose stamp names other model code than this process runs (`CodeMismatchError`,
    raised out of `run_one`, not stored as a failed row). A stamp without a code_hash is not checked."""
    stamp = run.get("stamp")
    expected = stamp.get("code_hash") if isinstance(stamp, dict) else None
    if expected is not None and local_code_hash() != expected:
        raise CodeMismatchError(
            f"{_where()} runs other model code (code hash {local_code_hash()}, the sweep's runs {expected}; "
            f"hhbus_plant.maps.provenance.CODE_MODULES): refused; run the sweep's commit on every worker host")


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
        from hhbus_driver.cycles import load_cycle
        try:
            load_cycle(value)
        except HhbusError as exc:
            raise _err(path, key, f"= {value!r} is not a cycle: {exc}") from None
    return value


def load_spec(path, catalogue=None) -> SweepSpec:
    """Read and validate a sweep spec; every error names the file and key. Nothing is written."""
    from hhbus_analysis.catalogue import read_yaml_mapping

    path = Path(path)
    data = read_yaml_mapping(path, SweepSpecError, "sweep spec")
    allowed = {"name", "description", "kernel", "design", "settings", "cycles", "base", "parameters", "samples", "seed"}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise _err(path, unknown[0], f"is unknown (allowed: {', '.join(sorted(allowed))})")
    if catalogue is None:
        from hhbus_analysis.catalogue import load_catalogue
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


def design_points(spec: SweepSpec) -> list[dict]:
    """The parameter changes of each run, before the cycles (one_at_a_time: the nominal point first)."""
    if spec.design == "one_at_a_time":
        points = [{}]
        for name, values in spec.parameters.items():
            points += [{name: v} for v in values]
        return points
    if spec.design == "grid":
        names = list(spec.parameters)
        return [dict(zip(names, combo)) for combo in itertools.product(*(spec.parameters[n] for n in names))]
    from scipy.stats import qmc

    names = list(spec.parameters)
    unit = qmc.LatinHypercube(d=len(names), seed=spec.seed).random(spec.samples)
    lows = np.array([spec.parameters[n][0] for n in names])
    highs = np.array([spec.parameters[n][1] for n in names])
    scaled = qmc.scale(unit, lows, highs)
    return [{n: float(row[i]) for i, n in enumerate(names)} for row in scaled]


def config_hash(config: dict) -> str:
    return hashlib.sha256(json.dumps(config, sort_keys=True, separators=(",", ":")).encode()).hexdigest()[:24]


def context_stamp(params, catalogue_dir=None) -> dict:
    """What besides the configuration decides a run's numbers: the parameter files, the catalogue
    files and the physics code (maps.provenance.CODE_MODULES). Part of every run's hash."""
    from hhbus_analysis.catalogue import FILES, default_catalogue_directory
    from hhbus_plant.maps.provenance import code_hashes, combined_hash

    directory = Path(catalogue_dir) if catalogue_dir is not None else default_catalogue_directory()
    digest = hashlib.sha256()
    for name in sorted(FILES.values()):
        digest.update(name.encode() + b"\0" + (directory / name).read_bytes())
    data = hashlib.sha256()  # every parameter YAML and fuzzy system of the data directory (dynamics.yaml too)
    for path in sorted(Path(params.source_directory).glob("*")):
        if path.suffix in (".yaml", ".fis"):
            data.update(path.name.encode() + b"\0" + path.read_bytes())
    return {"parameter_hash": params.source_hash, "data_hash": data.hexdigest()[:24],
            "catalogue_hash": digest.hexdigest()[:24], "code_hash": combined_hash(code_hashes())[:24]}


def expand(spec: SweepSpec, stamp: dict) -> list[dict]:
    """Every run of the spec: {"run_id", "cycle", "kernel", "settings", "changes", "stamp"}; run_ids unique."""
    runs, seen = [], set()
    for cycle in spec.cycles:
        for point in design_points(spec):
            changes = {**spec.base, **point}
            config = {"cycle": cycle, "kernel": spec.kernel, "settings": spec.settings, "changes": changes,
                      "stamp": stamp}
            run_id = config_hash(config)
            if run_id in seen:
                continue
            seen.add(run_id)
            runs.append({"run_id": run_id, **config})
    return runs


def apply_changes(params, catalogue, changes: dict):
    """The BusParameters of a run: catalogue units first, then every other change."""
    from hhbus_analysis.catalogue import with_components
    from hhbus_plant.params import BAR, PlantModelParameters

    p = with_components(params, catalogue, changes.get("motor"), changes.get("pump"), changes.get("emotor"))
    c = changes
    if "gear_ratio" in c:
        p = replace(p, transmission=replace(p.transmission, gear_ratio=c["gear_ratio"]))
    mass = c.get("vehicle_mass_kg", p.vehicle.mass) + c.get("passenger_load_kg", 0.0)
    if "air_density" in c or mass != p.vehicle.mass:
        p = p.with_vehicle(mass=mass, air_density=c.get("air_density", p.vehicle.air_density))
    if "accumulator_volume_l" in c or "accumulator_precharge_bar" in c:
        acc = replace(p.accumulator, gas_volume=c.get("accumulator_volume_l", p.accumulator.gas_volume * 1e3) * 1e-3,
                      precharge_pressure=c.get("accumulator_precharge_bar", p.accumulator.precharge_pressure / BAR) * BAR)
        if acc.precharge_pressure >= acc.max_pressure:
            raise HhbusError(f"accumulator precharge {acc.precharge_pressure / BAR:g} bar is not below its maximum "
                             f"{acc.max_pressure / BAR:g} bar")
        p = replace(p, accumulator=acc)
    e = p.emotor
    p = replace(p, emotor=replace(e, iron_loss_coefficient=e.iron_loss_coefficient * c.get("emotor_iron_loss_scale", 1.0),
                                  copper_loss_coefficient=e.copper_loss_coefficient * c.get("emotor_copper_loss_scale", 1.0)))
    units = {}
    for name in ("pump", "motor"):
        u = getattr(p, name)
        u = replace(u, oil_viscosity=u.oil_viscosity * c.get("oil_viscosity_scale", 1.0),
                    slip_coefficient=u.slip_coefficient * c.get("leakage_scale", 1.0),
                    friction_coefficient=u.friction_coefficient * c.get("friction_scale", 1.0))
        if u.friction_coefficient >= u.min_displacement_fraction:
            raise HhbusError(f"{name} friction coefficient {u.friction_coefficient:g} is not below its minimum "
                             f"displacement fraction {u.min_displacement_fraction:g}: no torque at low displacement")
        units[name] = u
    p = replace(p, **units)
    if "plant_model" in c:
        p = replace(p, plant=PlantModelParameters(model=c["plant_model"]))
    return p


def run_cycle(cycles: dict, name: str, dt: float, grade_pct: float | None):
    cycle = cycles[name]
    if abs(cycle.dt - dt) > 1e-12:
        cycle = cycle.resample(dt)
    if grade_pct:
        cycle = replace(cycle, grade=np.asarray(cycle.grade) + math.atan(grade_pct / 100.0))
    return cycle


def run_one(run: dict, params, cycles: dict, catalogue) -> dict:
    """One run: its row (configuration, hash, metrics; or its error). Deterministic: the same run
    gives the same numbers bit for bit, in this process or on any worker."""
    from hhbus_analysis.catalogue import component_mass
    from hhbus_plant.maps import build_optimal_map
    from hhbus_plant.solver import J_PER_KWH

    check_code(run)
    started = time.perf_counter()
    row = {"run_id": run["run_id"], "cycle": run["cycle"], "kernel": run["kernel"],
           "config_json": json.dumps({k: run[k] for k in ("cycle", "kernel", "settings", "changes", "stamp")},
                                     sort_keys=True),
           **{f"p_{k}": v for k, v in run["changes"].items()}}
    try:
        changes, settings = run["changes"], run["settings"]
        p = apply_changes(params, catalogue, changes)
        cycle = run_cycle(cycles, run["cycle"], settings["dt"], changes.get("grade_pct"))
        mesh, grid = settings["mesh"], settings["grid"]
        omap = build_optimal_map(p, mesh[0], mesh[1], grid[0], grid[1], tables=False)
        metrics = {"component_mass_kg": component_mass(p), "map_feasible_fraction": float(np.mean(omap.feasible))}
        if run["kernel"] == "ideal":
            from hhbus_analysis.map_studies import ideal_saving

            s = ideal_saving(cycle, p, omap)
            metrics.update(energy_fixed_kwh=s.energy_baseline / J_PER_KWH, energy_kwh=s.energy_map / J_PER_KWH,
                           saving_pct=s.saving_percent, outside_envelope_samples=float(s.outside_envelope_samples),
                           limit_samples=float(sum(s.map_limit_counts.values())))
        else:
            chosen = variant(changes.get("strategy", "fuzzy"))
            base, base_loop = closed_loop_run(variant("fixed"), cycle, p, settings["dt"], omap)
            if chosen.strategy == "fixed" and not chosen.regeneration:
                res, used = base, base_loop
            else:
                res, used = closed_loop_run(chosen, cycle, p, settings["dt"], omap)
            row["plant_model"] = p.plant.model  # the model the strategy ran on
            row["loop"], row["baseline_loop"] = used, base_loop  # hhbus_analysis.loop_choice
            e_b, e_s = base["energy_electric_kwh"], res["energy_electric_kwh"]
            metrics.update(energy_fixed_kwh=e_b, energy_kwh=e_s, saving_pct=100.0 * (e_b - e_s) / e_b if e_b else math.nan,
                           speed_error_pct=res["speed_error_pct"], em_speed_error_pct=res.get("em_speed_error_pct", math.nan),
                           max_pressure_bar=res["max_pressure_bar"], limit_samples=float(res["limit_violations"]))
        row.update({k: float(v) for k, v in metrics.items()}, status="ok", error=None)
    except Exception as exc:  # a failed run is a row with its error, not a crash
        row.update(status="failed", error=f"{type(exc).__name__}: {exc}")
    row["wall_s"] = time.perf_counter() - started
    return row


def closed_loop_run(chosen, cycle, params, dt: float, omap) -> tuple[dict, str]:
    """The `closed_loop` kernel's loop of one variant (fuzzy driver, its strategy on `omap`, the
    plant of `params`): (its summary, the loop it ran on: hhbus_analysis.loop_choice)."""
    from hhbus_analysis.loop_choice import run_loop
    from hhbus_driver.driver import make_driver
    from hhbus_hst_ctrl.strategies import make_strategy
    from hhbus_plant.dynamic_plant import make_plant

    strategy = make_strategy(chosen.strategy, params, dt, optimal_map=omap, regeneration=chosen.regeneration)
    result, used = run_loop(chosen, cycle, params, dt, driver=make_driver(params, dt), strategy=strategy,
                            plant=make_plant(params, dt))
    return result.summary(), used


PARTS_DIR = "results.parts"  # the append-only journal beside results.parquet: one part file per batch of rows


class ResultStore:
    """The rows of a sweep, one per run_id, append-only (issue 30): each `flush` writes the rows
    added since the last one as one new part file, DIR/results.parts/part-<time_ns>-<pid>-<n>.parquet,
    atomically (temp file, fsync, rename); nothing already written is rewritten, so storing N rows
    costs O(N), not the O(N^2) of rewriting one file. `compact` (at the end of `execute`, also on
    Ctrl-C) writes DIR/results.parquet, every row of the dataset, atomically, and then deletes the
    parts it holds. The rows are read back as one table (`read_results`: pyarrow.dataset over
    results.parquet and the parts, schemas unified), the first row of each run_id kept: a crash
    between the compact file's rename and the parts' deletion leaves each of those rows twice on
    disk, once on read."""

    def __init__(self, directory):
        self.directory = Path(directory)
        self.path = self.directory / RESULTS_FILE
        self.parts = self.directory / PARTS_DIR
        self.rows: dict[str, dict] = {}
        self.pending: list[dict] = []
        self.write_s = 0.0          # s spent writing part files (the store's write cost)
        self.rows_written = 0
        self.parts_written = 0
        if result_files(self.directory):
            self.rows = {r["run_id"]: r for r in read_results(self.directory).to_pylist()}

    def add(self, row: dict) -> None:
        """A run's row; a run_id already stored is not stored again (one row per run)."""
        if row["run_id"] in self.rows:
            return
        self.rows[row["run_id"]] = row
        self.pending.append(row)

    def flush(self) -> Path | None:
        """The pending rows as one new part file (None when there are none)."""
        if not self.pending:
            return None
        started = time.perf_counter()
        self.parts.mkdir(parents=True, exist_ok=True)
        path = self.parts / f"part-{time.time_ns():020d}-{os.getpid()}-{self.parts_written:06d}.parquet"
        _write_parquet_atomic(path, self.pending)
        self.rows_written += len(self.pending)
        self.parts_written += 1
        self.pending = []
        self.write_s += time.perf_counter() - started
        return path

    def compact(self) -> Path:
        """DIR/results.parquet with every stored row (one per run_id), then the parts it holds deleted."""
        self.flush()
        self.directory.mkdir(parents=True, exist_ok=True)
        merged = result_files(self.directory)[1:] if self.path.is_file() else result_files(self.directory)
        _write_parquet_atomic(self.path, list(self.rows.values()))
        for part in merged:
            if part.parent == self.parts:
                part.unlink(missing_ok=True)
        return self.path


def _write_parquet_atomic(path: Path, rows: list[dict]) -> Path:
    import pyarrow as pa
    import pyarrow.parquet as pq
    from hhbus_common.files import atomic_write

    columns = sorted({k for r in rows for k in r})
    sink = pa.BufferOutputStream()
    pq.write_table(pa.Table.from_pylist([{c: r.get(c) for c in columns} for r in rows]), sink)
    return atomic_write(path, sink.getvalue().to_pybytes())


def result_files(directory) -> list[Path]:
    """The files of a sweep's results, in the order they were written: results.parquet, then the parts."""
    directory = Path(directory)
    files = [directory / RESULTS_FILE] if (directory / RESULTS_FILE).is_file() else []
    parts = directory / PARTS_DIR
    if parts.is_dir():
        files += sorted(p for p in parts.glob("part-*.parquet") if p.is_file())
    return files


def pq_rows_on_disk(directory) -> int:
    """The rows of every results file before deduplication (what the store holds on disk)."""
    import pyarrow.parquet as pq
    return sum(pq.ParquetFile(f).metadata.num_rows for f in result_files(directory))


def read_results(directory, _attempts: int = 5):
    """Every row of a sweep directory as one pyarrow Table (pyarrow.dataset over results.parquet and
    the part files, their schemas unified: a column all null in one part takes the type the others
    give it), one row per run_id (the first written kept). Safe beside a running sweep: a part
    deleted by its compaction while read is read again from the compact file."""
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.dataset as ds

    for attempt in range(_attempts):
        files = result_files(directory)
        if not files:
            return pa.table({"run_id": pa.array([], pa.string())})
        try:
            datasets = [ds.dataset(str(f), format="parquet") for f in files]
            schema = pa.unify_schemas([d.schema for d in datasets], promote_options="permissive")
            table = ds.dataset([str(f) for f in files], schema=schema, format="parquet").to_table()
            break
        except (FileNotFoundError, OSError):
            if attempt == _attempts - 1:
                raise
            time.sleep(0.05)
    if table.num_rows == 0:
        return table
    index = pa.array(np.arange(table.num_rows))
    first = table.append_column("_row", index).group_by("run_id").aggregate([("_row", "min")])
    keep = pc.sort_indices(first["_row_min"])
    return table.take(pc.take(first["_row_min"], keep))


class ProgressBar:
    """One line on stderr: done/total, failures, runs per second, time left."""

    def __init__(self, total: int, enabled: bool = True):
        self.total, self.enabled = total, enabled
        self.done = self.failed = 0
        self.start = self.last = time.monotonic()

    def update(self, failed: bool = False, force: bool = False) -> None:
        self.done += 1
        self.failed += int(failed)
        now = time.monotonic()
        if not self.enabled or (not force and now - self.last < 0.2 and self.done < self.total):
            return
        self.last = now
        rate = self.done / max(now - self.start, 1e-9)
        left = (self.total - self.done) / rate if rate > 0 else 0.0
        frac = self.done / self.total if self.total else 1.0
        bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
        sys.stderr.write(f"\r[{bar}] {self.done}/{self.total} runs, {self.failed} failed, {rate:5.2f} runs/s, "
                         f"{left:5.0f} s left ")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


# Dask's nanny exports MALLOC_TRIM_THRESHOLD_=65536 to its workers; a fixed trim threshold also
# freezes glibc's mmap threshold at 128 KiB, so every large numpy temporary of the map search is a
# fresh mmap with its page faults (a run took ~15 % longer with it, measured in one process). The
# workers keep glibc's defaults, like the process that runs a sweep serially. The statistical
# profiler (a stack sample every 10 ms) is off: nobody looks at a dashboard here.
WORKER_CONFIG = {"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
                 "distributed.worker.profile.enabled": False}


def local_cluster(workers: int | None = None):
    """A LocalCluster on 127.0.0.1 (worker processes, one thread each, dashboard off)."""
    import dask
    from distributed import LocalCluster

    import signal

    n = workers or os.cpu_count() or 1
    # the worker processes inherit SIGINT ignored: Ctrl-C (sent to the whole process group by a
    # terminal) interrupts only this process, which saves the rows and then stops the cluster
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with dask.config.set(WORKER_CONFIG):
            return LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                                dashboard_address=None, silence_logs=40)
    finally:
        signal.signal(signal.SIGINT, previous)


INTERRUPT_POLL_S = 0.05  # s: how often the Dask loop looks for Ctrl-C (and new results) when none arrived


@contextmanager
def _interrupt_at_safe_points():
    """Ctrl-C (SIGINT) as a flag the Dask loop reads between results (yields its reader), so the
    KeyboardInterrupt is raised in our loop, not wherever the signal lands inside distributed's
    threads and callbacks (one landing there was swallowed: the sweep ran to its end, exit 0). Only
    while SIGINT has Python's default handler (a shell's background job ignores it, and keeps doing
    so), and only in the main thread."""
    import signal
    import threading

    flag = threading.Event()
    if threading.current_thread() is not threading.main_thread() \
            or signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        yield flag.is_set
        return
    previous = signal.signal(signal.SIGINT, lambda _signum, _frame: flag.set())
    try:
        yield flag.is_set
    finally:
        signal.signal(signal.SIGINT, previous)


@dataclass
class SweepOutcome:
    total: int
    skipped: int
    ran: int
    failed: int
    wall_s: float
    store: ResultStore = field(repr=False, default=None)


def execute(runs: list[dict], params, cycles: dict, catalogue, store: ResultStore, client=None,
            progress: bool = True, flush_every_s: float = 1.0, on_row: Callable | None = None) -> SweepOutcome:
    """Run every run not yet in `store` on the Dask `client` (default: in this process, one after
    the other, through `batch.run_batch`); rows go to the store as they arrive, a part file at most
    every `flush_every_s`, compacted at the end (also when interrupted or the scheduler is lost:
    `SchedulerLostError`). A worker lost mid-run: the scheduler runs its tasks again elsewhere
    (run_id is the task key: one row per run, never two). Workers with other model code than the
    runs' stamps: `CodeMismatchError` before any run (`check_workers`)."""
    todo = [r for r in runs if r["run_id"] not in store.rows]
    outcome = SweepOutcome(total=len(runs), skipped=len(runs) - len(todo), ran=0, failed=0, wall_s=0.0, store=store)
    bar = ProgressBar(len(todo), progress)
    started = last_flush = time.monotonic()

    def take(row):
        nonlocal last_flush
        store.add(row)
        outcome.ran += 1
        outcome.failed += row["status"] != "ok"
        bar.update(row["status"] != "ok")
        if on_row is not None:
            on_row(row)
        if time.monotonic() - last_flush >= flush_every_s:
            store.flush()
            last_flush = time.monotonic()

    try:
        if client is None:  # in this process: the batch entry point, one run after the other
            from hhbus_analysis.batch import run_batch

            run_batch(todo, workers=1, params=params, cycles=cycles, catalogue=catalogue,
                      on_result=lambda _index, row: take(row))
        elif todo:
            from concurrent.futures import CancelledError

            from distributed import as_completed

            check_workers(client, todo)
            shared = client.scatter([params, cycles, catalogue], broadcast=True)
            futures = [client.submit(run_one, run, *shared, key=f"hhbus-run-{run['run_id']}", pure=False, retries=3)
                       for run in todo]
            with _interrupt_at_safe_points() as interrupted:
                pending = as_completed(futures)
                while not pending.is_empty():
                    if interrupted():
                        raise KeyboardInterrupt
                    done = pending.next_batch(block=False)
                    if not done:
                        time.sleep(INTERRUPT_POLL_S)
                    for future in done:
                        try:
                            row = future.result()
                        # distributed: "... cancelled for reason: scheduler-connection-lost", or the result's
                        # fetch cut (CommClosedError, an OSError; run_one returns its own errors as rows)
                        except (CancelledError, OSError) as exc:
                            raise SchedulerLostError(
                                f"the Dask scheduler {client.scheduler.address} was lost mid-sweep "
                                f"({str(exc).splitlines()[0] if str(exc) else type(exc).__name__}); "
                                f"{len(store.rows)} rows are stored in {store.directory}: rerun to resume") from None
                        take(row)
                        future.release()
    finally:
        bar.close()
        if outcome.ran or not store.path.is_file() or store.parts.is_dir():
            store.compact()
        outcome.wall_s = time.monotonic() - started
    return outcome


def check_workers(client, runs: list[dict]) -> None:
    """Before any run is submitted: every worker of the cluster must compute with the model code the
    runs' stamps name (`local_code_hash` on each worker); otherwise `CodeMismatchError` naming them.
    A worker that joins later is checked by each run it takes (`check_code`)."""
    expected = {r["stamp"].get("code_hash") for r in runs if isinstance(r.get("stamp"), dict)} - {None}
    if not expected:
        return
    bad = {address: h for address, h in client.run(local_code_hash).items() if h not in expected}
    if bad:
        raise CodeMismatchError(
            f"dask worker(s) {', '.join(f'{a} (code hash {h})' for a, h in sorted(bad.items()))} run other model "
            f"code than the sweep's runs ({', '.join(sorted(expected))}; hhbus_plant.maps.provenance.CODE_MODULES): "
            f"refused; run the sweep's commit on every worker host")


def load_cycles(names, dt: float | None = None) -> dict:
    from hhbus_driver.cycles import load_cycle
    return {name: load_cycle(name, dt=dt) for name in names}


def study_rows(store_or_rows) -> list[dict]:
    rows = store_or_rows.rows.values() if isinstance(store_or_rows, ResultStore) else store_or_rows
    return [r for r in rows if r.get("status") == "ok"]


def sensitivity_table(rows: list[dict], spec: SweepSpec) -> list[dict]:
    """Per cycle and parameter value: the saving and its change from the nominal run (one_at_a_time),
    and per cycle the band (min, nominal, max) of the saving over every run."""
    out = []
    for cycle in spec.cycles:
        mine = [r for r in rows if r["cycle"] == cycle]
        changes = {r["run_id"]: json.loads(r["config_json"])["changes"] for r in mine}
        nominal = [r for r in mine if changes[r["run_id"]] == spec.base]
        nom = nominal[0]["saving_pct"] if nominal else math.nan
        for r in mine:
            delta = {k: v for k, v in changes[r["run_id"]].items() if spec.base.get(k) != v}
            out.append({"cycle": cycle, "change": delta, "saving_pct": r["saving_pct"],
                        "delta_pct": r["saving_pct"] - nom, "energy_kwh": r["energy_kwh"]})
    return out


def saving_bands(rows: list[dict], spec: SweepSpec) -> dict:
    bands = {}
    for cycle in spec.cycles:
        table = [t for t in sensitivity_table(rows, spec) if t["cycle"] == cycle]
        if not table:
            continue
        nominal = [t["saving_pct"] for t in table if not t["change"]]
        values = [t["saving_pct"] for t in table]
        bands[cycle] = {"nominal_pct": nominal[0] if nominal else math.nan, "min_pct": min(values),
                        "max_pct": max(values), "runs": len(values)}
    return bands


def sensitivity_markdown(rows: list[dict], spec: SweepSpec) -> str:
    """A Markdown table of a one-at-a-time study: per cycle the nominal saving, its band, and the
    saving at each parameter value."""
    table = sensitivity_table(rows, spec)
    bands = saving_bands(rows, spec)
    columns = [(name, value) for name, values in spec.parameters.items() for value in values]
    head = "| cycle | saving | band | " + " | ".join(f"{n} {v:g}" if isinstance(v, float) else f"{n} {v}"
                                                   for n, v in columns) + " |"
    lines = [head, "| --- | ---: | ---: | " + " | ".join("---:" for _ in columns) + " |"]
    for cycle, band in bands.items():
        cells = []
        for name, value in columns:
            hit = [t for t in table if t["cycle"] == cycle and t["change"] == {name: value}]
            cells.append(f"{hit[0]['saving_pct']:.1f} %" if hit else "-")
        lines.append(f"| {cycle} | {band['nominal_pct']:.1f} % | {band['min_pct']:.1f} .. {band['max_pct']:.1f} % | "
                     + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_tornado(rows: list[dict], spec: SweepSpec, directory) -> list:
    """Tornado of the saving's sensitivities per cycle: for each parameter the change of the saving
    (percentage points) at each of its values against the nominal run."""
    from hhbus_common.figures import FigureWriter, pyplot

    plt = pyplot()
    writer = FigureWriter(directory)
    table = sensitivity_table(rows, spec)
    names = list(spec.parameters)
    fig, axes = plt.subplots(1, len(spec.cycles), figsize=(4.2 * len(spec.cycles), 0.5 * len(names) + 2.0),
                             squeeze=False, sharey=True)
    def deltas(rows_of_cycle, name):
        return [(t["change"][name], t["delta_pct"]) for t in rows_of_cycle if set(t["change"]) == {name}]

    # one order for every panel (they share the y axis): the largest swing over all cycles on top
    names.sort(key=lambda n: max((abs(d) for _v, d in deltas(table, n)), default=0.0))
    for ax, cycle in zip(axes[0], spec.cycles):
        mine = [t for t in table if t["cycle"] == cycle]
        nominal = [t["saving_pct"] for t in mine if not t["change"]]
        spans = [(name, deltas(mine, name)) for name in names]
        for i, (name, values) in enumerate(spans):
            deltas_of_name = values
            for value, d in deltas_of_name:
                ax.barh(i, d, color="tab:red" if d < 0 else "tab:green", alpha=0.7)
                ax.text(d, i, f" {value:g}" if isinstance(value, float) else f" {value}", va="center", fontsize=7,
                        ha="left" if d >= 0 else "right")
        ax.set_yticks(range(len(spans)), [s[0] for s in spans], fontsize=8)
        ax.axvline(0.0, color="k", lw=0.8)
        ax.set(xlabel="change of the saving (percentage points)",
               title=f"{cycle}: nominal {nominal[0]:.1f} %" if nominal else cycle)
    writer.save(fig, "tornado.png")
    return writer.paths


def plot_pareto(rows: list[dict], directory, name: str = "pareto.png") -> list:
    """Energy against component mass over every successful run, the Pareto front in red."""
    from hhbus_analysis.selection import pareto_front
    from hhbus_common.figures import FigureWriter, pyplot

    plt = pyplot()
    writer = FigureWriter(directory)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for cycle in sorted({r["cycle"] for r in rows}):
        mine = [r for r in rows if r["cycle"] == cycle]
        mass = np.array([r["component_mass_kg"] for r in mine])
        energy = np.array([r["energy_kwh"] for r in mine])
        points = ax.scatter(mass, energy, s=10, label=cycle)
        front = pareto_front(mass, energy)
        order = np.argsort(mass[front])
        ax.plot(mass[front][order], energy[front][order], "-", color=points.get_facecolor()[0], lw=1.5)
    ax.set(xlabel="pump + motor + e-motor mass (kg)", ylabel="cycle energy (kWh)",
           title="Energy against component mass (lines: Pareto fronts)")
    ax.legend(fontsize=7)
    writer.save(fig, name)
    return writer.paths

"""One run of a sweep (issue 16): `run_one` turns a run's configuration into its row (its metrics,
or its error), deterministic bit for bit in this process or on any Dask worker, either
- kernel `ideal`: the backward solution (eq. 5.12-5.20) of the cycle with the coarse optimal map's
  displacement schedule (section 7.1) against Dm = Dp = 1 (`map_studies.ideal_saving`), or
- kernel `closed_loop`: the closed loop (fuzzy driver, a strategy, the plant) against the same loop
  with `fixed`, each on the compiled loop where it compiles (hhbus_analysis.loop_choice; the row's
  `loop` and `baseline_loop`).
A run whose stamp names other model code than this process runs is refused (`check_code`).
"""
from __future__ import annotations

import functools
import json
import math
import os
import time
from dataclasses import replace

import numpy as np

from hhbus_analysis.catalogue import component_mass, with_components
from hhbus_analysis.map_studies import ideal_saving
from hhbus_analysis.variants import variant
from hhbus_common.errors import HhbusError
from hhbus_driver.cycles import load_cycle
from hhbus_plant.maps import build_optimal_map
from hhbus_plant.maps.provenance import code_hashes, combined_hash
from hhbus_plant.params import BAR, PlantModelParameters
from hhbus_plant.solver import J_PER_KWH

class CodeMismatchError(HhbusError):
    """A Dask worker computes with other model code than the sweep's runs name (their stamp's
    code_hash, the provenance hash of hhbus_plant.maps.provenance.CODE_MODULES): refused."""


@functools.lru_cache(maxsize=1)
def local_code_hash() -> str:
    """This process's model-code hash, as `context_stamp` writes it into every run (computed once)."""
    return combined_hash(code_hashes())[:24]


def _where() -> str:
    try:
        from distributed import get_worker  # deferred: distributed, optional (a Dask worker only)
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


def apply_changes(params, catalogue, changes: dict):
    """The BusParameters of a run: catalogue units first, then every other change."""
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
        omap = run_map(params, catalogue, changes, p, mesh, grid)
        metrics = {"component_mass_kg": component_mass(p), "map_feasible_fraction": float(np.mean(omap.feasible))}
        if run["kernel"] == "ideal":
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


# the keys of a run's changes that leave the optimal map as it is (the cycle, the strategy, the plant model)
NOT_IN_MAP = ("strategy", "plant_model", "grade_pct", "cycle")
_MAPS: dict = {}
MAPS_KEPT = 16  # maps kept per process (a 100 x 100 map without tables: ~1 MB)


def run_map(params, catalogue, changes: dict, p, mesh, grid):
    """The coarse optimal map of a run (`p`: the run's parameters, from `params` and `changes`), built
    once per process for every run of the same parameter point and settings (each cycle and
    strategy of it): the map depends on the parameters alone; the build is deterministic, so a kept
    map is the map a new build gives."""
    key = (id(params), id(catalogue), json.dumps({k: v for k, v in changes.items() if k not in NOT_IN_MAP},
                                                 sort_keys=True), tuple(mesh), tuple(grid))
    if key not in _MAPS:
        if len(_MAPS) >= MAPS_KEPT:
            _MAPS.pop(next(iter(_MAPS)))
        _MAPS[key] = (params, catalogue, build_optimal_map(p, mesh[0], mesh[1], grid[0], grid[1], tables=False))
    return _MAPS[key][2]


def closed_loop_run(chosen, cycle, params, dt: float, omap) -> tuple[dict, str]:
    """The `closed_loop` kernel's loop of one variant (fuzzy driver, its strategy on `omap`, the
    plant of `params`): (its summary, the loop it ran on: hhbus_analysis.loop_choice)."""
    # deferred: numba's compiled loop and the controllers, which the `ideal` kernel (and a Dask worker
    # that only runs it) does not need
    from hhbus_analysis.loop_choice import run_loop
    from hhbus_driver.driver import make_driver
    from hhbus_hst_ctrl.strategies import make_strategy
    from hhbus_plant.dynamic_plant import make_plant

    strategy = make_strategy(chosen.strategy, params, dt, optimal_map=omap, regeneration=chosen.regeneration)
    result, used = run_loop(chosen, cycle, params, dt, driver=make_driver(params, dt), strategy=strategy,
                            plant=make_plant(params, dt))
    return result.summary(), used


def load_cycles(names, dt: float | None = None) -> dict:
    return {name: load_cycle(name, dt=dt) for name in names}

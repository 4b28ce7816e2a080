"""Compare the displacement strategies on one cycle (thesis section 8; issues 7 and 9).

Every variant runs the same closed loop (fuzzy driver, strategy, plant): in-process by default,
or through the ROS graph. Variants: the four strategies in drive mode (`fixed`, `ideal`, `fuzzy`,
`pi`), `fuzzy+regen` (the fuzzy controller with regenerative braking and launch assist from
the accumulator) and `electric` (the same bus and e-motor with a fixed reduction, regenerating
directly; future work 5), `power_split` and `power_split+regen` (the power-split transmission of
issue 17, its map's strategy, without and with regenerative braking through the locked-up train;
docs/power_split.md). Savings are against `fixed`, the HST without optimisation.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

from hhbus_analysis import dp_bound, study_cache
# the tables and the figures live in their own modules; their names are compare's too, as before the split
from hhbus_analysis.compare_plots import plot_comparison
from hhbus_analysis.compare_tables import (CONTROL_COLUMNS, QUASI_STATIC_COLUMNS, TABLE_COLUMNS, THESIS,
                                           format_value, markdown_report, quasi_static_values, table_text,
                                           thesis_text)
from hhbus_analysis.dp_bound import BOUNDS
from hhbus_analysis.loop_choice import OBJECTS, compiled_reason, requested, run_loop
from hhbus_analysis.metrics import J_PER_KWH
from hhbus_analysis.study_pool import Job, run_jobs
from hhbus_common.errors import ArgumentError
from hhbus_driver.cycles import load_cycle
from hhbus_driver.driver import make_driver
from hhbus_hst_ctrl.strategies import make_strategy
from hhbus_plant.params import PLANT_MODELS, PlantModelParameters, load_parameters
from hhbus_plant.transmissions import TRANSMISSIONS, make_transmission_plant  # `--transmission` of run, compare and results
# the one registry of variants (issue 25): names and their parts (driver, strategy, transmission,
# regeneration, coast policy); `thesis` is fuzzy_thesis with the thesis' driver; a plugin's name is a variant too
from hhbus_analysis.variants import VARIANTS, variant as parse_variant
from hhbus_common.data_directory import DataDirectory

SERIES = ("time", "vehicle_speed", "emotor_speed", "motor_displacement_fraction", "pump_displacement_fraction",
          "emotor_electric_power", "pressure", "total_efficiency", "accumulator_pressure",
          "accumulator_state_of_charge", "valve_mode", "accelerator_pedal", "brake_pedal")


@dataclass
class VariantResult:
    variant: str
    summary: dict
    balance: dict
    series: dict  # name -> array over steps 1..N (plus reference_speed, reference_emotor_speed)
    # issue 13: the same variant on the quasi-static plant, run beside it (compare(quasi_static=...)); not in compare.json
    quasi_static: "VariantResult | None" = None
    run: object = None  # the ClosedLoopResult itself (run_variant(keep_run=True): the Python API); not in compare.json


def select_transmissions(variants, transmissions: str | None):
    """The variants whose transmission is in the comma-separated `transmissions` (None or "": all);
    ArgumentError naming an unknown transmission or a selection that leaves nothing."""
    if not transmissions:
        return tuple(variants)
    chosen = [t.strip() for t in transmissions.split(",") if t.strip()]
    for t in chosen:
        if t not in TRANSMISSIONS:
            raise ArgumentError(f"argument --transmission: {t!r} is not one of {', '.join(TRANSMISSIONS)}")
    kept = tuple(v for v in variants if parse_variant(v).transmission in chosen)
    if not kept:
        raise ArgumentError(f"argument --transmission: no variant of {', '.join(chosen)} among {', '.join(variants)}")
    return kept


def run_variant(variant: str, cycle_name: str, dt: float = 0.01, maps_dir=None,
                plant_model: str | None = None, coast_policy: str | None = None,
                duration_s: float = 0.0, keep_run: bool = False, loop: str | None = None) -> VariantResult:
    """One variant on one cycle, in-process (no ROS); `maps_dir`: a DataDirectory or path (default maps/);
    `plant_model`: dynamic | quasi_static (default: the parameters' plant.model); `coast_policy`: the
    strategy's on the HST (Variant.with_coast_policy; None: its own); `duration_s`: only the cycle's first
    seconds (0: the whole cycle); `loop`: auto (the compiled loop where the variant compiles) | compiled |
    objects (hhbus_analysis.loop_choice; the summary's `loop` says which ran); `keep_run`: the run itself
    as `.run` (the Python API)."""
    v = parse_variant(variant).with_coast_policy(coast_policy)
    data = DataDirectory.resolve(maps_dir)
    # the parameters and the map read once per process while their files are unchanged (study_cache)
    params = with_plant_model(study_cache.parameters(data), plant_model)  # regeneration too (both models have it)
    cycle = load_cycle(cycle_name, dt=dt).head(duration_s)
    omap = study_cache.optimal_map(data, params) if v.strategy != "power_split" else None
    strategy = make_strategy(v.strategy, params, dt, optimal_map=omap, data=data, regeneration=v.regeneration,
                             coast_policy=v.coast_policy)
    plant = make_transmission_plant(params, dt, v.transmission)
    driver = make_driver(params, dt, data=data, variant=v.driver)
    result, used = run_loop(v, cycle, params, dt, driver=driver, strategy=strategy, plant=plant, data=data, loop=loop)
    summary = result.summary()
    summary["strategy"] = variant
    summary["loop"] = used
    summary["plant_model"] = {"hst": params.plant.model, "electric": "electric_drive"}.get(v.transmission, v.transmission)
    summary["transmission"] = v.transmission
    if v.electric:
        summary["em_speed_error_pct"] = math.nan  # no transmission ratio to control: not defined
        summary["em_speed_tracking_error_pct"] = math.nan
    balance = result.plant.energy_balance()
    summary["friction_brake_kwh"] = balance["brake"] / J_PER_KWH
    summary["accumulator_end_kwh"] = balance["accumulator_stored"] / J_PER_KWH
    summary["balance_residual_pct"] = 100.0 * balance["residual"] / balance["wheel"] if balance["wheel"] > 0 else math.nan
    # issue 13: the losses of the spinning units while the HST carries no drive torque, the battery's
    # own loss, and the coast/brake policy that decides them (the electric bus's machine stays energised)
    summary["idle_coast_loss_kwh"] = balance.get("idle_coast", math.nan) / J_PER_KWH
    summary["battery_loss_kwh"] = balance.get("battery_loss", math.nan) / J_PER_KWH
    summary["coast_policy"] = "hold" if v.electric else strategy.coast_policy
    series = {name: result.series(name)[1:] for name in SERIES}
    series["reference_speed"] = result.series("reference_speed", "references")
    series["reference_emotor_speed"] = result.series("reference_emotor_speed", "hst_commands")
    return VariantResult(variant, summary, balance, series, run=result if keep_run else None)


def with_plant_model(params, plant_model: str | None):
    """`params` with plant.model set to `plant_model` (None or "": unchanged); ParameterError if unknown."""
    if not plant_model:
        return params
    if plant_model not in PLANT_MODELS:
        raise ArgumentError(f"argument --plant-model: {plant_model!r} is not one of {', '.join(PLANT_MODELS)}")
    return replace(params, plant=PlantModelParameters(plant_model))


def variant_jobs(cycle_name: str, variants, dt: float = 0.01, maps_dir=None, plant_model: str | None = None,
                 quasi_static=(), coast_policy: str | None = None, duration_s: float = 0.0,
                 loop: str | None = None, bounds: bool = False) -> list[Job]:
    """The runs of `compare` as study_pool jobs: every variant; those of `quasi_static` on the HST again on
    the quasi-static plant (unless the rows run quasi-static already); with `bounds` the DP bounds."""
    data = DataDirectory.resolve(maps_dir)
    params = with_plant_model(load_parameters(data), plant_model)
    seconds = duration_s or load_cycle(cycle_name).duration
    also = ([v for v in variants if v in quasi_static and parse_variant(v).drives_hst]
            if params.plant.model != "quasi_static" else [])
    jobs = []
    for v, model in [(v, plant_model) for v in variants] + [(v, "quasi_static") for v in also]:
        chosen = parse_variant(v).with_coast_policy(coast_policy)
        compiled = requested(loop) != OBJECTS and compiled_reason(chosen, with_plant_model(params, model)) is None
        jobs.append(Job(run_variant, (v, cycle_name, dt, maps_dir, model, coast_policy, duration_s), {"loop": loop},
                        f"{cycle_name} {v}" + (" (quasi_static)" if model == "quasi_static" else ""),
                        seconds * (0.01 / dt) * (COMPILED_COST if compiled else 1.0)))
    if bounds:
        jobs.append(Job(bound_results, (cycle_name, maps_dir), {}, f"{cycle_name} {' and '.join(BOUNDS)}",
                        seconds * BOUND_COST))
    return jobs


COMPILED_COST, BOUND_COST = 0.08, 0.3  # a job's cost against the objects' loop (the order only; bench/studies.py)


def collect(jobs: list[Job], results: list, variants) -> list[VariantResult]:
    """`variant_jobs`' results as compare's rows: the variants in order, each with its run on the
    quasi-static plant as `.quasi_static`, the bounds after them, the savings added."""
    rows, beside, bounds = [], {}, []
    for job, r in zip(jobs, results):
        if job.fn is bound_results:
            bounds += r
        elif job.args[4] == "quasi_static" and len(rows) >= len(variants):
            beside[r.variant] = r
        else:
            rows.append(r)
    for r in rows:
        extra = beside.get(r.variant)
        if extra is not None and r.summary.get("plant_model") != extra.summary.get("plant_model"):
            r.quasi_static = extra
    rows += bounds
    add_savings(rows)
    if bounds:
        add_bound_shares(rows)
    return rows


def compare(cycle_name: str, variants=VARIANTS, dt: float = 0.01, maps_dir=None, workers: int | None = None,
            progress=None, plant_model: str | None = None, quasi_static=(),
            coast_policy: str | None = None, duration_s: float = 0.0, loop: str | None = None,
            bounds: bool = False) -> list[VariantResult]:
    """Run the variants (on one process pool, one worker per core by default: hhbus_analysis.study_pool)
    and add the savings; `duration_s`: only the cycle's first seconds (0: the whole cycle); `loop`:
    run_variant's; `bounds`: the DP bounds too, in the same pool, after the variants, with their shares.

    `quasi_static`: variants (of `variants`) also run on the quasi-static plant, in the same pool, each
    attached to its row as `.quasi_static` with its saving against the quasi-static `fixed` (issue 13);
    none for another transmission (its own plant) or where the row ran quasi-static (the same run twice).
    `coast_policy`: every HST variant's (Variant.with_coast_policy; None: each strategy's own).
    `progress(done, total, label)` as each run finishes."""
    jobs = variant_jobs(cycle_name, variants, dt, maps_dir, plant_model, quasi_static, coast_policy, duration_s,
                        loop, bounds)
    done = [0]

    def step(job, _result, _seconds):
        done[0] += 1
        if progress:
            progress(done[0], len(jobs), job.label)

    return collect(jobs, run_jobs(jobs, workers, progress=step), variants)


def add_savings(results: list[VariantResult]) -> None:
    baseline = next((r for r in results if r.variant == "fixed"), None)
    for r in results:
        s = r.summary
        s["saving_pct"] = (100.0 * (1.0 - s["energy_electric_kwh"] / baseline.summary["energy_electric_kwh"])
                           if baseline is not None else math.nan)
        s["thesis"] = THESIS.get(r.variant, {})
    beside = [r.quasi_static for r in results if r.quasi_static is not None]
    if beside:
        add_savings(beside)  # against the quasi-static `fixed`


FOLLOWS_CYCLE_PCT = 5.0  # speed error (%) above which a run is not counted as driving the cycle


def bound_results(cycle_name: str, maps_dir=None, dt: float | None = None) -> list[VariantResult]:
    """Both DP bounds of the cycle (`dp_bound`: drive only; `dp_bound_regen`: with the accumulator; in
    BOUNDS order) on the quasi-static plant, with their grid-halving convergence checks
    (`dp_bound.bounds`), as VariantResults (no series) for the table and JSON."""
    params = with_plant_model(study_cache.parameters(DataDirectory.resolve(maps_dir)), "quasi_static")
    cycle = load_cycle(cycle_name)
    rows = []
    for b in dp_bound.bounds(params, cycle, dt):
        summary = {"strategy": b.variant, "cycle": b.cycle, "energy_electric_kwh": b.energy_electric_kwh,
                   "kwh_per_km": b.energy_electric_kwh / (cycle.distance / 1e3) if cycle.distance > 0 else math.nan,
                   "speed_error_pct": 0.0, "em_speed_error_pct": math.nan, "limit_violations": 0,
                   "plant_model": "quasi_static", "dp_dt_s": b.dt, "dp_grid": b.grid,
                   "dp_energy_coarse_kwh": b.energy_coarse_kwh, "dp_convergence_pct": b.convergence_pct,
                   "dp_uncarried_steps": b.uncarried_steps}
        rows.append(VariantResult(b.variant, summary, {}, {}))
    return rows


def add_bound_shares(results: list[VariantResult]) -> None:
    """Per variant `saving_pct_of_bound`: its saving against `fixed` as a share (%) of the bound's,
    the drive variants against `dp_bound`, the regenerating ones against `dp_bound_regen`; NaN for
    another powertrain (the electric bus, the power split: the bounds are the HST's), a run more than FOLLOWS_CYCLE_PCT off the cycle (it did
    not drive it) and where no bound or no saving is there."""
    by = {r.variant: r.summary for r in results}
    for r in results:
        if r.variant not in BOUNDS and not parse_variant(r.variant).drives_hst:
            r.summary["saving_pct_of_bound"] = math.nan  # another powertrain (electric, power split)
            continue
        regenerates = r.variant == "dp_bound_regen" or (r.variant not in BOUNDS and parse_variant(r.variant).regeneration)
        bound = by.get("dp_bound_regen" if regenerates else "dp_bound")
        share = math.nan
        if r.summary.get("speed_error_pct", 0.0) > FOLLOWS_CYCLE_PCT:
            pass  # it did not drive the cycle (the thesis driver): its energy is not comparable
        elif bound is not None and bound.get("saving_pct", math.nan) > 0:
            share = 100.0 * r.summary["saving_pct"] / bound["saving_pct"]
        r.summary["saving_pct_of_bound"] = share


__all__ = ["VariantResult", "run_variant", "compare", "variant_jobs", "collect", "add_savings",
           "bound_results", "add_bound_shares", "with_plant_model", "select_transmissions", "SERIES", "BOUNDS",
           "THESIS", "VARIANTS", "parse_variant", "plot_comparison", "CONTROL_COLUMNS", "QUASI_STATIC_COLUMNS",
           "TABLE_COLUMNS", "format_value", "markdown_report", "quasi_static_values", "table_text", "thesis_text"]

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

import numpy as np

from hhbus_analysis import dp_bound
from hhbus_analysis.control_quality import cruise_window
from hhbus_analysis.loop_choice import OBJECTS, compiled_reason, requested, run_loop
from hhbus_analysis.metrics import J_PER_KWH
from hhbus_analysis.study_pool import Job, run_jobs
from hhbus_common.data_directory import DataDirectory
from hhbus_common.errors import ArgumentError
from hhbus_driver.cycles import load_cycle
from hhbus_driver.driver import make_driver
from hhbus_hst_ctrl.strategies import make_strategy
from hhbus_plant.params import PLANT_MODELS, PlantModelParameters, load_parameters
from hhbus_plant.transmissions import TRANSMISSIONS, make_transmission_plant  # `--transmission` of run, compare and results
# the one registry of variants (issue 25): names and their parts (driver, strategy, transmission,
# regeneration, coast policy); `thesis` is fuzzy_thesis with the thesis' driver; a plugin's name is a variant too
from hhbus_analysis.variants import VARIANTS, variant as parse_variant

# the thesis' figures (sections 8.1-8.3, abstract), shown beside ours
THESIS = {
    "fixed": {"saving_pct": 0.0},
    "ideal": {"saving_pct": 6.0, "saving_pct_abstract": 9.0},
    "fuzzy": {"saving_pct": 4.5, "speed_error_pct": 7.0, "em_speed_error_pct": 11.0},
}
THESIS["fuzzy_thesis"] = THESIS["thesis"] = THESIS["fuzzy"]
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
    params = with_plant_model(load_parameters(data), plant_model)  # regeneration too (both models have it)
    cycle = load_cycle(cycle_name, dt=dt).head(duration_s)
    strategy = make_strategy(v.strategy, params, dt, data=data, regeneration=v.regeneration,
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
        jobs += [Job(bound_result, (cycle_name, b, maps_dir), {}, f"{cycle_name} {b}", seconds * BOUND_COST)
                 for b in BOUNDS]
    return jobs


COMPILED_COST, BOUND_COST = 0.08, 0.3  # a job's cost against the objects' loop (the order only; bench/studies.py)


def collect(jobs: list[Job], results: list, variants) -> list[VariantResult]:
    """`variant_jobs`' results as compare's rows: the variants in order, each with its run on the
    quasi-static plant as `.quasi_static`, the bounds after them, the savings added."""
    rows, beside, bounds = [], {}, []
    for job, r in zip(jobs, results):
        if job.fn is bound_result:
            bounds.append(r)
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


BOUNDS = ("dp_bound", "dp_bound_regen")  # issue 14: hhbus_analysis.dp_bound, not closed-loop runs
FOLLOWS_CYCLE_PCT = 5.0  # speed error (%) above which a run is not counted as driving the cycle


BOUND_FUNCTIONS = {"dp_bound": dp_bound.drive_bound, "dp_bound_regen": dp_bound.regeneration_bound}


def bound_result(cycle_name: str, bound: str, maps_dir=None, dt: float | None = None) -> VariantResult:
    """One DP bound of the cycle (`dp_bound`: drive only; `dp_bound_regen`: with the accumulator) on the
    quasi-static plant, with its grid-halving convergence check, as a VariantResult (no series) for the
    table and JSON."""
    params = with_plant_model(load_parameters(DataDirectory.resolve(maps_dir)), "quasi_static")
    cycle = load_cycle(cycle_name)
    b = dp_bound.converged(BOUND_FUNCTIONS[bound], params, cycle, dt)
    summary = {"strategy": b.variant, "cycle": b.cycle, "energy_electric_kwh": b.energy_electric_kwh,
               "kwh_per_km": b.energy_electric_kwh / (cycle.distance / 1e3) if cycle.distance > 0 else math.nan,
               "speed_error_pct": 0.0, "em_speed_error_pct": math.nan, "limit_violations": 0,
               "plant_model": "quasi_static", "dp_dt_s": b.dt, "dp_grid": b.grid,
               "dp_energy_coarse_kwh": b.energy_coarse_kwh, "dp_convergence_pct": b.convergence_pct,
               "dp_uncarried_steps": b.uncarried_steps}
    return VariantResult(b.variant, summary, {}, {})


def bound_results(cycle_name: str, maps_dir=None, dt: float | None = None) -> list[VariantResult]:
    """Both DP bounds of the cycle (`bound_result`), in BOUNDS order."""
    return [bound_result(cycle_name, bound, maps_dir, dt) for bound in BOUNDS]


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


TABLE_COLUMNS = (("energy_electric_kwh", "energy kWh", "{:.4f}"), ("kwh_per_km", "kWh/km", "{:.3f}"),
                 ("saving_pct", "saving %", "{:+.2f}"), ("saving_pct_of_bound", "% of bound", "{:.0f}"), ("speed_error_pct", "speed err %", "{:.2f}"),
                 ("em_speed_error_pct", "EM speed err %", "{:.2f}"), ("limit_violations", "limit hits", "{:d}"),
                 ("friction_brake_kwh", "friction kWh", "{:.4f}"),
                 ("balance_residual_pct", "balance %", "{:+.3f}"), ("coast_policy", "coast", "{}"),
                 ("idle_coast_loss_kwh", "idle/coast kWh", "{:.4f}"))


# issue 24 (hhbus_analysis.control_quality): the control-quality table beside the energy table
CONTROL_COLUMNS = (("em_speed_ripple_pct", "EM speed ripple %", "{:.2f}"), ("power_ripple_pct", "power ripple %", "{:.2f}"),
                   ("pressure_ripple_pct", "pressure ripple %", "{:.2f}"),
                   ("em_speed_error_pct", "EM speed err %", "{:.2f}"),
                   ("em_speed_tracking_error_pct", "EM tracking err %", "{:.2f}"),
                   ("motor_displacement_travel_per_km", "Dm travel /km", "{:.1f}"),
                   ("pump_displacement_travel_per_km", "Dp travel /km", "{:.1f}"),
                   ("launches", "launches", "{:d}"), ("launch_accelerator_reversals_max", "launch reversals max", "{:.0f}"),
                   ("launch_accelerator_overshoot_max", "launch overshoot max", "{:.2f}"),
                   ("launch_pressure_p2p_bar_max", "launch p p-p max bar", "{:.0f}"),
                   ("pedal_flips", "pedal flips", "{:d}"), ("max_pressure_of_relief_pct", "max p % of relief", "{:.1f}"),
                   ("relief_energy_j", "relief J", "{:.0f}"))


def format_value(fmt, value):
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return fmt.format(value)


def thesis_text(variant: str) -> str:
    t = THESIS.get(variant)
    if not t:
        return "-"
    parts = []
    if "saving_pct" in t and variant != "fixed":
        parts.append(f"saving ~{t['saving_pct']:g} %" + (f" (abstract ~{t['saving_pct_abstract']:g} %)" if "saving_pct_abstract" in t else ""))
    if "speed_error_pct" in t:
        parts.append(f"speed err ~{t['speed_error_pct']:g} %")
    if "em_speed_error_pct" in t:
        parts.append(f"EM err ~{t['em_speed_error_pct']:g} %")
    return ", ".join(parts) or "baseline"


QUASI_STATIC_COLUMNS = (("energy_electric_kwh", "QS energy kWh", "{:.4f}"), ("saving_pct", "QS saving %", "{:+.2f}"))


def quasi_static_values(result: VariantResult, columns=QUASI_STATIC_COLUMNS) -> list[str]:
    """`columns` of the run beside `result` on the quasi-static plant; "-" where there is none."""
    qs = result.quasi_static.summary if result.quasi_static is not None else {}
    return [format_value(fmt, qs.get(key)) for key, _, fmt in columns]


def table_text(results: list[VariantResult], markdown: bool = False, columns=TABLE_COLUMNS) -> str:
    """The per-variant table; with the quasi-static columns where any row has a run beside it.
    `columns=CONTROL_COLUMNS`: the control-quality table (no QS or thesis columns; the DP bounds,
    which have no time series, left out)."""
    energy = columns is TABLE_COLUMNS
    if not energy:
        results = [r for r in results if r.variant not in BOUNDS]
    beside = energy and any(r.quasi_static is not None for r in results)
    extra = [label for _, label, _ in QUASI_STATIC_COLUMNS] if beside else []
    header = ["variant"] + [label for _, label, _ in columns] + extra + (["thesis"] if energy else [])
    rows = [[r.variant] + [format_value(fmt, r.summary.get(key)) for key, _, fmt in columns]
            + (quasi_static_values(r) if beside else []) + ([thesis_text(r.variant)] if energy else [])
            for r in results]
    if markdown:
        lines = ["| " + " | ".join(header) + " |", "|" + "|".join(" --- " for _ in header) + "|"]
        lines += ["| " + " | ".join(row) + " |" for row in rows]
        return "\n".join(lines)
    widths = [max(len(str(x)) for x in col) for col in zip(header, *rows)]
    left = (0, len(header) - 1) if energy else (0,)  # the variant and the thesis' text
    fmt_row = lambda row: "  ".join(str(x).ljust(w) if i in left else str(x).rjust(w)  # noqa: E731
                                    for i, (x, w) in enumerate(zip(row, widths)))
    return "\n".join([fmt_row(header)] + [fmt_row(row) for row in rows])


def plot_comparison(results: list[VariantResult], directory, cycle_name: str) -> list:
    """Figures 8.1, 8.5/8.6, 8.9 for every variant, and the accumulator."""
    from hhbus_common.figures import FigureWriter, pyplot

    plt = pyplot()
    writer = FigureWriter(directory)
    bounds = [r for r in results if not r.series]
    results = [r for r in results if r.series]  # the DP bounds have no time series
    save = writer.save
    by = {r.variant: r for r in results}

    first = results[0].series
    fig, ax = plt.subplots(figsize=(10, 4))
    ax.plot(first["time"], first["reference_speed"] * 3.6, "k--", lw=1.2, label="reference")
    for r in results:
        ax.plot(r.series["time"], r.series["vehicle_speed"] * 3.6, lw=0.9, label=r.variant)
    ax.set(xlabel="time (s)", ylabel="speed (km/h)", title=f"{cycle_name}: desired vs actual velocity (fig 8.1)")
    ax.legend(fontsize=8, ncol=4)
    save(fig, "compare_speed.png")

    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for name in ("ideal", "fuzzy", "pi", "fixed"):
        if name in by:
            s = by[name].series
            axes[0].plot(s["time"], s["emotor_speed"] * 60 / (2 * math.pi), lw=0.8, label=name)
            axes[1].plot(s["time"], s["motor_displacement_fraction"], lw=0.8, label=name)
    if "fuzzy" in by:
        s = by["fuzzy"].series
        axes[0].plot(s["time"], s["reference_emotor_speed"] * 60 / (2 * math.pi), "k:", lw=1.0, label="optimal (map)")
    axes[0].set(ylabel="e-motor speed (rpm)", title="ideal vs actual e-motor speed (figs 8.5/8.7)")
    axes[1].set(xlabel="time (s)", ylabel="Dm fraction", title="hydraulic motor displacement (figs 8.6/8.8)")
    for ax in axes:
        ax.legend(fontsize=8, ncol=5)
    save(fig, "compare_emotor_displacement.png")

    fig, ax = plt.subplots(figsize=(10, 4))
    for r in results:
        ax.plot(r.series["time"], r.series["emotor_electric_power"] / 1e3, lw=0.7, label=r.variant)
    ax.set(xlabel="time (s)", ylabel="electric power (kW)", title=f"{cycle_name}: power consumption (figs 8.9/8.10)")
    ax.legend(fontsize=8, ncol=3)
    save(fig, "compare_power.png")

    zoom_variants = [name for name in ("ideal", "pi", "fuzzy", "fuzzy_thesis") if name in by]
    window = cruise_window(first["time"], first["reference_speed"]) if zoom_variants else None
    if window is not None:  # issue 24: the cruise sample by sample, where a hunting controller shows
        fig, axes = plt.subplots(3, 1, figsize=(10, 7.5), sharex=True)
        for name in zoom_variants:
            s, ripple = by[name].series, by[name].summary
            t = s["time"][window]
            axes[0].plot(t, s["emotor_speed"][window] * 60 / (2 * math.pi), lw=0.9,
                         label=f"{name} ({format_value('{:.2f} %', ripple.get('em_speed_ripple_pct'))})")
            axes[1].plot(t, s["motor_displacement_fraction"][window], lw=0.9, label=name)
            axes[2].plot(t, s["emotor_electric_power"][window] / 1e3, lw=0.9,
                         label=f"{name} ({format_value('{:.2f} %', ripple.get('power_ripple_pct'))})")
        s = by[zoom_variants[0]].series
        axes[0].plot(s["time"][window], s["reference_emotor_speed"][window] * 60 / (2 * math.pi), "k:", lw=1.0,
                     label=f"optimal (map, {zoom_variants[0]})")
        axes[0].set(ylabel="e-motor speed (rpm)",
                    title=f"{cycle_name}: 10 s of the longest steady cruise (legend: the run's cruise ripple)")
        axes[1].set(ylabel="Dm fraction")
        axes[2].set(xlabel="time (s)", ylabel="electric power (kW)")
        for ax in axes:
            ax.legend(fontsize=8, ncol=5)
        save(fig, "compare_cruise_zoom.png")

    fig, ax = plt.subplots(figsize=(8, 4))
    names = [r.variant for r in results]
    ax.bar(names, [r.summary["energy_electric_kwh"] for r in results], color="tab:blue")
    for i, r in enumerate(results):
        ax.annotate(f"{r.summary['saving_pct']:+.1f} %", (i, r.summary["energy_electric_kwh"]), ha="center", va="bottom", fontsize=8)
    for b, style in zip(bounds, ("--", ":")):
        ax.axhline(b.summary["energy_electric_kwh"], color="k", ls=style, lw=1.0,
                   label=f"{b.variant} {b.summary['energy_electric_kwh']:.3f} kWh")
    if bounds:
        ax.legend(fontsize=8, loc="lower right")
    ax.set(ylabel="battery energy (kWh)", title=f"{cycle_name}: energy per variant (saving vs fixed)")
    save(fig, "compare_energy.png")

    if "fuzzy+regen" in by:
        s = by["fuzzy+regen"].series
        fig, axes = plt.subplots(2, 1, figsize=(10, 5), sharex=True)
        axes[0].plot(s["time"], s["accumulator_pressure"] / 1e5, lw=0.9)
        axes[0].set(ylabel="accumulator pressure (bar)", title="fuzzy+regen: accumulator")
        axes[1].plot(s["time"], s["accumulator_state_of_charge"], lw=0.9, label="state of charge")
        axes[1].plot(s["time"], s["valve_mode"] / 2, lw=0.6, alpha=0.6, label="valve mode / 2 (0 drive, .5 regen, 1 discharge)")
        axes[1].set(xlabel="time (s)", ylabel="1")
        axes[1].legend(fontsize=8)
        save(fig, "compare_accumulator.png")
    return writer.paths


def markdown_report(results: list[VariantResult], cycle_name: str, figures, mode: str) -> str:
    names = [getattr(p, "name", str(p)) for p in figures]
    by = {r.variant: r.summary for r in results}
    lines = [f"# Strategy comparison on `{cycle_name}` ({mode})", "",
             "Battery energy of each variant over the cycle, its saving against `fixed` (Dm = Dp = 1, the HST",
             "without optimisation), the driver's speed error (100 x mean|v - v_ref| / mean v_ref) and the",
             "e-motor speed error against the map's optimum (while driving). The thesis column gives its",
             "figures (sections 8.1-8.3).", "", table_text(results, markdown=True), "",
             "Control quality (docs/controller.md, \"Control quality\"): ripple in steady cruise (RMS about the 2 s",
             "moving mean, relative to the mean), the e-motor speed error of that moving mean, displacement travel per",
             "km, the worst launch, pedal flips, the relief valve.", "",
             table_text(results, markdown=True, columns=CONTROL_COLUMNS), ""]
    if "fuzzy" in by and "ideal" in by and by["ideal"]["saving_pct"] > 0:
        lines += [f"The fuzzy controller keeps {100 * by['fuzzy']['saving_pct'] / by['ideal']['saving_pct']:.0f} % "
                  f"of the ideal saving (thesis: 4.5 of 6 = 75 %).", ""]
    if "fuzzy+regen" in by:
        s = by["fuzzy+regen"]
        lines += [f"Regeneration: friction braking falls from {by.get('fuzzy', s)['friction_brake_kwh']:.3f} to "
                  f"{s['friction_brake_kwh']:.3f} kWh; {s['accumulator_end_kwh']:.3f} kWh remain in the accumulator "
                  f"at the end (not credited); the energy balance closes to {s['balance_residual_pct']:+.3f} % of the wheel energy.", ""]
    for name in BOUNDS:
        if name in by:
            b = by[name]
            lines += [f"`{name}`: the least battery energy on the quasi-static plant for this cycle "
                      f"(hhbus_analysis.dp_bound, {'drive only, displacements within their rate limits' if name == 'dp_bound' else 'with the accumulator, its gas volume the state'}; "
                      f"DP step {b['dp_dt_s']:g} s, grid {b['dp_grid']}; on the grid twice as coarse "
                      f"{b['dp_energy_coarse_kwh']:.4f} kWh, {b['dp_convergence_pct']:+.3f} %; "
                      f"{b['dp_uncarried_steps']} steps beyond the envelope not charged).", ""]
    lines += [f"![{n}]({n})" for n in names]
    return "\n".join(lines) + "\n"

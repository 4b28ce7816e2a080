"""The figures of a comparison (hhbus_analysis.compare): figs 8.1, 8.5/8.6 and 8.9 for every
variant, the cruise zoom (issue 24), the energy bars with the DP bounds, the accumulator.

Each figure is drawn by `draw_figure(name, ...)` on its own, so `./hhbus compare` draws them on its
process pool, one figure per job (`figure_jobs`; issue 26), each job given only the series its figure
plots (`slim`); `plot_comparison` draws them one after the other here. Same figures either way.
"""
from __future__ import annotations

import math
from pathlib import Path

from hhbus_analysis.compare_tables import format_value
from hhbus_analysis.control_quality import cruise_window
from hhbus_analysis.study_pool import Job
from hhbus_common.figures import FigureWriter, pyplot

FIGURES = ("compare_speed.png", "compare_emotor_displacement.png", "compare_power.png", "compare_cruise_zoom.png",
           "compare_energy.png", "compare_accumulator.png")
EMOTOR_VARIANTS = ("ideal", "fuzzy", "pi", "fixed")
ZOOM_VARIANTS = ("ideal", "pi", "fuzzy", "fuzzy_thesis")
# the series each figure reads (time and reference_speed of every run: the first run's axis and the cruise window)
FIGURE_SERIES = {
    "compare_speed.png": ("vehicle_speed",),
    "compare_emotor_displacement.png": ("emotor_speed", "motor_displacement_fraction", "reference_emotor_speed"),
    "compare_power.png": ("emotor_electric_power",),
    "compare_cruise_zoom.png": ("emotor_speed", "motor_displacement_fraction", "emotor_electric_power",
                                "reference_emotor_speed"),
    "compare_energy.png": (),
    "compare_accumulator.png": ("accumulator_pressure", "accumulator_state_of_charge", "valve_mode"),
}


def figure_names(results) -> list[str]:
    """The figures `results` give, in FIGURES order (the cruise zoom where a zoom variant ran and the
    cycle has a steady cruise, the accumulator where fuzzy+regen ran)."""
    runs = [r for r in results if r.series]
    by = {r.variant for r in runs}
    names = []
    for name in FIGURES:
        if name == "compare_cruise_zoom.png":
            first = runs[0].series
            if not by.intersection(ZOOM_VARIANTS) or cruise_window(first["time"], first["reference_speed"]) is None:
                continue
        if name == "compare_accumulator.png" and "fuzzy+regen" not in by:
            continue
        names.append(name)
    return names


def figure_needs(variants) -> dict:
    """The runs each figure reads, by variant name, of a comparison of `variants` (in their order): a
    figure can be drawn as soon as these are in (`./hhbus compare` starts it then, while other runs go
    on); None: every run, the bounds and the savings (the energy bars, drawn from compare.collect's rows).
    The first variant is always among them: its time axis and its cruise window are the figures'."""
    runs = list(variants)
    first = set(runs[:1])
    return {"compare_speed.png": set(runs), "compare_power.png": set(runs),
            "compare_emotor_displacement.png": first | (set(EMOTOR_VARIANTS) & set(runs)),
            "compare_cruise_zoom.png": first | (set(ZOOM_VARIANTS) & set(runs)),
            "compare_accumulator.png": first | ({"fuzzy+regen"} & set(runs)),
            "compare_energy.png": None}


def slim(results, name: str) -> list:
    """`results` with only the series figure `name` reads (what a figure job is sent: a few MB, not all)."""
    from dataclasses import replace

    keep = ("time", "reference_speed") + FIGURE_SERIES[name]
    return [replace(r, summary=dict(r.summary), series={k: r.series[k] for k in keep if k in r.series},
                    quasi_static=None, run=None) if r.series else
            replace(r, summary=dict(r.summary), quasi_static=None, run=None) for r in results]


def figure_jobs(results, directory, cycle_name: str, names=None) -> list:
    """The figures of `results` (`names`: those of them; default all) as study_pool jobs (`draw_figure`,
    each with its slimmed results), in FIGURES order; each job's result is the figure's path."""
    cost = {"compare_energy.png": 0.2, "compare_cruise_zoom.png": 0.6, "compare_accumulator.png": 0.5}
    return [Job(draw_figure, (name, slim(results, name), str(directory), cycle_name), {}, name.split(".")[0],
                cost.get(name, 1.0)) for name in figure_names(results) if names is None or name in names]


def plot_comparison(results: list[VariantResult], directory, cycle_name: str) -> list:
    """Figures 8.1, 8.5/8.6, 8.9 for every variant, and the accumulator."""
    return [draw_figure(name, results, directory, cycle_name) for name in figure_names(results)]


def draw_figure(figure: str, results: list[VariantResult], directory, cycle_name: str) -> Path:
    """Figure `figure` (one of FIGURES) of `results` into `directory`; its path."""
    plt = pyplot()
    writer = FigureWriter(directory)
    bounds = [r for r in results if not r.series]
    results = [r for r in results if r.series]  # the DP bounds have no time series
    save = writer.save
    by = {r.variant: r for r in results}
    first = results[0].series

    if figure == "compare_speed.png":
        fig, ax = plt.subplots(figsize=(10, 4))
        ax.plot(first["time"], first["reference_speed"] * 3.6, "k--", lw=1.2, label="reference")
        for r in results:
            ax.plot(r.series["time"], r.series["vehicle_speed"] * 3.6, lw=0.9, label=r.variant)
        ax.set(xlabel="time (s)", ylabel="speed (km/h)", title=f"{cycle_name}: desired vs actual velocity (fig 8.1)")
        ax.legend(fontsize=8, ncol=4)
        return save(fig, figure)

    if figure == "compare_emotor_displacement.png":
        fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
        for name in EMOTOR_VARIANTS:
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
        return save(fig, figure)

    if figure == "compare_power.png":
        fig, ax = plt.subplots(figsize=(10, 4))
        for r in results:
            ax.plot(r.series["time"], r.series["emotor_electric_power"] / 1e3, lw=0.7, label=r.variant)
        ax.set(xlabel="time (s)", ylabel="electric power (kW)", title=f"{cycle_name}: power consumption (figs 8.9/8.10)")
        ax.legend(fontsize=8, ncol=3)
        return save(fig, figure)

    if figure == "compare_cruise_zoom.png":  # issue 24: the cruise sample by sample, where a hunting controller shows
        zoom_variants = [name for name in ZOOM_VARIANTS if name in by]
        window = cruise_window(first["time"], first["reference_speed"])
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
        return save(fig, figure)

    if figure == "compare_energy.png":
        fig, ax = plt.subplots(figsize=(8, 4))
        names = [r.variant for r in results]
        ax.bar(names, [r.summary["energy_electric_kwh"] for r in results], color="tab:blue")
        for i, r in enumerate(results):
            ax.annotate(f"{r.summary['saving_pct']:+.1f} %", (i, r.summary["energy_electric_kwh"]), ha="center",
                        va="bottom", fontsize=8)
        for b, style in zip(bounds, ("--", ":")):
            ax.axhline(b.summary["energy_electric_kwh"], color="k", ls=style, lw=1.0,
                       label=f"{b.variant} {b.summary['energy_electric_kwh']:.3f} kWh")
        if bounds:
            ax.legend(fontsize=8, loc="lower right")
        ax.set(ylabel="battery energy (kWh)", title=f"{cycle_name}: energy per variant (saving vs fixed)")
        return save(fig, figure)

    if figure == "compare_accumulator.png":
        s = by["fuzzy+regen"].series
        fig, axes = plt.subplots(2, 1, figsize=(10, 5), sharex=True)
        axes[0].plot(s["time"], s["accumulator_pressure"] / 1e5, lw=0.9)
        axes[0].set(ylabel="accumulator pressure (bar)", title="fuzzy+regen: accumulator")
        axes[1].plot(s["time"], s["accumulator_state_of_charge"], lw=0.9, label="state of charge")
        axes[1].plot(s["time"], s["valve_mode"] / 2, lw=0.6, alpha=0.6, label="valve mode / 2 (0 drive, .5 regen, 1 discharge)")
        axes[1].set(xlabel="time (s)", ylabel="1")
        axes[1].legend(fontsize=8)
        return save(fig, figure)
    raise ValueError(f"unknown comparison figure {figure!r} (one of {', '.join(FIGURES)})")


__all__ = ["plot_comparison", "draw_figure", "figure_jobs", "figure_names", "figure_needs", "slim", "FIGURES",
           "FIGURE_SERIES"]

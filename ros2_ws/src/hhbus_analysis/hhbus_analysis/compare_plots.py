"""The figures of a comparison (hhbus_analysis.compare): figs 8.1, 8.5/8.6 and 8.9 for every
variant, the cruise zoom (issue 24), the energy bars with the DP bounds, the accumulator.
"""
from __future__ import annotations

import math

from hhbus_analysis.compare_tables import format_value
from hhbus_analysis.control_quality import cruise_window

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

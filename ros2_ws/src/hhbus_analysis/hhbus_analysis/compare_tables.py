"""The tables of a comparison (hhbus_analysis.compare): the energy table with the thesis' figures
(sections 8.1-8.3) and the quasi-static columns, the control-quality table (issue 24), and the
Markdown report of `./hhbus compare`.
"""
from __future__ import annotations

import math

from hhbus_analysis.dp_bound import BOUNDS

# the thesis' figures (sections 8.1-8.3, abstract), shown beside ours
THESIS = {
    "fixed": {"saving_pct": 0.0},
    "ideal": {"saving_pct": 6.0, "saving_pct_abstract": 9.0},
    "fuzzy": {"saving_pct": 4.5, "speed_error_pct": 7.0, "em_speed_error_pct": 11.0},
}
THESIS["fuzzy_thesis"] = THESIS["thesis"] = THESIS["fuzzy"]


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
                   ("pedal_flips", "pedal flips", "{:d}"), ("valve_mode_changes", "mode changes", "{:d}"),
                   ("mode_change_jerk_max_m_s3", "mode-change jerk max m/s3", "{:.0f}"),
                   ("max_pressure_of_relief_pct", "max p % of relief", "{:.1f}"),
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

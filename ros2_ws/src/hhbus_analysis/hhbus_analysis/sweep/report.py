"""A sweep's report (issue 16): the sensitivity table and the saving's band per cycle (one at a
time), its Markdown, the tornado and the energy-mass Pareto plots.
"""
from __future__ import annotations

import json
import math

import numpy as np

from hhbus_analysis.selection import pareto_front
from hhbus_analysis.sweep.spec import SweepSpec
from hhbus_analysis.sweep.store import ResultStore
from hhbus_common.figures import FigureWriter, pyplot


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

"""Figures of runs for scripts and notebooks: each returns a matplotlib Figure and leaves the backend
as the caller has it (a notebook shows it inline; `fig.savefig("x.svg")` writes any format)."""
from __future__ import annotations

import numpy as np

from hhbus_analysis import run_plots
from hhbus_analysis.variants import split_regeneration
from hhbus_common.figures import pyplot
from hhbus_hst_ctrl.registry import is_file_spec
from hhbus.runs import Comparison, Run, parameters


def _label(run: Run) -> str:
    """A short label: a file spec's class name, else the run's name."""
    return run.name.rpartition(":")[2] if is_file_spec(split_regeneration(run.name)[0]) else run.name


def _states(runs) -> dict:
    out = {}
    for run in runs:
        label = _label(run)
        while label in out:
            label += "'"
        out[label] = run.states
    return out


def plot_operating_points(run: Run, units=run_plots.UNITS, maps=None):
    """The run's operating points over the pump, motor and e-motor efficiency maps (eq. 5.4-5.7, 5.1)."""
    return run_plots.plot_operating_points(run.states, parameters(maps if maps is not None else run.maps),
                                           label=_label(run), units=units)


def plot_energy_breakdown(*runs: Run):
    """Where each run's battery energy went: wheel, e-motor, pump, motor, battery, brakes, relief, other."""
    return run_plots.plot_energy_breakdown(_states(runs))


def plot_runs(*runs: Run, panels=run_plots.OVERLAY):
    """Several runs overlaid: speed, e-motor speed, Dm, electric power, pressure, energy over time."""
    return run_plots.plot_overlay(_states(runs), panels)


def plot_comparison(comparison: Comparison):
    """Battery energy per variant with its saving against `fixed` (the bars of `./hhbus compare`)."""
    plt = pyplot()
    rows = [r for r in comparison.results if r.series]
    fig, ax = plt.subplots(figsize=(max(5.0, 1.2 * len(rows) + 2.0), 4.0))
    names = [r.variant.rpartition(":")[2] if is_file_spec(r.variant) else r.variant for r in rows]
    energies = np.array([r.summary["energy_electric_kwh"] for r in rows])
    ax.bar(names, energies, color="tab:blue")
    for i, r in enumerate(rows):
        ax.annotate(f"{r.summary.get('saving_pct', np.nan):+.1f} %", (i, energies[i]), ha="center", va="bottom", fontsize=8)
    ax.set(ylabel="battery energy (kWh)", title=f"{comparison.cycle}: energy per variant (saving vs fixed)")
    fig.tight_layout()
    return fig


__all__ = ["plot_operating_points", "plot_energy_breakdown", "plot_runs", "plot_comparison"]

"""Model mismatch (issue 14): every variant on N plants that differ from the model the optimal map, the
fuzzy systems and the controllers were built with.

Each plant i draws, from one seeded generator (numpy PCG64(seed)), independently and uniformly:
- oil viscosity x U(0.7, 1.3) (both units' `oil_viscosity`: the viscous torque loss and, inversely,
  the laminar leakage of the Wilson model, eq. 5.4-5.7);
- leakage x U(0.7, 1.3) (both units' `slip_coefficient`: wear, clearances);
- e-motor iron loss x U(0.7, 1.3) (`iron_loss_coefficient` of the HVH 250 loss model);
- passenger load U(0, 3,672 kg), the load capacity of table 6.1: the bus's mass is then
  5,600 - 3,672 + load kg (the model is built at the 5,600 kg gross weight);
- sensor noise and lag x U(0.5, 2.0) (every noise fraction and lag of maps/dynamics.yaml `sensors`)
  and a seed of its own for the sensors' noise generator (these act on the dynamic plant, the
  default here; the quasi-static plant has no sensor models).
The controllers (map, driver, strategies) keep the nominal parameters. Per variant the mean and the
spread (sample standard deviation, min, max) of the energy, the saving against `fixed` on the same
plant, the speed error and the e-motor speed error. The same seed gives the same numbers (tested).
"""
from __future__ import annotations

import math

import numpy as np

from hhbus_analysis.batch import run_batch, scenario
# the draws live in their own module (the batch builds a drawn plant without the study)
from hhbus_analysis.plant_draws import (FACTOR_RANGE, LOAD_CAPACITY, SENSOR_RANGE, PlantDraw, draw_plants,  # noqa: F401
                                        perturbed)
from hhbus_analysis.variants import DRIVE_VARIANTS, variant
from hhbus_common.errors import ArgumentError
from hhbus_common.figures import FigureWriter, pyplot

METRICS = ("energy_electric_kwh", "saving_pct", "speed_error_pct", "em_speed_error_pct")
DEFAULT_VARIANTS = DRIVE_VARIANTS  # the HST's drive-mode variants with our driver (hhbus_analysis.variants)


def scenarios(cycle_name: str, draws, variants, dt: float, plant_model: str = "dynamic") -> list[dict]:
    """The batch scenarios of the study (hhbus_analysis.batch): every variant on every drawn plant."""
    for v in variants:
        if variant(v).electric:
            raise ArgumentError("--mismatch: the electric bus has no HST to mismatch; leave it out of --variants")
    return [scenario(cycle_name, v, plant_model=plant_model, dt=dt, plant=d) for d in draws for v in variants]


def run_one(variant: str, cycle_name: str, draw: PlantDraw, dt: float, maps_dir=None,
            plant_model: str = "dynamic") -> dict:
    """One variant on one perturbed plant: its summary (energy, errors)."""
    return _row(run_batch(scenarios(cycle_name, [draw], [variant], dt, plant_model), workers=1, maps_dir=maps_dir)[0])


def _row(result: dict) -> dict:
    return {k: result[k] for k in ("variant", "plant", "plant_model", "energy_electric_kwh", "speed_error_pct",
                                   "em_speed_error_pct", "limit_violations", "loop")}


def mismatch(cycle_name: str, n: int, seed: int = 0, variants=DEFAULT_VARIANTS, dt: float = 0.01, maps_dir=None,
             workers: int | None = None, plant_model: str = "dynamic", progress=None) -> dict:
    """Every variant on N perturbed plants, through hhbus_analysis.batch.run_batch (`workers` processes,
    default one per core); returns {draws, runs, stats} (JSON-ready)."""
    draws, variants, jobs = study_scenarios(cycle_name, n, seed, variants, dt, plant_model)
    done = [0]

    def step(_index, _result):
        done[0] += 1
        if progress:
            progress(done[0], len(jobs))

    return study(cycle_name, n, seed, dt, plant_model, draws, variants,
                 run_batch(jobs, workers=workers, maps_dir=maps_dir, on_result=step))


def study_scenarios(cycle_name: str, n: int, seed: int, variants, dt: float, plant_model: str = "dynamic"):
    """(draws, variants with `fixed` first where missing, the batch scenarios) of the study."""
    draws = draw_plants(n, seed)
    if "fixed" not in variants:
        variants = ("fixed",) + tuple(variants)
    return draws, tuple(variants), scenarios(cycle_name, draws, variants, dt, plant_model)


def study(cycle_name: str, n: int, seed: int, dt: float, plant_model: str, draws, variants, results) -> dict:
    """The study ({draws, runs, stats}, JSON-ready) from the batch results of `study_scenarios`."""
    runs = [_row(r) for r in results]
    baseline = {r["plant"]: r["energy_electric_kwh"] for r in runs if r["variant"] == "fixed"}
    for r in runs:
        r["saving_pct"] = 100.0 * (1.0 - r["energy_electric_kwh"] / baseline[r["plant"]])
    return {"cycle": cycle_name, "plants": n, "seed": int(seed), "dt": dt, "plant_model": plant_model,
            "draws": [d.as_dict() for d in draws], "runs": runs, "stats": statistics(runs, variants)}


def statistics(runs: list[dict], variants) -> dict:
    """Per variant and metric: mean, std (sample, ddof 1; 0 for one plant), min, max."""
    out = {}
    for v in variants:
        rows = [r for r in runs if r["variant"] == v]
        out[v] = {}
        for m in METRICS:
            x = np.array([r[m] for r in rows], dtype=float)
            x = x[np.isfinite(x)]
            out[v][m] = ({"mean": float(x.mean()), "std": float(x.std(ddof=1)) if x.size > 1 else 0.0,
                          "min": float(x.min()), "max": float(x.max())} if x.size else
                         {"mean": math.nan, "std": math.nan, "min": math.nan, "max": math.nan})
    return out


def table_text(result: dict, markdown: bool = False) -> str:
    header = ["variant", "energy kWh", "saving %", "speed err %", "EM speed err %"]
    rows = []
    for v, stats in result["stats"].items():
        cell = lambda m, f: "-" if not math.isfinite(stats[m]["mean"]) else (  # noqa: E731
            f"{stats[m]['mean']:{f}} +- {stats[m]['std']:{f.lstrip('+')}}")
        rows.append([v, cell("energy_electric_kwh", ".4f"), cell("saving_pct", "+.2f"),
                     cell("speed_error_pct", ".2f"), cell("em_speed_error_pct", ".2f")])
    if markdown:
        return "\n".join(["| " + " | ".join(header) + " |", "|" + "|".join(" --- " for _ in header) + "|"]
                         + ["| " + " | ".join(r) + " |" for r in rows])
    widths = [max(len(str(x)) for x in col) for col in zip(header, *rows)]
    return "\n".join("  ".join(str(x).ljust(w) if i == 0 else str(x).rjust(w) for i, (x, w) in enumerate(zip(r, widths)))
                     for r in [header] + rows)


def plot_mismatch(result: dict, directory) -> list:
    """Energy and saving of every variant on every plant (points) with the mean (bar)."""
    plt = pyplot()
    writer = FigureWriter(directory)
    variants = list(result["stats"])
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, metric, label in ((axes[0], "energy_electric_kwh", "battery energy (kWh)"),
                              (axes[1], "saving_pct", "saving vs fixed on the same plant (%)")):
        for i, v in enumerate(variants):
            x = [r[metric] for r in result["runs"] if r["variant"] == v]
            ax.bar(i, result["stats"][v][metric]["mean"], color="tab:blue", alpha=0.4)
            ax.plot(np.full(len(x), i), x, "k.", ms=4)
        ax.set_xticks(range(len(variants)), variants, rotation=30, fontsize=8)
        ax.set(ylabel=label)
    fig.suptitle(f"{result['cycle']}: {result['plants']} mismatched plants (seed {result['seed']}, "
                 f"{result['plant_model']} plant)")
    writer.save(fig, "mismatch.png")
    return writer.paths


__all__ = ["PlantDraw", "draw_plants", "perturbed", "run_one", "mismatch", "statistics", "table_text",
           "plot_mismatch", "scenarios", "DEFAULT_VARIANTS", "LOAD_CAPACITY"]

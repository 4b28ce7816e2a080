"""Studies over the optimal map and driving cycles (thesis sections 7.1 and 8.3): the map's
displacement schedule over a cycle, the ideal energy saving against Dm = Dp = 1, the optimal-Dp
distribution (fig 7.3) and the fixed-pump study (a single Dp suffices, section 7.1).
Analysis, not physics: the map itself is `hhbus_plant.maps`."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from hhbus_plant.maps import OptimalMap, optimum_fields, search_optimum
from hhbus_plant.params import BusParameters
from hhbus_plant.solver import solve_backward
from hhbus_plant.vehicle import tractive_torque as _tractive_torque


def cycle_tractive_torque(cycle, params: BusParameters) -> np.ndarray:
    """T_T over a cycle, as `solver.solve_backward` computes it (eq. 5.9, 5.11)."""
    grade = np.broadcast_to(np.asarray(getattr(cycle, "grade", 0.0), dtype=float), np.shape(cycle.speed))
    return _tractive_torque(params.vehicle, np.asarray(cycle.speed, float), np.asarray(cycle.acceleration, float),
                            grade)


def displacement_schedule(cycle, params: BusParameters, omap: OptimalMap):
    """(Dm, Dp, inside) over a cycle from the map: `lookup_nearest_feasible` at each driving
    sample's (T_T, V); Dm = Dp = 1 where the HST carries no torque (irrelevant for energy there).
    `inside` is False where the query fell outside the feasible envelope (fallback used)."""
    torque = cycle_tractive_torque(cycle, params)
    speed = np.asarray(cycle.speed, float)
    driving = torque > 0
    dm = np.ones_like(speed)
    dp = np.ones_like(speed)
    inside = np.ones(speed.shape, dtype=bool)
    if driving.any():
        res = omap.lookup_nearest_feasible(torque[driving], speed[driving])
        dm[driving] = res.motor_displacement_fraction
        dp[driving] = res.pump_displacement_fraction
        inside[driving] = res.feasible
    return dm, dp, inside


@dataclass(frozen=True)
class SavingResult:
    cycle: str
    energy_baseline: float        # J, Dm = Dp = 1
    energy_map: float             # J, the map's schedule
    saving_percent: float
    samples: int
    driving_samples: int
    outside_envelope_samples: int  # driving samples where the map fell back to the nearest feasible node
    baseline_limit_counts: dict
    map_limit_counts: dict

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def ideal_saving(cycle, params: BusParameters, omap: OptimalMap, include_inertia: bool = True) -> SavingResult:
    """The thesis' ideal energy saving (section 8.3): electric energy over the cycle with the map's
    displacement schedule vs the fixed full displacement baseline Dm = Dp = 1, both from
    `solver.solve_backward` (with the units' inertia unless include_inertia=False)."""

    base = solve_backward(cycle, params, 1.0, 1.0, include_inertia=include_inertia)
    dm, dp, inside = displacement_schedule(cycle, params, omap)
    opt = solve_backward(cycle, params, dm, dp, include_inertia=include_inertia)
    driving = base.hst.driving
    e_b, e_m = base.energy_electric, opt.energy_electric
    return SavingResult(cycle=getattr(cycle, "name", "?"), energy_baseline=e_b, energy_map=e_m,
                        saving_percent=100.0 * (e_b - e_m) / e_b if e_b > 0 else math.nan,
                        samples=int(np.size(cycle.speed)), driving_samples=int(np.count_nonzero(driving)),
                        outside_envelope_samples=int(np.count_nonzero(driving & ~inside)),
                        baseline_limit_counts=base.limit_counts(), map_limit_counts=opt.limit_counts())


def fixed_pump_map(params: BusParameters, omap: OptimalMap, pump_fraction: float) -> OptimalMap:
    """The map re-optimised over Dm only, with Dp fixed (same mesh and Dm grid)."""
    res = search_optimum(params, omap.torque, omap.speed, omap.motor_fractions, np.array([float(pump_fraction)]))
    fields, feasible = optimum_fields(params, omap.torque, omap.speed, omap.motor_fractions,
                                    np.array([float(pump_fraction)]), res)
    meta = {"derived_from": omap.metadata.get("npz_sha256"), "fixed_pump_fraction": float(pump_fraction)}
    return OptimalMap(torque=omap.torque, speed=omap.speed, motor_fractions=omap.motor_fractions,
                      pump_fractions=np.array([float(pump_fraction)]), fields=fields, feasible=feasible,
                      metadata=meta)


def optimal_pump_distribution(omap: OptimalMap, bins: int = 10) -> dict:
    """Histogram of the optimal Dp over the feasible mesh points (thesis fig 7.3)."""
    dp = omap.fields["pump_displacement_fraction"][omap.feasible]
    edges = np.linspace(omap.pump_fractions[0], 1.0, bins + 1)
    counts, _ = np.histogram(dp, bins=edges)
    return {"edges": edges.tolist(), "fraction": (counts / max(1, dp.size)).tolist(),
            "at_full_displacement": float(np.mean(dp >= 1.0 - 1e-12)) if dp.size else math.nan,
            "median": float(np.median(dp)) if dp.size else math.nan}


def fixed_pump_study(params: BusParameters, omap: OptimalMap, cycles: Sequence, candidates=None) -> dict:
    """The thesis' claim (section 7.1): a fixed pump displacement suffices. For each candidate Dp
    (default: every 5th value of the map's Dp grid, and 1) Dm alone is re-optimised (`fixed_pump_map`); the best single Dp is
    the one with the least electric energy over the first cycle (the default cycle); its energy
    on every cycle is compared with the free (Dm, Dp) map, both through `ideal_saving`."""
    if candidates is None:  # every 5th Dp of the map's grid, and 1
        candidates = np.unique(np.append(omap.pump_fractions[::5], omap.pump_fractions[-1]))
    candidates = np.asarray(candidates, float)
    first = cycles[0]
    energies = []
    for dp in candidates:
        energies.append(ideal_saving(first, params, fixed_pump_map(params, omap, float(dp))).energy_map)
    best = float(candidates[int(np.argmin(energies))])
    fixed = fixed_pump_map(params, omap, best)
    rows = []
    for cyc in cycles:
        free = ideal_saving(cyc, params, omap)
        fix = ideal_saving(cyc, params, fixed)
        rows.append({"cycle": free.cycle, "energy_baseline_J": free.energy_baseline,
                     "energy_free_J": free.energy_map, "energy_fixed_J": fix.energy_map,
                     "fixed_cost_percent": 100.0 * (fix.energy_map - free.energy_map) / free.energy_map,
                     "saving_free_percent": free.saving_percent, "saving_fixed_percent": fix.saving_percent,
                     "fixed_limit_counts": fix.map_limit_counts})
    return {"best_fixed_pump_fraction": best, "criterion_cycle": getattr(first, "name", "?"),
            "energy_by_fixed_pump_fraction": {f"{float(d):.4f}": float(e) for d, e in zip(candidates, energies)},
            "feasible_fraction_fixed": float(fixed.feasible.mean()), "feasible_fraction_free": float(omap.feasible.mean()),
            "rows": rows}

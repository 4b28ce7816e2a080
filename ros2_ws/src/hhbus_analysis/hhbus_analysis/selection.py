"""Component selection over the whole catalogue (thesis section 6, figs 6.3-6.6; issue 16).

Every combination motor x pump x e-motor x gear of the catalogue (`hhbus_analysis.catalogue`) is
sized against the cycle with `sizing.size_components` (the backward solution, eq. 5.12-5.20, against
each unit's limits), plus the gear's own limit (the pump at its speed limit must not overspeed the
e-motor, eq. 5.19). Each passing combination gets its optimal map (section 7.1, on a coarse mesh)
and its ideal cycle energy (`map_studies.ideal_saving`, section 8.3); the ranking is by that energy.
Each unit is also judged alone, with the thesis' other two units and gear: which units fail, and why.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field, replace

import numpy as np

from hhbus_analysis.catalogue import Catalogue, component_mass, with_components
from hhbus_analysis.map_studies import ideal_saving
from hhbus_analysis.sizing import Requirement, size_components
from hhbus_common.figures import FigureWriter, pyplot
from hhbus_plant import emotor as em
from hhbus_plant.maps import build_optimal_map
from hhbus_plant.params import RPM, BusParameters
from hhbus_plant.solver import J_PER_KWH

DEFAULT_MESH = (30, 30)   # coarse optimisation mesh (torque x speed) of each passing combination
DEFAULT_GRID = (31, 31)   # (Dm x Dp) grid
THESIS_CHOICE = ("hvm165", "pvw250", "hvh250")
GREYS = ("0.25", "0.6")  # the cycle's requirement points; the units' envelopes are in colour


@dataclass(frozen=True)
class Combination:
    motor: str
    pump: str
    emotor: str
    gear_ratio: float

    @property
    def key(self) -> str:
        return f"{self.motor}+{self.pump}+{self.emotor}@{self.gear_ratio:g}"


@dataclass
class CombinationResult:
    combination: Combination
    passed: bool
    failures: list                       # the Requirement entries that fail
    requirements: list = field(default_factory=list)
    component_mass_kg: float = float("nan")
    energy_fixed_kwh: float = float("nan")   # Dm = Dp = 1 over the cycle (backward solution)
    energy_ideal_kwh: float = float("nan")   # the optimal map's schedule
    saving_pct: float = float("nan")
    outside_envelope_samples: int = 0
    map_feasible_fraction: float = float("nan")

    def reasons(self) -> list[str]:
        return [failure_text(r) for r in self.failures]

    def as_dict(self) -> dict:
        c = self.combination
        return {"motor": c.motor, "pump": c.pump, "emotor": c.emotor, "gear_ratio": c.gear_ratio,
                "passed": self.passed, "failures": self.reasons(), "component_mass_kg": self.component_mass_kg,
                "energy_fixed_kwh": self.energy_fixed_kwh, "energy_ideal_kwh": self.energy_ideal_kwh,
                "saving_pct": self.saving_pct, "outside_envelope_samples": self.outside_envelope_samples,
                "map_feasible_fraction": self.map_feasible_fraction}


def failure_text(r: Requirement) -> str:
    return f"{r.component} {r.quantity} ({r.case}): needs {r.required:.1f}, limit {r.limit:.1f}"


def gear_requirement(params: BusParameters) -> Requirement:
    """The e-motor speed with the pump at its speed limit (eq. 5.19) against the e-motor's limit."""
    return Requirement("gear", "emotor_speed_at_pump_limit_rpm", f"gear {params.transmission.gear_ratio:g}",
                       params.transmission.gear_ratio * params.pump.max_speed / RPM, params.emotor.max_speed / RPM)


def combination_parameters(params: BusParameters, catalogue: Catalogue, combination: Combination) -> BusParameters:
    p = with_components(params, catalogue, combination.motor, combination.pump, combination.emotor)
    return replace(p, transmission=replace(p.transmission, gear_ratio=float(combination.gear_ratio)))


def requirements_of(cycle, params: BusParameters, pump_fractions=(1.0, 0.9)) -> list[Requirement]:
    """Every requirement of the cycle against these parameters: `size_components` and the gear."""
    low = params.pump.min_displacement_fraction
    fractions = tuple(x for x in pump_fractions if x >= low) or (1.0,)
    return [gear_requirement(params)] + size_components(cycle, params, fractions).requirements


def evaluate_combination(cycle, params: BusParameters, catalogue: Catalogue, combination: Combination,
                         mesh=DEFAULT_MESH, grid=DEFAULT_GRID, pump_fractions=(1.0, 0.9)) -> CombinationResult:
    """Size one combination; if it passes, its coarse optimal map and ideal cycle energy."""

    p = combination_parameters(params, catalogue, combination)
    reqs = requirements_of(cycle, p, pump_fractions)
    failures = [r for r in reqs if not r.passed]
    out = CombinationResult(combination, passed=not failures, failures=failures, requirements=reqs,
                            component_mass_kg=component_mass(p))
    if out.passed:
        omap = build_optimal_map(p, mesh[0], mesh[1], grid[0], grid[1], tables=False)
        s = ideal_saving(cycle, p, omap)
        out.energy_fixed_kwh = s.energy_baseline / J_PER_KWH
        out.energy_ideal_kwh = s.energy_map / J_PER_KWH
        out.saving_pct = s.saving_percent
        out.outside_envelope_samples = s.outside_envelope_samples
        out.map_feasible_fraction = float(np.mean(omap.feasible))
    return out


def combinations(catalogue: Catalogue, gears) -> list[Combination]:
    return [Combination(m, p, e, float(g)) for m, p, e, g in
            itertools.product(catalogue.motors, catalogue.pumps, catalogue.emotors, gears)]


def default_gears(params: BusParameters) -> tuple[float, ...]:
    return tuple(sorted({3.0, float(params.transmission.gear_ratio), 5.0}))


@dataclass
class UnitVerdict:
    kind: str
    id: str
    label: str
    passed: bool
    reasons: list                 # its own failing checks
    passing_combinations: int
    with_thesis_units: list = field(default_factory=list)  # what fails with the thesis' other units


@dataclass
class SelectionReport:
    cycle_name: str
    mesh: tuple
    grid: tuple
    gears: tuple
    results: list                      # CombinationResult, every combination
    units: list                        # UnitVerdict, every catalogue unit

    @property
    def ranked(self) -> list:
        return sorted((r for r in self.results if r.passed), key=lambda r: (r.energy_ideal_kwh, r.component_mass_kg))

    def passes(self, motor: str, pump: str, emotor: str) -> bool:
        return any(r.passed for r in self.results if (r.combination.motor, r.combination.pump,
                                                      r.combination.emotor) == (motor, pump, emotor))

    def as_dict(self) -> dict:
        return {"cycle": self.cycle_name, "mesh": list(self.mesh), "grid": list(self.grid), "gears": list(self.gears),
                "combinations": len(self.results), "passing": sum(r.passed for r in self.results),
                "thesis_choice_passes": self.passes(*THESIS_CHOICE),
                "units": [u.__dict__ for u in self.units],
                "ranked": [r.as_dict() for r in self.ranked],
                "failing": [r.as_dict() for r in self.results if not r.passed]}


def unit_verdicts(cycle, params: BusParameters, catalogue: Catalogue, results: list,
                  pump_fractions=(1.0, 0.9)) -> list[UnitVerdict]:
    """Each unit with the thesis' other two units and the parameter set's gear: its own requirements
    (figs 6.3-6.6: motor, pump, e-motor; the pressure counts for both hydraulic units)."""
    own = {"motor": ("motor", "hst", "vehicle"), "pump": ("pump", "hst", "gear"), "emotor": ("emotor", "gear")}
    out = []
    for kind in ("motor", "pump", "emotor"):
        for unit_id, unit in catalogue.of_kind(kind).items():
            p = with_components(params, catalogue, **{kind: unit_id})
            reqs = requirements_of(cycle, p, pump_fractions)
            failing = [failure_text(r) for r in reqs if r.component in own[kind] and not r.passed]
            others = [failure_text(r) for r in reqs if r.component not in own[kind] and not r.passed]
            n = sum(1 for r in results if r.passed and getattr(r.combination, kind) == unit_id)
            out.append(UnitVerdict(kind, unit_id, unit.label, not failing, failing, n, others))
    return out


def select_components(cycle, params: BusParameters, catalogue: Catalogue, gears=None, mesh=DEFAULT_MESH,
                      grid=DEFAULT_GRID, pump_fractions=(1.0, 0.9), mapper=None) -> SelectionReport:
    """Every combination of the catalogue against the cycle. `mapper(function, items) -> results`
    runs the evaluations (default: one after the other; the CLI passes a Dask one)."""
    gears = tuple(gears) if gears is not None else default_gears(params)
    combos = combinations(catalogue, gears)

    def one(combination):
        return evaluate_combination(cycle, params, catalogue, combination, mesh, grid, pump_fractions)

    results = list(mapper(one, combos) if mapper is not None else map(one, combos))
    units = unit_verdicts(cycle, params, catalogue, results, pump_fractions)
    return SelectionReport(getattr(cycle, "name", "cycle"), tuple(mesh), tuple(grid), gears, results, units)


def table_text(report: SelectionReport, top: int = 15) -> str:
    lines = [f"{'rank':>4} {'motor':<11} {'pump':<11} {'e-motor':<18} {'gear':>4} {'mass kg':>8} "
             f"{'fixed kWh':>9} {'ideal kWh':>9} {'saving':>7}"]
    for i, r in enumerate(report.ranked[:top], 1):
        c = r.combination
        lines.append(f"{i:>4} {c.motor:<11} {c.pump:<11} {c.emotor:<18} {c.gear_ratio:>4g} {r.component_mass_kg:>8.0f} "
                     f"{r.energy_fixed_kwh:>9.3f} {r.energy_ideal_kwh:>9.3f} {r.saving_pct:>6.1f}%")
    return "\n".join(lines)


def plot_selection(report: SelectionReport, cycle, params: BusParameters, catalogue: Catalogue, directory) -> list:
    """Figs 6.3-6.6 for the whole catalogue: the cycle's requirement (thesis units, the parameter set's
    gear, Dm = 1 and each pump fraction) against every unit's limits; and the energy-mass scatter."""
    plt = pyplot()
    writer = FigureWriter(directory)
    sizing = size_components(cycle, params)
    first = next(iter(sizing.solutions.values())).hst
    verdict = {(u.kind, u.id): u.passed for u in report.units}
    cmap = plt.get_cmap("tab20")

    def style(kind, unit_id):
        return "-" if verdict.get((kind, unit_id)) else ":"

    for kind, name, title in (("motor", "select_motors.png", "fig 6.3"), ("pump", "select_pumps.png", "fig 6.4")):
        fig, ax = plt.subplots(figsize=(8, 5))
        sols = [(case, sol.hst) for case, sol in sizing.solutions.items()] if kind == "pump" else [("Dm=1", first)]
        for j, (case, h) in enumerate(sols):
            speed = h.motor_speed if kind == "motor" else h.pump_speed
            torque = h.motor_shaft_torque if kind == "motor" else h.pump_shaft_torque
            ax.scatter(speed / RPM, torque, s=3, alpha=0.5, color=GREYS[j % 2], label=f"requirement {case}")
        for i, (unit_id, unit) in enumerate(catalogue.of_kind(kind).items()):
            v = unit.values
            w = np.linspace(1.0, v["max_speed_rpm"], 200)
            ax.plot(w / RPM, np.minimum(v["rated_torque_nm"], v["rated_power_kw"] / w), style(kind, unit_id),
                    color=cmap(i % 20), label=f"{unit.model}{'' if verdict.get((kind, unit_id)) else ' (fails)'}")
        note = "" if kind == "motor" else ": the requirement is the thesis' pump's (it scales with displacement)"
        ax.set(xlabel=f"{kind} speed (rpm)", ylabel=f"{kind} torque (N m)",
               title=f"{kind.capitalize()}s of the catalogue vs {report.cycle_name} ({title}){note}")
        ax.title.set_fontsize(9)
        ax.legend(fontsize=6, ncol=2)
        writer.save(fig, name)

    for quantity, name, title in (("torque", "select_emotors_torque.png", "fig 6.5"),
                                   ("power", "select_emotors_power.png", "fig 6.6")):
        fig, ax = plt.subplots(figsize=(8, 5))
        for j, (case, sol) in enumerate(sizing.solutions.items()):
            y = sol.hst.emotor_torque if quantity == "torque" else sol.hst.emotor_mechanical_power / 1e3
            ax.scatter(sol.hst.emotor_speed / RPM, y, s=3, alpha=0.5, color=GREYS[j % 2], label=f"requirement {case}")
        for i, (unit_id, unit) in enumerate(catalogue.emotors.items()):
            e = with_components(params, catalogue, emotor=unit_id).emotor
            w = np.linspace(1.0, e.max_speed, 300)
            env = em.max_torque(e, w)
            ax.plot(w / RPM, env if quantity == "torque" else env * w / 1e3, style("emotor", unit_id),
                    color=cmap(i % 20), label=f"{unit.model}{'' if verdict.get(('emotor', unit_id)) else ' (fails)'}")
        ax.set(xlabel="e-motor speed (rpm)", ylabel="e-motor torque (N m)" if quantity == "torque" else "e-motor power (kW)",
               title=f"E-motors of the catalogue vs {report.cycle_name} ({title}), gear {params.transmission.gear_ratio:g}")
        ax.legend(fontsize=7)
        writer.save(fig, name)

    ranked = report.ranked
    if ranked:
        fig, ax = plt.subplots(figsize=(7, 4.5))
        mass = np.array([r.component_mass_kg for r in ranked])
        energy = np.array([r.energy_ideal_kwh for r in ranked])
        ax.scatter(mass, energy, s=10, label="passing combinations")
        front = pareto_front(mass, energy)
        order = np.argsort(mass[front])
        ax.plot(mass[front][order], energy[front][order], "r.-", label="Pareto front")
        for r in ranked:
            if (r.combination.motor, r.combination.pump, r.combination.emotor) == THESIS_CHOICE:
                ax.scatter([r.component_mass_kg], [r.energy_ideal_kwh], marker="*", s=120, color="k",
                           label="the thesis' choice (HVM 165, PVW 250, HVH 250)")
        ax.set(xlabel="pump + motor + e-motor mass (kg)", ylabel="cycle energy, ideal map (kWh)",
               title=f"Passing combinations on {report.cycle_name} (mesh {report.mesh[0]}x{report.mesh[1]})")
        handles, labels = ax.get_legend_handles_labels()
        unique = dict(zip(labels, handles))
        ax.legend(unique.values(), unique.keys(), fontsize=7)
        writer.save(fig, "select_pareto.png")
    return writer.paths


def pareto_front(cost: np.ndarray, value: np.ndarray) -> np.ndarray:
    """Indices of the points not dominated in (cost, value), both to be minimised."""
    cost, value = np.asarray(cost, float), np.asarray(value, float)
    keep = []
    for i in range(cost.size):
        dominated = np.any((cost <= cost[i]) & (value <= value[i]) & ((cost < cost[i]) | (value < value[i])))
        if not dominated and np.isfinite(cost[i]) and np.isfinite(value[i]):
            keep.append(i)
    return np.array(keep, dtype=int)

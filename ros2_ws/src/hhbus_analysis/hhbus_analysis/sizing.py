"""Component sizing against a driving cycle (thesis section 6, figs 6.3-6.6).

The backward solution of the cycle (section 5.3) gives the requirement envelope of each
component; it is checked against the component's limits (tables 6.2-6.4) for full motor
displacement and each pump displacement asked for. Also the cycle's energy at the wheels and
its parts, the peak tractive force, torque and power.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hhbus_common.figures import FigureWriter, pyplot
from hhbus_plant import emotor as em
from hhbus_plant.hydraulic_units import leakage_flow
from hhbus_plant.params import BAR, RPM, BusParameters
from hhbus_plant.solver import J_PER_KWH, BackwardSolution, solve_backward


@dataclass(frozen=True)
class Requirement:
    component: str      # "motor", "pump", "emotor"
    quantity: str       # e.g. "speed_rpm", "torque_nm", "power_kw", "pressure_bar"
    case: str           # displacement case, e.g. "Dm=1, Dp=1"
    required: float     # peak over the cycle
    limit: float

    @property
    def passed(self) -> bool:
        return bool(self.required <= self.limit * (1 + 1e-9))

    @property
    def name(self) -> str:
        """The check's name, e.g. 'motor speed_rpm (any)'."""
        return f"{self.component} {self.quantity} ({self.case})"


@dataclass
class SizingReport:
    cycle_name: str
    air_density: float
    requirements: list[Requirement] = field(default_factory=list)
    solutions: dict[str, BackwardSolution] = field(default_factory=dict)
    energy: dict[str, float] = field(default_factory=dict)
    peaks: dict[str, float] = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return all(r.passed for r in self.requirements)

    def as_dict(self) -> dict:
        return {
            "cycle": self.cycle_name, "air_density": self.air_density, "passed": self.passed,
            "failed_checks": [r.name for r in self.requirements if not r.passed],
            "requirements": [dict(component=r.component, quantity=r.quantity, case=r.case,
                                  required=r.required, limit=r.limit, passed=r.passed)
                             for r in self.requirements],
            "energy_wheel_kwh": self.energy, "peaks": self.peaks,
        }


def wheel_energy_parts(solution: BackwardSolution, params: BusParameters) -> dict[str, float]:
    """Energy at the wheels over the cycle (kWh): positive, negative and the net's parts
    (rolling, aerodynamic, grade, inertia = m_eq a v), which sum to the net (eq. 5.9, 5.11)."""
    v, dt = solution.speed, solution.dt
    wheel_power = solution.tractive_torque * v / params.vehicle.wheel_radius
    parts = {
        "rolling": float(np.sum(solution.road_load.rolling * v) * dt),
        "aerodynamic": float(np.sum(solution.road_load.aerodynamic * v) * dt),
        "grade": float(np.sum(solution.road_load.grade * v) * dt),
        "inertia": float(np.sum(params.vehicle.equivalent_mass * solution.acceleration * v) * dt),
    }
    out = {name: value / J_PER_KWH for name, value in parts.items()}
    out["positive"] = float(np.sum(np.maximum(wheel_power, 0.0)) * dt) / J_PER_KWH
    out["negative"] = float(np.sum(np.minimum(wheel_power, 0.0)) * dt) / J_PER_KWH
    out["net"] = out["positive"] + out["negative"]
    return out


def size_components(cycle, params: BusParameters, pump_fractions=(1.0, 0.9)) -> SizingReport:
    """Requirement envelope of the cycle against each component's limits (figs 6.3-6.6).

    A cycle faster than the bus is evaluated like any other: its failing checks (the bus's top
    speed first, then the unit speeds it implies) make the report fail; it is not a data error."""
    report = SizingReport(cycle_name=getattr(cycle, "name", "cycle"), air_density=params.vehicle.air_density)
    motor, pump, emotor = params.motor, params.pump, params.emotor
    report.requirements.append(Requirement("vehicle", "top_speed_kmh", "any", float(np.max(cycle.speed)) * 3.6,
                                           params.top_speed * 3.6))
    for x_p in pump_fractions:
        case = f"Dm=1, Dp={x_p:g}"
        sol = solve_backward(cycle, params, 1.0, x_p)
        report.solutions[case] = sol
        h = sol.hst
        drive = h.driving
        if len(report.requirements) == 1:  # motor side does not depend on Dp
            report.requirements += [
                Requirement("motor", "speed_rpm", "any", float(np.max(h.motor_speed)) / RPM, motor.max_speed / RPM),
                Requirement("motor", "torque_nm", "Dm=1", float(np.max(h.motor_shaft_torque)), motor.rated_torque),
                Requirement("motor", "power_kw", "any", float(np.max(h.motor_shaft_torque * h.motor_speed)) / 1e3, motor.rated_power / 1e3),
                Requirement("hst", "pressure_bar", "Dm=1", float(np.max(np.where(drive, h.pressure, 0.0))) / BAR, params.max_pressure / BAR),
            ]
        em_envelope = em.max_torque(emotor, h.emotor_speed)
        report.requirements += [
            Requirement("pump", "speed_rpm", case, float(np.max(np.where(drive, h.pump_speed, 0.0))) / RPM, pump.max_speed / RPM),
            Requirement("pump", "torque_nm", case, float(np.max(h.pump_shaft_torque)), pump.rated_torque),
            Requirement("pump", "power_kw", case, float(np.max(h.pump_shaft_torque * h.pump_speed)) / 1e3, pump.rated_power / 1e3),
            Requirement("emotor", "speed_rpm", case, float(np.max(np.where(drive, h.emotor_speed, 0.0))) / RPM, emotor.max_speed / RPM),
            Requirement("emotor", "torque_margin_nm", case, float(np.max(h.emotor_torque - em_envelope)), 0.0),
            Requirement("emotor", "power_kw", case, float(np.max(h.emotor_mechanical_power)) / 1e3, emotor.max_power / 1e3),
        ]
    first = next(iter(report.solutions.values()))
    report.energy = wheel_energy_parts(first, params)
    wheel_power = first.tractive_torque * first.speed / params.vehicle.wheel_radius
    # lowest constant pump displacement with Dm = 1 that keeps the pump within its speed limit
    # (eq. 5.12 with the leakage at the cycle's pressure): the thesis' "minimum displacement" case
    h = first.hst
    needed = (h.motor_flow + leakage_flow(pump, h.pressure)) / (pump.max_speed * pump.displacement)
    lowest_pump_fraction = float(np.max(np.where(h.driving, needed, 0.0)))
    report.peaks = {
        "tractive_force_n": float(np.max(first.tractive_force)),
        "tractive_torque_nm": float(np.max(first.tractive_torque)),
        "tractive_power_kw": float(np.max(wheel_power)) / 1e3,
        "braking_force_n": float(np.max(first.friction_brake_force)),
        "lowest_pump_fraction_at_full_motor_displacement": lowest_pump_fraction,
    }
    return report


def plot_sizing(report: SizingReport, params: BusParameters, directory) -> list:
    """Figures like 6.3 (motor), 6.4 (pump), 6.5/6.6 (e-motor torque and power) as PNG."""
    plt = pyplot()
    writer = FigureWriter(directory)
    save, paths = writer.save, writer.paths
    first = next(iter(report.solutions.values())).hst
    motor, pump, emotor = params.motor, params.pump, params.emotor

    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.scatter(first.motor_speed / RPM, first.motor_shaft_torque, s=4, label="cycle requirement")
    w = np.linspace(1, motor.max_speed, 200)
    ax.plot(w / RPM, np.minimum(motor.rated_torque, motor.rated_power / w), "r-", label="HVM 165 torque / power rating")
    ax.axvline(motor.max_speed / RPM, color="r", ls="--", label="max continuous speed")
    ax.set(xlabel="motor speed (rpm)", ylabel="motor torque (N m)", title=f"Hydraulic motor vs {report.cycle_name} (fig 6.3)")
    ax.set_ylim(0, motor.rated_torque * 1.3)
    ax.legend(fontsize=8)
    save(fig, "sizing_motor.png")

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for case, sol in report.solutions.items():
        ax.scatter(sol.hst.pump_speed / RPM, sol.hst.pump_shaft_torque, s=4, label=f"requirement {case}")
    w = np.linspace(1, pump.max_speed, 200)
    ax.plot(w / RPM, np.minimum(pump.rated_torque, pump.rated_power / w), "r-", label="PVW 250 torque / power rating")
    ax.axvline(pump.max_speed / RPM, color="r", ls="--", label="max continuous speed")
    ax.set(xlabel="pump speed (rpm)", ylabel="pump torque (N m)", title=f"Hydraulic pump vs {report.cycle_name} (fig 6.4)")
    ax.legend(fontsize=8)
    save(fig, "sizing_pump.png")

    for quantity, name, title in (("torque", "sizing_emotor_torque.png", "fig 6.5"),
                                   ("power", "sizing_emotor_power.png", "fig 6.6")):
        fig, ax = plt.subplots(figsize=(7, 4.5))
        w = np.linspace(1, emotor.max_speed, 300)
        env = em.max_torque(emotor, w)
        for case, sol in report.solutions.items():
            y = sol.hst.emotor_torque if quantity == "torque" else sol.hst.emotor_mechanical_power / 1e3
            ax.scatter(sol.hst.emotor_speed / RPM, y, s=4, label=f"requirement {case}")
        ax.plot(w / RPM, env if quantity == "torque" else env * w / 1e3, "r-", label="HVH 250 envelope")
        ax.set(xlabel="e-motor speed (rpm)", ylabel="e-motor torque (N m)" if quantity == "torque" else "e-motor power (kW)",
               title=f"E-motor {quantity} vs {report.cycle_name} ({title})")
        ax.legend(fontsize=8)
        save(fig, name)
    return paths

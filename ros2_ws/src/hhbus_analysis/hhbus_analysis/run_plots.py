"""The figures engineers ask of a run (issue 27): operating points over the efficiency maps, the energy
and loss breakdown per component, several runs overlaid. ROS-free: each takes a run's plant-state
series (a dict field -> array over the steps, as `ClosedLoopResult.arrays()` and
`hhbus_bringup.report.load_bag_series(bag)["state"]` give) and returns a matplotlib Figure, leaving
the backend alone (the CLI chooses Agg, a notebook its inline one).

The maps are the plant's own models: the Wilson loss model of the pump and the motor (eq. 5.4-5.7,
`hhbus_plant.hydraulic_units`) over pressure x displacement at the speed the unit turned at most
while driving, and the e-motor's loss model over speed x torque (`hhbus_plant.emotor`); the points
are the run's steps while the unit carries power (their mean efficiency, as the plant reported it, in
the legend).
"""
from __future__ import annotations

import math

import numpy as np

from hhbus_common.figures import pyplot
from hhbus_plant import emotor as em
from hhbus_plant import hydraulic_units as hu
from hhbus_plant.params import BAR, RPM, BusParameters

UNITS = ("pump", "motor", "emotor")
LEVELS = [0.3, 0.5, 0.6, 0.7, 0.75, 0.8, 0.85, 0.88, 0.9, 0.92, 0.94, 0.95, 0.96, 0.97]
MAX_POINTS = 4000  # per axes: enough to see the cloud, few enough for a light SVG/PDF
J_PER_KWH = 3.6e6


def _driving(states) -> np.ndarray:
    return np.asarray(states["emotor_electric_power"]) > 1e3  # W: the HST carries drive power


class OperatingPoints:
    """The points plot_operating_points draws, collected over a run's states given whole or batch by
    batch (the streamed report, issue 30): per unit the steps it carries power on, every s-th of them,
    s the least power of two that leaves at most MAX_POINTS (kept while they come: when they pass
    MAX_POINTS, every other one is dropped and s doubles), with the fields the figure needs."""

    FIELDS = {"pump": ("pressure", "pump_displacement_fraction", "pump_speed", "pump_volumetric_efficiency",
                       "pump_mechanical_efficiency"),
              "motor": ("pressure", "motor_displacement_fraction", "motor_speed", "motor_volumetric_efficiency",
                        "motor_mechanical_efficiency"),
              "emotor": ("emotor_speed", "emotor_torque", "emotor_efficiency")}

    def __init__(self):
        self.driving_steps = 0
        self.kept = {u: {"count": 0, "stride": 1, "order": np.empty(0, dtype=np.int64),
                         **{f: np.empty(0) for f in fields}} for u, fields in self.FIELDS.items()}

    def add(self, states: dict) -> None:
        driving = _driving(states)
        self.driving_steps += int(driving.sum())
        for unit, fields in self.FIELDS.items():
            if unit == "emotor":
                mask = np.abs(np.asarray(states["emotor_electric_power"])) > 1e3
            else:
                mask = driving & (np.abs(np.asarray(states[f"{unit}_speed"])) > 1.0)
            k = self.kept[unit]
            where = np.flatnonzero(mask)
            order = k["count"] + np.arange(where.size)  # the place of each among the unit's points
            k["count"] += where.size
            take = order % k["stride"] == 0
            k["order"] = np.concatenate([k["order"], order[take]])
            for f in fields:
                k[f] = np.concatenate([k[f], np.asarray(states[f], dtype=float)[where[take]]])
            while k["order"].size > MAX_POINTS:
                k["stride"] *= 2
                keep = k["order"] % k["stride"] == 0
                for f in ("order", *fields):
                    k[f] = k[f][keep]

    def unit(self, name: str) -> dict:
        return self.kept[name]


def plot_operating_points(states, params: BusParameters, label: str = "", units=UNITS):
    """One axes per unit of `units` ("pump", "motor", "emotor"): the unit's efficiency map with
    the run's operating points on it (driving steps, thinned to MAX_POINTS). `states`: the run's
    state series, or an OperatingPoints collected from them."""
    plt = pyplot()
    if not isinstance(states, OperatingPoints):
        collected = OperatingPoints()
        collected.add(states)
        states = collected
    fig, axes = plt.subplots(1, len(units), figsize=(5.2 * len(units), 4.4), squeeze=False)
    for ax, unit_name in zip(axes[0], units):
        k = states.unit(unit_name)
        if unit_name in ("pump", "motor"):
            unit = getattr(params, unit_name)
            fn = hu.pump_efficiency if unit_name == "pump" else hu.motor_efficiency
            speed = np.abs(k[f"{unit_name}_speed"])
            w_map = float(np.median(speed)) if speed.size else 0.5 * unit.max_speed
            p = np.linspace(5, params.max_pressure / BAR, 120)
            x = np.linspace(unit.min_displacement_fraction, 1, 100)
            eff = fn(unit, p[None, :] * BAR, x[:, None], w_map).total
            cs = ax.contourf(p, x, eff, levels=[0] + LEVELS + [1], cmap="viridis")
            ax.contour(p, x, eff, levels=LEVELS, colors="k", linewidths=0.3)
            eta = k[f"{unit_name}_volumetric_efficiency"] * k[f"{unit_name}_mechanical_efficiency"]
            ax.scatter(k["pressure"] / BAR, k[f"{unit_name}_displacement_fraction"],
                       s=4, color="tab:red", alpha=0.5, linewidths=0, label=f"run (mean efficiency {np.nanmean(eta):.3f})")
            ax.legend(fontsize=7, loc="lower right")
            ax.set(xlabel="pressure (bar)", ylabel="displacement fraction",
                   title=f"{unit_name}: map at {w_map / RPM:.0f} rpm (median), points at their speed")
        else:
            e = params.emotor
            w = np.linspace(50, e.max_speed, 200)
            t = np.linspace(-e.max_torque, e.max_torque, 161)
            envelope = em.max_torque(e, w)
            eta = np.where(np.abs(t[:, None]) <= envelope[None, :], em.efficiency(e, t[:, None], w[None, :]), np.nan)
            cs = ax.contourf(w / RPM, t, eta, levels=[0.5, 0.7, 0.8, 0.85, 0.88, 0.9, 0.92, 0.93, 0.94, 0.95, 0.96, 0.97],
                             cmap="viridis")
            ax.plot(w / RPM, envelope, "r-", w / RPM, -envelope, "r-", lw=0.8)
            ax.scatter(k["emotor_speed"] / RPM, k["emotor_torque"], s=4, color="tab:red", alpha=0.5, linewidths=0,
                       label=f"run (mean efficiency {np.nanmean(k['emotor_efficiency']):.3f})")
            ax.legend(fontsize=7, loc="lower right")
            ax.set(xlabel="e-motor speed (rpm)", ylabel="torque (N m)", title="e-motor: loss-model map and points")
        fig.colorbar(cs, ax=ax, label="total efficiency")
    fig.suptitle(f"operating points{': ' + label if label else ''} ({states.driving_steps} driving steps)")
    fig.tight_layout()
    return fig


def energy_breakdown(states: dict) -> dict[str, float]:
    """kWh over the run, from the state series: `battery cells` (the energy drawn from the cells) and
    where it went, parts that add up to it: the wheel's positive energy split into `friction brake`
    and `road load and kinetic` (the rest of it), the `e-motor loss`, `pump loss` and `motor loss`
    (the rectangle rule over the steps of power in minus power out: eq. 5.1, 5.4-5.7; the pump's
    includes its leakage), the `battery loss`, the `relief valve` and `other drivetrain` (what
    remains: gear, differential, charge pump, line; minus what regeneration gave back)."""
    acc = EnergyBreakdown()
    acc.add(states)
    return acc.result()


class EnergyBreakdown:
    """energy_breakdown over a run's states given whole or batch by batch (the streamed report): the
    integrals are sums per batch added exactly (math.fsum; one batch: numpy's sum, as before)."""

    GAINED = ("energy_battery_internal", "energy_electric", "energy_wheel_positive", "energy_friction_brake",
              "energy_relief")

    def __init__(self):
        self.parts = {k: [] for k in ("e-motor loss", "pump loss", "motor loss")}
        self.first: dict[str, float] = {}
        self.final: dict[str, float] = {}
        self.t_last = None

    def add(self, states: dict) -> None:
        t = np.asarray(states["time"], dtype=float)
        if not t.size:
            return
        if self.t_last is None:
            dt = np.diff(t, prepend=t[0]) if len(t) > 1 else np.zeros_like(t)
        else:
            dt = np.diff(t, prepend=self.t_last)
        self.t_last = float(t[-1])
        p = np.asarray(states["pressure"])
        powers = {"e-motor loss": np.asarray(states["emotor_electric_power"]) - np.asarray(states["emotor_mechanical_power"]),
                  "pump loss": np.asarray(states["pump_torque"]) * np.asarray(states["pump_speed"]) - p * np.asarray(states["pump_flow"]),
                  "motor loss": p * np.asarray(states["motor_flow"]) - np.asarray(states["motor_torque"]) * np.asarray(states["motor_speed"])}
        for k, power in powers.items():
            self.parts[k].append(float(np.sum(np.nan_to_num(power) * dt)))
            if len(self.parts[k]) > 256:  # bounded: the batches' sums so far, added exactly
                self.parts[k] = [math.fsum(self.parts[k])]
        for name in self.GAINED:
            values = states.get(name) if hasattr(states, "get") else None
            if values is None or not len(values):
                continue
            self.first.setdefault(name, float(values[0]))
            self.final[name] = float(values[-1])

    def result(self) -> dict[str, float]:
        def gained(name):
            return (self.final[name] - self.first[name]) / J_PER_KWH if name in self.final else 0.0

        def integral(key):
            parts = self.parts[key]
            return (parts[0] if len(parts) == 1 else math.fsum(parts)) / J_PER_KWH

        cells = gained("energy_battery_internal") or gained("energy_electric")
        wheel, brake = gained("energy_wheel_positive"), gained("energy_friction_brake")
        out = {"road load and kinetic": wheel - brake, "friction brake": brake,
               "e-motor loss": integral("e-motor loss"), "pump loss": integral("pump loss"),
               "motor loss": integral("motor loss"),
               "battery loss": max(0.0, cells - gained("energy_electric")), "relief valve": gained("energy_relief")}
        out["other drivetrain"] = cells - sum(out.values())
        out["battery cells"] = cells
        return out


PARTS = ("road load and kinetic", "friction brake", "e-motor loss", "pump loss", "motor loss", "battery loss",
         "relief valve", "other drivetrain")


def plot_energy_breakdown(runs: dict):
    """Stacked bars, one per run (`runs`: label -> state series, or its energy_breakdown): where the
    cells' energy went."""
    plt = pyplot()
    rows = {label: states if isinstance(states, dict) and "battery cells" in states else energy_breakdown(states)
            for label, states in runs.items()}
    fig, ax = plt.subplots(figsize=(max(5.0, 1.6 * len(rows) + 3.5), 4.6))
    labels = list(rows)
    bottom = np.zeros(len(labels))
    for part, colour in zip(PARTS, plt.get_cmap("tab10").colors):
        values = np.array([rows[k][part] for k in labels])
        ax.bar(labels, values, bottom=bottom, label=part, color=colour)
        bottom += values
    for i, k in enumerate(labels):
        ax.annotate(f"{rows[k]['battery cells']:.3f} kWh", (i, rows[k]["battery cells"]), ha="center", va="bottom", fontsize=8)
    ax.set(ylabel="energy (kWh)", title="where the battery's energy went (from the plant state)")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    return fig


OVERLAY = (("vehicle_speed", 3.6, "speed (km/h)"), ("emotor_speed", 60 / (2 * math.pi), "e-motor speed (rpm)"),
           ("motor_displacement_fraction", 1.0, "Dm fraction"), ("emotor_electric_power", 1e-3, "electric power (kW)"),
           ("pressure", 1 / BAR, "pressure (bar)"), ("energy_electric", 1 / J_PER_KWH, "battery energy (kWh)"))


def plot_overlay(runs: dict, panels=OVERLAY):
    """Several runs overlaid (`runs`: label -> state series, whose field may be a pair (time, values):
    the streamed report's points that draw it): one axes per (field, scale, label)."""
    plt = pyplot()
    fig, axes = plt.subplots(len(panels), 1, figsize=(10, 1.9 * len(panels)), sharex=True, squeeze=False)
    for ax, (name, scale, ylabel) in zip(axes[:, 0], panels):
        for label, states in runs.items():
            xy = states[name]
            t, y = xy if isinstance(xy, tuple) else (states["time"], xy)
            ax.plot(np.asarray(t), np.asarray(y) * scale, lw=0.8, label=label)
        ax.set(ylabel=ylabel)
    axes[0, 0].legend(fontsize=8, ncol=min(4, len(runs)))
    axes[-1, 0].set(xlabel="time (s)")
    axes[0, 0].set_title(f"{len(runs)} runs overlaid")
    fig.tight_layout()
    return fig


__all__ = ["plot_operating_points", "OperatingPoints", "EnergyBreakdown", "energy_breakdown", "plot_energy_breakdown", "plot_overlay", "UNITS", "OVERLAY", "PARTS"]

"""Efficiency maps of the units (efficiency_HP.m, efficiency_HM.m) and of the e-motor (EM_eff.m) as PNG."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from hhbus_common.figures import pyplot
from hhbus_plant import emotor as em
from hhbus_plant import hydraulic_units as hu
from hhbus_plant.params import BAR, RPM, BusParameters


def calibration_figures(params: BusParameters) -> dict[str, float]:
    """The calibration targets of DESIGN section 3 as numbers: peak efficiencies."""
    out = {}
    for unit, fn in ((params.pump, hu.pump_efficiency), (params.motor, hu.motor_efficiency)):
        p = np.linspace(10, params.max_pressure / BAR, 120)[:, None, None] * BAR
        x = np.linspace(unit.min_displacement_fraction, 1, 46)[None, :, None]
        w = np.linspace(100, unit.max_speed / RPM, 60)[None, None, :] * RPM
        out[f"{unit.name}_peak_efficiency"] = float(np.max(fn(unit, p, x, w).total))
    w = np.linspace(10, params.emotor.max_speed, 400)[None, :]
    t = np.minimum(np.linspace(1, params.emotor.max_torque, 300)[:, None], em.max_torque(params.emotor, w))
    out["emotor_peak_efficiency"] = float(np.max(em.efficiency(params.emotor, t, w)))
    return out


def plot_efficiency_maps(params: BusParameters, directory) -> list[Path]:
    plt = pyplot()  # the backend is the caller's (the CLI: Agg)

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    levels = [0.3, 0.5, 0.6, 0.7, 0.75, 0.8, 0.85, 0.88, 0.9, 0.92, 0.94, 0.95, 0.96]
    for unit, fn, label in ((params.pump, hu.pump_efficiency, "PVW 250 pump (efficiency_HP)"),
                            (params.motor, hu.motor_efficiency, "HVM 165 motor (efficiency_HM)")):
        p = np.linspace(5, params.max_pressure / BAR, 150)
        x = np.linspace(unit.min_displacement_fraction, 1, 120)
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.3))
        for ax, speed_rpm in zip(axes, (0.5 * unit.max_speed / RPM, unit.max_speed / RPM)):
            eff = fn(unit, p[None, :] * BAR, x[:, None], speed_rpm * RPM)
            cs = ax.contourf(p, x, eff.total, levels=[0] + levels + [1], cmap="viridis")
            ax.contour(p, x, eff.total, levels=levels, colors="k", linewidths=0.4)
            ax.set(xlabel="pressure (bar)", ylabel="displacement fraction", title=f"{label} at {speed_rpm:.0f} rpm")
        fig.colorbar(cs, ax=axes, label="total efficiency")
        path = directory / f"efficiency_{unit.name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    e = params.emotor
    w = np.linspace(50, e.max_speed, 300)
    t = np.linspace(-e.max_torque, e.max_torque, 241)
    env = em.max_torque(e, w)
    eta = em.efficiency(e, t[:, None], w[None, :])
    eta = np.where(np.abs(t[:, None]) <= env[None, :], eta, np.nan)
    fig, ax = plt.subplots(figsize=(7.5, 5))
    cs = ax.contourf(w / RPM, t, eta, levels=[0.5, 0.7, 0.8, 0.85, 0.88, 0.9, 0.92, 0.93, 0.94, 0.95, 0.96, 0.97], cmap="viridis")
    ax.plot(w / RPM, env, "r-", w / RPM, -env, "r-")
    fig.colorbar(cs, label="efficiency (motoring above 0, generating below)")
    ax.set(xlabel="e-motor speed (rpm)", ylabel="torque (N m)", title="REMY HVH 250 loss-model efficiency (EM_eff)")
    path = directory / "efficiency_emotor.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    paths.append(path)
    return paths

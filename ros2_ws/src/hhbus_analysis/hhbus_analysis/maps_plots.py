"""Figures of the optimisation maps (thesis figs 7.2-7.4) with matplotlib (Agg), PNG files."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from hhbus_common.figures import pyplot
from hhbus_plant.maps import OptimalMap

#: file stem -> (field, colour-bar label, title)
FIGURES = {
    "map_motor_displacement": ("motor_displacement_fraction", "optimal Dm (fraction)",
                               "Optimal hydraulic motor displacement (cf. thesis fig 7.2)"),
    "map_pump_displacement": ("pump_displacement_fraction", "optimal Dp (fraction)",
                              "Optimal hydraulic pump displacement (cf. thesis fig 7.3)"),
    "map_total_efficiency": ("total_efficiency", "total efficiency P_wheel / P_electric (%)",
                             "Optimal total efficiency (cf. thesis fig 7.4)"),
    "map_hst_efficiency": ("hst_efficiency", "HST efficiency P_motor shaft / P_pump shaft (%)",
                           "HST efficiency at the optimum"),
    "map_emotor_speed": ("emotor_speed", "optimal e-motor speed (rpm)",
                         "Optimal e-motor speed (controller reference, section 7.4)"),
}


def plot_maps(omap: OptimalMap, out_dir, title_suffix: str = "") -> list[Path]:
    """Write one PNG per entry of FIGURES into out_dir; infeasible mesh points stay blank."""
    plt = pyplot()  # the backend is the caller's (the CLI: Agg)

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    speed_kmh = omap.speed * 3.6
    written = []
    for stem, (name, label, title) in FIGURES.items():
        z = np.array(omap.fields[name], dtype=float)
        if name.endswith("efficiency"):
            z = 100.0 * z
        if name == "emotor_speed":
            z = z * 60.0 / (2.0 * np.pi)
        z = np.ma.masked_invalid(np.where(omap.feasible, z, np.nan))
        fig, ax = plt.subplots(figsize=(7.5, 5.0), dpi=110)
        mesh = ax.pcolormesh(speed_kmh, omap.torque, z, shading="nearest", cmap="viridis")
        if name.endswith("efficiency") and np.isfinite(z.filled(np.nan)).any():
            cs = ax.contour(speed_kmh, omap.torque, z, levels=[10, 30, 50, 65, 70, 75, 80], colors="w",
                            linewidths=0.6)
            ax.clabel(cs, fmt="%g", fontsize=7)
        fig.colorbar(mesh, ax=ax, label=label)
        ax.set_xlabel("vehicle speed (km/h)")
        ax.set_ylabel("tractive torque at the wheels (N*m)")
        ax.set_title(title + title_suffix, fontsize=10)
        ax.text(0.99, 0.99, "blank: no feasible (Dm, Dp)", transform=ax.transAxes, ha="right", va="top",
                fontsize=7)
        fig.tight_layout()
        path = out_dir / f"{stem}.png"
        fig.savefig(path)
        plt.close(fig)
        written.append(path)
    return written

"""Where the power split wins and where it loses in the torque x speed plane (issue 17).

Three optima on the HST map's mesh: the HST's (maps/optimal_map, fig 7.4), the power split's
(maps/power_split_map: split candidates and the lock-up) and the splitting mode's alone (the
lock-up left out: what the variator branch costs). `plot_efficiency_comparison` draws them side by
side with the difference to the HST; `regions` gives the figures docs/power_split.md quotes.

    tools/env.sh python -m hhbus_analysis.power_split_study [--out docs/figures] [--maps DIR]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from hhbus_common.errors import HhbusError
from hhbus_common.figures import FigureWriter, pyplot
from hhbus_plant.maps import load_map
from hhbus_plant.maps.power_split import build_power_split_map, load_power_split_map
from hhbus_plant.params import load_parameters
from hhbus_plant.power_split import evaluate_split, load_power_split

LOW_TORQUE = 1000.0  # N*m at the wheels: "low tractive torque" of fig 7.4 (the HST below ~65 %)


def maps_for_study(params):
    """(HST map, power split map, splitting-mode-alone map) of the parameters' data directory."""
    split = load_power_split(params.source_directory)
    hst = load_map(Path(params.source_directory) / "optimal_map.npz", params)
    return hst, load_power_split_map(params, split), build_power_split_map(params, split, lockup=False)


def _eta(omap):
    return np.where(omap.feasible, omap.fields["total_efficiency"], np.nan)


def regions(hst, power_split, split_only) -> dict:
    """Efficiency ranges and win shares (points where both are feasible), all mesh and low torque."""
    out = {}
    low = (hst.torque <= LOW_TORQUE)[:, None] & np.ones(len(hst.speed), bool)[None, :]
    for name, other in (("power_split", power_split), ("split_mode_alone", split_only)):
        a, b = _eta(other), _eta(hst)
        both = np.isfinite(a) & np.isfinite(b)
        for where, mask in (("all", both), ("low_torque", both & low)):
            d = 100.0 * (a - b)[mask]
            out[f"{name}.{where}"] = {
                "points": int(mask.sum()), "wins_pct": round(100.0 * float((d > 0).mean()), 1),
                "gain_pp_min": round(float(d.min()), 1), "gain_pp_median": round(float(np.median(d)), 1),
                "gain_pp_max": round(float(d.max()), 1)}
        lock = other.feasible & (other.fields["pump_displacement_fraction"] == 0.0)
        out[f"{name}.lockup_share_pct"] = round(100.0 * float(lock.sum() / max(other.feasible.sum(), 1)), 1)
        out[f"{name}.feasible_beyond_hst_pct"] = round(100.0 * float((other.feasible & ~hst.feasible).mean()), 1)
    for name, omap in (("hst", hst), ("power_split", power_split), ("split_mode_alone", split_only)):
        eta = 100.0 * _eta(omap)
        out[f"{name}.efficiency_pct"] = {"all": [round(float(np.nanmin(eta)), 1), round(float(np.nanmax(eta)), 1)],
                                         "low_torque": [round(float(np.nanmin(eta[low])), 1),
                                                        round(float(np.nanmax(eta[low])), 1)]}
    return out


def hydraulic_share(params, split_only) -> list[float]:
    """Range of the variator's share of the ring power (%) at the splitting mode's optimum."""
    xb, xa = split_only.fields["motor_displacement_fraction"], split_only.fields["pump_displacement_fraction"]
    ok = split_only.feasible
    tt, vv = np.meshgrid(split_only.torque, split_only.speed, indexing="ij")
    point = evaluate_split(params, load_power_split(params.source_directory), tt[ok], vv[ok], xb[ok], xa[ok])
    return [round(100 * float(point.hydraulic_power_fraction.min()), 1),
            round(100 * float(point.hydraulic_power_fraction.max()), 1)]


def plot_efficiency_comparison(hst, power_split, split_only, out_dir) -> Path:
    """docs/figures/power_split_efficiency.png: fig 7.4 for the HST, the power split, the splitting
    mode alone, and the splitting mode's gain over the HST (percentage points)."""
    plt = pyplot()
    kmh = hst.speed * 3.6
    fig, axes = plt.subplots(2, 2, figsize=(12, 8.5), sharex=True, sharey=True)
    panels = ((hst, "HST optimum (cf. thesis fig 7.4)"), (power_split, "power split optimum (lock-up everywhere)"),
              (split_only, "power split, splitting mode alone (no lock-up)"))
    for ax, (omap, title) in zip(axes.flat, panels):
        z = np.ma.masked_invalid(100.0 * _eta(omap))
        mesh = ax.pcolormesh(kmh, omap.torque, z, shading="nearest", cmap="viridis", vmin=0, vmax=95)
        cs = ax.contour(kmh, omap.torque, z, levels=[10, 30, 50, 65, 70, 75, 80, 85, 88], colors="w", linewidths=0.6)
        ax.clabel(cs, fmt="%g", fontsize=7)
        ax.set_title(title, fontsize=10)
        fig.colorbar(mesh, ax=ax, label="total efficiency P_wheel / P_electric (%)")
    ax = axes.flat[3]
    d = np.ma.masked_invalid(100.0 * (_eta(split_only) - _eta(hst)))
    lim = float(np.nanmax(np.abs(d.filled(np.nan)))) if d.count() else 1.0
    mesh = ax.pcolormesh(kmh, hst.torque, d, shading="nearest", cmap="RdBu", vmin=-lim, vmax=lim)
    cs = ax.contour(kmh, hst.torque, d, levels=[-10, 0, 10, 20, 30], colors="k", linewidths=0.6)
    ax.clabel(cs, fmt="%g", fontsize=7)
    ax.set_title("splitting mode alone minus HST (percentage points; blue: power split wins)", fontsize=10)
    fig.colorbar(mesh, ax=ax, label="efficiency difference (points)")
    for ax in axes[1]:
        ax.set_xlabel("vehicle speed (km/h)")
    for ax in axes[:, 0]:
        ax.set_ylabel("tractive torque at the wheels (N*m)")
    fig.suptitle("Optimal total efficiency, HST vs power split, on the HST map's mesh (blank: infeasible)", fontsize=11)
    return FigureWriter(out_dir).save(fig, "power_split_efficiency.png")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hhbus_analysis.power_split_study", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="docs/figures", help="figure directory (default %(default)s)")
    parser.add_argument("--maps", default=None, metavar="DIR", help="data directory (default: the repository's maps/)")
    args = parser.parse_args(argv)
    try:
        params = load_parameters(args.maps)
        maps = maps_for_study(params)
    except HhbusError as exc:
        print(f"hhbus: error: {exc}", file=sys.stderr)
        return 2
    path = plot_efficiency_comparison(*maps, args.out)
    print(json.dumps({"figure": str(path), **regions(*maps),
                      "split_mode_alone.hydraulic_share_pct": hydraulic_share(params, maps[2])}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

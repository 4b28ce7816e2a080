"""``hhbus maps``: build, inspect and plot the optimisation maps (thesis section 7.1).

    hhbus maps build [--mesh NxM] [--grid NxM] [--out PATH] [--force] [--maps DIR]
    hhbus maps show [PATH] [--json] [--maps DIR]
    hhbus maps plot [PATH] [--out DIR] [--maps DIR]
    hhbus maps saving [PATH] [--cycles bogota_urban,sort1,sort2,sort3] [--json] [--maps DIR]
    hhbus maps acceleration [PATH] [--cycles ...] [--maps DIR]

``build`` writes DIR/optimal_map.npz + .json (default DIR: maps/), skipping the work when the file
is current unless --force. ``saving`` computes the ideal energy saving against Dm = Dp = 1
and the fixed-pump study, the tables of docs/maps.md.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from hhbus_common.errors import ArgumentError
from hhbus_bringup.commands import add_maps_argument, data_directory

NAME = "maps"
DEFAULT_CYCLES = "bogota_urban,sort1,sort2,sort3"


def _pair(text: str, what: str) -> tuple[int, int]:

    parts = text.lower().split("x")
    try:
        if len(parts) != 2:
            raise ValueError
        a, b = int(parts[0]), int(parts[1])
    except ValueError:
        raise ArgumentError(f"argument --{what}: expected NxM (e.g. 100x100), got {text!r}") from None
    return a, b


def _maps_arguments(parser) -> None:
    """--maps DIR (the data directory: its parameters, and its optimal_map.npz unless PATH is
    given); --maps-dir is its deprecated spelling, kept as a hidden alias."""
    add_maps_argument(parser)
    parser.add_argument("--maps-dir", dest="maps", type=Path, help=argparse.SUPPRESS)


def _map_path(args, data) -> Path:
    """The map a command reads or writes: PATH / --out if given, else DIR/optimal_map.npz."""
    return getattr(args, "path", None) or data.optimal_map


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(NAME, help="build or inspect the optimisation maps",
                              description="Optimisation maps of thesis section 7.1: build, show, plot, saving.")
    sub = p.add_subparsers(dest="maps_command", metavar="<action>")
    b = sub.add_parser("build", help="build the optimal map (default DIR/optimal_map.npz, DIR = --maps or maps/)")
    b.add_argument("--mesh", default="100x100", help="torque x speed points (2..200 each; default 100x100)")
    b.add_argument("--grid", default="101x101", help="Dm x Dp values (2..101 each; default 101x101)")
    b.add_argument("--out", type=Path, default=None, help="output path (.npz; the .json sidecar goes beside it)")
    b.add_argument("--force", action="store_true", help="rebuild even if the map is current")
    b.add_argument("--chunk-mb", type=float, default=8.0, help="candidate memory per worker chunk (MB)")
    _maps_arguments(b)
    s = sub.add_parser("show", help="provenance and summary of a map")
    s.add_argument("path", nargs="?", type=Path, default=None)
    s.add_argument("--json", action="store_true")
    _maps_arguments(s)
    pl = sub.add_parser("plot", help="PNG figures like thesis figs 7.2-7.4")
    pl.add_argument("path", nargs="?", type=Path, default=None)
    pl.add_argument("--out", type=Path, default=None, help="directory (default docs/figures)")
    _maps_arguments(pl)
    sv = sub.add_parser("saving", help="ideal energy saving vs Dm = Dp = 1, and the fixed-pump study")
    sv.add_argument("path", nargs="?", type=Path, default=None)
    sv.add_argument("--cycles", default=DEFAULT_CYCLES, help=f"comma-separated cycles (default {DEFAULT_CYCLES})")
    sv.add_argument("--json", action="store_true")
    _maps_arguments(sv)
    ac = sub.add_parser("acceleration", help="future work 2: acceleration as a third map axis, its effect on the saving")
    ac.add_argument("path", nargs="?", type=Path, default=None)
    ac.add_argument("--cycles", default=DEFAULT_CYCLES, help=f"comma-separated cycles (default {DEFAULT_CYCLES})")
    _maps_arguments(ac)
    p.set_defaults(_run=run, _parser=p)
    return p


def _acceleration(args) -> int:
    # deferred (./hhbus --help), as in every subcommand below: numpy, numba, matplotlib
    from hhbus_driver.cycles import load_cycle
    from hhbus_plant import maps
    from hhbus_analysis.acceleration_axis import acceleration_axis_study
    from hhbus_plant.params import load_parameters

    data = data_directory(args)
    params = load_parameters(data)
    omap = maps.load_map(_map_path(args, data), params)
    print("Acceleration axis (future work 2): backward solver with the units' inertia, Dm x Dp grid 101 x 101\n")
    print("| cycle | E Dm = Dp = 1 (kWh) | E 2-D map (kWh) | E (T, V, a) optimum (kWh) | saving 2-D (%) | saving (T, V, a) (%) | gain (pp) | inertia cost (%) |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for name in (n.strip() for n in args.cycles.split(",") if n.strip()):
        r = acceleration_axis_study(load_cycle(name, dt=0.1), params, omap)
        print(f"| {r.cycle} | {r.energy_baseline_kwh:.4f} | {r.energy_map2d_kwh:.4f} | {r.energy_map3d_kwh:.4f} | "
              f"{r.saving_map2d_pct:.2f} | {r.saving_map3d_pct:.2f} | {r.third_axis_gain_pct:+.3f} | "
              f"{r.inertia_cost_pct:.2f} |")
    return 0


class ProgressBar:
    """A one-line progress bar on stderr (only redrawn when the percentage changes)."""

    def __init__(self, label: str, stream=sys.stderr):
        self.label, self.stream, self.last, self.t0 = label, stream, -1, time.perf_counter()

    def __call__(self, done: int, total: int) -> None:
        pct = int(100 * done / max(total, 1))
        if pct == self.last:
            return
        self.last = pct
        bar = "#" * (pct // 4) + "." * (25 - pct // 4)
        self.stream.write(f"\r{self.label} [{bar}] {pct:3d}% {time.perf_counter() - self.t0:5.1f} s")
        if done >= total:
            self.stream.write("\n")
        self.stream.flush()


def _build(args) -> int:
    # deferred (./hhbus --help): numpy, numba (as in every subcommand here)
    from hhbus_plant import maps
    from hhbus_plant.params import load_parameters

    data = data_directory(args)
    params = load_parameters(data)
    mesh, grid = _pair(args.mesh, "mesh"), _pair(args.grid, "grid")
    out = args.out or data.optimal_map  # --maps DIR: DIR's map, never the repository's
    if not args.force and Path(out).with_suffix(".npz").is_file():
        try:
            current = maps.read_map(out)
            settings = current.metadata.get("build", {})
            if (not maps.staleness(current.metadata, params) and settings.get("mesh") == list(mesh)
                    and settings.get("grid") == list(grid)):
                print(f"{out}: current (parameters and code unchanged); use --force to rebuild")
                return 0
        except maps.MapError:
            pass
    omap = maps.build_optimal_map(params, mesh[0], mesh[1], grid[0], grid[1],
                                  progress=ProgressBar("maps build"), chunk_bytes=int(args.chunk_mb * 2**20))
    npz, js = maps.save_map(omap, out)
    b = omap.metadata["build"]
    print(f"wrote {npz} and {js.name}: mesh {b['mesh']}, grid {b['grid']}, {b['candidates']:.3g} candidates "
          f"in {b['search_seconds']:.2f} s search / {b['build_seconds']:.2f} s total, "
          f"{100 * omap.feasible.mean():.1f} % of the mesh feasible")
    return 0


def _show(args) -> int:
    # deferred (./hhbus --help): numpy, numba
    from hhbus_plant import maps
    from hhbus_plant.params import load_parameters

    data = data_directory(args)
    path = _map_path(args, data)
    omap = maps.read_map(path)
    meta = omap.metadata
    stale = maps.staleness(meta, load_parameters(data))
    summary = omap.summary()
    if args.json:
        json.dump({"path": str(path), "stale": stale, "metadata": meta, "summary": summary}, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    code = meta.get("code", {})
    print(f"map: {path}")
    print(f"  created: {meta.get('created_utc')}  code: {code.get('git_describe')} "
          f"(source hash {str(code.get('source_hash'))[:12]})")
    print(f"  parameters: {meta.get('parameter_directory')} hash {str(meta.get('parameter_hash'))[:12]}")
    print(f"  status: {'STALE: ' + '; '.join(stale) if stale else 'current'}")
    b = meta.get("build", {})
    print(f"  mesh {b.get('mesh')} (torque {omap.torque[0]:.0f}..{omap.torque[-1]:.0f} N*m, speed "
          f"{3.6 * omap.speed[0]:.2f}..{3.6 * omap.speed[-1]:.1f} km/h), grid {b.get('grid')}, "
          f"{b.get('candidates', 0):.3g} candidates, build {b.get('build_seconds')} s")
    print(f"  feasible fraction: {100 * summary['feasible_fraction']:.1f} %")

    def pr(key):
        lo, hi = summary[key]
        return f"{100 * lo:.1f}..{100 * hi:.1f} %"

    print(f"  low torque ({summary['low_torque_band_Nm'][0]:.0f}..{summary['low_torque_band_Nm'][1]:.0f} N*m): "
          f"total efficiency {pr('total_efficiency_low_torque')}, HST {pr('hst_efficiency_low_torque')}")
    print(f"  high torque ({summary['high_torque_band_Nm'][0]:.0f}..{summary['high_torque_band_Nm'][1]:.0f} N*m): "
          f"total efficiency {pr('total_efficiency_high_torque')}, HST {pr('hst_efficiency_high_torque')}")
    print(f"  max total efficiency {100 * summary['total_efficiency_max']:.1f} %, max HST efficiency "
          f"{100 * summary['hst_efficiency_max']:.1f} %")
    q = summary["optimal_pump_fraction_quartiles"]
    if q:
        print("  optimal Dp percentiles 5/25/50/75/95: " + " / ".join(f"{x:.2f}" for x in q))
    print(f"  tables: {', '.join(k for k in sorted(omap.tables) if '.' not in k)}")
    return 0


def _plot(args) -> int:
    # deferred (./hhbus --help): numpy, numba, matplotlib
    from hhbus_plant import maps
    from hhbus_analysis.maps_plots import plot_maps

    from hhbus_bringup.cli import repo_root  # deferred: hhbus_bringup.cli imports this module (a circle at the top)

    omap = maps.read_map(_map_path(args, data_directory(args)))
    out = args.out or (repo_root() / "docs" / "figures")
    for path in plot_maps(omap, out):
        print(f"wrote {path}")
    return 0


def _saving(args) -> int:
    # deferred (./hhbus --help): numpy, numba, matplotlib
    from hhbus_driver.cycles import load_cycle
    from hhbus_plant import maps
    from hhbus_analysis import map_studies
    from hhbus_plant.params import load_parameters

    data = data_directory(args)
    params = load_parameters(data)
    omap = maps.load_map(_map_path(args, data), params)
    cycles = [load_cycle(name.strip()) for name in args.cycles.split(",") if name.strip()]
    rows = [map_studies.ideal_saving(c, params, omap) for c in cycles]
    study = map_studies.fixed_pump_study(params, omap, cycles)
    dist = map_studies.optimal_pump_distribution(omap)
    if args.json:
        json.dump({"ideal_saving": [r.as_dict() for r in rows], "fixed_pump": study, "optimal_pump_distribution": dist},
                  sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    kwh = 3.6e6
    print("Ideal saving: map schedule vs Dm = Dp = 1 (solve_backward, with inertia)\n")
    print("| cycle | samples (driving) | E baseline (kWh) | E map (kWh) | saving (%) | driving samples outside envelope "
          "| baseline limit violations | map limit violations |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | --- | --- |")
    for r in rows:
        bl = {k: v for k, v in r.baseline_limit_counts.items() if v} or "none"
        ml = {k: v for k, v in r.map_limit_counts.items() if v} or "none"
        print(f"| {r.cycle} | {r.samples} ({r.driving_samples}) | {r.energy_baseline / kwh:.4f} | "
              f"{r.energy_map / kwh:.4f} | {r.saving_percent:.2f} | {r.outside_envelope_samples} | {bl} | {ml} |")
    print(f"\nFixed pump: best single Dp = {study['best_fixed_pump_fraction']:.3f} (least energy on "
          f"{study['criterion_cycle']}); optimal Dp = 1 at {100 * dist['at_full_displacement']:.1f} % of the "
          f"feasible mesh, median {dist['median']:.2f}\n")
    print("| cycle | E free Dp (kWh) | E fixed Dp (kWh) | cost of fixing Dp (%) | saving free (%) | saving fixed (%) |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    for r in study["rows"]:
        print(f"| {r['cycle']} | {r['energy_free_J'] / kwh:.4f} | {r['energy_fixed_J'] / kwh:.4f} | "
              f"{r['fixed_cost_percent']:.3f} | {r['saving_free_percent']:.2f} | {r['saving_fixed_percent']:.2f} |")
    return 0


def run(args: argparse.Namespace) -> int:
    action = getattr(args, "maps_command", None)
    if action is None:
        args._parser.print_help(sys.stderr)
        return 2
    return {"build": _build, "show": _show, "plot": _plot, "saving": _saving,
            "acceleration": _acceleration}[action](args)

"""``hhbus select --cycle C``: component selection over the whole catalogue (thesis section 6,
figs 6.3-6.6; issue 16).

Every motor x pump x e-motor x gear combination of maps/catalogue/ is sized against the cycle; the
units that fail and why; for each passing combination its coarse optimal map and ideal cycle
energy; a ranked table, JSON and figures. Exit status 0 when the thesis' choice (HVM 165, PVW 250,
HVH 250) is among those that pass, 1 otherwise.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from hhbus_bringup.commands import add_maps_argument, data_directory
from hhbus_common.errors import ArgumentError

NAME = "select"


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(NAME, help="component selection over the catalogue (figs 6.3-6.6)",
                              description=__doc__.split("\n\n")[1])
    p.add_argument("--cycle", default="bogota_urban", help="built-in cycle name or CSV path (default bogota_urban)")
    p.add_argument("--dt", type=float, default=0.1, help="solver step, s (default 0.1)")
    p.add_argument("--gears", default=None, help="gear ratios, comma separated (default 3, the parameter set's, 5)")
    p.add_argument("--mesh", type=int, default=30, help="optimisation mesh per axis of each passing combination (default 30)")
    p.add_argument("--grid", type=int, default=31, help="(Dm, Dp) grid per axis (default 31)")
    p.add_argument("--workers", type=int, default=None, help="evaluate on a local Dask cluster with N workers")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS", help="evaluate on an existing Dask cluster")
    p.add_argument("--top", type=int, default=15, help="rows of the ranked table to print (default 15)")
    p.add_argument("--out", type=Path, default=Path("runs/select"), help="directory for the JSON and figures")
    add_maps_argument(p)
    return p


def run(args: argparse.Namespace) -> int:
    # deferred (./hhbus --help imports every command module): numpy, numba, PyYAML, matplotlib
    from hhbus_analysis.catalogue import load_catalogue
    from hhbus_analysis import selection as sel
    from hhbus_common.files import write_json_atomic
    from hhbus_driver.cycles import load_cycle
    from hhbus_plant.params import load_parameters

    if not 5 <= args.mesh <= 200 or not 5 <= args.grid <= 201:
        raise ArgumentError(f"argument --mesh/--grid: {args.mesh}/{args.grid} outside [5, 200]")
    gears = None
    if args.gears:
        try:
            gears = tuple(float(g) for g in args.gears.split(","))
        except ValueError:
            raise ArgumentError(f"argument --gears {args.gears!r}: expected numbers separated by commas") from None
        if any(not 1.0 <= g <= 8.0 for g in gears):
            raise ArgumentError(f"argument --gears {args.gears!r}: each must be in [1, 8]")
    params = load_parameters(data_directory(args))
    catalogue = load_catalogue()
    cycle = load_cycle(args.cycle, dt=args.dt)
    client = cluster = None
    mapper = None
    try:
        if args.workers or args.scheduler:
            # deferred: dask.distributed, only with --workers or --scheduler
            from distributed import Client
            from hhbus_analysis.sweep import local_cluster
            cluster = None if args.scheduler else local_cluster(args.workers)
            client = Client(args.scheduler or cluster)

            def mapper(function, items):
                return client.gather(client.map(function, items, pure=False))
        report = sel.select_components(cycle, params, catalogue, gears=gears, mesh=(args.mesh, args.mesh),
                                       grid=(args.grid, args.grid), mapper=mapper)
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    n_pass = sum(r.passed for r in report.results)
    print(f"Selection against '{cycle.name}' ({cycle.duration:.0f} s): {len(report.results)} combinations "
          f"({len(catalogue.motors)} motors x {len(catalogue.pumps)} pumps x {len(catalogue.emotors)} e-motors x "
          f"gears {', '.join(f'{g:g}' for g in report.gears)}), {n_pass} pass; maps {args.mesh}x{args.mesh} mesh, "
          f"{args.grid}x{args.grid} grid")
    for u in report.units:
        verdict = "pass" if u.passed else "FAIL: " + "; ".join(u.reasons)
        if u.passed and u.with_thesis_units:
            verdict += " (its own checks; with the thesis' other units: " + "; ".join(u.with_thesis_units) + ")"
        print(f"  {u.kind:<6} {u.id:<18} {u.label:<42} {u.passing_combinations:>3} combinations  {verdict}")
    print(sel.table_text(report, args.top))
    choice = report.passes(*sel.THESIS_CHOICE)
    print(f"thesis' choice HVM 165 + PVW 250 + HVH 250: {'passes' if choice else 'does NOT pass'}")
    args.out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(args.out / "selection.json", {**report.as_dict(),
                                                    "catalogue": {k: [u.as_dict() for u in catalogue.of_kind(k).values()]
                                                                  for k in ("motor", "pump", "emotor")}})
    for path in sel.plot_selection(report, cycle, params, catalogue, args.out):
        print(f"wrote {path}")
    print(f"wrote {args.out / 'selection.json'}")
    return 0 if choice else 1

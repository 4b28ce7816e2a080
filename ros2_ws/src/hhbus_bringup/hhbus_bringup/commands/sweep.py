"""``hhbus sweep SPEC.yaml``: a design study on Dask (issue 16; docs/studies.md).

Expands the spec (grid, one-at-a-time or Latin hypercube over gear, masses, accumulator, losses,
catalogue units, strategies, cycles, plant model) into runs, skips those already in
DIR/results.parquet, runs the rest on a local Dask cluster on 127.0.0.1 (one worker per core by
default) or on the cluster at --scheduler, and writes one row per run (configuration, content hash,
metrics or error), the tornado of sensitivities, the energy/mass Pareto front and summary.json.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from hhbus_bringup.commands import add_maps_argument, data_directory
from hhbus_common.errors import ArgumentError

NAME = "sweep"


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(NAME, help="parameter sweeps and sensitivity studies on Dask",
                              description=__doc__.split("\n\n")[1])
    p.add_argument("spec", type=Path, help="the study (YAML), e.g. maps/studies/sensitivity.yaml")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="an existing Dask scheduler, e.g. tcp://10.0.0.5:8786 (default: a local cluster on 127.0.0.1)")
    p.add_argument("--workers", type=int, default=None, help="local cluster workers (default: one per core)")
    p.add_argument("--out", type=Path, default=None, help="output directory (default runs/sweep_<spec name>)")
    p.add_argument("--serial", action="store_true", help="run in this process, no Dask (for debugging)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_maps_argument(p)
    return p


def run(args: argparse.Namespace) -> int:
    # deferred (./hhbus --help imports every command module): numpy, numba, PyYAML, matplotlib, dask
    from hhbus_analysis.catalogue import load_catalogue
    from hhbus_analysis import sweep as sw
    from hhbus_common.files import atomic_write, write_json_atomic
    from hhbus_plant.params import load_parameters

    if args.workers is not None and not 1 <= args.workers <= 512:
        raise ArgumentError(f"argument --workers: {args.workers} is outside [1, 512]")
    catalogue = load_catalogue()
    spec = sw.load_spec(args.spec, catalogue)          # validated whole before anything is written
    params = load_parameters(data_directory(args))
    runs = sw.expand(spec, sw.context_stamp(params))
    out = args.out or Path("runs") / f"sweep_{spec.name}"
    store = sw.ResultStore(out)
    cycles = sw.load_cycles(spec.cycles)
    print(f"sweep '{spec.name}': {len(runs)} runs ({spec.design}, kernel {spec.kernel}, cycles {', '.join(spec.cycles)}); "
          f"{sum(r['run_id'] in store.rows for r in runs)} already in {store.path}")
    client = cluster = None
    try:
        if not args.serial and any(r["run_id"] not in store.rows for r in runs):
            from distributed import Client
            if args.scheduler:
                client = Client(args.scheduler)
            else:
                cluster = sw.local_cluster(args.workers)
                client = Client(cluster)
            print(f"dask: {args.scheduler or 'local cluster on 127.0.0.1'}, "
                  f"{len(client.scheduler_info()['workers'])} workers")
        outcome = sw.execute(runs, params, cycles, catalogue, store, client=client, progress=not args.no_progress)
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    wanted = {r["run_id"] for r in runs}
    rows = [r for r in sw.study_rows(store) if r["run_id"] in wanted]
    print(f"ran {outcome.ran} runs ({outcome.failed} failed) in {outcome.wall_s:.1f} s, skipped {outcome.skipped}; "
          f"{len(store.rows)} rows in {store.path}")
    for r in store.rows.values():
        if r["run_id"] in wanted and r["status"] != "ok":
            print(f"  failed {r['run_id']} {r['cycle']}: {r['error']}")
    figures = []
    if rows and spec.design == "one_at_a_time":
        figures += sw.plot_tornado(rows, spec, out)
    if rows:
        figures += sw.plot_pareto(rows, out)
    bands = sw.saving_bands(rows, spec) if spec.design == "one_at_a_time" else {}
    for cycle, b in bands.items():
        print(f"  {cycle:<14} saving {b['nominal_pct']:.1f} % (band {b['min_pct']:.1f} .. {b['max_pct']:.1f} %, "
              f"{b['runs']} runs)")
    if bands:
        atomic_write(out / "sensitivity.md", sw.sensitivity_markdown(rows, spec))
        figures.append(out / "sensitivity.md")
    summary = {"spec": spec.path, "name": spec.name, "runs": len(runs), "ok": len(rows), "bands": bands,
               "stamp": runs[0]["stamp"] if runs else {}, "results": str(store.path)}
    write_json_atomic(out / "summary.json", summary)
    for path in figures:
        print(f"wrote {path}")
    print(f"wrote {out / 'summary.json'}")
    return 0

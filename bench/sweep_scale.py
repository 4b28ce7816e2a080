#!/usr/bin/env python3
"""The sweep at scale (issue 30): a closed-loop Latin hypercube of short cycles on the local Dask
cluster, into the append-only results store.

The study: kernel closed_loop (the fuzzy driver, the `fuzzy` strategy, the dynamic plant, each run
against the same loop with `fixed`: `sweep.run_one`, the Python in-process loop), a 20 s hop
(0 -> 25 km/h -> 0), dt 0.1 s, a 10 x 10 map mesh and 9 x 9 (Dm, Dp) grid per run, a Latin
hypercube over the gear ratio, the passenger load and the leakage: --runs runs (default 10,000).
Measured, in this order:
  1. the computation per run: the first --serial runs one by one in this process (no Dask);
  2. the scheduler's own cost per task: --noop-tasks empty tasks through the same cluster
     (submit, schedule, run nothing, result back: what the scheduler and the client do per run,
     in series, whatever the number of workers);
  3. the sweep: `sweep.execute` of every run on a LocalCluster of --workers workers on 127.0.0.1,
     rows flushed to a part file every second, compacted into results.parquet at the end. Printed:
     runs/s and runs/s per worker, the overhead per run (a worker's wall time per run minus the
     computation inside it), the store's write cost per row (part files, and the compaction), and
     what rewriting the whole file at every flush (the store before issue 30) would have cost.
  4. a projection to N workers: min(N / (computation + overhead per run), 1 / scheduler cost per
     task), the scheduler being the one serial resource.
Last line: a JSON object. The cluster's start-up is not counted.

    tools/env.sh python bench/sweep_scale.py [--runs 10000] [--workers 2] [--serial 20] [--noop-tasks 2000]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for pkg in (ROOT / "ros2_ws" / "src").iterdir():
    if pkg.is_dir() and str(pkg) not in sys.path:
        sys.path.insert(0, str(pkg))

HOP = "time_s,speed_kmh\n0,0\n8,25\n14,25\n20,0\n"


def _noop(i):
    return i


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=10_000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--serial", type=int, default=20, help="runs timed one by one in this process")
    ap.add_argument("--noop-tasks", type=int, default=2000, help="empty tasks timing the scheduler")
    ap.add_argument("--json", type=Path, default=None, help="also write the JSON object here")
    args = ap.parse_args(argv)
    if args.runs < 1 or args.workers < 1:
        ap.error("--runs and --workers must be >= 1")

    from distributed import Client, as_completed

    from hhbus_analysis import sweep as sw
    from hhbus_analysis.catalogue import load_catalogue
    from hhbus_plant.params import load_parameters

    params, catalogue = load_parameters(), load_catalogue()
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "hop.csv").write_text(HOP)
        spec = sw.SweepSpec(name="scale", path="bench", kernel="closed_loop", design="latin_hypercube",
                            settings={"dt": 0.1, "mesh": [10, 10], "grid": [9, 9]}, cycles=[str(tmp / "hop.csv")],
                            base={"strategy": "fuzzy", "plant_model": "dynamic"},
                            parameters={"gear_ratio": [3.0, 5.0], "passenger_load_kg": [0.0, 2000.0],
                                        "leakage_scale": [0.5, 2.0]}, samples=args.runs, seed=0)
        runs = sw.expand(spec, sw.context_stamp(params))
        cycles = sw.load_cycles(spec.cycles)
        print(f"{len(runs)} closed-loop runs (fuzzy vs fixed, dynamic plant, 20 s hop at dt 0.1 s, 10 x 10 mesh, "
              f"9 x 9 grid); {os.cpu_count()} cores, load average {load0[0]:.1f} / {load0[1]:.1f} / {load0[2]:.1f}")
        sw.run_one(runs[0], params, cycles, catalogue)  # imports, numba caches
        serial = runs[:max(1, min(args.serial, len(runs)))]
        t0 = time.perf_counter()
        serial_rows = {r["run_id"]: sw.run_one(r, params, cycles, catalogue) for r in serial}
        serial_s = (time.perf_counter() - t0) / len(serial)
        print(f"1. one by one in this process: {1e3 * serial_s:.0f} ms per run ({len(serial)} runs)")

        cluster = sw.local_cluster(args.workers)
        client = Client(cluster)
        try:
            client.run(sw.run_one, runs[0], params, cycles, catalogue)  # warm every worker
            t0 = time.perf_counter()
            pending = as_completed([client.submit(_noop, i, pure=False) for i in range(args.noop_tasks)])
            for future in pending:
                future.result()
                future.release()
            sched_s = (time.perf_counter() - t0) / args.noop_tasks
            print(f"2. the scheduler's cost per task (empty tasks, {args.noop_tasks}): {1e3 * sched_s:.2f} ms")

            sw._write_parquet_atomic(tmp / "warm.parquet", [serial_rows[serial[0]["run_id"]]])  # pyarrow's imports
            store = sw.ResultStore(tmp / "out")
            t0 = time.perf_counter()
            compact_s = {}
            real_compact = store.compact

            def timed_compact():
                started = time.perf_counter()
                path = real_compact()
                compact_s["s"] = time.perf_counter() - started
                return path

            store.compact = timed_compact
            outcome = sw.execute(runs, params, cycles, catalogue, store, client=client, progress=False)
            wall = time.perf_counter() - t0
        finally:
            client.close()
            cluster.close()
        load1 = os.getloadavg()
        assert outcome.ran == len(runs), outcome
        table = sw.read_results(tmp / "out")
        rows = {r["run_id"]: r for r in table.to_pylist()}
        assert len(rows) == len(runs) == table.num_rows and sw.pq_rows_on_disk(tmp / "out") == len(runs)
        same = all(rows[k]["energy_kwh"] == v["energy_kwh"] for k, v in serial_rows.items())
        compute_s = sum(r["wall_s"] for r in rows.values()) / len(rows)
        per_worker_s = wall * args.workers / len(runs)          # a worker's wall time per run
        overhead_s = per_worker_s - compute_s
        write_row_us = 1e6 * store.write_s / max(1, store.rows_written)
        # the store before issue 30: the whole file rewritten at each of the flushes (one a second)
        t1 = time.perf_counter()
        sw._write_parquet_atomic(tmp / "rewrite.parquet", list(rows.values()))
        rewrite_s = time.perf_counter() - t1
        old_store_s = 0.5 * rewrite_s * store.parts_written  # sum over flushes of a file growing linearly
    rate = len(runs) / wall
    print(f"3. sweep on {args.workers} workers: {wall:.1f} s, {rate:.2f} runs/s, {rate / args.workers:.2f} runs/s "
          f"per worker; computation inside the worker {1e3 * compute_s:.0f} ms a run, a worker's wall time "
          f"{1e3 * per_worker_s:.0f} ms a run: overhead {1e3 * overhead_s:.0f} ms a run "
          f"({outcome.failed} failed; same numbers as one by one: {same}); load average after {load1[0]:.1f}")
    print(f"   store: {store.rows_written} rows in {store.parts_written} part files, {write_row_us:.0f} us a row "
          f"({1e3 * store.write_s:.0f} ms in all, {1e3 * store.write_s / max(1, store.parts_written):.1f} ms a part "
          f"file), compaction {1e3 * compact_s.get('s', 0.0):.0f} ms "
          f"({1e6 * compact_s.get('s', 0.0) / len(runs):.0f} us a row); rewriting the whole file at each flush "
          f"would have cost ~{old_store_s:.1f} s ({1e3 * rewrite_s:.0f} ms for the last one)")
    step = compute_s + overhead_s
    projection = {n: min(n / step, 1.0 / sched_s) for n in (1, 2, 4, 8, 16, 32, 64, 128, 256)}
    limit = int(step / sched_s)
    print("4. projection: " + ", ".join(f"{n} workers {r:.1f} runs/s" for n, r in projection.items())
          + f"; the scheduler saturates at ~{1 / sched_s:.0f} runs/s (about {limit} workers)")
    out = {"runs": len(runs), "workers": args.workers, "cores": os.cpu_count(),
           "load_average_before": [round(v, 2) for v in load0], "load_average_after": [round(v, 2) for v in load1],
           "serial_ms_per_run": round(1e3 * serial_s, 1), "wall_s": round(wall, 2), "runs_per_s": round(rate, 3),
           "runs_per_s_per_worker": round(rate / args.workers, 3), "compute_ms_per_run": round(1e3 * compute_s, 1),
           "overhead_ms_per_run": round(1e3 * overhead_s, 1), "scheduler_ms_per_task": round(1e3 * sched_s, 3),
           "store_write_us_per_row": round(write_row_us, 1), "store_parts": store.parts_written,
           "store_ms_per_part": round(1e3 * store.write_s / max(1, store.parts_written), 2),
           "compaction_s": round(compact_s.get("s", 0.0), 3), "rewrite_store_estimate_s": round(old_store_s, 2),
           "failed": outcome.failed, "same_numbers": same,
           "projection_runs_per_s": {str(n): round(r, 2) for n, r in projection.items()},
           "scheduler_saturates_at_workers": limit}
    if args.json:
        from hhbus_common.files import write_json_atomic
        write_json_atomic(args.json, out)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())

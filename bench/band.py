#!/usr/bin/env python3
"""The sensitivity band of the headline figures (issue 26): the closed-loop saving of `ideal` and
`fuzzy` against `fixed`, with the whole-cycle losses, on every cycle of the results table, one
parameter at a time (maps/studies/band_ideal.yaml, band_fuzzy.yaml: `./hhbus sweep`, each run on the
compiled loop where it compiles), beside the band the README quoted before: the backward `ideal`
kernel without the whole-cycle losses (maps/studies/sensitivity.yaml, commit 8baead3).

Writes bench/results/band.json (`./hhbus results` puts it into docs/results.md) and prints the table.

    tools/env.sh python bench/band.py [--workers 2] [--out runs/band] [--json bench/results/band.json]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SPECS = {"ideal": ROOT / "maps" / "studies" / "band_ideal.yaml", "fuzzy": ROOT / "maps" / "studies" / "band_fuzzy.yaml"}
# the band the README quoted before issue 26: the ideal saving of the backward kernel (no whole-cycle
# losses, the coarse 30 x 30 map, 0.1 s), maps/studies/sensitivity.yaml at commit 8baead3
BACKWARD = {"bogota_urban": (6.8, 5.5, 8.4), "sort1": (5.7, 4.6, 7.0), "sort2": (7.5, 6.0, 9.1),
            "sort3": (7.4, 5.9, 9.1)}


def _rows(directory: Path) -> list[dict]:
    import pyarrow.parquet as pq
    return [r for r in pq.read_table(directory / "results.parquet").to_pylist() if r["status"] == "ok"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "band")
    ap.add_argument("--json", type=Path, default=ROOT / "bench" / "results" / "band.json")
    args = ap.parse_args(argv)

    out = {"load_average_1min_before": round(os.getloadavg()[0], 2), "workers": args.workers, "bands": {},
           "backward_before": {c: dict(zip(("nominal_pct", "min_pct", "max_pct"), v)) for c, v in BACKWARD.items()}}
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT).stdout.strip()
    out["commit"] = commit
    for strategy, spec in SPECS.items():
        directory = args.out / strategy
        started = time.perf_counter()
        done = subprocess.run([sys.executable, "-m", "hhbus_bringup.cli", "sweep", str(spec), "--out", str(directory),
                               "--workers", str(args.workers), "--no-progress"], cwd=ROOT, text=True)
        if done.returncode != 0:
            return done.returncode
        summary = json.loads((directory / "summary.json").read_text())
        rows = _rows(directory)
        loops = sorted({f"{r.get('loop')}/{r.get('baseline_loop')}" for r in rows})
        out[f"{strategy}_wall_s"] = round(time.perf_counter() - started, 1)
        out[f"{strategy}_loops"] = loops  # the strategy's loop / the fixed baseline's
        for cycle, band in summary["bands"].items():
            changes = {}
            for r in rows:
                if r["cycle"] != cycle:
                    continue
                change = {k: v for k, v in json.loads(r["config_json"])["changes"].items() if k != "strategy"}
                label = ", ".join(f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}" for k, v in change.items())
                changes[label or "nominal"] = round(r["saving_pct"], 3)
            out["bands"].setdefault(cycle, {})[strategy] = {**{k: round(v, 3) if isinstance(v, float) else v
                                                               for k, v in band.items()}, "runs_by_change": changes}
    out["load_average_1min_after"] = round(os.getloadavg()[0], 2)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=1) + "\n")
    print("| cycle | ideal saving (band) | fuzzy saving (band) | before: backward ideal kernel (band) |")
    print("| --- | ---: | ---: | ---: |")
    for cycle, by in out["bands"].items():
        cells = [f"{by[s]['nominal_pct']:.1f} % ({by[s]['min_pct']:.1f} .. {by[s]['max_pct']:.1f})" if s in by else "-"
                 for s in SPECS]
        old = BACKWARD.get(cycle)
        cells.append(f"{old[0]:.1f} % ({old[1]:.1f} .. {old[2]:.1f})" if old else "-")
        print(f"| {cycle} | " + " | ".join(cells) + " |")
    print(f"wrote {args.json}; ideal {out['ideal_wall_s']} s, fuzzy {out['fuzzy_wall_s']} s "
          f"(loops: ideal {out['ideal_loops']}, fuzzy {out['fuzzy_loops']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())

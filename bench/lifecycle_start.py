"""Start-up cost of the launcher-driven lifecycle (issue 28): `./hhbus run` to the plant's first
state (summary.json `first_step_wall_s`) with `--lifecycle launcher` (configure, then activate, over
each node's change_state) against `--lifecycle self` (each node moves itself), alternated so both
see the same load; and the launcher's own record of when each node answered (logs/lifecycle.json).

    tools/env.sh python bench/lifecycle_start.py [--pairs 3] [--processes composed|separate]

Last line: a JSON object.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path


def load() -> float:
    return os.getloadavg()[0]


def one_run(out: Path, lifecycle: str, processes: str) -> dict:
    argv = [sys.executable, "-m", "hhbus_bringup.cli", "run", "--out", str(out), "--quiet", "--cycle", "sort1",
            "--duration", "2", "--no-plots", "--lifecycle", lifecycle, "--processes", processes]
    r = subprocess.run(argv, capture_output=True, text=True, timeout=600)
    if r.returncode != 0:
        raise SystemExit(f"run failed ({lifecycle}): {r.stderr[-2000:]}")
    summary = json.loads((out / "summary.json").read_text())
    record = out / "logs" / "lifecycle.json"
    seconds = json.loads(record.read_text())["seconds"] if record.exists() else {}
    return {"first_step_wall_s": summary["first_step_wall_s"],
            "activated_s": max((t["activate"] for t in seconds.values()), default=None),
            "configure_spread_s": (max(t["configure"] for t in seconds.values())
                                   - min(t["configure"] for t in seconds.values())) if seconds else None,
            "load": load()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", type=int, default=3)
    ap.add_argument("--processes", default="composed")
    args = ap.parse_args()
    runs: dict[str, list[dict]] = {"launcher": [], "self": []}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.pairs):
            for lifecycle in ("launcher", "self") if i % 2 == 0 else ("self", "launcher"):
                r = one_run(Path(tmp) / f"{lifecycle}{i}", lifecycle, args.processes)
                runs[lifecycle].append(r)
                print(f"{lifecycle:8s} pair {i}: first state {r['first_step_wall_s']:.2f} s after launch"
                      + (f", all active at {r['activated_s']:.2f} s of bring-up" if r["activated_s"] else "")
                      + f" (load {r['load']:.1f})", flush=True)
    result = {"processes": args.processes, "pairs": args.pairs}
    for lifecycle, rs in runs.items():
        result[f"{lifecycle}_first_step_median_s"] = statistics.median(r["first_step_wall_s"] for r in rs)
    result["ratio_launcher_over_self"] = result["launcher_first_step_median_s"] / result["self_first_step_median_s"]
    result["load_range"] = [min(r["load"] for rs in runs.values() for r in rs), max(r["load"] for rs in runs.values() for r in rs)]
    print(f"first state, median: launcher {result['launcher_first_step_median_s']:.2f} s, "
          f"self {result['self_first_step_median_s']:.2f} s (x{result['ratio_launcher_over_self']:.2f})")
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

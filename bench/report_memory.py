"""Peak memory of the report of a run, before and after the streamed report (issue 30).

    tools/env.sh python bench/report_memory.py [--cycle vecto_urban_9m] [--runs 300,2000,0] [--bags DIR]
                                               [--out FILE.json]

1. The bags: the in-process closed loop (fuzzy driver and strategy, dynamic plant) over the first
   N s of --cycle for each N of --runs (0: the whole cycle; vecto_urban_9m is 8,071 s, 807,100
   steps), written as the recorder writes (hhbus_bringup.inprocess_bag.write_run_bag: zstd chunks of
   64 KiB, CRCs) with the graph's four /hhbus topics, 4 messages per step (a graph run adds /clock
   and /diagnostics: 5 per step). --bags DIR keeps them there (<cycle>_<N>/, reused when present).
2. Peak RSS (the child's ru_maxrss from wait4) of, each in a fresh Python:
   `read before`: load_bag_series + bag_summary (the whole bag in memory: the report until issue 30,
   and still the path of a bag that cannot be streamed);
   `read after`: the summary streamed (hhbus_bringup.report_stream.digest_bag, plots=False);
   `report before`: `hhbus report BAG` with every bag read whole (streamed_digest patched to
   refuse: the path of a bag that cannot be streamed, what `hhbus report` did before);
   `report after`: `hhbus report BAG --out DIR` (one pass, bounded memory).
Printed: per run its messages, the bag's size, each peak in MB and the ratio before/after, and the
growth per million messages of each (the slope between the shortest and the longest run). No test
asserts a figure.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

READ = """
import sys
from hhbus_bringup.report import bag_summary, load_bag_series
data = load_bag_series(sys.argv[1])
s = bag_summary(data)
print(len(data["state"]["step"]), s["energy_electric_kwh"])
"""

STREAM = """
import sys
from hhbus_bringup.report_stream import digest_bag
d = digest_bag(sys.argv[1], None, plots=False)
print(d.rows, d.summary["energy_electric_kwh"])
"""

REPORT_WHOLE = """
import sys
import hhbus_bringup.report
from hhbus_bringup.cli import main
hhbus_bringup.report.streamed_digest = lambda *a, **k: None  # every bag read whole, as before issue 30's streaming
sys.exit(main(["report", sys.argv[1], "--out", sys.argv[2]]))
"""


def make_bag(cycle_name: str, seconds: float, path: Path) -> float:
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_bringup.inprocess_bag import write_run_bag
    from hhbus_driver.cycles import load_cycle
    from hhbus_hst_ctrl.strategies import make_strategy
    from hhbus_plant.maps import default_map_path, read_map
    from hhbus_plant.params import load_parameters

    start = time.monotonic()
    params = load_parameters()
    cycle = load_cycle(cycle_name, dt=0.01)
    if seconds > 0:
        n = int(seconds / 0.01) + 1
        cycle = replace(cycle, time=cycle.time[:n], speed=cycle.speed[:n], acceleration=cycle.acceleration[:n],
                        grade=cycle.grade[:n])
    # the map as stored: the bag is the report's input, whatever the map's provenance
    strategy = make_strategy("fuzzy", params, 0.01, optimal_map=read_map(default_map_path()))
    result = run_closed_loop(cycle, "fuzzy", params, 0.01, strategy=strategy)
    write_run_bag(result, path)
    return time.monotonic() - start


def child_peak(argv: list[str]) -> tuple[float, float, str]:
    """(peak RSS MB, wall s, last stdout line) of ``argv``, measured by a fresh Python that runs it
    (RUSAGE_CHILDREN keeps the largest child so far: one measuring process per command)."""
    code = ("import json, subprocess, sys, os, time, resource\n"
            "t = time.monotonic()\n"
            "p = subprocess.run(sys.argv[1:], capture_output=True, text=True)\n"
            "r = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024\n"
            "print(json.dumps([r, time.monotonic() - t, p.returncode, p.stdout.strip().splitlines()[-1:] , p.stderr[-1500:]]))\n")
    out = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, cwd=ROOT)
    rss, wall, rc, last, err = json.loads(out.stdout)
    if rc != 0:
        raise SystemExit(f"{' '.join(argv)} failed: {err}")
    return rss, wall, (last or [""])[0]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cycle", default="vecto_urban_9m")
    ap.add_argument("--runs", default="300,2000,0", help="seconds of the cycle per run (0: all of it)")
    ap.add_argument("--bags", type=Path, default=None, help="keep the bags in DIR (reused when present)")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    from hhbus_bringup.bag import topic_counts

    tmp = Path(tempfile.mkdtemp(prefix="report_memory.", dir=ROOT / "runs" if (ROOT / "runs").is_dir() else None))
    py = [sys.executable]
    rows = []
    for seconds in [float(x) for x in args.runs.split(",")]:
        bag = (args.bags or tmp) / f"{args.cycle}_{seconds:g}"
        made_s = None
        if not (bag / "metadata.yaml").is_file():
            made_s = make_bag(args.cycle, seconds, bag)
        messages = sum(topic_counts(bag).values())
        size = sum(f.stat().st_size for f in bag.glob("*.mcap"))
        load = os.getloadavg()[0]
        peaks = {"read before": child_peak(py + ["-c", READ, str(bag)]),
                 "read after": child_peak(py + ["-c", STREAM, str(bag)]),
                 "report before": child_peak(py + ["-c", REPORT_WHOLE, str(bag), str(tmp / "before")]),
                 "report after": child_peak(py + ["-m", "hhbus_bringup.cli", "report", str(bag), "--out",
                                                  str(tmp / "after")])}
        row = {"seconds": seconds, "messages": messages, "bag_bytes": size, "made_s": made_s,
               "load": (load + os.getloadavg()[0]) / 2,
               "peaks_mb": {k: v[0] for k, v in peaks.items()}, "walls_s": {k: v[1] for k, v in peaks.items()}}
        rows.append(row)
        print(f"{args.cycle} {'all' if not seconds else f'{seconds:g} s'}: {messages} messages, bag "
              f"{size / 2**20:.1f} MiB" + (f" (made in {made_s:.0f} s)" if made_s else "") + f"; load {row['load']:.1f}",
              flush=True)
        for what in ("read", "report"):
            b, a = peaks[f"{what} before"], peaks[f"{what} after"]
            print(f"  {what:6s} before {b[0]:7.1f} MB ({b[1]:5.1f} s)  after {a[0]:7.1f} MB ({a[1]:5.1f} s)  "
                  f"ratio {b[0] / a[0]:5.2f}", flush=True)
    if len(rows) > 1:
        lo, hi = min(rows, key=lambda r: r["messages"]), max(rows, key=lambda r: r["messages"])
        dm = (hi["messages"] - lo["messages"]) / 1e6
        slopes = {k: (hi["peaks_mb"][k] - lo["peaks_mb"][k]) / dm for k in hi["peaks_mb"]} if dm > 0 else {}
        print("growth per million messages: " + ", ".join(f"{k} {v:+.1f} MB" for k, v in slopes.items()))
    if args.out:
        from hhbus_common.files import write_json_atomic
        write_json_atomic(args.out, {"cycle": args.cycle, "runs": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Peak memory of `hhbus report` on a long run's bag (issue 30: "the report in bounded memory").

    tools/env.sh python bench/report_memory.py [--cycle vecto_urban_9m] [--seconds 0] [--bag DIR] [--out FILE.json]

1. The bag: the in-process closed loop (fuzzy driver and strategy, dynamic plant) over --cycle
   (--seconds 0: the whole cycle; vecto_urban_9m is 8,071 s, 807,100 steps), written as the recorder
   writes (hhbus_bringup.inprocess_bag.write_run_bag: zstd chunks of 64 KiB, CRCs) with the graph's
   four /hhbus topics, 4 messages per step (a graph run adds /clock and /diagnostics: 5 per step).
   --bag DIR reuses a bag made before (it is kept in DIR when given and absent).
2. Peak RSS (the child's ru_maxrss from wait4) of, each in a fresh Python:
   `read`: load_bag_series + bag_summary (the report's reading and summary, no figure);
   `report`: the whole `hhbus report BAG --out DIR` (summary and every figure);
   `baseline`: the same report on the bag's first 20 s (the imports, matplotlib, the figures' own
   memory), so that (peak - baseline) / messages is the memory a message costs.
Printed: messages, the bag's size, each peak in MB, MB per million messages above the baseline and
the projection to a 10x longer run. No test asserts a figure.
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


def make_bag(cycle_name: str, seconds: float, path: Path) -> float:
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_bringup.inprocess_bag import write_run_bag
    from hhbus_driver.cycles import load_cycle
    from hhbus_hst_ctrl.strategies import make_strategy
    from hhbus_plant.params import load_parameters

    start = time.monotonic()
    params = load_parameters()
    cycle = load_cycle(cycle_name, dt=0.01)
    if seconds > 0:
        n = int(seconds / 0.01) + 1
        cycle = replace(cycle, time=cycle.time[:n], speed=cycle.speed[:n], acceleration=cycle.acceleration[:n],
                        grade=cycle.grade[:n])
    result = run_closed_loop(cycle, "fuzzy", params, 0.01, strategy=make_strategy("fuzzy", params, 0.01))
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
    ap.add_argument("--seconds", type=float, default=0.0)
    ap.add_argument("--bag", type=Path, default=None, help="the bag directory (made when absent, kept)")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="report_memory.", dir=ROOT / "runs" if (ROOT / "runs").is_dir() else None))
    bag = args.bag or tmp / "bag"
    made_s = None
    if not (bag / "metadata.yaml").is_file():
        made_s = make_bag(args.cycle, args.seconds, bag)
    from hhbus_bringup.bag import topic_counts
    messages = sum(topic_counts(bag).values())
    size = sum(f.stat().st_size for f in bag.glob("*.mcap"))
    short = tmp / "short"
    make_bag(args.cycle, 20.0, short)
    short_messages = sum(topic_counts(short).values())
    py = [sys.executable]
    figures = {}
    figures["read"] = child_peak(py + ["-c", READ, str(bag)])
    figures["report"] = child_peak(py + ["-m", "hhbus_bringup.cli", "report", str(bag), "--out", str(tmp / "report")])
    figures["baseline"] = child_peak(py + ["-m", "hhbus_bringup.cli", "report", str(short), "--out",
                                           str(tmp / "report_short")])
    per_million = (figures["report"][0] - figures["baseline"][0]) / ((messages - short_messages) / 1e6)
    load = os.getloadavg()[0]
    print(f"{args.cycle}{f' ({args.seconds:g} s)' if args.seconds else ''}: {messages} messages, "
          f"bag {size / 2**20:.1f} MiB" + (f", made in {made_s:.0f} s" if made_s else "") + f"; load {load:.1f}")
    for key, (rss, wall, last) in figures.items():
        print(f"  {key:9s} peak RSS {rss:8.1f} MB  wall {wall:6.1f} s  {last[:80]}")
    print(f"  above the baseline: {per_million:.1f} MB per million messages; a 10x longer run "
          f"({10 * messages / 1e6:.1f} M messages): ~{figures['baseline'][0] + per_million * 10 * messages / 1e6:.0f} MB")
    if args.out:
        args.out.write_text(json.dumps({"cycle": args.cycle, "seconds": args.seconds, "messages": messages,
                                        "bag_bytes": size, "load": load, "mb_per_million_messages": per_million,
                                        "peaks_mb": {k: v[0] for k, v in figures.items()},
                                        "walls_s": {k: v[1] for k, v in figures.items()}}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

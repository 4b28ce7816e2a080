"""Export time per million messages (issue 28, exports; docs/exports.md).

    tools/env.sh python bench/export.py [--cycle bogota_urban] [--seconds 0] [--bag DIR] [--repeat 1]

Builds a bag of the in-process closed loop over --cycle (fuzzy driver and strategy, dynamic plant,
100 Hz; the graph's four /hhbus topics and bytes, hhbus_bringup.inprocess_bag) unless --bag names
one (a run directory or bag from `./hhbus run`: then /clock and /diagnostics too), and exports it
with ``hhbus_bringup.export.export`` to MF4, Parquet and CSV in a temporary directory. For each format
it prints the wall time, the time per million messages (min over --repeat), the output size and its
bytes per message; the reading alone (``load_tables``: the log times and the columns) beside them.
The load average is printed: the machine is shared. No test asserts a time.
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from dataclasses import replace
from pathlib import Path


def _size(path: Path) -> int:
    return path.stat().st_size if path.is_file() else sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def make_bag(cycle_name: str, seconds: float, directory: Path) -> Path:
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_bringup.inprocess_bag import write_run_bag
    from hhbus_driver.cycles import load_cycle
    from hhbus_plant.params import load_parameters

    cycle = load_cycle(cycle_name, dt=0.01)
    if seconds > 0:
        n = int(round(seconds * 100)) + 1
        cycle = replace(cycle, time=cycle.time[:n], speed=cycle.speed[:n], acceleration=cycle.acceleration[:n],
                        grade=cycle.grade[:n])
    t0 = time.perf_counter()
    result = run_closed_loop(cycle, "fuzzy", load_parameters(), 0.01)
    bag = directory / "run" / "bag"
    bag.parent.mkdir()
    write_run_bag(result, bag)
    print(f"bag: {cycle.name}, {len(result.states)} steps, written in {time.perf_counter() - t0:.1f} s")
    return bag


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[1])
    ap.add_argument("--cycle", default="bogota_urban")
    ap.add_argument("--seconds", type=float, default=0.0, help="the first seconds of the cycle (0: all)")
    ap.add_argument("--bag", type=Path, default=None, help="export this bag instead of building one")
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()

    from hhbus_bringup.export import FORMATS, export, load_tables

    with tempfile.TemporaryDirectory(prefix="hhbus-export-bench-") as tmp:
        tmp = Path(tmp)
        bag = args.bag or make_bag(args.cycle, args.seconds, tmp)
        times = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            tables = load_tables(bag)
            times.append(time.perf_counter() - t0)
        messages = sum(len(t) for t in tables)
        channels = sum(len(t.channels) for t in tables)
        print(f"{messages} messages, {len(tables)} topics, {channels} channels; load average "
              f"{os.getloadavg()[0]:.1f}")
        print(f"  {'reading':8s} {min(times):7.2f} s   {min(times) / messages * 1e6:6.2f} s per million messages")
        for fmt in FORMATS:
            times = []
            for i in range(args.repeat):
                out = tmp / f"out{i}.{fmt}"
                t0 = time.perf_counter()
                target, _ = export(bag, fmt, out)
                times.append(time.perf_counter() - t0)
            size = _size(target)
            print(f"  {fmt:8s} {min(times):7.2f} s   {min(times) / messages * 1e6:6.2f} s per million messages   "
                  f"{size / 1e6:8.1f} MB ({size / messages:.0f} B per message)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

#!/usr/bin/env python3
"""Benchmark of the studies on the compiled loop (issue 26): each target beside its figure, and the
ratio to the Python objects' loop measured in this same process.

1. per variant, microseconds per closed-loop step on the compiled loop where it compiles
   (hhbus_analysis.loop_choice) and on the objects (`--cycle`, default sort1, `--seconds` of it): the
   loop's own (the summary's real-time factor) and the whole compare.run_variant (parameters, map,
   objects, the loop, the summary and series);
2. `compare --cycle sort1` as the CLI runs it (every variant and both DP bounds, one process pool,
   `--workers`), on `auto` and on `objects` (`--no-objects`: skip the objects' run);
3. with `--results`: `./hhbus results` at its defaults (or `--results-args`), into a copy of README.md
   and docs/ under a temporary --root (the checkout's files are not touched), its wall time; the
   objects' figure for it is the sum of its jobs' times scaled by the per-step ratio of 1 (estimated,
   as the objects' run takes 12-40 min);
4. with `--make`: `make test` (the whole suite, its pytest time from the summary line) and a warm
   `make run` (the default scenario, the build up to date), their wall times.
Last line: a JSON object with every figure.

    tools/env.sh python bench/studies.py [--cycle sort1] [--seconds 0] [--workers 2] [--results]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for pkg in (ROOT / "ros2_ws" / "src").iterdir():
    if pkg.is_dir() and str(pkg) not in sys.path:
        sys.path.insert(0, str(pkg))

TARGETS = {"us_per_step": 10.0, "compare_sort1_s": 3.0, "results_s": 180.0, "results_moonshot_s": 60.0,
           "make_test_s": 180.0}


def _per_step(variants, cycle: str, seconds: float) -> dict:
    from hhbus_analysis.compare import run_variant

    out = {}
    for v in variants:
        row = {}
        for loop in ("auto", "objects"):
            run_variant(v, cycle, duration_s=2.0, loop=loop)  # warm: imports, kernels, the map
            started = time.perf_counter()
            r = run_variant(v, cycle, duration_s=seconds, loop=loop)
            wall = time.perf_counter() - started
            steps = round(r.summary["duration_s"] / 0.01) + 1
            rtf = r.summary["real_time_factor"]  # the loop's own time (the kernel's, or the objects' loop)
            row[loop] = {"loop": r.summary["loop"], "wall_s": wall, "us_per_step": 1e6 * 0.01 / rtf,
                         "run_us_per_step": 1e6 * wall / steps, "energy_kwh": r.summary["energy_electric_kwh"]}
        row["same_energy"] = row["auto"]["energy_kwh"] == row["objects"]["energy_kwh"]
        row["ratio"] = row["objects"]["wall_s"] / row["auto"]["wall_s"]
        out[v] = row
        row["loop_ratio"] = row["objects"]["us_per_step"] / row["auto"]["us_per_step"]
        print(f"  {v:18s} {row['auto']['loop']:8s} loop {row['auto']['us_per_step']:6.1f} us/step (target <= "
              f"{TARGETS['us_per_step']:g} compiled), objects {row['objects']['us_per_step']:6.1f}, x{row['loop_ratio']:.1f}; "
              f"the whole run_variant {row['auto']['run_us_per_step']:6.1f} vs {row['objects']['run_us_per_step']:6.1f} "
              f"us/step, x{row['ratio']:.1f}; same energy: {row['same_energy']}", flush=True)
    return out


def _compare(cycle: str, workers: int, loop: str) -> float:
    cmd = [sys.executable, "-m", "hhbus_bringup.cli", "compare", "--cycle", cycle, "--workers", str(workers),
           "--loop", loop, "--out", str(Path(tempfile.mkdtemp(prefix="hhbus-bench-compare-")))]
    started = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - started
    if done.returncode != 0:
        raise SystemExit(f"bench/studies.py: compare failed: {done.stderr[-2000:]}")
    return wall


def _results(workers: int, extra: list[str]) -> tuple[float, float]:
    """(wall time, the sum of the jobs' own times) of `results` into a temporary root."""
    root = Path(tempfile.mkdtemp(prefix="hhbus-bench-results-"))
    shutil.copy(ROOT / "README.md", root / "README.md")
    shutil.copytree(ROOT / "docs", root / "docs")
    cmd = [sys.executable, "-m", "hhbus_bringup.cli", "results", "--root", str(root), "--workers", str(workers), *extra]
    started = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - started
    if done.returncode != 0:
        raise SystemExit(f"bench/studies.py: results failed: {done.stderr[-2000:]}")
    jobs = sum(float(s) for s in re.findall(r" ([0-9.]+) s \(\d+ s\)$", done.stderr, re.M))
    shutil.rmtree(root, ignore_errors=True)
    return wall, jobs


WARM_MAKE_RUN_BEFORE_S = 37.0   # a warm `make run` before issue 26 at a load of 1 (the README)


def _make() -> dict:
    """Wall times of `make test` (with pytest's own from its summary line) and of a warm `make run`."""
    out = {}
    for target in ("test", "run"):
        started = time.perf_counter()
        done = subprocess.run(["make", target], capture_output=True, text=True, cwd=ROOT)
        out[f"make_{target}_s"] = time.perf_counter() - started
        if done.returncode != 0:
            raise SystemExit(f"bench/studies.py: make {target} failed: {(done.stdout + done.stderr)[-2000:]}")
        if target == "test":
            summary = re.findall(r"=+ (.*\d+ passed.*) in ([0-9.]+)s", done.stdout)
            out["make_test_summary"], out["make_test_pytest_s"] = (summary[-1][0], float(summary[-1][1])) \
                if summary else ("no summary line", math.nan)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cycle", default="sort1")
    ap.add_argument("--seconds", type=float, default=0.0, help="of the cycle, for the per-step figures (0: all)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--variants", default=None, help="comma-separated (default: every named variant)")
    ap.add_argument("--no-objects", action="store_true", help="skip compare on the objects")
    ap.add_argument("--results", action="store_true", help="also time ./hhbus results (minutes)")
    ap.add_argument("--results-args", default="", help="arguments of results (default: its defaults)")
    ap.add_argument("--make", action="store_true", help="also time `make test` and a warm `make run` (minutes)")
    args = ap.parse_args(argv)

    from hhbus_analysis.variants import VARIANTS

    variants = tuple(v for v in (args.variants.split(",") if args.variants else VARIANTS) if v)
    out = {"cores": os.cpu_count(), "load_average_1min_before": round(os.getloadavg()[0], 2), "cycle": args.cycle,
           "targets": TARGETS}
    print(f"{args.cycle}{f' (first {args.seconds:g} s)' if args.seconds else ''}, {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.1f}")
    print("1. per step, compiled loop (auto) against the objects:")
    out["per_step"] = _per_step(variants, args.cycle, args.seconds)
    print(f"2. ./hhbus compare --cycle {args.cycle} (every variant, both DP bounds, {args.workers} workers):")
    out["compare_s"] = _compare(args.cycle, args.workers, "auto")
    line = f"  auto {out['compare_s']:.1f} s (target <= {TARGETS['compare_sort1_s']:g} s; 11.6 s before issue 26)"
    if not args.no_objects:
        out["compare_objects_s"] = _compare(args.cycle, args.workers, "objects")
        line += f", objects {out['compare_objects_s']:.1f} s, x{out['compare_objects_s'] / out['compare_s']:.1f}"
    print(line, flush=True)
    if args.results:
        extra = args.results_args.split()
        print(f"3. ./hhbus results {' '.join(extra) or '(defaults)'} into a temporary --root:", flush=True)
        wall, jobs = _results(args.workers, extra)
        steps = [r for r in out["per_step"].values()]
        ratio = (sum(r["objects"]["wall_s"] for r in steps) / sum(r["auto"]["wall_s"] for r in steps)) if steps else 1.0
        out.update(results_s=wall, results_jobs_s=jobs, results_objects_estimate_s=wall * ratio)
        print(f"  {wall:.0f} s (target <= {TARGETS['results_s']:g} s, moonshot {TARGETS['results_moonshot_s']:g} s; "
              f"12 min 18 s before issue 26 on a quiet machine); the jobs' own time {jobs:.0f} s; on the objects "
              f"~{wall * ratio:.0f} s (estimated: x{ratio:.1f}, the per-step ratio of 1)", flush=True)
    if args.make:
        print("4. make test, and a warm make run:", flush=True)
        out.update(_make())
        print(f"  make test {out['make_test_s']:.0f} s wall, pytest {out['make_test_pytest_s']:.0f} s "
              f"({out['make_test_summary']}; target <= {TARGETS['make_test_s']:g} s; 4 min 10 s before issue 26 on a "
              f"quiet machine); warm make run {out['make_run_s']:.0f} s (target: no slower than before issue 26, "
              f"{WARM_MAKE_RUN_BEFORE_S:g} s)", flush=True)
    else:
        print("  make test (target <= 180 s) and warm make run: --make times them")
    out["load_average_1min_after"] = round(os.getloadavg()[0], 2)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""Benchmark of the DP bounds (issue 26): per cycle, the pair of bounds as `compare` runs it
(`dp_bound.bounds`: one job, the regeneration bound reading the drive bound's fine-grid minima)
against the same pair with the regeneration bound evaluating its own grid (the cost before), both
compiled and in this process; and the compiled kernels against their uncompiled source (the oracle)
on the first `--oracle-s` of sort1. Prints the energies (equal in every form) and the ratios.

    tools/env.sh python bench/dp_bound.py [--cycles sort1,bogota_urban,sort2,sort3,vecto_urban_9m] [--oracle-s 10]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for pkg in (ROOT / "ros2_ws" / "src").iterdir():
    if pkg.is_dir() and str(pkg) not in sys.path:
        sys.path.insert(0, str(pkg))

from hhbus_analysis import dp_bound as dp  # noqa: E402
from hhbus_analysis.compare import with_plant_model  # noqa: E402
from hhbus_common.kernels import uncompiled  # noqa: E402
from hhbus_driver.cycles import DrivingCycle, load_cycle  # noqa: E402
from hhbus_plant.params import load_parameters  # noqa: E402


def _timed(fn, *args, **kwargs):
    started = time.perf_counter()
    result = fn(*args, **kwargs)
    return result, time.perf_counter() - started


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cycles", default="sort1,bogota_urban,sort2,sort3,vecto_urban_9m")
    ap.add_argument("--oracle-s", type=float, default=10.0)
    args = ap.parse_args(argv)
    params = with_plant_model(load_parameters(), "quasi_static")
    dp.bounds(params, DrivingCycle.from_speed("warm", "warm-up", [0.0, 1.0, 2.0, 1.0, 0.0], 1.0))  # the kernels
    out = {"cores": os.cpu_count(), "load_average_1min_before": round(os.getloadavg()[0], 2), "cycles": {}}
    print(f"DP bounds, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
    for name in [c for c in args.cycles.split(",") if c]:
        cycle = load_cycle(name)
        (drive, regen), shared = _timed(dp.bounds, params, cycle)
        dp._BEST_DRIVES.clear()
        drive_alone, t_drive = _timed(dp.converged, dp.drive_bound, params, cycle)
        dp._BEST_DRIVES.clear()   # the regeneration bound evaluates its own grid, as before the shared job
        regen_alone, t_regen = _timed(dp.converged, dp.regeneration_bound, params, cycle)
        same = drive == drive_alone and regen == regen_alone
        row = {"steps": drive.steps, "dp_bound_kwh": drive.energy_electric_kwh,
               "dp_bound_regen_kwh": regen.energy_electric_kwh, "pair_s": shared,
               "separate_s": t_drive + t_regen, "ratio": (t_drive + t_regen) / shared, "same_energies": same}
        out["cycles"][name] = row
        print(f"  {name:16s} {drive.steps:6d} steps: {drive.energy_electric_kwh:.4f} / {regen.energy_electric_kwh:.4f} "
              f"kWh; the pair {shared:5.1f} s, each on its own grid {t_drive + t_regen:5.1f} s, x{row['ratio']:.2f}; "
              f"same energies: {same}", flush=True)
    full = load_cycle("sort1")
    n = int(round(args.oracle_s / full.dt)) + 1
    head = DrivingCycle.from_speed("sort1_head", "head of sort1", full.speed[:n], full.dt)
    compiled, t_compiled = _timed(dp.drive_bound, params, head)
    oracle, t_oracle = _timed(dp.drive_bound, params, head, kernel=uncompiled(dp.drive_bound_kernel))
    out["oracle"] = {"seconds_of_sort1": args.oracle_s, "compiled_s": t_compiled, "uncompiled_s": t_oracle,
                     "ratio": t_oracle / t_compiled, "same": compiled == oracle}
    print(f"  drive bound, first {args.oracle_s:g} s of sort1: compiled {t_compiled * 1e3:.0f} ms, its source "
          f"uncompiled {t_oracle:.1f} s (x{t_oracle / t_compiled:.0f}); the same result: {compiled == oracle}")
    out["load_average_1min_after"] = round(os.getloadavg()[0], 2)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""Benchmark of the optimisation-map build (thesis section 7.1; issue 4).

One run measures
  1. the full vectorised build `hhbus_plant.maps.build_optimal_map` on a 100 x 100 (torque x speed)
     mesh x 101 x 101 (Dm x Dp) grid (~1.02e8 candidates): candidates per second of the search
     and the total build time (search + evaluate_hst at the optima + appendix tables);
  2. the thesis' method, a straightforward per-point loop (optimization.m): Python loops over
     mesh points and (Dm, Dp) pairs calling the scalar physics `hst.evaluate_hst` one candidate
     at a time, on a sub-grid (default 4 x 4 mesh x 11 x 11 grid), with a check that both
     methods pick the same optimum on that sub-grid;
  3. peak resident memory (ru_maxrss) of the process.
Last line: a JSON object with candidates_per_s, loop_candidates_per_s, speedup, peak_rss_mb.

    .venv/bin/python bench/maps.py [--mesh 100x100] [--grid 101x101] [--loop-mesh 4x4] [--loop-grid 11x11]
"""
from __future__ import annotations

import argparse
import json
import resource
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for pkg in (ROOT / "ros2_ws" / "src").iterdir():
    if pkg.is_dir() and str(pkg) not in sys.path:
        sys.path.insert(0, str(pkg))

import numpy as np  # noqa: E402

from hhbus_plant import hst, maps  # noqa: E402
from hhbus_plant.params import load_parameters  # noqa: E402


def pair(text):
    a, b = text.lower().split("x")
    return int(a), int(b)


def loop_optimum(params, torque, speed, xm, xp):
    """optimization.m: every mesh point, every (Dm, Dp), scalar physics; keeps the best efficiency."""
    best = np.full((len(torque), len(speed), 2), -1, dtype=int)
    for i, t in enumerate(torque):
        for j, v in enumerate(speed):
            eta_best = -1.0
            for a, dm in enumerate(xm):
                for b, dp in enumerate(xp):
                    op = hst.evaluate_hst(params, float(t), float(v), float(dm), float(dp))
                    if bool(op.feasible):
                        eta = float(op.total_efficiency)
                        if eta > eta_best:
                            eta_best = eta
                            best[i, j] = (a, b)
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mesh", type=pair, default=(100, 100))
    ap.add_argument("--grid", type=pair, default=(101, 101))
    ap.add_argument("--loop-mesh", type=pair, default=(4, 4))
    ap.add_argument("--loop-grid", type=pair, default=(11, 11))
    ap.add_argument("--repeat", type=int, default=3, help="full builds; the fastest is reported")
    args = ap.parse_args(argv)
    params = load_parameters()

    maps.build_optimal_map(params, 10, 10, 11, 11, tables=False)  # warm-up (imports, BLAS)
    builds = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        omap = maps.build_optimal_map(params, args.mesh[0], args.mesh[1], args.grid[0], args.grid[1])
        builds.append((time.perf_counter() - t0, omap.metadata["build"]["search_seconds"]))
    build_s, search_s = min(builds)
    n = omap.metadata["build"]["candidates"]
    cps = n / search_s
    print(f"vectorised build: mesh {args.mesh[0]}x{args.mesh[1]} x grid {args.grid[0]}x{args.grid[1]} = {n:.4g} "
          f"candidates; search {search_s:.3f} s ({cps:.4g} candidates/s), full build {build_s:.3f} s "
          f"(best of {args.repeat}: {', '.join(f'{b:.2f}' for b, _ in builds)} s)")

    t_max, v_top = maps.mesh_limits(params)
    torque = np.linspace(t_max / args.loop_mesh[0], t_max, args.loop_mesh[0])
    speed = np.linspace(v_top / args.loop_mesh[1], v_top, args.loop_mesh[1])
    xm = np.linspace(params.motor.min_displacement_fraction, 1, args.loop_grid[0])
    xp = np.linspace(params.pump.min_displacement_fraction, 1, args.loop_grid[1])
    t0 = time.perf_counter()
    best = loop_optimum(params, torque, speed, xm, xp)
    loop_s = time.perf_counter() - t0
    n_loop = torque.size * speed.size * xm.size * xp.size
    lcps = n_loop / loop_s
    vec = maps.search_optimum(params, torque, speed, xm, xp)
    same = bool(np.array_equal(best[..., 0], vec.motor_index) and np.array_equal(best[..., 1], vec.pump_index))
    print(f"per-point loop (thesis' method): {n_loop} candidates in {loop_s:.3f} s ({lcps:.4g} candidates/s); "
          f"same optimum as the vectorised search on that sub-grid: {same}")
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    speedup = cps / lcps
    print(f"speedup {speedup:.4g}x; peak RSS {rss_mb:.1f} MB; targets: 1e8 candidates < 5 s "
          f"({'met' if n / cps < 5 else 'NOT met'}), speedup >= 100 ({'met' if speedup >= 100 else 'NOT met'})")
    print(json.dumps({"candidates_per_s": round(cps), "loop_candidates_per_s": round(lcps, 1),
                      "speedup": round(speedup, 1), "peak_rss_mb": round(rss_mb, 1),
                      "build_seconds": round(build_s, 3), "search_seconds": round(search_s, 3),
                      "candidates": n, "loop_same_optimum": same}))
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())

"""The worst margins of both loops per strategy and driver (issue 24; docs/controller.md "Loop analysis").

    tools/env.sh python bench/loop_margins.py [--variants fuzzy/ours,pi/ours,fuzzy_thesis/ours,fuzzy/thesis]
                                              [--grid 8x8] [--cycles all|none|NAME,...] [--json PATH]

For each strategy/driver pair, `hhbus_analysis.loop_analysis.study` over the optimal map's grid and
the built-in cycles' cruise points: the e-motor speed loop (the strategy, cut at the Dm command)
and the speed loop (the driver, cut at the accelerator), each at its worst point of the grid and of
the cruise points (least phase margin; points where the loop is open, where L itself is unstable
or, for the e-motor loop, where Dm sits at its stop are ranked last), and how many points have a closed loop outside the unit circle. `./hhbus loops`
gives every point and the figures.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import time

from hhbus_analysis import loop_analysis as la
from hhbus_common.data_directory import DataDirectory
from hhbus_plant.params import load_parameters


def _line(kind, p, loop):
    if p is None:
        return f"    {kind:<7} -"
    r = p.loops[loop]
    gm_db = 20 * math.log10(r.gain_margin) if 0 < r.gain_margin < math.inf else math.inf
    return (f"    {kind:<7} T {p.point.torque:6.0f} N m, v {p.point.speed * 3.6:5.1f} km/h, Dm {p.point.motor_fraction:.2f}: "
            f"GM {r.gain_margin:6.2f} ({gm_db:6.1f} dB), PM {r.phase_margin_deg:7.1f} deg, crossover "
            f"{r.crossover_hz:5.2f} Hz, phase crossover {r.phase_crossover_rad_s / (2 * math.pi):5.2f} Hz"
            + ("  (Dm at its stop)" if p.point.saturated else "")
            + (f"  (L unstable: {r.unstable_open_loop} poles)" if r.unstable_open_loop else "")
            + (f"  {p.label}" if p.label else ""))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--variants", default="fuzzy/ours,pi/ours,fuzzy_thesis/ours,fuzzy/thesis")
    ap.add_argument("--grid", default="8x8")
    ap.add_argument("--cycles", default="all")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    nt, nv = (int(x) for x in args.grid.split("x"))
    cycles = {"all": la.CRUISE_CYCLES, "none": ()}.get(args.cycles, tuple(args.cycles.split(",")))
    data = DataDirectory.resolve(None)
    params = load_parameters(data)
    out = {}
    print(f"loop margins: grid {args.grid}, cruise points of {', '.join(cycles) or 'no cycle'}; "
          f"load average {os.getloadavg()[0]:.1f}")
    for variant in args.variants.split(","):
        strategy, driver = variant.split("/")
        start = time.process_time()
        st = la.study(params, strategy, driver, cycles, nt, nv, data=data)
        cpu = time.process_time() - start
        unstable = sum(p.spectral_radius >= 1.0 for p in st.points())
        print(f"\n{strategy} / {driver}: {len(st.grid)} grid + {len(st.cruise)} cruise points, "
              f"{unstable} with a closed loop outside the unit circle ({cpu:.0f} CPU s)")
        out[variant] = {"unstable_points": unstable, "points": len(st.points())}
        for loop in la.LOOPS:
            print(f"  {la.LOOP_TITLES[loop]}")
            worst = {}
            for kind, pts in (("grid", st.grid), ("cruise", st.cruise)):
                ranked = st.worst(loop, pts)
                p = ranked[0] if ranked else None
                print(_line(kind, p, loop))
                worst[kind] = p.as_dict() if p is not None else None
            out[variant][loop] = worst
    if args.json:
        from hhbus_common.files import atomic_write
        atomic_write(args.json, json.dumps(out, indent=1))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

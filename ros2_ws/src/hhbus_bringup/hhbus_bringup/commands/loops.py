"""``hhbus loops``: gain and phase margins of the two loops over the map's torque x speed grid and the cycles' cruise points (issue 24).

The dynamic plant, the strategy and the driver are linearised about each operating point by
central finite differences of their own steps (hhbus_analysis.loop_analysis; docs/controller.md,
"Loop analysis"). Prints, per loop (the e-motor speed loop of the strategy, the speed loop of the
driver), the margins worst point first, and writes heat maps of the phase and gain margins over
torque x speed and a Bode plot of each loop at its worst point; ``--json PATH`` writes every point.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from hhbus_common.errors import ArgumentError
from hhbus_common.files import atomic_write
from hhbus_bringup.commands import add_maps_argument, data_directory

NAME = "loops"


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(NAME, help="loop analysis: gain and phase margins over the map and the cruise points",
                              description=__doc__.split("\n\n")[1])
    p.add_argument("--strategy", default="fuzzy", help="displacement strategy (default fuzzy): fuzzy | pi | "
                                                       "fuzzy_thesis | ideal | fixed | a plugin's name")
    p.add_argument("--driver", default="ours", help="driver variant (default ours): ours | thesis")
    p.add_argument("--cycle", default="all",
                   help="the cruise points of this cycle (built-in name or CSV), 'all' (default: bogota_urban, "
                        "sort1-3, vecto_urban_9m) or 'none'")
    p.add_argument("--grid", default="8x8", help="torque x speed nodes of the map analysed (default 8x8)")
    p.add_argument("--rows", type=int, default=10, help="grid rows printed per loop, worst first (default 10)")
    add_maps_argument(p)
    p.add_argument("--out", type=Path, default=Path("runs/loops"), help="directory for the PNG figures "
                                                                         "(default runs/loops)")
    p.add_argument("--json", type=Path, default=None, metavar="PATH", help="also write every point as JSON")
    return p


def _grid(text: str) -> tuple[int, int]:
    try:
        nt, nv = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise ArgumentError(f"argument --grid: {text!r} is not NxM (e.g. 8x8)") from None
    if not (1 <= nt <= 40 and 1 <= nv <= 40):
        raise ArgumentError(f"argument --grid: {text!r}: each count must be in 1..40")
    return nt, nv


def _fmt(x, spec=".2f", width=7):
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return f"{'-':>{width}}"
    if isinstance(x, float) and math.isinf(x):
        return f"{'inf' if x > 0 else '-inf':>{width}}"
    return f"{x:>{width}{spec}}"


def _row(p, loop) -> str:
    r = p.loops[loop]
    gm_db = 20 * math.log10(r.gain_margin) if 0 < r.gain_margin < math.inf else (math.inf if r.gain_margin > 0 else -math.inf)
    where = f"{p.point.torque:7.0f} {p.point.speed * 3.6:6.1f}"
    flags = ("sat " if p.point.saturated else "") + ("open " if r.no_feedback else "") + (
        f"L unstable ({r.unstable_open_loop}) " if r.unstable_open_loop else "")
    return (f"{where} {p.point.motor_fraction:5.2f} {_fmt(r.gain_margin)} {_fmt(gm_db, '.1f', 6)} "
            f"{_fmt(r.phase_margin_deg, '.1f', 7)} {_fmt(r.crossover_hz, '.2f', 7)} "
            f"{_fmt(r.phase_crossover_rad_s / (2 * math.pi), '.2f', 7)} {_fmt(r.overshoot_pct, '.1f', 7)} "
            f"{_fmt(r.settling_time_s, '.2f', 6)} {p.spectral_radius:8.5f}  {flags}{p.label}")


HEADER = ("  T (N m) v km/h    Dm      GM  GM dB  PM deg   wc Hz  w180 Hz  over %  ts s   max|z|  "
          "notes")


def run(args: argparse.Namespace) -> int:
    # deferred (./hhbus --help): python-control, scipy, numba, matplotlib
    from hhbus_analysis import loop_analysis as la
    from hhbus_common.figures import FigureWriter
    from hhbus_driver.driver import DRIVER_VARIANTS
    from hhbus_plant.params import load_parameters

    if args.strategy == "power_split":   # another transmission: not the HST's loops
        raise ArgumentError("argument --strategy: power_split drives the power-split transmission; the loop "
                            "analysis is the HST's (any other strategy name or plugin)")
    if args.driver not in DRIVER_VARIANTS:
        raise ArgumentError(f"argument --driver: {args.driver!r} is not one of {', '.join(DRIVER_VARIANTS)}")
    nt, nv = _grid(args.grid)
    cycles = {"all": la.CRUISE_CYCLES, "none": ()}.get(args.cycle, (args.cycle,))
    if cycles and args.cycle not in ("all", "none"):
        from hhbus_driver.cycles import load_cycle  # deferred: numpy (CLI startup)
        load_cycle(args.cycle)   # a bad name or CSV: the CycleError now, before the analysis
    data = data_directory(args)
    params = load_parameters(data)
    if params.dynamics is None:
        raise ArgumentError(f"{data.root}: the loop analysis needs the dynamic plant (dynamics.yaml)")

    def progress(k, n):
        if k == n or k % 10 == 0:
            print(f"  {k}/{n} points", file=sys.stderr, flush=True)

    st = la.study(params, args.strategy, args.driver, cycles, nt, nv, data=data, progress=progress)
    print(f"Loop analysis: strategy {st.strategy}, driver {st.driver}, dynamic plant, lockstep at "
          f"{1 / la.DT:.0f} Hz; {len(st.grid)} grid points, {len(st.cruise)} cruise points")
    print("L = -(command out / command in), the loop cut at its command, the other loop closed; GM, PM from "
          "control.stability_margins; wc the gain crossover, w180 the phase crossover; over/ts: step of "
          "L/(1+L); max|z|: the closed loop's (both loops) largest pole (>= 1: unstable); sat: Dm at its stop "
          "(the e-motor loop is clamped there); L unstable (n): L has n poles outside the unit circle (the other "
          "loop is unstable there; the margins then do not decide stability, max|z| does)")
    for loop in la.LOOPS:
        ranked = st.worst(loop, st.grid)
        print(f"\n{la.LOOP_TITLES[loop]}: map grid, worst first ({min(args.rows, len(ranked))} of {len(ranked)})")
        print(HEADER)
        for p in ranked[:args.rows]:
            print(_row(p, loop))
        if st.cruise:
            print(f"{la.LOOP_TITLES[loop]}: cruise points, worst first")
            print(HEADER)
            for p in st.worst(loop, st.cruise):
                print(_row(p, loop))
    writer = FigureWriter(args.out)
    la.plot_margin_maps(st, writer)
    la.plot_worst_bode(st, writer)
    for path in writer.paths:
        print(f"wrote {path}")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(args.json, json.dumps(st.as_dict(), indent=1))
        print(f"wrote {args.json}")
    return 0

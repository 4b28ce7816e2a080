"""Control quality of every variant (issue 24): the cruise ripple, tracking, travel, launch and
pedal figures of hhbus_analysis.control_quality, in-process (run_variant, 100 Hz), on the first
300 s of bogota_urban and the first 400 s of sort2, on both plants where the variant has them.

    tools/env.sh python bench/control_quality.py [--workers 2] [--cycles bogota_urban:300,sort2:400]

Prints one table per figure group (each cell "first cycle / second cycle"), the saving against
`fixed` on the same plant and segment, and as the last line a JSON object with every figure.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for package in (ROOT / "ros2_ws" / "src").iterdir():
    if str(package) not in sys.path:
        sys.path.insert(0, str(package))

HST = ("fixed", "ideal", "pi", "fuzzy", "fuzzy_thesis", "fuzzy+regen")
OWN_PLANT = ("power_split", "electric")  # their own plant: one row each
FIGURES = (("em_speed_ripple_pct", "EM speed ripple %", "{:.2f}"), ("power_ripple_pct", "power ripple %", "{:.2f}"),
           ("pressure_ripple_pct", "pressure ripple %", "{:.2f}"), ("em_speed_error_pct", "EM speed err %", "{:.2f}"),
           ("em_speed_tracking_error_pct", "EM tracking err %", "{:.2f}"),
           ("motor_displacement_travel_per_km", "Dm travel /km", "{:.1f}"),
           ("pump_displacement_travel_per_km", "Dp travel /km", "{:.1f}"),
           ("launch_accelerator_reversals_max", "launch reversals max", "{:.0f}"),
           ("launch_accelerator_overshoot_max", "launch overshoot max", "{:.2f}"),
           ("launch_pressure_p2p_bar_max", "launch p p-p max bar", "{:.0f}"),
           ("pedal_flips", "pedal flips", "{:d}"), ("max_pressure_of_relief_pct", "max p % relief", "{:.1f}"),
           ("relief_energy_j", "relief J", "{:.0f}"), ("saving_pct", "saving %", "{:+.2f}"),
           ("cruise_s", "cruise s", "{:.0f}"))


def _one(job):
    from hhbus_analysis.compare import run_variant
    variant, cycle, duration, plant_model = job
    started = time.perf_counter()
    r = run_variant(variant, cycle, 0.01, None, plant_model, None, duration)
    keys = [k for k, _, _ in FIGURES if k != "saving_pct"] + ["energy_electric_kwh", "plant_model", "launches"]
    return job, {k: r.summary.get(k) for k in keys}, time.perf_counter() - started


def _cell(fmt, value):
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return fmt.format(value)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--cycles", default="bogota_urban:300,sort2:400", help="NAME:SECONDS,...")
    ap.add_argument("--variants", default=",".join(HST + OWN_PLANT))
    args = ap.parse_args(argv)
    cycles = [(c.split(":")[0], float(c.split(":")[1])) for c in args.cycles.split(",")]
    variants = args.variants.split(",")
    rows = [(v, m) for m in ("dynamic", "quasi_static") for v in variants if v in HST]
    rows += [(v, None) for v in variants if v in OWN_PLANT]
    jobs = [(v, c, d, m) for v, m in rows for c, d in cycles]
    started = time.perf_counter()
    results = {}
    if args.workers > 1:
        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            for job, figures, wall in pool.map(_one, jobs):
                results[job] = figures
    else:
        for job in jobs:
            results[job] = _one(job)[1]
    wall = time.perf_counter() - started
    for (v, c, d, m), figures in results.items():  # saving against fixed on the same plant (the
        base = results.get(("fixed", c, d, m if m is not None else "dynamic"))  # dynamic one: other transmissions)
        figures["saving_pct"] = (100.0 * (1.0 - figures["energy_electric_kwh"] / base["energy_electric_kwh"])
                                 if base else math.nan)
    names = " / ".join(f"{c} {d:g} s" for c, d in cycles)
    print(f"control quality (hhbus_analysis.control_quality), in-process 100 Hz; cells: {names}\n")
    header = ["plant", "variant"] + [label for _, label, _ in FIGURES]
    table = []
    for v, m in rows:
        cells = [results[(v, c, d, m)] for c, d in cycles]
        plant = m or cells[0]["plant_model"]
        table.append([plant, v] + [" / ".join(_cell(fmt, cell.get(key)) for cell in cells) for key, _, fmt in FIGURES])
    print("| " + " | ".join(header) + " |")
    print("|" + "|".join([" --- ", " --- "] + [" ---: "] * len(FIGURES)) + "|")
    for line in table:
        print("| " + " | ".join(line) + " |")
    print(f"\n{len(jobs)} runs in {wall:.0f} s on {args.workers} worker(s), load {os.getloadavg()[0]:.1f}")
    out = {f"{m or results[(v, cycles[0][0], cycles[0][1], m)]['plant_model']}/{v}/{c}": results[(v, c, d, m)]
           for v, m in rows for c, d in cycles}
    finite = lambda x: None if isinstance(x, float) and not math.isfinite(x) else x  # noqa: E731
    print(json.dumps({k: {f: finite(x) for f, x in figures.items()} for k, figures in out.items()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Re-engagement before and after (issue 26, the issue-24 leftover), on the compiled loop.

`destroke` strokes the motor back to 1 below REENGAGE_SPEED once the brake pedal is released
(hhbus_hst_ctrl.kernels.strategy_command); before, the accelerator pressed after a braking met
Dm ~ 0.1. For each cycle and variant: the summary's energy, pressure and control-quality figures
with the re-engagement off (`reengage_speed` 0: the behaviour before) and on, whole cycles.

    tools/env.sh python bench/reengagement.py [--cycles bogota_urban,sort1,sort2] [--variants fuzzy,ideal,pi,fuzzy+regen]

Last line: the figures as one JSON object.
"""
from __future__ import annotations

import argparse
import json

from hhbus_analysis.compiled_loop import build_loop, run_compiled
from hhbus_analysis.variants import variant
from hhbus_driver.cycles import load_cycle
from hhbus_plant.params import load_parameters

DT = 0.01
KEYS = ("kwh_per_km", "max_pressure_bar", "speed_error_pct", "em_speed_error_pct", "em_speed_ripple_pct",
        "power_ripple_pct", "motor_displacement_travel_per_km", "launch_pressure_p2p_bar_max", "relief_energy_j")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", default="bogota_urban,sort1,sort2")
    parser.add_argument("--variants", default="fuzzy,ideal,pi,fuzzy+regen")
    args = parser.parse_args()
    params = load_parameters()
    out = {}
    for cycle_name in args.cycles.split(","):
        cycle = load_cycle(cycle_name, dt=DT)
        for name in args.variants.split(","):
            v = variant(name)
            figures = {}
            for label, speed in (("before", 0.0), ("after", None)):
                loop = build_loop(cycle, params, DT, variant=v)
                if speed is not None:
                    loop[2].reengage_speed = speed   # read by strategy_constants in run_compiled
                summary = run_compiled(cycle, params, DT, variant=v, loop=loop).closed_loop().summary()
                figures[label] = {key: summary[key] for key in KEYS}
            out[f"{cycle_name}:{name}"] = figures
            print(f"{cycle_name:13s} {name:12s} " + "  ".join(
                f"{key}={figures['before'][key]:.4g}->{figures['after'][key]:.4g}" for key in KEYS))
    print(json.dumps(out))


if __name__ == "__main__":
    main()

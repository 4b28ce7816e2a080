"""How the bus stops: the last seconds before each standstill, on the compiled loop (equal to the
in-process loop and the lockstep graph bit for bit).

A stop is a step where the vehicle speed falls below STANDSTILL (0.1 m/s); its approach is the
APPROACH_S (3 s) before it. Per cycle and variant:
- stops, and those **not braked to standstill**: the brake pressed (> PEDAL_ON) in the approach, then
  released (<= PEDAL_ON) before the standstill, with the median unbraked time;
- stops with the **accelerator after the brake** in the approach (a creep after the reference);
- the worst jerk |da| / dt in the approach (to 5 steps after the stop), median and max over the stops;
- the **standstill step**: the largest |da| / dt from the stop to STANDSTILL_S after it (the braking
  deceleration ending as the bus stands), median over the stops;
- the run's steps above 10 m/s^3 and its energy (kWh).

On the tree before the driver's stop rule (docs/driver.md, "braking to a stop below the sensor's
range") the same script printed, fuzzy: bogota_urban 11 stops, 11 unbraked (median 0.78 s), approach
jerk median 40 m/s^3 (max 46), standstill step median 11 m/s^3, 42 steps > 10 m/s^3; vecto_urban_9m
115 stops, 115 unbraked (1.47 s), 104 with the accelerator after the brake, 44 m/s^3, standstill 0,
591 steps. After it: the approach 2 and 7 m/s^3, the standstill step 87 and 54 m/s^3 (the trade:
the braking deceleration now ends at standstill).

    tools/env.sh python bench/stops.py [--cycles bogota_urban,vecto_urban_9m,sort1] [--variants fuzzy,electric]
"""
from __future__ import annotations

import argparse

import numpy as np

from hhbus_analysis.compare import run_variant

STANDSTILL = 0.1  # m/s
APPROACH_S = 3.0  # s
STANDSTILL_S = 1.0  # s after the stop
PEDAL_ON = 0.01


def stop_figures(variant: str, cycle: str) -> dict:
    result = run_variant(variant, cycle, keep_run=True)
    a = result.run.arrays()
    v, brake, accelerator, t = a["vehicle_speed"], a["brake_pedal"], a["accelerator_pedal"], a["time"]
    dt = float(t[1] - t[0])
    jerk = np.abs(np.diff(a["vehicle_acceleration"])) / dt
    n = int(round(APPROACH_S / dt))
    stops = np.flatnonzero((v[:-1] >= STANDSTILL) & (v[1:] < STANDSTILL)) + 1
    unbraked, creeps, worst, standstill = [], 0, [], []
    for k in stops:
        window = slice(max(0, k - n), k)
        b = brake[window]
        pressed = np.flatnonzero(b > PEDAL_ON)
        if pressed.size:
            released = np.flatnonzero(b[pressed[0]:] <= PEDAL_ON)
            if released.size:
                unbraked.append(dt * (b.size - pressed[0] - released[0]))
            creeps += int(np.any(accelerator[window][pressed[0]:] > PEDAL_ON))
        worst.append(float(jerk[max(0, k - n):k + 5].max()))
        standstill.append(float(jerk[k:k + int(round(STANDSTILL_S / dt))].max()))
    return {"stops": int(stops.size), "not_braked_to_standstill": len(unbraked),
            "unbraked_median_s": float(np.median(unbraked)) if unbraked else 0.0,
            "accelerator_after_brake": creeps,
            "approach_jerk_median_m_s3": float(np.median(worst)) if worst else float("nan"),
            "approach_jerk_max_m_s3": float(np.max(worst)) if worst else float("nan"),
            "standstill_step_median_m_s3": float(np.median(standstill)) if standstill else float("nan"),
            "steps_above_10_m_s3": int(np.count_nonzero(jerk > 10.0)),
            "energy_electric_kwh": float(result.summary["energy_electric_kwh"])}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cycles", default="bogota_urban,vecto_urban_9m,sort1")
    ap.add_argument("--variants", default="fuzzy,electric")
    args = ap.parse_args(argv)
    for cycle in filter(None, args.cycles.split(",")):
        for variant in filter(None, args.variants.split(",")):
            f = stop_figures(variant, cycle)
            print(f"{cycle:15s} {variant:9s} {f['stops']:3d} stops, {f['not_braked_to_standstill']:3d} not braked to "
                  f"standstill (median {f['unbraked_median_s']:.2f} s unbraked), {f['accelerator_after_brake']:3d} with "
                  f"the accelerator after the brake; approach jerk median {f['approach_jerk_median_m_s3']:.0f}, max "
                  f"{f['approach_jerk_max_m_s3']:.0f} m/s^3; standstill step median {f['standstill_step_median_m_s3']:.0f} "
                  f"m/s^3; {f['steps_above_10_m_s3']} steps > 10 m/s^3; "
                  f"{f['energy_electric_kwh']:.3f} kWh", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

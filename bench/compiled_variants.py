"""Every variant's cost per step, compiled against Python objects (issue 26, part 1).

For each variant of the registry (hhbus_analysis.variants.NAMED, the coast policies of the HST on
`fuzzy` and `ideal` besides): the compiled closed loop's wall time per step
(hhbus_analysis.compiled_loop.run_compiled, CPU time of the call, objects built beforehand, best of
`--repeat` after a warm-up, on the whole cycle; the kernel's wall time in the JSON) and the in-process
loop of Python objects (hhbus_analysis.simulation.run_closed_loop, the same driver, strategy and plant;
CPU time of the run, on the cycle's first `--objects-seconds`),
with the target (<= 10 us per step in the compiled loop) beside each figure; a variant that does not
compile says why (`compiled_support`).

    tools/env.sh python bench/compiled_variants.py [--cycle bogota_urban] [--repeat 3] [--objects-seconds 120]
                                                   [--plant-model dynamic|quasi_static]

Last line: the figures as one JSON object.
"""
from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import replace

from hhbus_analysis.compiled_loop import build_loop, compiled_support, run_compiled
from hhbus_analysis.simulation import run_closed_loop
from hhbus_analysis.variants import NAMED
from hhbus_driver.cycles import load_cycle
from hhbus_driver.driver import make_driver
from hhbus_hst_ctrl.strategies import make_strategy
from hhbus_plant.electric_drive import ElectricDrivePlant
from hhbus_plant.params import load_parameters
from hhbus_plant.transmissions import make_transmission_plant

TARGET_US = 10.0   # issue 26: every variant <= 10 us per step in the compiled loop
DT = 0.01


def _cases():
    yield from NAMED
    for name in ("fuzzy", "ideal"):
        base = next(v for v in NAMED if v.name == name)
        for policy in ("hold", "freewheel"):   # destroke is their own
            yield base.with_coast_policy(policy)


def _objects_us(v, cycle, params) -> float:
    """run_closed_loop's CPU us per step with the objects compare.run_variant builds."""
    strategy = make_strategy(v.strategy, params, DT, regeneration=v.regeneration, coast_policy=v.coast_policy)
    plant = None
    if v.transmission == "electric":
        plant = ElectricDrivePlant(params, DT)
    elif v.transmission != "hst":
        plant = make_transmission_plant(params, DT, v.transmission)
    driver = make_driver(params, DT, variant=v.driver)
    start = time.process_time()
    run_closed_loop(cycle, v.strategy, params, DT, strategy=strategy, plant=plant, driver=driver)
    return 1e6 * (time.process_time() - start) / len(cycle)


def _compiled_us(v, cycle, params, repeat: int) -> tuple[float, float]:
    """run_compiled's (CPU, wall of its kernel) us per step, the best of `repeat` (the objects built
    beforehand, `build_loop`)."""
    cpu, wall = [], []
    for _ in range(repeat):
        loop = build_loop(cycle, params, DT, variant=v)
        start = time.process_time()
        run = run_compiled(cycle, params, DT, variant=v, loop=loop)
        cpu.append(time.process_time() - start)
        wall.append(run.wall_time)
    return 1e6 * min(cpu) / len(cycle), 1e6 * min(wall) / len(cycle)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycle", default="bogota_urban")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--objects-seconds", type=float, default=120.0)
    parser.add_argument("--plant-model", default="dynamic", choices=("dynamic", "quasi_static"))
    args = parser.parse_args()
    params = load_parameters()
    params = replace(params, plant=replace(params.plant, model=args.plant_model))
    cycle = load_cycle(args.cycle, dt=DT)
    head = cycle.head(args.objects_seconds)
    print(f"{args.cycle}, {args.plant_model} plant: {len(cycle)} steps compiled, {len(head)} steps as objects; dt {DT} s; "
          f"load {os.getloadavg()[0]:.1f}; target <= {TARGET_US:.0f} us/step compiled")
    print(f"{'variant':24s} {'compiled CPU us/step':>17s} {'target':>8s} {'objects CPU us/step':>16s} {'speed-up':>9s}")
    out = {"cycle": args.cycle, "plant_model": args.plant_model, "steps": len(cycle), "objects_steps": len(head), "target_us": TARGET_US,
           "load": round(os.getloadavg()[0], 2), "variants": {}}
    for v in _cases():
        label = v.name + (f" ({v.coast_policy})" if v.coast_policy else "")
        _objects_us(v, head.head(2.0), params)   # warm (the kernels the classes call, numba's cache)
        objects = _objects_us(v, head, params)
        reason = compiled_support(v, params)
        row = {"objects_us": round(objects, 2)}
        if reason is None:
            run_compiled(head.head(2.0), params, DT, variant=v)   # warm (numba's cache)
            compiled, wall = _compiled_us(v, cycle, params, args.repeat)
            row |= {"compiled_us": round(compiled, 2), "compiled_wall_us": round(wall, 2),
                    "meets_target": compiled <= TARGET_US}
            print(f"{label:24s} {compiled:17.2f} {'<= 10 ' + ('ok' if compiled <= TARGET_US else 'NO'):>8s} "
                  f"{objects:16.1f} {objects / compiled:8.1f}x")
        else:
            row["not_compiled"] = reason
            print(f"{label:24s} {'-':>17s} {'<= 10 NO':>8s} {objects:16.1f}    ({reason})")
        out["variants"][label] = row
    print(json.dumps(out))


if __name__ == "__main__":
    main()

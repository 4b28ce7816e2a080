"""Where the in-process loop's time goes, part by part (issue 15): us per call of each part of one
10 ms step of hhbus_analysis.simulation.run_closed_loop, replayed on the inputs of a recorded run.

    tools/env.sh python bench/loop_parts.py [--cycle sort1] [--seconds 60] [--strategy fuzzy] [--repeat 5]

For each plant model (dynamic, quasi_static) the loop runs once (the recording); then each part is
timed alone over the recorded inputs, `--repeat` times (min and median of the repeats):
`reference` (DrivingCycle.reference), `driver` (FuzzyDriver.command, reset first), `strategy`
(Strategy.command, reset first), `plant` (Plant.step from reset with the recorded commands),
`state_sample` (PlantStateSample(**fields) of a recorded state), `loop` (the whole run_closed_loop)
in CPU time (time.thread_time), and `loop_wall` (run_closed_loop's own wall_time per step); with the
dynamic plant and `fuzzy`, `compiled_loop_wall` (hhbus_analysis.compiled_loop.run_compiled's kernel, wall
us per step, after a warm-up). The parts' sum against the loop is the loop's own
bookkeeping. The load average is printed beside the figures (the machine is shared).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import time


def _timed(fn, n_calls: int, repeat: int) -> dict:
    """us per call of CPU time (time.thread_time: on a shared machine the figure that depends least on
    the load), min and median over `repeat` runs."""
    runs = []
    for _ in range(repeat):
        t0 = time.thread_time()
        fn()
        runs.append(1e6 * (time.thread_time() - t0) / n_calls)
    return {"min": round(min(runs), 2), "median": round(statistics.median(runs), 2)}


def measure(cycle, strategy_name: str, plant_model: str, repeat: int) -> dict:
    from hhbus_analysis.compare import with_plant_model
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_common.signals import PlantStateSample
    from hhbus_driver.driver import make_driver
    from hhbus_hst_ctrl.strategies import make_strategy
    from hhbus_plant.dynamic_plant import make_plant
    from hhbus_plant.params import load_parameters

    params = with_plant_model(load_parameters(), plant_model)
    dt = cycle.dt
    driver, strategy, plant = make_driver(params, dt), make_strategy(strategy_name, params, dt), make_plant(params, dt)
    recorded = run_closed_loop(cycle, strategy_name, params, dt, driver=driver, strategy=strategy, plant=plant)
    n = len(recorded.references)
    refs, states = recorded.references, recorded.states[:-1]
    pairs = list(zip(refs, states))
    commands = list(zip(recorded.driver_commands, recorded.hst_commands, [r.road_grade for r in refs]))
    fields = [{f.name: getattr(s, f.name) for f in dataclasses.fields(s)} for s in states]

    def references():
        reference = cycle.reference
        for k in range(n):
            reference(k)

    def drive():
        driver.reset()
        command = driver.command
        for ref, state in pairs:
            command(ref, state)

    def control():
        strategy.reset()
        command = strategy.command
        for state in states:
            command(state)

    def plant_steps():
        plant.reset()
        step = plant.step
        for d, h, g in commands:
            step(d, h, g)

    def samples():
        for f in fields:
            PlantStateSample(**f)

    parts = {"reference": _timed(references, n, repeat), "driver": _timed(drive, n, repeat),
             "strategy": _timed(control, n, repeat), "plant": _timed(plant_steps, n, repeat),
             "state_sample": _timed(samples, n, repeat)}
    walls = []

    def loop():
        driver.reset(), strategy.reset(), plant.reset()  # the loop does not reset them: each run from the start
        walls.append(1e6 * run_closed_loop(cycle, strategy_name, params, dt, driver=driver, strategy=strategy,
                                           plant=plant).wall_time / n)

    parts["loop"] = _timed(loop, n, repeat)
    parts["loop_wall"] = {"min": round(min(walls), 2), "median": round(statistics.median(walls), 2)}
    parts["parts_sum_min"] = round(sum(parts[k]["min"] for k in ("reference", "driver", "strategy", "plant")), 2)
    if plant_model == "dynamic" and strategy_name == "fuzzy":
        parts["compiled_loop_wall"] = _compiled_wall(cycle, params, dt, n, repeat)
    return parts


def _compiled_wall(cycle, params, dt, n: int, repeat: int) -> dict:
    """run_compiled's wall us per step (its kernel alone), min and median of `repeat` after one warm-up."""
    from hhbus_analysis.compiled_loop import build_loop, run_compiled

    walls = [1e6 * run_compiled(cycle, params, dt, loop=build_loop(cycle, params, dt)).wall_time / n
             for _ in range(repeat + 1)][1:]
    return {"min": round(min(walls), 2), "median": round(statistics.median(walls), 2)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycle", default="sort1")
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--strategy", default="fuzzy")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    from hhbus_driver.cycle_node import truncate_cycle
    from hhbus_driver.cycles import load_cycle

    cycle = truncate_cycle(load_cycle(args.cycle, dt=0.01), args.seconds)
    out = {"cycle": args.cycle, "seconds": args.seconds, "strategy": args.strategy,
           "load_before": [round(x, 2) for x in os.getloadavg()]}
    for model in ("dynamic", "quasi_static"):
        out[model] = measure(cycle, args.strategy, model, args.repeat)
    out["load_after"] = [round(x, 2) for x in os.getloadavg()]
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

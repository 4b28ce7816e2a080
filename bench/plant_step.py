"""The dynamic plant's step, compiled against its oracle (issue 15; components.step_kernel).

    tools/env.sh python bench/plant_step.py [--cycle sort1] [--seconds 60] [--repeat 5]
                                            [--no-loop] [--no-compile-times] [--out FILE.json]

1. `plant_step_us`: us per DynamicPlant.step by what the step did (the admitted valve mode: DRIVE,
   REGENERATION, DISCHARGE; `freewheel`: DRIVE with the inverter off), for the compiled whole step
   (the default: `plant_step_kernel` and the PlantStateSample built from its row), the same
   without the sample (`compiled_row`: `DynamicPlant.step_row`) and the plain-Python step
   (`compiled=False`, the oracle), with their ratio. The
   commands are a closed loop's (fuzzy driver, fuzzy strategy with regeneration and the freewheel
   coast policy) over the first --seconds of --cycle, replayed open loop into a fresh plant
   --repeat times; each figure is the mean over that category's steps, min and median over the
   repeats (wall clock; the load average beside it: the machine is shared).
   `plant_step_parts_us`: each part of one compiled DRIVE step timed alone (timeit, min of the
   repeats): (the substep loop alone: no longer timed, issue 25),
   the whole step's kernel alone (`plant_step_kernel`: the loop and everything around it), the
   kernel with its Python call (`step_row`), the row's tolist alone, the sample built from the
   row (`sample_from_row`, its tolist included), and the whole `step`: where the remaining
   microseconds go.
   `plant_replay_us`: us per step of `DynamicPlant.replay` over the whole replay (one compiled loop,
   a command array in, the rows out: the plant's half of a future compiled closed loop, with no
   Python and no numba dispatch per step), min and median over the repeats.
2. `inprocess_us_per_step`: hhbus_analysis.simulation's closed loop (fuzzy driver and strategy,
   as bench/graph.py's) per plant model: dynamic (compiled), dynamic_oracle, quasi_static; wall
   (the loop's own wall_time) and CPU (process time of the loop, the parts built before it).
3. `kernel_compile_s` / `kernel_cache_load_s`: CPU s of a fresh process constructing a
   DynamicPlant (which compiles or loads the kernel) with an empty numba cache (a temporary
   NUMBA_CACHE_DIR), then again with the cache that run wrote.
No test asserts a time.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DT = 0.01
CATEGORIES = ("DRIVE", "REGENERATION", "DISCHARGE", "freewheel")


def loop_commands(cycle_name: str, seconds: float):
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_driver.cycle_node import truncate_cycle
    from hhbus_driver.cycles import load_cycle
    from hhbus_hst_ctrl.strategies import make_strategy
    from hhbus_plant.params import load_parameters

    params = load_parameters()
    cycle = truncate_cycle(load_cycle(cycle_name, dt=DT), seconds)
    strategy = make_strategy("fuzzy", params, DT, regeneration=True, coast_policy="freewheel")
    r = run_closed_loop(cycle, "fuzzy", params, DT, strategy=strategy)
    return params, [(d, h, ref.road_grade) for d, h, ref in zip(r.driver_commands, r.hst_commands, r.references)]


def _category(state, hst) -> str:
    """The admitted valve mode; a DRIVE step with the inverter off is `freewheel`."""
    if state.valve_mode == 0 and not hst.emotor_enabled:
        return "freewheel"
    return CATEGORIES[state.valve_mode]


def step_times(params, commands, compiled: bool, repeat: int, row: bool = False) -> dict:
    """{category: {"min": us, "median": us, "steps": n}} of the replayed steps (`compiled` None:
    the plant's default, e.g. an older tree's plant without the argument; `row`: `step_row`, no
    sample)."""
    from hhbus_plant.dynamic_plant import DynamicPlant

    plant = DynamicPlant(params, DT) if compiled is None else DynamicPlant(params, DT, compiled=compiled)
    clock = time.perf_counter
    per_repeat = {c: [] for c in CATEGORIES}
    counts = {}
    numbers = [(d.accelerator_pedal, d.brake_pedal, h.motor_displacement_fraction, h.pump_displacement_fraction,
                h.valve_mode, h.emotor_enabled, g) for d, h, g in commands]
    if row:
        from hhbus_plant.components.step_kernel import R_VALVE_MODE
    for _ in range(repeat):
        plant.reset()
        sums = dict.fromkeys(CATEGORIES, 0.0)
        counts = dict.fromkeys(CATEGORIES, 0)
        for (driver, hst, grade), args in zip(commands, numbers):
            if row:
                t0 = clock()
                values = plant.step_row(*args)
                t1 = clock()
                mode = int(values[R_VALVE_MODE])
                c = "freewheel" if mode == 0 and not hst.emotor_enabled else CATEGORIES[mode]
            else:
                t0 = clock()
                state = plant.step(driver, hst, grade)
                t1 = clock()
                c = _category(state, hst)
            sums[c] += t1 - t0
            counts[c] += 1
        for c in CATEGORIES:
            if counts[c]:
                per_repeat[c].append(1e6 * sums[c] / counts[c])
    return {c: {"min": round(min(v), 2), "median": round(statistics.median(v), 2), "steps": counts[c]}
            for c, v in per_repeat.items() if v}


def step_parts(params, commands, repeat: int, number: int = 2000) -> dict:
    """us per call of each part of one compiled step, at the state of the replay's busiest DRIVE
    step (the largest tractive demand), with that step's commands: where the step's time goes.
    The substep loop alone takes the arguments the Python step (the oracle, at the same state)
    hands its own loop; the whole kernel alone has its noise row index put back before each call
    (so it stays in the drawn block, one array store)."""
    import timeit

    from hhbus_plant import dynamic_plant as dp
    from hhbus_plant.components.step_kernel import S_NOISE_INDEX, plant_step_kernel

    plant = dp.DynamicPlant(params, DT)
    k = max(range(len(commands)), key=lambda i: commands[i][0].accelerator_pedal
            if commands[i][1].valve_mode == 0 and commands[i][1].emotor_enabled else -1.0)
    for driver, hst, grade in commands[:k]:
        plant.step(driver, hst, grade)
    driver, hst, grade = commands[k]
    numbers = (driver.accelerator_pedal, driver.brake_pedal, hst.motor_displacement_fraction,
               hst.pump_displacement_fraction, hst.valve_mode, hst.emotor_enabled, grade)
    plant.step_row(*numbers)   # the noise block drawn
    vector = plant._vector
    index = float(vector[S_NOISE_INDEX])
    kernel_args = (plant._constants, plant.substeps, plant._sensor_table, plant._battery_table, plant._noise,
                   vector, plant._row, plant._out, *numbers[:4], numbers[4], bool(numbers[5]), numbers[6])

    def whole_kernel():
        vector[S_NOISE_INDEX] = index
        plant_step_kernel(*kernel_args)
    row = plant._row.copy()
    parts = {   # (the substep loop alone is no longer timed: the Python step that handed it its arguments is gone, issue 25)
        "plant_step_kernel": whole_kernel,
        "step_row": lambda: plant.step_row(*numbers),
        "row_tolist": lambda: plant._row.tolist(),
        "sample_from_row": lambda: dp.sample_from_row(row),
        "step": lambda: plant.step(driver, hst, grade),
    }
    return {name: round(1e6 * min(timeit.repeat(fn, number=number, repeat=repeat)) / number, 2)
            for name, fn in parts.items()}


def replay_times(params, commands, repeat: int) -> dict:
    """{"min", "median": us per step} of DynamicPlant.replay over the commands (a fresh plant each)."""
    import numpy as np

    from hhbus_common.signals import VALVE_MODES
    from hhbus_plant.dynamic_plant import DynamicPlant

    array = np.array([(d.accelerator_pedal, d.brake_pedal, h.motor_displacement_fraction,
                       h.pump_displacement_fraction, h.valve_mode if h.valve_mode in VALVE_MODES else -1,
                       float(bool(h.emotor_enabled)), g) for d, h, g in commands], dtype=float)
    times = []
    for _ in range(repeat):
        plant = DynamicPlant(params, DT)
        t0 = time.perf_counter()
        plant.replay(array)
        times.append(1e6 * (time.perf_counter() - t0) / len(array))
    return {"min": round(min(times), 2), "median": round(statistics.median(times), 2)}


def inprocess_times(cycle_name: str, seconds: float, repeat: int) -> dict:
    """{plant: {"min", "median": wall us per step, "cpu_min", "cpu_median": CPU us per step}} of the
    closed loop (driver, strategy and plant built before it, so the CPU time is the loop's)."""
    from hhbus_analysis.compare import with_plant_model
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_driver.cycle_node import truncate_cycle
    from hhbus_driver.cycles import load_cycle
    from hhbus_driver.driver import make_driver
    from hhbus_hst_ctrl.strategies import make_strategy
    from hhbus_plant.dynamic_plant import DynamicPlant, make_plant
    from hhbus_plant.params import load_parameters

    cycle = truncate_cycle(load_cycle(cycle_name, dt=DT), seconds)
    out = {}
    for name, model, compiled in (("dynamic", "dynamic", True), ("dynamic_oracle", "dynamic", False),
                                  ("quasi_static", "quasi_static", None)):
        params = with_plant_model(load_parameters(), model)
        wall, cpu = [], []
        for _ in range(repeat):
            plant = make_plant(params, DT) if compiled is None else DynamicPlant(params, DT, compiled=compiled)
            driver, strategy = make_driver(params, DT), make_strategy("fuzzy", params, DT)
            c0 = time.process_time()
            res = run_closed_loop(cycle, "fuzzy", params, dt=DT, plant=plant, driver=driver, strategy=strategy)
            cpu.append(1e6 * (time.process_time() - c0) / (len(res.states) - 1))
            wall.append(1e6 * res.wall_time / (len(res.states) - 1))
        out[name] = {"min": round(min(wall), 1), "median": round(statistics.median(wall), 1),
                     "cpu_min": round(min(cpu), 1), "cpu_median": round(statistics.median(cpu), 1)}
    return out


COMPILE_PROBE = r"""
import sys, time
t0 = time.process_time()
from hhbus_plant.dynamic_plant import DynamicPlant
from hhbus_plant.params import load_parameters
params = load_parameters()
t1 = time.process_time()
DynamicPlant(params, 0.01, compiled=False)
t2 = time.process_time()
DynamicPlant(params, 0.01)
t3 = time.process_time()
print((t3 - t2) - (t2 - t1), t1 - t0)
"""


def compile_times() -> dict:
    """CPU s of the kernel's compilation (an empty numba cache) and of its load from the cache:
    a compiled DynamicPlant's construction less an oracle one's, imports excluded."""
    src = os.pathsep.join(str(p) for p in sorted((ROOT / "ros2_ws" / "src").iterdir()) if p.is_dir())
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONPATH=src + os.pathsep + os.environ.get("PYTHONPATH", ""))
        runs = [subprocess.run([sys.executable, "-c", COMPILE_PROBE], env=env, capture_output=True, text=True,
                               check=True).stdout.split() for _ in range(2)]
    return {"kernel_compile_s": round(float(runs[0][0]), 2), "kernel_cache_load_s": round(float(runs[1][0]), 3),
            "import_s": round(float(runs[1][1]), 2)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycle", default="sort1")
    ap.add_argument("--seconds", type=float, default=60.0, help="of the cycle (default 60)")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--no-loop", action="store_true", help="skip the in-process loop figures")
    ap.add_argument("--no-compile-times", action="store_true")
    ap.add_argument("--out", type=Path, help="write the figures as JSON here too")
    args = ap.parse_args(argv)

    params, commands = loop_commands(args.cycle, args.seconds)
    results: dict = {"cycle": args.cycle, "seconds": args.seconds, "repeat": args.repeat}
    load_before = os.getloadavg()[0]
    compiled = step_times(params, commands, True, args.repeat)
    compiled_row = step_times(params, commands, True, args.repeat, row=True)
    oracle = step_times(params, commands, False, args.repeat)
    results["plant_step_us"] = {"compiled": compiled, "compiled_row": compiled_row, "oracle": oracle}
    results["plant_step_load"] = [round(load_before, 2), round(os.getloadavg()[0], 2)]
    print(f"dynamic plant step, us (min / median of {args.repeat} replays of {args.cycle} {args.seconds:g} s; "
          f"load {load_before:.2f} -> {os.getloadavg()[0]:.2f}):")
    for c in CATEGORIES:
        if c in compiled:
            k, r, o = compiled[c], compiled_row[c], oracle[c]
            print(f"  {c:13s} {k['steps']:5d} steps: compiled {k['min']:7.1f} / {k['median']:7.1f}, "
                  f"without the sample {r['min']:6.1f} / {r['median']:6.1f}, "
                  f"oracle {o['min']:7.1f} / {o['median']:7.1f}  (x{o['min'] / k['min']:.1f} / "
                  f"x{o['median'] / k['median']:.1f})")
    replay = replay_times(params, commands, args.repeat)
    results["plant_replay_us"] = replay
    print(f"  the whole replay in one compiled loop (DynamicPlant.replay, rows out): {replay['min']:.2f} / "
          f"{replay['median']:.2f} us per step")
    parts = step_parts(params, commands, args.repeat)
    results["plant_step_parts_us"] = parts
    print(f"  where a compiled DRIVE step's time goes, us per call (min of {args.repeat}; load "
          f"{os.getloadavg()[0]:.2f}): " + ", ".join(f"{k} {v:.2f}" for k, v in parts.items()))
    if not args.no_loop:
        load_before = os.getloadavg()[0]
        loop = inprocess_times(args.cycle, args.seconds, args.repeat)
        results["inprocess_us_per_step"] = loop
        results["inprocess_load"] = [round(load_before, 2), round(os.getloadavg()[0], 2)]
        print(f"in-process closed loop (fuzzy), us per step, min / median, wall and CPU (target 10; load "
              f"{load_before:.2f} -> {os.getloadavg()[0]:.2f}):")
        for name, figure in loop.items():
            print(f"  {name:15s} wall {figure['min']:7.1f} / {figure['median']:7.1f}, "
                  f"CPU {figure['cpu_min']:7.1f} / {figure['cpu_median']:7.1f}")
    if not args.no_compile_times:
        results.update(compile_times())
        print(f"kernel: compile {results['kernel_compile_s']:.2f} CPU s with an empty cache, load "
              f"{results['kernel_cache_load_s']:.3f} CPU s from numba's cache (imports {results['import_s']:.2f} s)")
    if args.out:
        from hhbus_common.files import write_json_atomic

        write_json_atomic(args.out, results)
    return 0


if __name__ == "__main__":
    sys.exit(main())

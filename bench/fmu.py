"""The FMU step cost (issue 28, docs/fmu.md): the plant exported as an FMI 2.0 co-simulation FMU and
stepped through fmpy, against the plant's own step.

    tools/env.sh python bench/fmu.py [--cycle sort1] [--seconds 30] [--repeat 3] [--bundled] [--out FILE.json]

For each plant model (dynamic, quasi_static) the commands of a closed loop (fuzzy driver, fuzzy
strategy) over the first --seconds of --cycle are replayed open loop, --repeat times, into
1. the plant itself (`make_plant(...).step`): `plant_us_per_step`;
2. `FmuPlant` (what `./hhbus run --plant fmu:FILE.fmu` steps: fmpy's FMU2Slave, the inputs set, one
   fmi2DoStep, the outputs read back as a PlantStateSample): `fmu_us_per_step`, and their ratio;
3. fmpy's own master (`fmpy.simulate_fmu` with the commands as its input signal, the whole state as
   output; validation, extraction and instantiation included): `simulate_fmu_us_per_step`;
and it times one FMI call through pythonfmu's bridge (`fmi2GetReal` of one variable) and the
slave's own Python `do_step` (the plant step inside the FMU), which split the FMU's cost: bridge
calls x their cost + the plant. Also the export (pythonfmu build) and FmuPlant's start
(extract + instantiate + initialise). `--bundled`: a fresh Python that has no hhbus of its own runs
the FMU (its bundled sources: numba compiles the dynamic plant's kernels with an empty cache):
seconds to the first step. Wall clock, min and median over the repeats, the load average beside
them (the machine is shared). No test asserts a time.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

DT = 0.01
MODELS = ("dynamic", "quasi_static")


def closed_loop(cycle_name: str, seconds: float, params, model: str):
    """The in-process closed loop on plant `model`: its result and its commands (driver, hst, grade)."""
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_driver.cycle_node import truncate_cycle
    from hhbus_driver.cycles import load_cycle
    from hhbus_plant.dynamic_plant import make_plant

    cycle = truncate_cycle(load_cycle(cycle_name, dt=DT), seconds)
    r = run_closed_loop(cycle, "fuzzy", params, DT, plant=make_plant(params, DT, model))
    return r, [(d, h, ref.road_grade) for d, h, ref in zip(r.driver_commands, r.hst_commands, r.references)]


def per_step(step, commands) -> float:
    t = time.perf_counter()
    for d, h, g in commands:
        step(d, h, g)
    return (time.perf_counter() - t) / len(commands) * 1e6


def stats(values: list[float]) -> dict:
    return {"min": round(min(values), 2), "median": round(statistics.median(values), 2)}


def bench_model(model: str, fmu: Path, params, loop, commands, repeat: int) -> dict:
    import numpy as np
    from fmpy import simulate_fmu

    from hhbus_plant.dynamic_plant import make_plant
    from hhbus_plant.fmu.fmu_plant import FmuPlant, input_signals

    plant_us, fmu_us, sim_us, start_s = [], [], [], []
    for _ in range(repeat):
        plant = make_plant(params, DT, model)
        plant_us.append(per_step(plant.step, commands))
        t = time.perf_counter()
        fp = FmuPlant(fmu, DT)
        start_s.append(time.perf_counter() - t)
        try:
            fmu_us.append(per_step(fp.step, commands))
        finally:
            fp.close()
        signals = input_signals(loop.driver_commands, loop.hst_commands, loop.references, DT)
        t = time.perf_counter()
        simulate_fmu(str(fmu), stop_time=len(signals) * DT, step_size=DT, output_interval=DT, input=signals)  # every output
        sim_us.append((time.perf_counter() - t) / len(signals) * 1e6)
    # the parts: one bridge call, and the slave's own do_step in Python (the plant inside the FMU)
    fp = FmuPlant(fmu, DT)
    try:
        vr = [fp._get["Real"][0][0]]
        n = 2000
        t = time.perf_counter()
        for _ in range(n):
            fp.fmu.getReal(vr)
        call_us = (time.perf_counter() - t) / n * 1e6
        calls = sum(1 for kind in fp._get.values() if kind[0]) + 1 + 1  # the gets, doStep, setReal
    finally:
        fp.close()
    ratio = statistics.median(fmu_us) / statistics.median(plant_us)
    return {"plant_us_per_step": stats(plant_us), "fmu_us_per_step": stats(fmu_us),
            "fmu_over_plant": round(ratio, 1), "simulate_fmu_us_per_step": stats(sim_us),
            "fmi_call_us": round(call_us, 1), "fmi_calls_per_step": calls,
            "fmu_plant_start_s": stats(start_s), "steps": len(commands),
            "np_version": np.__version__}


def bundled_first_step(fmu: Path) -> float:
    """Seconds for a Python without hhbus on its path (the venv's site-packages alone) to build the
    FMU's plant from its bundled sources and step it once (fmpy.simulate_fmu of one step)."""
    code = ("import time; t = time.perf_counter(); from fmpy import simulate_fmu; "
            f"simulate_fmu({str(fmu)!r}, stop_time={DT}, step_size={DT}, output_interval={DT}); "
            "import sys; assert 'resources/python' in sys.modules['hhbus_plant'].__file__; "
            "print(time.perf_counter() - t)")
    import sysconfig
    # -S: none of the venv's .pth files (hhbus.pth, the ROS install's paths): its site-packages alone
    env = {k: os.environ[k] for k in ("PATH", "HOME", "LANG", "TMPDIR") if k in os.environ}
    env["PYTHONPATH"] = sysconfig.get_paths()["purelib"]
    with tempfile.TemporaryDirectory() as cache:
        env["NUMBA_CACHE_DIR"] = cache
        out = subprocess.run([sys.executable, "-S", "-c", code], env=env, capture_output=True, text=True, check=True,
                             cwd=tempfile.gettempdir())
    return float(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cycle", default="sort1")
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--bundled", action="store_true", help="also time a fresh Python on the bundled sources")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)

    from hhbus_plant.fmu.export import export_fmu
    from hhbus_plant.params import load_parameters

    params = load_parameters()
    result = {"cycle": args.cycle, "seconds": args.seconds, "repeat": args.repeat,
              "load_average": os.getloadavg()[0]}
    with tempfile.TemporaryDirectory() as tmp:
        for model in MODELS:
            t = time.perf_counter()
            fmu = export_fmu(Path(tmp) / f"plant_{model}.fmu", model, dt=DT)
            export_s = time.perf_counter() - t
            model_loop, model_commands = closed_loop(args.cycle, args.seconds, params, model)
            r = bench_model(model, fmu, params, model_loop, model_commands, args.repeat)
            r["export_s"] = round(export_s, 2)
            r["fmu_bytes"] = fmu.stat().st_size
            if args.bundled:
                r["bundled_first_step_s"] = round(bundled_first_step(fmu), 1)
            result[model] = r
            p, f = r["plant_us_per_step"], r["fmu_us_per_step"]
            print(f"{model:13s} plant {p['min']:8.1f} us/step (median {p['median']:.1f})  "
                  f"FMU via fmpy {f['min']:8.1f} us/step (median {f['median']:.1f})  ratio x{r['fmu_over_plant']}  "
                  f"fmpy simulate_fmu {r['simulate_fmu_us_per_step']['median']:.1f} us/step  "
                  f"one FMI call {r['fmi_call_us']} us x {r['fmi_calls_per_step']} per step  "
                  f"export {r['export_s']} s" + (f"  bundled first step {r['bundled_first_step_s']} s"
                                                 if args.bundled else ""))
    result["load_average_end"] = os.getloadavg()[0]
    if args.out:
        from hhbus_common.files import write_json_atomic
        write_json_atomic(args.out, result)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

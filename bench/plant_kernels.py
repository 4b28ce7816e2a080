"""The quasi-static, electric and power-split plants' compiled steps against their classes before
(issue 26 part 1b; docs/plant_kernels.md).

    tools/env.sh python bench/plant_kernels.py [--before baed376] [--repeat 5] [--out FILE.json]

For each plant, the closed-loop commands of tests/data/plant_rows_v1.npz's sort1 and bogota_urban
cases (30 s each at 100 Hz: the quasi-static HST's fuzzy, fuzzy+regen and freewheel runs, the
electric bus, the power split and its regeneration) replayed open loop into a fresh plant, --repeat
times; us per step, min and median over the repeats:

- `before_step`: the class's `step` at commit --before (its Python step; the sources exported by
  `git archive` and run in a fresh process, so nothing of this tree is imported);
- `step`: today's `step` (the kernel, then the PlantStateSample of its row);
- `step_row`: the kernel with its Python call, the row alone;
- `replay`: one compiled loop over the command array (`replay`: no Python, no numba dispatch per
  step; what a compiled closed loop calls).

The target beside it is issue 26's: <= 10 us per step for the whole compiled closed loop (driver,
strategy, plant), so the plant's `replay` figure is the plant's share of it. The load average is
printed with the figures (a shared machine). No test asserts a time.
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
TARGET_LOOP_US = 10.0
PLANTS = {   # plant -> the fixture's closed-loop cases it runs
    "quasi_static": ("qs_fuzzy_sort1", "qs_fuzzy_bogota", "qs_regen_sort1", "qs_freewheel_sort1"),
    "electric": ("electric_sort1", "electric_bogota"),
    "power_split": ("power_split_sort1", "power_split_bogota", "power_split_regen_sort1"),
}

_spec = importlib.util.spec_from_file_location("record_plant_rows", ROOT / "tools" / "record_plant_rows.py")
record = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(record)

# run in a fresh process on the exported sources: us per step of `step` for each case, repeated
_BEFORE = r"""
import importlib.util, json, math, sys, time
import numpy as np
spec = importlib.util.spec_from_file_location("r", sys.argv[1]); r = importlib.util.module_from_spec(spec)
spec.loader.exec_module(r)
from hhbus_common.signals import DriverCommandSample, HstCommandSample
from hhbus_plant.params import load_parameters
fixture, repeat = np.load(sys.argv[2]), int(sys.argv[3])
params = load_parameters()
out = {}
for case in sys.argv[4:]:
    commands = fixture[case + "/commands"].astype(float)
    samples = [(DriverCommandSample(k, c[0], c[1], c[0] - c[1]), HstCommandSample(k, c[2], c[3], math.nan, int(c[4]),
                bool(c[5])), c[6]) for k, c in enumerate(commands.tolist())]
    times = []
    for _ in range(repeat):
        plant = r.case_plant(case, params)
        step = plant.step
        t = time.perf_counter()
        for d, h, g in samples:
            step(d, h, g)
        times.append((time.perf_counter() - t) / len(samples) * 1e6)
    out[case] = times
print(json.dumps(out))
"""


def before_times(revision: str, cases, repeat: int) -> dict:
    """us per step of each case's class at `revision` (exported; a fresh process)."""
    with tempfile.TemporaryDirectory(prefix="hhbus_bench_") as tmp:
        archive = subprocess.run(["git", "archive", revision, "ros2_ws/src", "maps"], cwd=ROOT, capture_output=True,
                                 check=True).stdout
        subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
        src = Path(tmp) / "ros2_ws" / "src"
        packages = [str(d) for d in sorted(src.iterdir()) if (d / d.name / "__init__.py").is_file()]
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(packages + [os.environ.get("PYTHONPATH", "")]),
                   HHBUS_MAPS_DIR=str(Path(tmp) / "maps"))
        script = Path(tmp) / "before.py"
        script.write_text(_BEFORE)
        # this tree's recorder (its cases' plants; it recorded the fixture on those classes)
        result = subprocess.run([sys.executable, str(script), str(ROOT / "tools" / "record_plant_rows.py"),
                                 str(record.FIXTURE), str(repeat), *cases], env=env, cwd=tmp, capture_output=True,
                                text=True)
        if result.returncode != 0:
            raise SystemExit(f"bench: the class at {revision} failed:\n{result.stderr[-2000:]}")
        return json.loads(result.stdout)


def today_times(case: str, params, repeat: int) -> dict:
    """us per step of today's plant for one case: step, step_row, replay (each `repeat` times)."""
    from hhbus_common.signals import DriverCommandSample, HstCommandSample

    fixture = np.load(record.FIXTURE)
    commands = fixture[f"{case}/commands"].astype(float)
    samples = [(DriverCommandSample(k, c[0], c[1], c[0] - c[1]), HstCommandSample(k, c[2], c[3], float("nan"),
                int(c[4]), bool(c[5])), c[6]) for k, c in enumerate(commands.tolist())]
    numbers = [(c[0], c[1], c[2], c[3], int(c[4]), c[5] != 0.0, c[6]) for c in commands.tolist()]
    record.case_plant(case, params).replay(commands[:2])   # compiled or loaded before the clock
    out = {"step": [], "step_row": [], "replay": []}
    n = len(commands)
    for _ in range(repeat):
        plant = record.case_plant(case, params)
        step = plant.step
        t = time.perf_counter()
        for d, h, g in samples:
            step(d, h, g)
        out["step"].append((time.perf_counter() - t) / n * 1e6)
        plant = record.case_plant(case, params)
        step_row = plant.step_row
        t = time.perf_counter()
        for a in numbers:
            step_row(*a)
        out["step_row"].append((time.perf_counter() - t) / n * 1e6)
        plant = record.case_plant(case, params)
        t = time.perf_counter()
        plant.replay(commands)
        out["replay"].append((time.perf_counter() - t) / n * 1e6)
    return out


def main(argv=None) -> int:
    from hhbus_plant.params import load_parameters

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--before", default="baed376", help="the commit of the classes before (default baed376)")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--out", help="the figures as JSON")
    args = parser.parse_args(argv)
    params = load_parameters()
    load = os.getloadavg()[0]
    cases = [c for plant_cases in PLANTS.values() for c in plant_cases]
    before = before_times(args.before, cases, args.repeat)
    result = {"before": args.before, "repeat": args.repeat, "target_loop_us": TARGET_LOOP_US, "plants": {}}
    print(f"us per plant step (min / median of {args.repeat}; load {load:.1f}); target: <= {TARGET_LOOP_US:g} us per "
          f"step for the whole compiled closed loop")
    print(f"{'plant':<14}{'before ' + args.before:>18}{'step':>16}{'step_row':>16}{'replay':>16}{'speed-up':>10}")
    for plant, plant_cases in PLANTS.items():
        figures = {"before_step": [], "step": [], "step_row": [], "replay": []}
        for case in plant_cases:
            figures["before_step"] += before[case]
            for name, values in today_times(case, params, args.repeat).items():
                figures[name] += values
        summary = {name: {"min": min(v), "median": statistics.median(v)} for name, v in figures.items()}
        summary["replay_speedup"] = summary["before_step"]["median"] / summary["replay"]["median"]
        result["plants"][plant] = summary
        cell = lambda name: f"{summary[name]['min']:.2f} / {summary[name]['median']:.2f}"  # noqa: E731
        print(f"{plant:<14}{cell('before_step'):>18}{cell('step'):>16}{cell('step_row'):>16}{cell('replay'):>16}"
              f"{summary['replay_speedup']:>9.0f}x")
    result["load_average"] = [load, os.getloadavg()[0]]
    print(f"replay beside the target: " + ", ".join(
        f"{p} {s['replay']['median']:.2f} us ({'within' if s['replay']['median'] <= TARGET_LOOP_US else 'above'} "
        f"{TARGET_LOOP_US:g} us)" for p, s in result["plants"].items()) + f"; load after {os.getloadavg()[0]:.1f}")
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

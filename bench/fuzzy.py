"""Speed of the hhbus fuzzy engine against skfuzzy's ControlSystemSimulation.

Uses maps/driver.fis when it exists, else a driver-like system built here (3 inputs:
acceleration 11 sets, velocity 9 sets, error 5 sets; output pedal 9 sets; the 11x9 rule
table of thesis fig. 7.11 plus error rules). Last line of output: a JSON object with
engine_us (single-input ``evaluate``), engine_general_us (the reference single-input path
``evaluate(x, path="reference")``, which the fast path equals to 1e-12), engine_batch_us, skfuzzy_us
and speedup (= skfuzzy_us / engine_us). Engine timings are the best of ``--repeat`` passes.

The compiled kernels (issue 15), printed beside the issue's budget of 10 us for a whole 10 ms
step (plant, driver, controller and map lookup together):
- ``fuzzy_us_per_evaluation``: per .fis of maps/, CPU us per ``evaluate`` by the kernels one part
  at a time (``path="fast"``, what a system the whole kernel does not cover runs) and by the
  whole-system kernel (``path="compiled"``), and their ratio;
- ``map_lookup_us``: CPU us per scalar ``lookup_nearest_feasible`` of the optimal map, the Python
  path + scipy k-d tree (oracle) and the kernel (``MapLookup`` result; ``lookup_values``: the
  tuple the strategies use), and the ratio;
- ``inprocess_loop`` (``--loop``): CPU us per step of the in-process loop and its parts, with the
  kernels and with their oracles, and whether the two loops' energies are equal bit for bit;
- ``kernel_compile_s`` / ``kernel_cache_load_s``: CPU s of a fresh process building the four
  systems and the map's lookup with an empty numba cache (a temporary NUMBA_CACHE_DIR), then
  again with it;
- ``loops_before_after`` (``--loops-before``): sort1 on the in-process loop (fuzzy, fuzzy_thesis with
  both drivers) and on the compiled loop with COMMIT's hhbus_fuzzy and with this tree's: whether
  every state is equal (a hash of the states) and the final electric energy;
- ``before_after`` (issue 25, ``--before COMMIT``, default 0104229: the engine with fast_path.py):
  CPU us per ``evaluate(x)`` (the call the nodes and the in-process loop make; x a list and an
  array) of the four .fis and of a Gaussian-input system (the kernels in parts; before, the fast
  path), by COMMIT's hhbus_fuzzy (``git archive``) and by this tree's, each in fresh processes
  run alternately (best of two), and the ratio after/before.

    .venv/bin/python bench/fuzzy.py [--fis PATH] [--single N] [--batch N] [--skfuzzy N] [--repeat R]
                                    [--no-compile-times] [--loop [CYCLE]] [--loop-strategy NAME]
                                    [--before COMMIT | --no-before] [--loops-before]
"""
from __future__ import annotations

import argparse
import functools
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for pkg in sorted((ROOT / "ros2_ws" / "src").iterdir()):
    if pkg.is_dir():
        sys.path.insert(0, str(pkg))

from hhbus_fuzzy.engine import FuzzySystem, Rule, Term, Variable, sample_mf  # noqa: E402
from hhbus_fuzzy.fis import read_fis  # noqa: E402

ACC = ["NegVeryHigh", "NegHigh", "NegMed", "NegLow", "NegVeryLow", "Zero",
       "PosVeryLow", "PosLow", "PosMed", "PosHigh", "PosVeryHigh"]
VEL = ["VeryLow", "Low", "LowHigh", "MedLow", "Med", "MedHigh", "HighLow", "High", "VeryHigh"]
ERR = ["NegHigh", "NegLow", "Zero", "PosLow", "PosHigh"]
PEDAL = ["BrakeHigh", "BrakeLow", "BrakeVeryLow", "Zero", "AccVeryLow", "AccLow", "AccMed",
         "AccHigh", "AccVeryHigh"]
# fig. 7.11: rows acceleration, columns velocity (rows given with one entry apply to all)
TABLE = {
    "NegVeryHigh": ["BrakeVeryLow"] * 9, "NegHigh": ["BrakeVeryLow"] * 9,
    "NegMed": ["BrakeVeryLow"] * 9, "NegLow": ["Zero"] * 9, "NegVeryLow": ["Zero"] * 9,
    "Zero": ["Zero", "Zero", "Zero", "AccVeryLow", "AccLow", "AccLow", "AccMed", "AccHigh", "AccVeryHigh"],
    "PosVeryLow": ["AccVeryLow"] * 4 + ["AccLow", "AccMed", "AccHigh", "AccVeryHigh", "AccVeryHigh"],
    "PosLow": ["AccLow"] * 3 + ["AccMed", "AccHigh"] + ["AccVeryHigh"] * 4,
    "PosMed": ["AccMed"] * 3 + ["AccHigh"] + ["AccVeryHigh"] * 5,
    "PosHigh": ["AccHigh"] * 3 + ["AccVeryHigh"] * 6,
    "PosVeryHigh": ["AccVeryHigh"] * 9,
}
ERROR_RULES = {"PosHigh": "BrakeHigh", "PosLow": "BrakeLow", "NegLow": "AccMed", "NegHigh": "AccVeryHigh"}


def _partition(names, lo, hi):
    """Triangles on evenly spaced centres, trapezoid shoulders at both ends."""
    c = np.linspace(lo, hi, len(names))
    s = c[1] - c[0]
    terms = []
    for k, name in enumerate(names):
        if k == 0:
            terms.append(Term(name, "trapmf", (lo, lo, lo + 0.25 * s, c[1])))
        elif k == len(names) - 1:
            terms.append(Term(name, "trapmf", (c[-2], hi - 0.25 * s, hi, hi)))
        else:
            terms.append(Term(name, "trimf", (float(c[k - 1]), float(c[k]), float(c[k + 1]))))
    return tuple(terms)


def driver_like_system() -> FuzzySystem:
    """The bench's stand-in for the driver system (the real one lives in maps/driver.fis)."""
    inputs = [Variable("acceleration", -1.5, 1.5, _partition(ACC, -1.5, 1.5)),
              Variable("velocity", 0.0, 80 / 3.6, _partition(VEL, 0.0, 80 / 3.6)),
              Variable("error", -1.0, 1.0, _partition(ERR, -1.0, 1.0))]
    outputs = [Variable("pedal", -1.0, 1.0, _partition(PEDAL, -1.0, 1.0))]
    rules = []
    for a, row in TABLE.items():
        for v, p in zip(VEL, row):
            rules.append(Rule((ACC.index(a) + 1, VEL.index(v) + 1, 0), (PEDAL.index(p) + 1,)))
    for e, p in ERROR_RULES.items():
        rules.append(Rule((0, 0, ERR.index(e) + 1), (PEDAL.index(p) + 1,)))
    return FuzzySystem("driver_bench", inputs, outputs, rules)


def skfuzzy_simulation(system: FuzzySystem, n_points: int = 201):
    """The same system in skfuzzy.control (antecedent universes of n_points samples)."""
    from skfuzzy import control as ctrl
    ants = []
    for v in system.inputs:
        a = ctrl.Antecedent(np.linspace(v.lo, v.hi, n_points), v.name)
        for t in v.terms:
            a[t.name] = sample_mf(t, a.universe)
        ants.append(a)
    cons = []
    for o, v in enumerate(system.outputs):
        c = ctrl.Consequent(system.output_universe(o), v.name, defuzzify_method=system.defuzz_method)
        for t in v.terms:
            c[t.name] = sample_mf(t, c.universe)
        cons.append(c)
    rules = []
    for k, r in enumerate(system.rules):
        parts = [(~a[v.terms[-i - 1].name] if i < 0 else a[v.terms[i - 1].name])
                 for i, a, v in zip(r.antecedent, ants, system.inputs) if i]
        ante = parts[0]
        for p in parts[1:]:
            ante = (ante & p) if r.connection == "and" else (ante | p)
        rules.append(ctrl.Rule(ante, [c[v.terms[i - 1].name] % r.weight
                                      for i, c, v in zip(r.consequent, cons, system.outputs) if i > 0],
                               label=f"r{k}"))
    return ctrl.ControlSystemSimulation(ctrl.ControlSystem(rules))


STEP_BUDGET_US = 10.0  # issue 15: the whole in-process step (plant, driver, controller, lookup)


def best_us(fn, rows, repeat):
    """CPU us per call of fn(*row): the best of ``repeat`` passes over the rows (after a
    warm-up). CPU time (time.process_time), not wall time: the machine is shared."""
    for row in rows[:200]:
        fn(*row)
    best = np.inf
    for _ in range(repeat):
        t0 = time.process_time()
        for row in rows:
            fn(*row)
        best = min(best, (time.process_time() - t0) / len(rows) * 1e6)
    return best


def kernel_figures(n_calls: int, repeat: int, seed: int) -> dict:
    """fuzzy_us_per_evaluation per maps/*.fis and path, and map_lookup_us."""
    from hhbus_common.data_directory import DataDirectory
    from hhbus_plant.maps import load_map
    from hhbus_plant.params import load_parameters

    rng = np.random.default_rng(seed)
    fuzzy = {}
    for path in sorted((ROOT / "maps").glob("*.fis")):
        system = read_fis(path)
        lo = np.array([v.lo for v in system.inputs])
        hi = np.array([v.hi for v in system.inputs])
        rows = [(list(x),) for x in lo + (hi - lo) * rng.uniform(-0.05, 1.05, (n_calls, len(lo)))]
        fast = best_us(functools.partial(system.evaluate, path="fast"), rows, repeat)
        compiled = (best_us(functools.partial(system.evaluate, path="compiled"), rows, repeat)
                    if system.compiled is not None else float("nan"))
        fuzzy[path.name] = {"fast_us": round(fast, 3), "compiled_us": round(compiled, 3),
                            "ratio": round(fast / compiled, 1)}
    data = DataDirectory.resolve(ROOT / "maps")
    omap = load_map(data.optimal_map, load_parameters(data))
    t = rng.uniform(0.0, 1.05 * omap.torque[-1], n_calls)
    v = rng.uniform(0.0, 1.05 * omap.speed[-1], n_calls)
    rows = list(zip(t.tolist(), v.tolist()))
    oracle = best_us(functools.partial(omap.lookup_nearest_feasible, compiled=False), rows, repeat)
    compiled = best_us(omap.lookup_nearest_feasible, rows, repeat)
    values = best_us(omap.lookup_values, rows, repeat)
    infeasible = float(np.mean([not omap.lookup_values(a, b)[4] for a, b in rows]))
    lookup = {"oracle_us": round(oracle, 3), "compiled_us": round(compiled, 3),
              "lookup_values_us": round(values, 3), "ratio": round(oracle / compiled, 1),
              "infeasible_fraction": round(infeasible, 3)}
    return {"fuzzy_us_per_evaluation": fuzzy, "map_lookup_us": lookup}


def loop_figures(cycle_name: str, strategy_name: str, repeat: int) -> dict:
    """CPU us per step of the in-process closed loop (hhbus_analysis.simulation.run_closed_loop, the
    default plant) and of its parts, with the kernels and with their oracles (the fuzzy kernels
    one part at a time, the Python lookup): the whole loop's wall time, then driver.command and strategy.command over the
    recorded references and states, and plant.step over the recorded commands (best of
    ``repeat`` passes each; the parts do not add up to the loop exactly: the loop also records)."""
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_common.data_directory import DataDirectory
    from hhbus_driver.cycles import load_cycle
    from hhbus_driver.driver import make_driver
    from hhbus_hst_ctrl.strategies import make_strategy
    from hhbus_plant.dynamic_plant import make_plant, plant_model_for
    from hhbus_plant.params import load_parameters

    params = load_parameters(DataDirectory.resolve(ROOT / "maps"))
    dt = 0.01
    cycle = load_cycle(cycle_name, dt=dt)
    figures = {"cycle": cycle_name, "strategy": strategy_name, "steps": len(cycle)}
    energies = {}
    for kernels in (False, True):
        driver, strategy = make_driver(params, dt), make_strategy(strategy_name, params, dt)
        if not kernels:
            driver.system.compiled = None
            if getattr(strategy, "system", None) is not None:
                strategy.system.compiled = None
            if strategy.reference.map is not None:
                strategy.reference.map.use_kernels = False
        loop = np.inf
        for _ in range(repeat):
            driver.reset()
            strategy.reset()
            t0 = time.process_time()
            result = run_closed_loop(cycle, strategy_name, params, dt, driver=driver, strategy=strategy)
            loop = min(loop, (time.process_time() - t0) / len(cycle) * 1e6)
        energies[kernels] = result.states[-1].energy_electric
        pairs = list(zip(result.references, result.states[:-1]))
        commands = list(zip(result.driver_commands, result.hst_commands, result.references))

        def per_step(fn, items, reset):
            best = np.inf
            for _ in range(repeat):
                reset()
                t0 = time.process_time()
                for item in items:
                    fn(*item)
                best = min(best, (time.process_time() - t0) / len(items) * 1e6)
            return best

        plant = make_plant(params, dt, plant_model_for(params, regeneration=strategy.regeneration))
        parts = {"driver": per_step(lambda r, st: driver.command(r, st), pairs, driver.reset),
                 "strategy": per_step(lambda r, st: strategy.command(st), pairs, strategy.reset),
                 "plant": per_step(lambda d, h, r: plant.step(d, h, r.road_grade), commands,
                                   plant.reset)}
        figures["kernels" if kernels else "oracle"] = {
            "loop_us_per_step": round(loop, 2), **{f"{k}_us_per_step": round(v, 2) for k, v in parts.items()},
            "real_time_factor": round(dt * 1e6 / loop, 1)}
    figures["energy_equal"] = bool(energies[True] == energies[False])
    return figures


COMPILE_PROBE = """
import sys, time
t0 = time.process_time()
from hhbus_common.data_directory import DataDirectory
from hhbus_fuzzy.fis import read_fis
from hhbus_plant.maps import load_map
from hhbus_plant.params import load_parameters
t1 = time.process_time()
maps = sys.argv[1]
for name in ("driver", "driver_thesis", "hst_controller", "hst_controller_thesis"):
    read_fis(f"{maps}/{name}.fis")
t2 = time.process_time()
data = DataDirectory.resolve(maps)
omap = load_map(data.optimal_map, load_parameters(data))
t3 = time.process_time()
omap.packed()
t4 = time.process_time()
print((t2 - t1) + (t4 - t3), t1 - t0)
"""


EVALUATION_PROBE = r"""
import json, sys, time
import numpy as np
from hhbus_fuzzy.engine import FuzzySystem
from hhbus_fuzzy.fis import read_fis
maps, n_calls, repeat, seed, gauss = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
systems = {name: read_fis(f"{maps}/{name}") for name in
           ("driver.fis", "driver_thesis.fis", "hst_controller.fis", "hst_controller_thesis.fis")}
systems["gaussian inputs (in parts)"] = FuzzySystem.from_spec(json.loads(gauss))


def best_us(fn, rows):
    for row in rows[:200]:
        fn(row)
    best = np.inf
    for _ in range(repeat):
        t0 = time.process_time()
        for row in rows:
            fn(row)
        best = min(best, (time.process_time() - t0) / len(rows) * 1e6)
    return best


rng = np.random.default_rng(seed)
out = {}
for name, system in systems.items():
    lo = np.array([v.lo for v in system.inputs])
    hi = np.array([v.hi for v in system.inputs])
    X = lo + (hi - lo) * rng.uniform(-0.05, 1.05, (n_calls, len(lo)))
    out[name] = {"list_us": best_us(system.evaluate, [list(map(float, x)) for x in X]),
                 "array_us": best_us(system.evaluate, list(X))}
print(json.dumps(out))
"""

GAUSS_SPEC = {
    "name": "gaussian inputs",
    "inputs": [{"name": n, "range": [0.0, 1.0],
                "terms": {f"g{k}": ["gaussmf", [0.12, k / 4]] for k in range(5)}} for n in ("a", "b")],
    "outputs": [{"name": "y", "range": [0.0, 1.0],
                 "terms": {f"t{k}": ["trimf", [k / 6 - 1 / 6, k / 6, k / 6 + 1 / 6]] for k in range(7)}}],
    "rules": [{"if": {"a": f"g{i}", "b": f"g{j}"}, "then": {"y": f"t{min(6, i + j // 2)}"}}
              for i in range(5) for j in range(5)]}
"""A system the whole-system kernel does not cover (Gaussian inputs): the kernels in parts."""


def _engine_environments(commit: str, tmp: Path) -> dict:
    """{"before": env, "after": env}: COMMIT's hhbus_fuzzy (git archive into ``tmp``) or this tree's
    first on PYTHONPATH, the other packages this tree's, a numba cache of their own."""
    import io
    import os
    import subprocess
    import tarfile

    src = [p for p in sorted((ROOT / "ros2_ws" / "src").iterdir()) if p.is_dir()]
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", commit, "ros2_ws/src/hhbus_fuzzy"],
                             capture_output=True, check=True).stdout
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        tar.extractall(tmp, filter="data")
    old = tmp / "ros2_ws" / "src" / "hhbus_fuzzy"
    paths = {"before": [old] + [p for p in src if p.name != "hhbus_fuzzy"], "after": src}
    return {which: dict(os.environ, PYTHONPATH=os.pathsep.join(map(str, paths[which]))
                        + os.pathsep + os.environ.get("PYTHONPATH", ""),
                        NUMBA_CACHE_DIR=str(tmp / f"cache_{which}"))
            for which in ("before", "after")}


LOOP_PROBE = r"""
import hashlib, json
import hhbus_fuzzy.engine
from hhbus_analysis.compiled_loop import run_compiled
from hhbus_analysis.simulation import run_closed_loop
from hhbus_common.data_directory import DataDirectory
from hhbus_driver.cycles import load_cycle
from hhbus_driver.driver import make_driver
from hhbus_hst_ctrl.strategies import make_strategy
from hhbus_plant.params import load_parameters

params = load_parameters(DataDirectory.resolve(None))
dt = 0.01
cycle = load_cycle("sort1", dt=dt)
out = {"engine": hhbus_fuzzy.engine.__file__}
for strategy, driver in (("fuzzy", "ours"), ("fuzzy_thesis", "ours"), ("fuzzy_thesis", "thesis")):
    r = run_closed_loop(cycle, strategy, params, dt, driver=make_driver(params, dt, variant=driver),
                        strategy=make_strategy(strategy, params, dt))
    out[f"in-process {strategy}, driver {driver}"] = [hashlib.sha256(repr(r.states).encode()).hexdigest()[:16],
                                                      repr(r.states[-1].energy_electric)]
c = run_compiled(cycle, params, dt)
out["compiled loop"] = [hashlib.sha256(c.states.tobytes()).hexdigest()[:16], repr(float(c.series("energy_electric")[-1]))]
print(json.dumps(out))
"""


def loops_before_after(commit: str) -> dict:
    """The whole sort1 cycle on the in-process loop (fuzzy and fuzzy_thesis, both drivers) and on
    the compiled loop, with COMMIT's hhbus_fuzzy and with this tree's: the hash of every state and
    the final electric energy, J (LOOP_PROBE in fresh processes)."""
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        envs = _engine_environments(commit, Path(tmp))
        runs = {which: json.loads(subprocess.run([sys.executable, "-c", LOOP_PROBE], env=env, capture_output=True,
                                                 text=True, check=True).stdout)
                for which, env in envs.items()}
    keys = [k for k in runs["after"] if k != "engine"]
    return {"before": commit, "runs": {k: {"before": runs["before"][k], "after": runs["after"][k],
                                           "equal": runs["before"][k] == runs["after"][k]} for k in keys}}


def before_after(commit: str, n_calls: int, repeat: int, seed: int) -> dict:
    """CPU us per evaluate(x) of COMMIT's hhbus_fuzzy and of this tree's (EVALUATION_PROBE in
    fresh processes, before and after alternately, twice; the best of each)."""
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        envs = _engine_environments(commit, Path(tmp))
        runs: dict[str, list] = {"before": [], "after": []}
        for _ in range(2):
            for which in ("before", "after"):
                done = subprocess.run([sys.executable, "-c", EVALUATION_PROBE, str(ROOT / "maps"),
                                       str(n_calls), str(repeat), str(seed), json.dumps(GAUSS_SPEC)],
                                      env=envs[which], capture_output=True, text=True, check=True)
                runs[which].append(json.loads(done.stdout))
    systems = {}
    for name in runs["after"][0]:
        f = {}
        for which in ("before", "after"):
            for form in ("list", "array"):
                f[f"{which}_{form}_us"] = round(min(r[name][f"{form}_us"] for r in runs[which]), 3)
        for form in ("list", "array"):
            f[f"{form}_ratio"] = round(f[f"after_{form}_us"] / f[f"before_{form}_us"], 3)
        systems[name] = f
    return {"before": commit, "systems": systems}


def compile_times() -> dict:
    """Kernel compile time (empty numba cache) and cache load time of a fresh process (CPU s:
    the machine is shared): the four systems' construction and the map's packing, imports
    excluded."""
    import os
    import subprocess
    import tempfile

    src = os.pathsep.join(str(p) for p in sorted((ROOT / "ros2_ws" / "src").iterdir()) if p.is_dir())
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache,
                   PYTHONPATH=src + os.pathsep + os.environ.get("PYTHONPATH", ""))
        runs = [subprocess.run([sys.executable, "-c", COMPILE_PROBE, str(ROOT / "maps")], env=env,
                               capture_output=True, text=True, check=True).stdout.split()
                for _ in range(2)]
    return {"kernel_compile_s": round(float(runs[0][0]), 2),
            "kernel_cache_load_s": round(float(runs[1][0]), 3),
            "import_s": round(float(runs[1][1]), 2)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fis", type=Path, default=ROOT / "maps" / "driver.fis")
    ap.add_argument("--single", type=int, default=5000, help="single-input calls (>= 2000)")
    ap.add_argument("--batch", type=int, default=10000, help="rows of the batched call")
    ap.add_argument("--skfuzzy", type=int, default=40, help="skfuzzy calls")
    ap.add_argument("--repeat", type=int, default=5, help="timed passes (best one reported)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-compile-times", action="store_true",
                    help="skip the two fresh processes that time the kernels' compilation")
    ap.add_argument("--loop", metavar="CYCLE", nargs="?", const="sort1",
                    help="also time the in-process closed loop on CYCLE (default sort1) and its parts, "
                         "kernels vs oracles (fuzzy strategy; --loop-strategy)")
    ap.add_argument("--loop-strategy", default="fuzzy")
    ap.add_argument("--before", metavar="COMMIT", default="0104229",
                    help="time evaluate() of COMMIT's hhbus_fuzzy against this tree's (default 0104229, "
                         "the engine before issue 25)")
    ap.add_argument("--no-before", action="store_true", help="skip the before/after timing")
    ap.add_argument("--loops-before", action="store_true",
                    help="also run sort1 on the in-process and compiled loops with --before's engine and "
                         "this tree's and compare every state (minutes: the old kernels compile)")
    args = ap.parse_args(argv)
    if args.fis.exists():
        system, origin = read_fis(args.fis), str(args.fis)
    else:
        system, origin = driver_like_system(), "bench/fuzzy.py driver_like_system()"
    print(f"system: {system!r} from {origin}; output resolution {system.resolution}")
    rng = np.random.default_rng(args.seed)
    lo = np.array([v.lo for v in system.inputs])
    hi = np.array([v.hi for v in system.inputs])
    X = lo + (hi - lo) * rng.random((max(args.single, args.batch, args.skfuzzy), len(lo)))

    rows = [list(x) for x in X[:args.single]]

    def per_call(fn):
        """us per call: the best of ``--repeat`` passes over the rows (the machine is shared;
        the best pass is the least disturbed one, as timeit reports)."""
        for x in rows[:200]:                 # warm-up
            fn(x)
        best = np.inf
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            for x in rows:
                fn(x)
            best = min(best, (time.perf_counter() - t0) / len(rows) * 1e6)
        return best

    engine_us = per_call(system.evaluate)
    general_us = per_call(functools.partial(system.evaluate, path="reference"))  # any operators

    system.evaluate_batch(X[:100])
    engine_batch_us = np.inf
    for _ in range(max(1, args.repeat // 2)):
        t0 = time.perf_counter()
        Yb = system.evaluate_batch(X[:args.batch])
        engine_batch_us = min(engine_batch_us, (time.perf_counter() - t0) / args.batch * 1e6)

    sim = skfuzzy_simulation(system)
    names = system.input_names
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        for v, n in zip(X[0], names):       # warm-up
            sim.input[n] = float(v)
        sim.compute()
        ref = []
        t0 = time.perf_counter()
        for x in X[:args.skfuzzy]:
            for v, n in zip(x, names):
                sim.input[n] = float(v)
            sim.compute()
            ref.append([sim.output.get(o, np.nan) for o in system.output_names])
        skfuzzy_us = (time.perf_counter() - t0) / args.skfuzzy * 1e6
    ref = np.array(ref)
    ok = ~np.isnan(ref)
    # skfuzzy interpolates input MFs on its sampled antecedent universe; ours are exact,
    # so agreement here is only approximate (the tests show 1e-9 on shared points)
    dev = float(np.max(np.abs(Yb[:args.skfuzzy][ok] - ref[ok]))) if ok.any() else float("nan")

    print(f"engine, single input : {engine_us:10.2f} us/evaluation (best of {args.repeat} passes "
          f"of {len(rows)} calls; whole-system kernel: {'yes' if system.compiled is not None else 'no'})")
    print(f"engine, general path : {general_us:10.2f} us/evaluation (path='reference', same rows)")
    print(f"engine, batched      : {engine_batch_us:10.2f} us/row (N={args.batch})")
    print(f"skfuzzy simulation   : {skfuzzy_us:10.2f} us/evaluation (mean of {args.skfuzzy} calls)")
    print(f"ratios: skfuzzy/engine = {skfuzzy_us / engine_us:.0f}, "
          f"skfuzzy/batched = {skfuzzy_us / engine_batch_us:.0f}, "
          f"single/batched = {engine_us / engine_batch_us:.1f}, "
          f"general/single = {general_us / engine_us:.1f}")
    print(f"max |engine - skfuzzy| over the skfuzzy inputs: {dev:.3g} "
          f"(skfuzzy fuzzifies by interpolation on a 201-point antecedent universe)")
    kernels = kernel_figures(max(2000, args.single // 2), args.repeat, args.seed)
    print(f"compiled kernels (issue 15; CPU us; budget {STEP_BUDGET_US:g} us for a whole 10 ms step):")
    for name, f in kernels["fuzzy_us_per_evaluation"].items():
        print(f"  {name:26s} in parts  {f['fast_us']:8.2f} us, compiled {f['compiled_us']:6.2f} us "
              f"(x{f['ratio']:.1f}) = {f['compiled_us'] / STEP_BUDGET_US:4.0%} of the step budget")
    m = kernels["map_lookup_us"]
    print(f"  {'map lookup (nearest)':26s} oracle    {m['oracle_us']:8.2f} us, compiled {m['compiled_us']:6.2f} us "
          f"(x{m['ratio']:.1f}; as a tuple {m['lookup_values_us']:.2f} us = "
          f"{m['lookup_values_us'] / STEP_BUDGET_US:.0%} of the budget; "
          f"{m['infeasible_fraction']:.0%} of the queries infeasible)")
    if not args.no_compile_times:
        kernels.update(compile_times())
        print(f"  kernels: compile {kernels['kernel_compile_s']:.2f} CPU s with an empty cache, "
              f"load {kernels['kernel_cache_load_s']:.3f} CPU s from numba's cache "
              f"(imports {kernels['import_s']:.2f} CPU s)")
    if args.loop:
        kernels["inprocess_loop"] = loop_figures(args.loop, args.loop_strategy, max(1, args.repeat // 2))
        f = kernels["inprocess_loop"]
        for path in ("oracle", "kernels"):
            g = f[path]
            print(f"  in-process loop, {f['cycle']} ({f['steps']} steps, {f['strategy']}), {path:7s}: "
                  f"{g['loop_us_per_step']:7.1f} us/step ({g['real_time_factor']:.0f}x real time; budget "
                  f"{STEP_BUDGET_US:g} us): driver {g['driver_us_per_step']:.1f}, strategy "
                  f"{g['strategy_us_per_step']:.1f}, plant {g['plant_us_per_step']:.1f} us/step")
        print(f"  final electric energy of the two loops equal bit for bit: {f['energy_equal']}")
    if not args.no_before:
        kernels["before_after"] = before_after(args.before, max(2000, args.single // 2), args.repeat, args.seed)
        b = kernels["before_after"]
        print(f"evaluate(x), CPU us per call, {b['before']} (before) -> this tree (after):")
        for name, f in b["systems"].items():
            print(f"  {name:34s} list {f['before_list_us']:6.2f} -> {f['after_list_us']:6.2f} "
                  f"(x{f['list_ratio']:.2f}), array {f['before_array_us']:6.2f} -> {f['after_array_us']:6.2f} "
                  f"(x{f['array_ratio']:.2f})")
    if args.loops_before:
        kernels["loops_before_after"] = loops_before_after(args.before)
        print(f"sort1, every state, {args.before}'s engine (before) and this tree's (after):")
        for name, f in kernels["loops_before_after"]["runs"].items():
            print(f"  {name:42s} {'equal' if f['equal'] else 'DIFFER'}: state hash {f['after'][0]}, "
                  f"final electric energy {f['after'][1]} J" + ("" if f["equal"] else f" (before {f['before']})"))
    print(json.dumps({"engine_us": round(engine_us, 3), "engine_general_us": round(general_us, 3),
                      "engine_batch_us": round(engine_batch_us, 3),
                      "skfuzzy_us": round(skfuzzy_us, 1),
                      "speedup": round(skfuzzy_us / engine_us, 1),
                      "step_budget_us": STEP_BUDGET_US, **kernels}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

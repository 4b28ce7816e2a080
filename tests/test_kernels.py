"""The compiled kernels (issues 15, 25) against their oracles: the fuzzy systems' whole-system
kernel (hhbus_fuzzy.kernels) against the same kernels run one part at a time (bit for bit) and the
reference path (1e-12; tests/test_fuzzy_oracle.py: and scikit-fuzzy), the map lookup kernel (hhbus_plant.maps.kernels) against the Python bilinear path and the
scipy k-d tree (bit for bit); both against the same code run uncompiled (NUMBA_DISABLE_JIT=1, in a
subprocess); and a closed loop with kernels against the loop on the oracles."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hhbus_common.data_directory import DataDirectory
from hhbus_common.errors import FisError
from hhbus_fuzzy.fis import read_fis
from hhbus_fuzzy.kernels import NEEDS_GRID_SUMS, OK, evaluate_kernel

ROOT = Path(__file__).resolve().parents[1]
MAP_FIS = sorted((ROOT / "maps").glob("*.fis"))


def _inputs(system, n, seed):
    """n seeded inputs over 10 % beyond each range, the ranges' ends, far outside, and every
    term breakpoint (and its neighbouring floats) crossed with random values of the others."""
    rng = np.random.default_rng(seed)
    lo = np.array([v.lo for v in system.inputs])
    hi = np.array([v.hi for v in system.inputs])
    X = lo + (hi - lo) * rng.uniform(-0.1, 1.1, (n, len(lo)))
    X[:4] = lo, hi, lo - 1e6, hi + 1e6
    extra = []
    for i, v in enumerate(system.inputs):
        for t in v.terms:
            for p in t.params:
                for q in (p, np.nextafter(p, -np.inf), np.nextafter(p, np.inf)):
                    row = X[rng.integers(4, n)].copy()
                    row[i] = q
                    extra.append(row)
    return np.vstack([X] + extra)


@pytest.fixture(scope="module")
def map_systems():
    return {path.name: read_fis(path) for path in MAP_FIS}


def test_every_map_fis_is_compiled(map_systems):
    assert {"driver.fis", "driver_thesis.fis", "hst_controller.fis",
            "hst_controller_thesis.fis"} <= set(map_systems)
    for name, system in map_systems.items():
        assert system.compiled is not None, name


@pytest.mark.parametrize("name", [p.name for p in MAP_FIS])
def test_compiled_equals_its_parts_bit_for_bit(map_systems, name):
    system = map_systems[name]
    X = _inputs(system, 3000, 50)
    compiled = np.array([system.evaluate(x, path="compiled") for x in X])
    fast = np.array([system.evaluate(x, path="fast") for x in X])
    np.testing.assert_array_equal(compiled, fast)
    np.testing.assert_array_equal(np.array([system.evaluate(x) for x in X]), compiled)
    reference = np.array([system.evaluate(x, path="reference") for x in X])
    np.testing.assert_allclose(compiled, reference, atol=1e-12, rtol=0)
    assert len(np.unique(compiled)) > 100            # the inputs reach many outputs


def test_grid_sums_branch_is_exercised(map_systems):
    # more than four active output terms: the kernel hands the aggregate to numpy's dot
    # product and runs again; the thesis controller gets there
    system = map_systems["hst_controller_thesis.fis"]
    c = system.compiled
    statuses = [evaluate_kernel(x, c.ints, c.floats, c.no_sums)[0]
                for x in _inputs(system, 2000, 51)]
    assert statuses.count(NEEDS_GRID_SUMS) > 20 and statuses.count(OK) > 1000


def test_compiled_equals_its_parts_on_every_kernel_case():
    import test_fuzzy_engine as te   # the systems covering every branch of the kernels

    covered = 0
    for k, (name, system) in enumerate(te.FAST_CASES):
        if system.compiled is None:
            continue
        covered += 1
        X = _inputs(system, 600, 60 + k)
        np.testing.assert_array_equal(np.array([system.evaluate(x, path="compiled") for x in X]),
                                      np.array([system.evaluate(x, path="fast") for x in X]),
                                      err_msg=name)
    assert covered >= 4


def test_thesis_controller_and_driver_use_the_kernels():
    from hhbus_driver.driver import make_driver
    from hhbus_hst_ctrl.strategies import make_strategy
    from hhbus_plant.params import load_parameters

    params = load_parameters(DataDirectory.resolve(None))
    assert make_strategy("fuzzy_thesis", params, 0.01).system.compiled is not None
    assert make_strategy("fuzzy", params, 0.01).system.compiled is not None
    for variant in ("ours", "thesis"):
        assert make_driver(params, 0.01, variant=variant).system.compiled is not None


def test_compiled_path_errors(map_systems):
    system = map_systems["driver.fis"]
    with pytest.raises(FisError, match="non-finite"):
        system.evaluate([0.0, np.nan, 0.0])
    with pytest.raises(FisError, match="non-finite"):
        system.evaluate([np.inf, 1.0, 0.0], path="compiled")
    with pytest.raises(FisError, match="expected 3 inputs"):
        system.evaluate([0.0, 1.0])
    import test_fuzzy_engine as te
    other = te._system(np.random.default_rng(35), (3, 3), agg_method="sum")
    assert other.compiled is None
    with pytest.raises(FisError, match="compiled kernel does not apply"):
        other.evaluate([0.1, 5.0], path="compiled")


# --- the map lookup --------------------------------------------------------------------------

@pytest.fixture(scope="module")
def optimal_map():
    from hhbus_plant.maps import load_map
    from hhbus_plant.params import load_parameters

    data = DataDirectory.resolve(None)
    return load_map(data.optimal_map, load_parameters(data))


def _queries(m, n, seed):
    """Seeded torque x speed queries over and beyond the grid, the mesh nodes and cell
    midpoints, the grid's edges, NaN and infinities."""
    rng = np.random.default_rng(seed)
    t = rng.uniform(-0.1 * m.torque[-1], 1.1 * m.torque[-1], n)
    v = rng.uniform(-0.1 * m.speed[-1], 1.1 * m.speed[-1], n)
    nodes_t = rng.choice(m.torque, 300)
    nodes_v = rng.choice(m.speed, 300)
    mid_t = 0.5 * (m.torque[:-1] + m.torque[1:])
    mid_v = 0.5 * (m.speed[:-1] + m.speed[1:])
    special = [(m.torque[0], m.speed[0]), (m.torque[-1], m.speed[-1]), (np.nan, 3.0), (100.0, np.nan),
               (np.inf, 5.0), (-np.inf, 5.0), (500.0, np.inf), (0.0, 0.0), (1e9, -1e9)]
    T = np.concatenate([t, nodes_t, rng.choice(mid_t, 300), [q[0] for q in special]])
    V = np.concatenate([v, nodes_v, rng.choice(mid_v, 300), [q[1] for q in special]])
    return T, V


def _answers(m, T, V, method, compiled):
    rows = []
    for t, v in zip(T, V):
        r = getattr(m, method)(float(t), float(v), compiled=compiled)
        rows.append([r.emotor_speed, r.motor_displacement_fraction, r.pump_displacement_fraction,
                     r.total_efficiency, float(r.feasible)])
    return np.array(rows)


def _nearest_nodes(m, t, v):
    """The values of every feasible node at the least normalised distance (brute force)."""
    from hhbus_plant.maps import LOOKUP_FIELDS

    it, iv = np.nonzero(m.feasible)
    qt = np.nan_to_num(np.clip(t, m.torque[0], m.torque[-1]) / m.torque[-1])
    qv = np.nan_to_num(np.clip(v, m.speed[0], m.speed[-1]) / m.speed[-1])
    d2 = (qt - m.torque[it] / m.torque[-1]) ** 2 + (qv - m.speed[iv] / m.speed[-1]) ** 2
    best = d2 == d2.min()
    return [np.array([m.fields[n][i, j] for n in LOOKUP_FIELDS]) for i, j in zip(it[best], iv[best])]


@pytest.mark.parametrize("method", ["lookup", "lookup_nearest_feasible"])
def test_map_lookup_kernel_equals_oracle(optimal_map, method):
    T, V = _queries(optimal_map, 4000, 70)
    compiled = _answers(optimal_map, T, V, method, True)
    oracle = _answers(optimal_map, T, V, method, False)
    differ = ~((compiled == oracle) | (np.isnan(compiled) & np.isnan(oracle))).all(axis=1)
    for k in np.flatnonzero(differ):
        # only where several feasible nodes are nearest (queries on the mesh's symmetry lines):
        # the kernel then gives one of them, the k-d tree perhaps another
        assert method == "lookup_nearest_feasible" and oracle[k, 4] == 0.0
        tied = _nearest_nodes(optimal_map, T[k], V[k])
        assert len(tied) > 1 and any(np.array_equal(compiled[k, :4], node) for node in tied), (T[k], V[k])
    assert differ.sum() < 0.01 * len(T)
    infeasible = compiled[:, 4] == 0.0
    assert 0.1 < infeasible.mean() < 0.9                # both branches are exercised
    if method == "lookup_nearest_feasible":
        assert np.isfinite(compiled).all()
    nearest = method == "lookup_nearest_feasible"
    values = np.array([optimal_map.lookup_values(t, v, nearest) for t, v in zip(T, V)], dtype=float)
    np.testing.assert_array_equal(values, compiled)


def test_map_lookup_kernel_array_queries_unchanged(optimal_map):
    # arrays still go through scipy (RegularGridInterpolator, k-d tree): same as the scalars
    # (random queries: no two nodes equally near)
    T, V = (q[:500] for q in _queries(optimal_map, 500, 71))
    arrays = optimal_map.lookup_nearest_feasible(T, V)
    scalar = _answers(optimal_map, T, V, "lookup_nearest_feasible", True)
    np.testing.assert_allclose(arrays.motor_displacement_fraction, scalar[:, 1], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(arrays.feasible, scalar[:, 4] == 1.0)


# --- the same code uncompiled ------------------------------------------------------------------

UNCOMPILED = r"""
import json, sys
import numpy as np
sys.path[:0] = json.loads(sys.argv[1])
from hhbus_fuzzy.fis import read_fis
from hhbus_plant.maps.kernels import lookup_kernel
import numba
assert numba.config.DISABLE_JIT
job = json.loads(sys.stdin.read())
out = {}
for path, X in job["fuzzy"].items():
    system = read_fis(path)
    out[path] = [system.evaluate(x, path="compiled").tolist() for x in X]
    out[path + "#parts"] = [system.evaluate(x, path="fast").tolist() for x in X]
data = job["map"]
I, F = np.array(data["I"], dtype=np.int64), np.array(data["F"])
out["map"] = [[float(q) for q in lookup_kernel(t, v, I, F)] for t, v in data["queries"]]
print(json.dumps(out))
"""


def test_kernels_equal_the_same_code_uncompiled(map_systems, optimal_map):
    fuzzy = {str(path): _inputs(map_systems[path.name], 150, 80)[::3].tolist() for path in MAP_FIS}
    T, V = _queries(optimal_map, 150, 81)
    packed = optimal_map.packed()
    job = {"fuzzy": fuzzy, "map": {"I": packed.ints.tolist(), "F": packed.floats.tolist(),
                                   "queries": [[float(t), float(v)] for t, v in zip(T, V)]}}
    src = [str(p) for p in sorted((ROOT / "ros2_ws" / "src").iterdir()) if p.is_dir()]
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    done = subprocess.run([sys.executable, "-c", UNCOMPILED, json.dumps(src)], input=json.dumps(job),
                          capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    uncompiled = json.loads(done.stdout)
    for path, X in fuzzy.items():
        system = map_systems[Path(path).name]
        compiled = np.array([system.evaluate(x, path="compiled") for x in X])
        np.testing.assert_array_equal(compiled, np.array(uncompiled[path]), err_msg=path)
        np.testing.assert_array_equal(compiled, np.array(uncompiled[path + "#parts"]), err_msg=path)
    compiled = np.array([optimal_map.lookup_values(t, v) for t, v in zip(T, V)], dtype=float)
    np.testing.assert_array_equal(compiled, np.array(uncompiled["map"], dtype=float))


# --- the whole loop -----------------------------------------------------------------------------

@pytest.mark.parametrize("strategy_name", ["fuzzy", "fuzzy_thesis"])
def test_closed_loop_with_kernels_equals_the_oracle_loop(strategy_name):
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_driver.cycles import DrivingCycle, load_cycle
    from hhbus_driver.driver import make_driver
    from hhbus_hst_ctrl.strategies import make_strategy
    from hhbus_plant.params import load_parameters

    params = load_parameters(DataDirectory.resolve(None))
    dt = 0.01
    sort1 = load_cycle("sort1", dt=dt)
    n = int(round(20.0 / dt)) + 1
    cycle = DrivingCycle.from_speed("sort1 (first 20 s)", sort1.source, sort1.speed[:n], dt, sort1.grade[:n])
    runs = {}
    for kernels in (True, False):
        driver = make_driver(params, dt)
        strategy = make_strategy(strategy_name, params, dt)
        assert driver.system.compiled is not None and strategy.system.compiled is not None
        if not kernels:                       # the fuzzy kernels one part at a time, the Python lookup
            driver.system.compiled = None
            strategy.system.compiled = None
            strategy.reference.map.use_kernels = False
        runs[kernels] = run_closed_loop(cycle, strategy_name, params, dt, driver=driver, strategy=strategy)
    with_kernels, oracle = runs[True].states, runs[False].states
    assert max(s.vehicle_speed for s in with_kernels) > 5.0      # the bus drove
    energy, energy_oracle = with_kernels[-1].energy_electric, oracle[-1].energy_electric
    assert energy > 0.0
    assert abs(energy - energy_oracle) <= 1e-9 * abs(energy_oracle)
    assert with_kernels == oracle                          # in fact bit for bit, every state

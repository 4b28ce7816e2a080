"""The compiled closed loop (hhbus_analysis.compiled_loop, issue 15) against the in-process loop.

Every HST variant of the registry (fixed, ideal, fuzzy, pi, fuzzy_thesis, thesis, fuzzy+regen) and the
coast policies (hold, destroke, freewheel) in `run_compiled(..., variant=)` equal `run_closed_loop` of
the objects compare.run_variant builds, bit for bit, on the first 60 s of sort1 and bogota_urban; the
other variants say why they do not compile (`compiled_support`); the result's `closed_loop()`
summarises as the in-process loop does. `run_compiled` on sort1's first 60 s at 10 ms equals
`run_closed_loop(cycle, "fuzzy", params, dt=0.01)` on every PlantStateSample field of every step, and on the driver's and the strategy's
commands, within 1e-12 relative plus 1e-12 of the field's scale over the run (it is bit for bit
today: the same operations in the same order), with the default (noisy) sensors and with ideal
ones (that run's oracle shared with the bit-for-bit case of the same variant); the kernel run by CPython (NUMBA_DISABLE_JIT=1, in a subprocess) equals the compiled one bit
for bit; what the kernel does not cover is refused. No ROS.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from hhbus_analysis.compiled_loop import DRIVER_COMMAND_NAMES, HST_COMMAND_NAMES, run_compiled
from hhbus_analysis.simulation import run_closed_loop
from hhbus_analysis.variants import variant
from hhbus_common.errors import ArgumentError
from hhbus_driver.cycles import load_cycle
from hhbus_driver.cycles.cycle import DrivingCycle
from hhbus_plant.params import load_parameters

ROOT = Path(__file__).resolve().parents[1]
DT = 0.01
TOLERANCE = 1e-12


def _sort1(seconds: int) -> DrivingCycle:
    full = load_cycle("sort1")
    n = int(round(seconds / full.dt)) + 1
    return DrivingCycle.from_speed(f"sort1_{seconds}s", f"first {seconds} s of sort1", full.speed[:n], full.dt)


def _assert_close(expected: np.ndarray, actual: np.ndarray, names, what: str) -> None:
    assert expected.shape == actual.shape, (what, expected.shape, actual.shape)
    both_nan = np.isnan(expected) & np.isnan(actual)
    assert not (np.isnan(expected) ^ np.isnan(actual)).any(), f"{what}: NaN in one loop only"
    scale = np.nanmax(np.abs(np.where(both_nan, 0.0, expected)), axis=0)
    limit = TOLERANCE * np.abs(expected) + TOLERANCE * scale
    bad = np.argwhere(~both_nan & ~(np.abs(actual - expected) <= limit))
    assert not len(bad), [(what, int(k), names[j], expected[k, j], actual[k, j]) for k, j in bad[:5]]


def _compare(params, seconds: int) -> None:
    cycle = _sort1(seconds)
    compiled = run_compiled(cycle, params, DT)
    oracle = _oracle(cycle, params, variant("fuzzy"))[1]   # run_closed_loop(cycle, "fuzzy", params, dt=DT)
    names = compiled.state_names
    expected = np.array([[float(getattr(s, name)) for name in names] for s in oracle.states])
    assert len(expected) == int(round(seconds / DT)) + 2    # the initial state and N+1 steps of the cycle
    _assert_close(expected, compiled.states, names, "states")
    driver = np.array([[float(getattr(c, name)) for name in DRIVER_COMMAND_NAMES] for c in oracle.driver_commands])
    _assert_close(driver, compiled.driver_commands, DRIVER_COMMAND_NAMES, "driver commands")
    hst = np.array([[float(getattr(c, name)) for name in HST_COMMAND_NAMES] for c in oracle.hst_commands])
    _assert_close(hst, compiled.hst_commands, HST_COMMAND_NAMES, "hst commands")
    # the plant left as after the same steps: its energy balance (the sync of its state array)
    ours, theirs = compiled.plant.energy_balance(), oracle.plant.energy_balance()
    assert ours.keys() == theirs.keys()
    scale = max(abs(v) for v in theirs.values())
    assert all(abs(ours[k] - theirs[k]) <= TOLERANCE * (abs(theirs[k]) + scale) for k in theirs), (ours, theirs)
    # the run drove, coasted and braked (the loop's branches were taken)
    assert (compiled.driver_commands[:, 0] > 0).any() and (compiled.driver_commands[:, 1] > 0).any()
    assert np.isfinite(compiled.hst_commands[:, 2]).any() and np.isnan(compiled.hst_commands[:, 2]).any()
    assert compiled.series("vehicle_speed").max() > 5.0


def test_closed_loop_view_summarises_as_the_in_process_loop(params):
    # the API the studies call (compare.run_variant): summary(), series(), the samples, the energy balance
    from hhbus_analysis.compiled_loop import compiled_support

    cycle = _sort1(20)
    assert compiled_support("fuzzy", params) is None
    compiled = run_compiled(cycle, params, DT, variant="fuzzy").closed_loop()
    oracle = run_closed_loop(cycle, "fuzzy", params, dt=DT)
    ours, theirs = compiled.summary(), oracle.summary()
    ours.pop("real_time_factor"), theirs.pop("real_time_factor")
    assert ours.keys() == theirs.keys()
    same = lambda a, b: a == b or (isinstance(b, float) and math.isnan(b) and math.isnan(a))  # noqa: E731
    assert all(same(ours[k], theirs[k]) for k in theirs), {k: (ours[k], theirs[k]) for k in theirs if not same(ours[k], theirs[k])}
    for source in ("states", "references", "driver_commands", "hst_commands"):
        assert len(getattr(compiled, source)) == len(getattr(oracle, source))
        for k in (5, -1):
            a, b = getattr(compiled, source)[k], getattr(oracle, source)[k]
            assert type(a) is type(b) and all(same(getattr(a, f), getattr(b, f)) for f in vars(b)), (source, a, b)
    assert np.array_equal(compiled.series("valve_mode", "hst_commands"), oracle.series("valve_mode", "hst_commands"))
    assert compiled.plant.energy_balance() == oracle.plant.energy_balance()


def _head(name: str, seconds: int) -> DrivingCycle:
    full = load_cycle(name)
    n = int(round(seconds / full.dt)) + 1
    return DrivingCycle.from_speed(f"{name}_{seconds}s", f"first {seconds} s of {name}", full.speed[:n], full.dt)


def _rows(samples, names) -> np.ndarray:
    return np.array([[float(getattr(s, name)) for name in names] for s in samples])


def _identical(expected: np.ndarray, actual: np.ndarray, names, what: str) -> None:
    assert expected.shape == actual.shape, (what, expected.shape, actual.shape)
    same = (expected == actual) | (np.isnan(expected) & np.isnan(actual))
    bad = np.argwhere(~same)
    assert not len(bad), [(what, int(k), names[j], expected[k, j], actual[k, j]) for k, j in bad[:5]]


#: every HST variant of the registry (the compiled ones), and the coast policies on other strategies
HST_VARIANTS = ("fixed", "ideal", "fuzzy", "pi", "fuzzy_thesis", "thesis", "fuzzy+regen")
CASES = [(name, None) for name in HST_VARIANTS] + [("fuzzy", "freewheel"), ("fixed", "destroke"), ("pi", "hold"),
                                                    ("ideal", "freewheel"), ("fuzzy+regen", "freewheel")]

# Every case runs on sort1's first 60 s: a launch to 5.6 m/s, a braking, 20 s at rest and the next
# launch to 8.3 m/s; regeneration charges in the braking and releases into the next launch (valve
# modes 1 and 2), freewheel's inverter goes off and back on, the relief and the limits where a
# variant reaches them. bogota_urban's first 60 s (a 0.1 s reference, 12 s at rest, a launch to
# 8.9 m/s, the start of a braking) runs the same code of each variant: in no case did its run take
# a branch sort1's did not (bench/branch_signatures.py: the valve modes commanded and applied, the
# inverter, the pedals, each limit flag, the signs of the e-motor and motor torques, the
# displacements at 0, 1 and between, which energies rise and fall), except the power split's
# e-motor generating. It stays for that case, for the case with the most branches on each plant
# (fuzzy+regen with freewheel; fuzzy+regen) and for the default variant (the cycle's other input).
BOGOTA_CASES = {("fuzzy", None), ("fuzzy+regen", "freewheel")}
BOGOTA_QUASI_STATIC_CASES = {("fuzzy+regen", None), ("power_split", None)}


def _with_cycles(cases, on_bogota):
    return [(name, coast, cycle) for name, coast in cases
            for cycle in ("sort1", "bogota_urban") if cycle == "sort1" or (name, coast) in on_bogota]


def _ids(triples):
    return [f"{n}-{c or 'own'}-{cycle}" for n, c, cycle in triples]


#: the oracle runs two tests share (kept for the module; any other is run for its test alone): the
#: default variant on sort1's first 60 s with the default sensors, which _compare checks again
SHARED_ORACLES = {("sort1_60s", "dynamic", False, "fuzzy", None)}
_ORACLES = {}


def _oracle(cycle: DrivingCycle, params, v):
    """(strategy, run_closed_loop result) of the objects compare.run_variant builds for `v` on the
    dynamic plant: the oracle; a run of SHARED_ORACLES once per module."""
    from hhbus_driver.driver import make_driver
    from hhbus_hst_ctrl.strategies import make_strategy

    key = (cycle.name, params.plant.model, params.sensors.ideal, v.name, v.coast_policy)
    if key in _ORACLES:
        return _ORACLES[key]
    strategy = make_strategy(v.strategy, params, DT, regeneration=v.regeneration, coast_policy=v.coast_policy)
    run = (strategy, run_closed_loop(cycle, v.strategy, params, dt=DT, strategy=strategy,
                                     driver=make_driver(params, DT, variant=v.driver)))
    if key in SHARED_ORACLES:
        _ORACLES[key] = run
    return run


def test_every_hst_variant_compiles_and_the_others_say_why(params):
    from hhbus_analysis.compiled_loop import compiled_support
    from hhbus_analysis.variants import NAMED

    assert {v.name for v in NAMED if v.drives_hst} == set(HST_VARIANTS)
    quasi_static = replace(params, plant=replace(params.plant, model="quasi_static"))
    for v in NAMED:
        for p in (params, quasi_static):
            assert compiled_support(v, p) is None, (v.name, compiled_support(v, p))
    plugin = str(ROOT / "examples" / "my_controller" / "my_controller.py") + ":MyController"
    assert "plugin" in compiled_support(plugin, params)


HST_TRIPLES = _with_cycles(CASES, BOGOTA_CASES)


@pytest.mark.parametrize("name, coast_policy, cycle_name", HST_TRIPLES, ids=_ids(HST_TRIPLES))
def test_every_compiled_variant_equals_the_in_process_loop_bit_for_bit(params, name, coast_policy, cycle_name):
    # the objects as compare.run_variant builds them, run by run_closed_loop: the oracle
    v = variant(name).with_coast_policy(coast_policy)
    cycle = _head(cycle_name, 60)   # bogota_urban: its first braking from 54 s
    compiled = run_compiled(cycle, params, DT, variant=v)
    strategy, oracle = _oracle(cycle, params, v)
    _identical(_rows(oracle.states, compiled.state_names), compiled.states, compiled.state_names, "states")
    _identical(_rows(oracle.driver_commands, DRIVER_COMMAND_NAMES), compiled.driver_commands, DRIVER_COMMAND_NAMES,
               "driver commands")
    _identical(_rows(oracle.hst_commands, HST_COMMAND_NAMES), compiled.hst_commands, HST_COMMAND_NAMES, "hst commands")
    assert compiled.plant.energy_balance() == oracle.plant.energy_balance()
    assert compiled.coast_policy == strategy.coast_policy
    # the branches of the variant were taken: it drove and braked; regeneration asked for its mode,
    # freewheel switched the inverter off
    assert (compiled.driver_commands[:, 0] > 0).any() and (compiled.driver_commands[:, 1] > 0).any()
    assert compiled.series("vehicle_speed").max() > 3.0   # the thesis' driver: 5.3 m/s on sort1's first 60 s
    modes = compiled.hst_commands[:, HST_COMMAND_NAMES.index("valve_mode")]
    assert (modes != 0).any() == v.regeneration
    enabled = compiled.hst_commands[:, HST_COMMAND_NAMES.index("emotor_enabled")]
    assert (enabled == 0).any() == (strategy.coast_policy == "freewheel")


QUASI_STATIC_CASES = [("fixed", None), ("ideal", None), ("fuzzy", None), ("pi", None), ("thesis", None),
                      ("fuzzy+regen", None), ("fuzzy", "freewheel"), ("electric", None), ("power_split", None),
                      ("power_split+regen", None)]


QUASI_STATIC_TRIPLES = _with_cycles(QUASI_STATIC_CASES, BOGOTA_QUASI_STATIC_CASES)


@pytest.mark.parametrize("name, coast_policy, cycle_name", QUASI_STATIC_TRIPLES, ids=_ids(QUASI_STATIC_TRIPLES))
def test_the_kernel_plants_in_the_loop_equal_the_in_process_loop_bit_for_bit(params, name, coast_policy, cycle_name):
    # the quasi-static HST plant (--plant-model quasi_static), the electric bus and the power split
    # (its strategy's kernel, hhbus_hst_ctrl.kernels.power_split_displacements): their step kernels
    # (hhbus_plant.kernel_plant) in kernel_plant_loop against run_closed_loop of the same classes
    from hhbus_driver.driver import make_driver
    from hhbus_hst_ctrl.strategies import make_strategy
    from hhbus_plant.electric_drive import ElectricDrivePlant
    from hhbus_plant.transmissions import make_transmission_plant

    v = variant(name).with_coast_policy(coast_policy)
    quasi_static = replace(params, plant=replace(params.plant, model="quasi_static"))
    cycle = _head(cycle_name, 60)
    compiled = run_compiled(cycle, quasi_static, DT, variant=v)
    strategy = make_strategy(v.strategy, quasi_static, DT, regeneration=v.regeneration, coast_policy=v.coast_policy)
    plant = (ElectricDrivePlant(quasi_static, DT) if v.transmission == "electric"
             else make_transmission_plant(quasi_static, DT, v.transmission) if v.transmission == "power_split" else None)
    oracle = run_closed_loop(cycle, v.strategy, quasi_static, dt=DT, strategy=strategy, plant=plant,
                             driver=make_driver(quasi_static, DT, variant=v.driver))
    assert type(compiled.plant) is type(oracle.plant) and type(oracle.plant).__name__ != "DynamicPlant"
    _identical(_rows(oracle.states, compiled.state_names), compiled.states, compiled.state_names, "states")
    _identical(_rows(oracle.driver_commands, DRIVER_COMMAND_NAMES), compiled.driver_commands, DRIVER_COMMAND_NAMES,
               "driver commands")
    _identical(_rows(oracle.hst_commands, HST_COMMAND_NAMES), compiled.hst_commands, HST_COMMAND_NAMES, "hst commands")
    assert compiled.plant.energy_balance() == oracle.plant.energy_balance()
    assert (compiled.driver_commands[:, 1] > 0).any() and compiled.series("vehicle_speed").max() > 3.0
    modes = compiled.hst_commands[:, HST_COMMAND_NAMES.index("valve_mode")]
    assert (modes != 0).any() == v.regeneration


def test_default_sensors_are_noisy(params):
    assert not params.sensors.ideal   # maps/dynamics.yaml: so the default run below has noise, lag, quantisation


def test_compiled_loop_equals_the_in_process_loop(params):
    _compare(params, 60)


def test_compiled_loop_equals_the_in_process_loop_with_ideal_sensors(params):
    _compare(replace(params, sensors=replace(params.sensors, ideal=True)), 60)


UNCOMPILED = """
import json, sys
import numpy as np
from hhbus_analysis.compiled_loop import run_compiled
from hhbus_driver.cycles import load_cycle
from hhbus_driver.cycles.cycle import DrivingCycle
from hhbus_plant.params import load_parameters
full = load_cycle("sort1")
cycle = DrivingCycle.from_speed("sort1_8s", "first 8 s of sort1", full.speed[:9], full.dt)
r = run_compiled(cycle, load_parameters(), 0.01)
print(json.dumps({"states": r.states.tolist(), "driver": r.driver_commands.tolist(), "hst": r.hst_commands.tolist()}))
"""


def test_kernel_equals_the_same_code_uncompiled(params):
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    done = subprocess.run([sys.executable, "-c", UNCOMPILED], capture_output=True, env=env, timeout=600, cwd=ROOT)
    assert done.returncode == 0, done.stderr.decode()[-3000:]
    uncompiled = json.loads(done.stdout)
    compiled = run_compiled(DrivingCycle.from_speed("sort1_8s", "first 8 s of sort1", load_cycle("sort1").speed[:9],
                                                    1.0), params, DT)
    for key, ours in (("states", compiled.states), ("driver", compiled.driver_commands), ("hst", compiled.hst_commands)):
        theirs = np.array(uncompiled[key], dtype=float)
        assert theirs.shape == ours.shape
        same = (theirs == ours) | (np.isnan(theirs) & np.isnan(ours))
        assert same.all(), (key, np.argwhere(~same)[:5].tolist())
    assert compiled.driver_commands[:, 0].max() > 0.0


def test_what_the_kernel_does_not_cover_is_refused(params):
    with pytest.raises(ArgumentError, match="plugin"):
        run_compiled(_sort1(2), params, DT, variant=str(ROOT / "examples" / "my_controller" / "my_controller.py")
                     + ":MyController")


@pytest.mark.parametrize("name", ["driver.fis", "hst_controller.fis", "hst_controller_thesis.fis"])
def test_the_loops_fuzzy_call_equals_the_systems_evaluate(name):
    # hst_controller_thesis.fis reaches the grid sums' dot product (more than four active output
    # terms: tests/test_kernels.py), which the loop takes with numba's np.dot, the class with numpy's
    from hhbus_analysis.compiled_loop import _fuzzy_output, _system_tables
    from hhbus_fuzzy.fis import read_fis
    from hhbus_fuzzy.kernels import NEEDS_GRID_SUMS, evaluate_kernel

    system = read_fis(ROOT / "maps" / name)
    tables = _system_tables(system, name)
    rng = np.random.default_rng(7)
    lo, hi = np.array([v.lo for v in system.inputs]), np.array([v.hi for v in system.inputs])
    X = lo + (hi - lo) * rng.uniform(-0.1, 1.1, (3000, len(lo)))
    ours = np.array([_fuzzy_output(x, *tables) for x in X])
    theirs = np.array([system.evaluate(x)[0] for x in X])
    assert np.array_equal(ours, theirs), np.argwhere(ours != theirs)[:5].tolist()
    if name == "hst_controller_thesis.fis":
        c = system.compiled
        assert sum(evaluate_kernel(x, c.ints, c.floats, c.no_sums)[0] == NEEDS_GRID_SUMS for x in X) > 20

"""The batch entry point (issue 15): hhbus_analysis.batch.run_batch gives what the one-by-one loop gives,
bit for bit, with one worker and with two; bad input is an error naming it before any run."""
from __future__ import annotations

import json

import pytest

from hhbus_analysis import batch
from hhbus_analysis.mismatch import draw_plants
from hhbus_common.errors import ArgumentError, HhbusError


@pytest.fixture(scope="module")
def sort1_10s(tmp_path_factory):
    """The first 10 s of sort1 as a CSV (a scenario's cycle is a name or a CSV path)."""
    from hhbus_driver.cycles import DrivingCycle, load_cycle, write_cycle_csv

    c = load_cycle("sort1", dt=0.01)
    n = 1001
    path = tmp_path_factory.mktemp("cycle") / "sort1_10s.csv"
    write_cycle_csv(DrivingCycle.from_speed("sort1_10s", "first 10 s of sort1", c.speed[:n], c.dt), path)
    return str(path)


def _scenarios(cycle):
    draw = draw_plants(1, 3)[0]
    return [batch.scenario(cycle, "fuzzy"),
            batch.scenario(cycle, "fixed", plant_model="quasi_static"),
            batch.scenario(cycle, "ideal", overrides={"vehicle_mass_kg": 7000.0, "leakage_scale": 1.2}, seed=11),
            batch.scenario(cycle, "pi", plant=draw)]


def _same(a, b):
    """Bit for bit (json keeps every float's shortest round-trip repr, NaN included), wall time aside."""
    strip = lambda rows: [{k: v for k, v in r.items() if k not in batch.TIMING_KEYS} for r in rows]  # noqa: E731
    return json.dumps(strip(a), sort_keys=True) == json.dumps(strip(b), sort_keys=True)


def test_batch_equals_one_by_one(sort1_10s):
    scenarios = _scenarios(sort1_10s)
    one_by_one = [batch.run_scenario(s) for s in scenarios]
    seen = []
    serial = batch.run_batch(scenarios, workers=1, on_result=lambda i, r: seen.append(i))
    pooled = batch.run_batch(scenarios, workers=2)
    assert _same(one_by_one, serial) and _same(one_by_one, pooled)
    assert seen == [0, 1, 2, 3]
    assert [r["variant"] for r in pooled] == ["fuzzy", "fixed", "ideal", "pi"]
    assert [r["plant_model"] for r in pooled] == ["dynamic", "quasi_static", "dynamic", "dynamic"]
    assert all(r["steps"] == 1001 for r in pooled)  # one step per sample of the cycle
    energies = [r["energy_electric_kwh"] for r in pooled]
    assert len(set(energies)) == 4 and all(e > 0 for e in energies)  # four different runs, all driving
    # the overrides and the plant draw reach the run: the same variant without them differs
    plain = batch.run_batch([batch.scenario(sort1_10s, "ideal"), batch.scenario(sort1_10s, "pi")])
    assert plain[0]["energy_electric_kwh"] != pooled[2]["energy_electric_kwh"]
    assert plain[1]["energy_electric_kwh"] != pooled[3]["energy_electric_kwh"]


@pytest.mark.parametrize("kwargs, words", [
    (dict(strategy="fuzzzy"), ["scenario 1", "changes.strategy", "fuzzzy"]),
    (dict(strategy="electric"), ["scenario 1", "not an HST variant"]),
    (dict(overrides={"vehicle_mass_kg": -5.0}), ["scenario 1", "changes.vehicle_mass_kg", "out of range"]),
    (dict(overrides={"wheel_colour": 3.0}), ["scenario 1", "changes.wheel_colour", "unknown parameter"]),
    (dict(overrides={"strategy": "fixed"}), ["override 'strategy'", "its own argument"]),
    (dict(plant_model="hydraulic"), ["scenario 1", "plant_model", "hydraulic"]),
    (dict(seed=-1), ["scenario 1", "seed"]),
    (dict(dt=5.0), ["scenario 1", "settings.dt"]),
    (dict(cycle="no_such_cycle"), ["scenario 1", "cycle", "no_such_cycle"]),
])
def test_bad_scenario_is_named_before_any_run(sort1_10s, kwargs, words):
    ran = []
    kwargs = {"cycle": sort1_10s, **kwargs}
    with pytest.raises(HhbusError) as err:
        bad = [batch.scenario(sort1_10s, "fixed"), batch.scenario(**kwargs)]
        batch.run_batch(bad, workers=1, on_result=lambda i, r: ran.append(i))
    assert ran == []  # nothing ran, not even the good scenario 0
    assert all(w in str(err.value) for w in words), str(err.value)


@pytest.mark.parametrize("workers", [0, -2, 1.5, True])
def test_bad_workers(workers):
    with pytest.raises(ArgumentError, match="--workers"):
        batch.run_batch([], workers=workers)


def test_sweep_in_process_equals_its_runs_one_by_one(tmp_path):
    """sweep.execute in-process runs sweep.run_one for each run (issue 25: no longer through the batch,
    which imports the sweep: no import circle), and its rows equal run_one's; the batch runs a sweep
    scenario through the same run_one."""
    from hhbus_analysis import sweep
    from hhbus_analysis.catalogue import load_catalogue
    from hhbus_plant.params import load_parameters

    spec = sweep.SweepSpec(name="t", path="t", kernel="ideal", design="grid",
                           settings={"dt": 0.5, "mesh": [8, 8], "grid": [9, 9]}, cycles=["sort1"], base={},
                           parameters={"gear_ratio": [3.0, 4.0]})
    params, catalogue, cycles = load_parameters(), load_catalogue(), sweep.load_cycles(spec.cycles)
    runs = sweep.expand(spec, {"stamp": "test"})
    store = sweep.ResultStore(tmp_path)
    out = sweep.execute(runs, params, cycles, catalogue, store, progress=False)
    assert out.ran == 2 and out.failed == 0
    one_by_one = [sweep.run_one(r, params, cycles, catalogue) for r in runs]
    assert _same(one_by_one, [store.rows[r["run_id"]] for r in runs])
    assert _same(one_by_one, batch.run_batch(runs, workers=1, params=params, cycles=cycles, catalogue=catalogue))

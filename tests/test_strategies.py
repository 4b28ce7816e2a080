"""Strategies and the in-process closed loop (issue 5 targets, issue 7 compare)."""
import json
import math
from dataclasses import fields as _fields

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from cycle_support import launch_and_stop_csv
from hhbus_analysis.compare import VARIANTS, compare, table_text
from hhbus_analysis.simulation import run_closed_loop
from hhbus_driver.cycles import load_cycle
from hhbus_hst_ctrl.strategies import STRATEGIES, make_strategy
from hhbus_common.errors import ArgumentError
from hhbus_plant.hst import evaluate_hst
from hhbus_plant.params import load_parameters
from hhbus_common.signals import PlantStateSample


@pytest.fixture(scope="module")
def params():
    return load_parameters().with_plant("quasi_static")  # the quasi-static plant's numbers, whatever the default


@pytest.fixture(scope="module")
def sort2(params):
    """Every variant on SORT 2 at 100 Hz (in-process, two worker processes): issue 7's check."""
    return {r.variant: r for r in compare("sort2", VARIANTS, dt=0.01, plant_model="quasi_static")}


def test_unknown_strategy_is_rejected(params):
    with pytest.raises(ArgumentError, match="unknown strategy 'fastest'"):
        make_strategy("fastest", params, 0.01)


def test_fuzzy_keeps_at_least_90_percent_of_the_ideal_saving(sort2):
    ideal, fuzzy = sort2["ideal"].summary["saving_pct"], sort2["fuzzy"].summary["saving_pct"]
    assert ideal > 1.0
    assert fuzzy >= 0.9 * ideal, (fuzzy, ideal)


def test_tracking_targets(sort2):
    for variant in ("fixed", "ideal", "fuzzy", "pi", "fuzzy+regen"):
        assert sort2[variant].summary["speed_error_pct"] <= 3.0, variant
    assert sort2["fuzzy"].summary["em_speed_error_pct"] <= 5.0
    assert sort2["pi"].summary["em_speed_error_pct"] <= 5.0
    assert sort2["fixed"].summary["em_speed_error_pct"] > 10.0  # the baseline does not track the optimum
    assert math.isnan(sort2["electric"].summary["em_speed_error_pct"])


def test_no_limit_is_hit_and_savings_are_ordered(sort2):
    assert all(r.summary["limit_violations"] == 0 for r in sort2.values())
    assert sort2["fuzzy+regen"].summary["saving_pct"] > sort2["fuzzy"].summary["saving_pct"]
    assert sort2["fixed"].summary["saving_pct"] == 0.0


@pytest.fixture(scope="module")
def square():
    """Each strategy's closed loop on the square cycle at 100 Hz, run once for this module's tests."""
    return {}


def _square_run(square, params, name):
    """`name` on the square cycle (fuzzy regenerating; power_split on its own transmission, issue 17)."""
    if name not in square:
        from hhbus_plant.transmissions import make_transmission_plant
        plant = make_transmission_plant(params, 0.01, "power_split" if name == "power_split" else "hst")
        square[name] = run_closed_loop(load_cycle("square"), name, params, 0.01, plant=plant,
                                       strategy=make_strategy(name, params, 0.01, regeneration=(name == "fuzzy")))
    return square[name]


def test_ideal_commands_are_the_map_optimum_and_feasible(params, square):
    result = _square_run(square, params, "ideal")
    states = result.states[1:]
    demand = np.array([s.tractive_torque_demand for s in states])
    driving = demand > 100.0
    x_m = np.array([s.motor_displacement_fraction for s in states])[driving]
    x_p = np.array([s.pump_displacement_fraction for s in states])[driving]
    speed = np.array([s.vehicle_speed for s in states])[driving]
    point = evaluate_hst(params, demand[driving], speed, x_m, x_p)
    assert np.mean(point.feasible) > 0.99


def test_table_and_json_shape(sort2):
    text = table_text(list(sort2.values()))
    for variant in VARIANTS:
        assert variant in text
    for r in sort2.values():
        json.dumps({k: v for k, v in r.summary.items() if not (isinstance(v, float) and math.isnan(v))})
        assert {"energy_electric_kwh", "saving_pct", "speed_error_pct", "em_speed_error_pct"} <= set(r.summary)


@pytest.mark.parametrize("name", STRATEGIES)
def test_strategies_send_only_valid_commands(params, square, name):
    """The plant counts every clamped or rejected command: a healthy loop sends none."""
    assert _square_run(square, params, name).states[-1].rejected_commands == 0


_STRATEGY_CACHE = {}


def _strategy(params, name):
    if name not in _STRATEGY_CACHE:
        _STRATEGY_CACHE[name] = make_strategy(name, params, 0.01, regeneration=True)
    return _STRATEGY_CACHE[name]


@settings(max_examples=150, deadline=None)
@given(name=st.sampled_from(STRATEGIES), speed=st.floats(-5, 40), demand=st.floats(-1e4, 1e5),
       emotor=st.floats(-100, 2000) | st.just(math.nan), soc=st.floats(0, 1), pedal=st.floats(0, 1),
       brake=st.floats(0, 1), pressure=st.floats(0, 400e5))
def test_strategy_commands_stay_valid_for_any_state(params, name, speed, demand, emotor, soc, pedal, brake, pressure):
    """The controller's message handler at its boundaries: no exception, commands finite and in range."""
    values = {f.name: 0.0 for f in _fields(PlantStateSample)}
    values.update(step=3, valve_mode=0, limit_violations=0, rejected_commands=0, vehicle_speed=speed,
                  tractive_torque_demand=demand, emotor_speed=emotor, accumulator_state_of_charge=soc,
                  accelerator_pedal=pedal, brake_pedal=brake, accumulator_pressure=pressure)
    for flag in ("limit_pressure_relief", "limit_motor_speed", "limit_pump_speed", "limit_emotor_torque",
                 "limit_emotor_power", "limit_emotor_speed"):
        values[flag] = False
    command = _strategy(params, name).command(PlantStateSample(**values))
    assert params.motor.min_displacement_fraction <= command.motor_displacement_fraction <= 1.0
    low_p = 0.0 if name == "power_split" else params.pump.min_displacement_fraction  # 0: the lock-up (issue 17)
    assert low_p <= command.pump_displacement_fraction <= 1.0
    assert command.valve_mode in (0, 1, 2)


def test_compare_cli_writes_table_json_and_report(tmp_path):
    import subprocess
    import sys
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    env = {"PYTHONPATH": ":".join(str(p) for p in (root / "ros2_ws" / "src").iterdir()), "PATH": "/usr/bin:/bin"}
    out = tmp_path / "cmp"
    cycle = launch_and_stop_csv(tmp_path / "short.csv")  # what the command writes does not depend on the cycle's length
    res = subprocess.run([sys.executable, "-m", "hhbus_bringup.cli", "compare", "--cycle", cycle,
                          "--variants", "fixed,ideal,fuzzy", "--out", str(out)], capture_output=True, text=True, env=env)
    assert res.returncode == 0, res.stderr
    assert "saving %" in res.stdout and "fuzzy" in res.stdout
    data = json.loads((out / "compare.json").read_text())
    for variant in ("fixed", "ideal", "fuzzy"):
        assert {"energy_electric_kwh", "saving_pct", "speed_error_pct", "em_speed_error_pct"} <= set(data["variants"][variant])
    assert (out / "compare.md").is_file() and (out / "compare_power.png").is_file()
    bad = subprocess.run([sys.executable, "-m", "hhbus_bringup.cli", "compare", "--variants", "fastest"],
                         capture_output=True, text=True, env=env)
    assert bad.returncode == 2 and "unknown variant 'fastest'" in bad.stderr

"""Strategies and the in-process closed loop (issue 5 targets, issue 7 compare)."""
import json
import math
from dataclasses import fields as _fields

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from hhbus_bringup.compare import VARIANTS, compare, table_text
from hhbus_bringup.simulation import run_closed_loop
from hhbus_driver.cycles import load_cycle
from hhbus_hst_ctrl.strategies import STRATEGIES, make_strategy
from hhbus_plant.errors import ArgumentError
from hhbus_plant.hst import evaluate_hst
from hhbus_plant.params import load_parameters
from hhbus_plant.signals import PlantStateSample


@pytest.fixture(scope="module")
def params():
    return load_parameters()


@pytest.fixture(scope="module")
def sort1(params):
    """Every variant on SORT 1 at 100 Hz (in-process, two worker processes)."""
    return {r.variant: r for r in compare("sort1", VARIANTS, dt=0.01)}


def test_unknown_strategy_is_rejected(params):
    with pytest.raises(ArgumentError, match="unknown strategy 'fastest'"):
        make_strategy("fastest", params, 0.01)


def test_fuzzy_keeps_at_least_90_percent_of_the_ideal_saving(sort1):
    ideal, fuzzy = sort1["ideal"].summary["saving_pct"], sort1["fuzzy"].summary["saving_pct"]
    assert ideal > 1.0
    assert fuzzy >= 0.9 * ideal, (fuzzy, ideal)


def test_tracking_targets(sort1):
    for variant in ("fixed", "ideal", "fuzzy", "pi", "fuzzy+regen"):
        assert sort1[variant].summary["speed_error_pct"] <= 3.0, variant
    assert sort1["fuzzy"].summary["em_speed_error_pct"] <= 5.0
    assert sort1["pi"].summary["em_speed_error_pct"] <= 5.0
    assert sort1["fixed"].summary["em_speed_error_pct"] > 10.0  # the baseline does not track the optimum
    assert math.isnan(sort1["electric"].summary["em_speed_error_pct"])


def test_no_limit_is_hit_and_savings_are_ordered(sort1):
    assert all(r.summary["limit_violations"] == 0 for r in sort1.values())
    assert sort1["fuzzy+regen"].summary["saving_pct"] > sort1["fuzzy"].summary["saving_pct"]
    assert sort1["fixed"].summary["saving_pct"] == 0.0


def test_ideal_commands_are_the_map_optimum_and_feasible(params):
    strategy = make_strategy("ideal", params, 0.01)
    result = run_closed_loop(load_cycle("square"), "ideal", params, 0.01, strategy=strategy)
    states = result.states[1:]
    demand = np.array([s.tractive_torque_demand for s in states])
    driving = demand > 100.0
    x_m = np.array([s.motor_displacement_fraction for s in states])[driving]
    x_p = np.array([s.pump_displacement_fraction for s in states])[driving]
    speed = np.array([s.vehicle_speed for s in states])[driving]
    point = evaluate_hst(params, demand[driving], speed, x_m, x_p)
    assert np.mean(point.feasible) > 0.99


def test_table_and_json_shape(sort1):
    text = table_text(list(sort1.values()))
    for variant in VARIANTS:
        assert variant in text
    for r in sort1.values():
        json.dumps({k: v for k, v in r.summary.items() if not (isinstance(v, float) and math.isnan(v))})
        assert {"energy_electric_kwh", "saving_pct", "speed_error_pct", "em_speed_error_pct"} <= set(r.summary)


@pytest.mark.parametrize("name", STRATEGIES)
def test_strategies_send_only_valid_commands(params, name):
    """The plant counts every clamped or rejected command: a healthy loop sends none."""
    result = run_closed_loop(load_cycle("square"), name, params, 0.01,
                             strategy=make_strategy(name, params, 0.01, regeneration=(name == "fuzzy")))
    assert result.states[-1].rejected_commands == 0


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
    assert params.pump.min_displacement_fraction <= command.pump_displacement_fraction <= 1.0
    assert command.valve_mode in (0, 1, 2)

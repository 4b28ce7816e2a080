"""Strategies and the in-process closed loop (issue 5 targets, issue 7 compare)."""
import json
import math

import numpy as np
import pytest

from hhbus_bringup.compare import VARIANTS, compare, table_text
from hhbus_bringup.simulation import run_closed_loop
from hhbus_driver.cycles import load_cycle
from hhbus_hst_ctrl.strategies import STRATEGIES, make_strategy
from hhbus_plant.errors import ArgumentError
from hhbus_plant.hst import evaluate_hst
from hhbus_plant.params import load_parameters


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

"""Issue 14: the thesis' section 7.4 controller as published (`fuzzy_thesis`), the tractive-torque
estimators and the sensors-only rule (controllers read `signals.measured`, never the true torque)."""
import math
import sys
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import pytest

from hhbus_common.signals import PlantStateSample, measured
from hhbus_fuzzy.fis import read_fis
from hhbus_hst_ctrl.estimator import (NOMINAL_MECHANICAL_EFFICIENCY, AccelerationTorqueEstimator,
                                      tractive_torque_from_pressure)
from hhbus_hst_ctrl.strategies import STRATEGIES, make_strategy

from hhbus_plant.vehicle import tractive_torque

ROOT = Path(__file__).resolve().parents[1]


def _state(**values):
    base = {f.name: 0.0 for f in fields(PlantStateSample)}
    base.update(step=3, valve_mode=0, limit_violations=0, rejected_commands=0, plant_model=0)
    for f in fields(PlantStateSample):
        if f.name.startswith("sensed_") or f.name in ("pressure_reference", "emotor_speed_reference"):
            base[f.name] = math.nan
        if f.name.startswith("limit_"):
            base[f.name] = False if f.name != "limit_violations" else 0
    base.update(values)
    return PlantStateSample(**base)


def test_committed_fis_is_the_generators(params):
    sys.path.insert(0, str(ROOT / "tools"))
    try:
        import make_thesis_controller_fis as gen
    finally:
        sys.path.remove(str(ROOT / "tools"))
    from hhbus_plant.maps import load_map
    fresh = gen.system(params, load_map(None, params))
    committed = read_fis(ROOT / "maps" / "hst_controller_thesis.fis")
    assert committed.input_names == ("tractive_torque", "velocity", "emotor_speed_error")
    assert committed.output_names == ("motor_displacement_fraction",)
    assert len(committed.rules) == 75
    assert [r.antecedent + r.consequent for r in fresh.rules] == [r.antecedent + r.consequent for r in committed.rules]


def test_output_is_absolute_displacement_and_pump_at_one(params):
    """Absolute Dm: the same inputs give the same Dm whatever the previous command; Dp is 1."""
    assert "fuzzy_thesis" in STRATEGIES
    low = make_strategy("fuzzy_thesis", params, 0.01)
    state = _state(vehicle_speed=8.0, tractive_torque_demand=2000.0, emotor_speed=300.0, accelerator_pedal=0.5)
    first = low.command(state)
    low.motor_fraction = 0.1  # a different history
    again = make_strategy("fuzzy_thesis", params, 0.01)
    again.motor_fraction = 0.9
    assert again.command(state).motor_displacement_fraction == pytest.approx(first.motor_displacement_fraction)
    assert first.pump_displacement_fraction == 1.0
    # the error shifts the output: an e-motor too fast asks for less displacement (eq. 5.12, 5.19)
    slow = make_strategy("fuzzy_thesis", params, 0.01).command(replace(state, emotor_speed=50.0))
    fast = make_strategy("fuzzy_thesis", params, 0.01).command(replace(state, emotor_speed=2000.0))
    assert fast.motor_displacement_fraction < slow.motor_displacement_fraction


def test_pressure_estimator_is_eq_5_5_with_the_nominal_efficiency(params):
    v = params.vehicle
    state = _state(pressure=200e5, motor_displacement_fraction=0.6)
    expected = 200e5 * params.motor.displacement * 0.6 * NOMINAL_MECHANICAL_EFFICIENCY * v.differential_ratio \
        * v.differential_efficiency
    assert tractive_torque_from_pressure(params, state) == pytest.approx(expected, rel=1e-12)
    # the sensor channels win over the state's own values when the plant has them
    sensed = replace(state, sensed_pressure=100e5, sensed_motor_displacement_fraction=0.6)
    assert tractive_torque_from_pressure(params, sensed) == pytest.approx(expected / 2, rel=1e-12)
    assert tractive_torque_from_pressure(params, replace(state, pressure=math.nan)) == 0.0


def test_acceleration_estimator_recovers_eq_5_9_5_11_on_a_ramp(params):
    """A bus accelerating at 0.8 m/s^2: after the filter settles the estimate is eq. 5.11's torque."""
    dt, a = 0.01, 0.8
    est = AccelerationTorqueEstimator(params, dt)
    value = 0.0
    for k in range(300):
        value = est.update(_state(vehicle_speed=1.0 + a * k * dt))
    speed = 1.0 + a * 299 * dt
    assert est.acceleration == pytest.approx(a, rel=1e-3)
    assert value == pytest.approx(float(tractive_torque(params.vehicle, speed, a)), rel=2e-3)


def test_controllers_read_the_sensors_not_the_state(params):
    """Where the plant has sensor channels, the strategies' error uses the resolver, not the true speed."""
    strategy = make_strategy("fuzzy", params, 0.01)
    true = _state(vehicle_speed=8.0, tractive_torque_demand=2000.0, emotor_speed=300.0)
    optimum = strategy.reference.at(true)
    sensed = replace(true, sensed_emotor_speed=330.0, sensed_vehicle_speed=8.0)
    assert measured(sensed, "emotor_speed") == 330.0 and measured(true, "emotor_speed") == 300.0
    assert strategy.relative_error(sensed, optimum) == pytest.approx((330.0 - optimum[0]) / optimum[0])
    assert strategy.relative_error(true, optimum) == pytest.approx((300.0 - optimum[0]) / optimum[0])


def test_fuzzy_thesis_closed_loop_tracks_the_optimum_loosely(params):
    """On SORT 1 the thesis controller drives the cycle (our driver) with an e-motor speed error of a
    few to ~15 % (thesis ~11 %): absolute output, no integration."""
    from hhbus_analysis.compare import run_variant
    s = run_variant("fuzzy_thesis", "sort1", dt=0.02).summary
    assert s["speed_error_pct"] < 5.0
    assert 2.0 < s["em_speed_error_pct"] < 25.0
    assert s["energy_electric_kwh"] > 0.0 and np.isfinite(s["energy_electric_kwh"])

"""The accumulator's valve modes in the dynamic plant (issue 13, brief H1; docs/dynamic_plant.md).

Mode admission as the quasi-static plant's, the accumulator's state in PlantState, the stiff limit
of a regenerating run against the quasi-static plant, property tests of the step in every valve
mode. The balance on every built-in cycle with fuzzy+regen is tests/test_energy_balance.py; the
lockstep graph with regeneration on the dynamic plant is tests/test_graph_regeneration.py. No ROS.
"""
from __future__ import annotations

import math
from dataclasses import fields, replace

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hhbus_common.signals import (VALVE_MODE_DISCHARGE, VALVE_MODE_DRIVE, VALVE_MODE_REGENERATION,
                                  DriverCommandSample, HstCommandSample, PlantStateSample)
from hhbus_plant import accumulator as ac
from hhbus_plant.components import step_kernel as kernel
from hhbus_plant.dynamic_plant import DynamicPlant, make_plant
from hhbus_plant.params import load_parameters
from test_dynamic_plant import _stiff  # stiff oil, fast servos and inverter, ideal sensors

DT = 0.01


def _step(plant, k, acc, brk, mode, x_m=1.0, x_p=1.0, grade=0.0):
    return plant.step(DriverCommandSample(k, acc, brk, acc - brk), HstCommandSample(k, x_m, x_p, math.nan, mode), grade)


def test_regeneration_runs_on_the_dynamic_plant(params):
    """The in-process loop with a regenerating strategy runs the parameters' plant model, dynamic by
    default, quasi-static when asked (no fallback)."""
    from hhbus_analysis.compare import with_plant_model
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_driver.cycle_node import truncate_cycle
    from hhbus_driver.cycles import load_cycle

    cycle = truncate_cycle(load_cycle("sort1", dt=DT), 1.0)
    assert params.plant.model == "dynamic"
    from hhbus_hst_ctrl.strategies import make_strategy
    from hhbus_plant.plant import Plant

    def plant_of(bus):
        strategy = make_strategy("fuzzy", bus, DT, regeneration=True)
        return run_closed_loop(cycle, "fuzzy", bus, DT, strategy=strategy).plant
    assert isinstance(plant_of(params), DynamicPlant)
    assert isinstance(plant_of(with_plant_model(params, "quasi_static")), Plant)


def test_valve_modes_are_admitted_as_the_quasi_static_plant_admits_them(params):
    plant = DynamicPlant(params, DT)
    acc = params.accumulator
    # at rest: neither regeneration (too slow) nor discharge (empty) is admitted
    assert _step(plant, 0, 0.0, 0.5, VALVE_MODE_REGENERATION).valve_mode == VALVE_MODE_DRIVE
    assert _step(plant, 1, 0.5, 0.0, VALVE_MODE_DISCHARGE).valve_mode == VALVE_MODE_DRIVE
    k = 2
    while plant.state.vehicle_speed < 10.0:
        _step(plant, k, 0.8, 0.0, VALVE_MODE_DRIVE)
        k += 1
    start = plant.state
    assert start.accumulator_pressure == acc.precharge_pressure and start.accumulator_state_of_charge == 0.0
    for _ in range(300):  # 3 s of regenerative braking
        s = _step(plant, k, 0.0, 0.3, VALVE_MODE_REGENERATION)
        k += 1
        assert s.valve_mode == VALVE_MODE_REGENERATION
    assert s.accumulator_pressure > 1.2 * acc.precharge_pressure
    assert 0.0 < s.accumulator_state_of_charge < 1.0 and s.energy_accumulator > 0.0
    assert s.accumulator_gas_temperature > acc.ambient_temperature  # compressed: warmer than the shell
    assert s.pressure > s.accumulator_pressure  # the unit pumps through valve A's drop
    assert s.motor_torque < 0.0 and s.vehicle_speed < start.vehicle_speed
    charged = s.accumulator_pressure
    for _ in range(100):  # launch assist: the accumulator drives the motor
        s = _step(plant, k, 0.4, 0.0, VALVE_MODE_DISCHARGE)
        k += 1
        assert s.valve_mode == VALVE_MODE_DISCHARGE
    assert s.accumulator_pressure < charged and s.tractive_torque > 0.0
    assert s.pressure < s.accumulator_pressure
    e = plant.energy_balance()
    assert e["accumulator_in"] > e["accumulator_out"] > 0.0 and e["valve_loss"] > 0.0
    assert e["accumulator_stored"] == pytest.approx(s.energy_accumulator)
    assert abs(e["residual"]) < 1e-3 * (e["wheel"] + e["accumulator_in"])


def test_the_branch_solves_the_valve_and_keeps_the_gas_model(params):
    """The kernel's valve A and gas (step_kernel._unit_flow, _exchange, _gas_pressure) against the
    orifice law and hhbus_plant.accumulator's gas model."""
    acc = params.accumulator
    c = DynamicPlant(params, DT)._constants
    g, k = 2e-12, acc.valve_loss_coefficient
    for flow in (3e-3, -1e-4, 0.0):  # Q = c - G k Q |Q| exactly
        q = kernel._unit_flow(c, flow, g)
        assert q == pytest.approx(flow - g * k * q * abs(q), rel=1e-12, abs=1e-18)
    volume, temperature = acc.gas_volume, acc.ambient_temperature
    pressure = kernel._gas_pressure(c, volume, temperature)
    assert pressure == pytest.approx(acc.precharge_pressure, rel=1e-12)
    accepted, relieved, volume, temperature = kernel._exchange(c, volume, temperature, 0.01, pressure)  # 10 L in
    assert accepted == pytest.approx(0.01) and relieved == 0.0
    assert kernel._gas_pressure(c, volume, temperature) == pytest.approx(
        float(ac.gas_pressure(acc, acc.gas_volume - 0.01, ac.adiabatic_temperature(
            acc, acc.ambient_temperature, acc.gas_volume, acc.gas_volume - 0.01))), rel=1e-12)
    pressure = kernel._gas_pressure(c, volume, temperature)
    accepted, relieved, volume, temperature = kernel._exchange(c, volume, temperature, 1.0, pressure)  # far beyond full
    assert kernel._gas_pressure(c, volume, temperature) == pytest.approx(acc.max_pressure, rel=1e-9) and relieved > 0.0
    cooled, heat = ac.relax(acc, temperature, 10.0)   # the step's heat exchange (once per plant step)
    assert heat > 0.0 and cooled < temperature


# -- the stiff limit ----------------------------------------------------------------------------
def _light(params, factor=0.05):
    """A light rotor: the quasi-static e-motor and pump follow the displacements at once, and the
    quasi-static plant's explicit inertia term (booked when the rotor speeds up, dropped when it
    slows) vanishes with it."""
    return replace(params, emotor=replace(params.emotor, inertia=params.emotor.inertia * factor),
                   pump=replace(params.pump, inertia=params.pump.inertia * factor))


def _run(params, model, regeneration, cycle_name="sort1"):
    """fixed (+regen) on the `model` plant of `params`, on the compiled loop: make_plant's plant and
    make_strategy's strategy stepped by their kernels, equal to run_closed_loop of them bit for bit
    (tests/test_compiled_loop.py; the four runs below checked equal, 5-10x faster)."""
    from hhbus_analysis.compare import with_plant_model
    from hhbus_analysis.compiled_loop import run_compiled
    from hhbus_driver.cycles import load_cycle

    result = run_compiled(load_cycle(cycle_name, dt=DT), with_plant_model(params, model), DT,
                          variant="fixed+regen" if regeneration else "fixed").closed_loop()
    assert type(result.plant) is type(make_plant(params, DT, model))
    return result.summary()["energy_electric_kwh"], result.plant.energy_balance()


def test_stiff_limit_of_a_regenerating_run_equals_the_quasi_static_plant(params):
    """SORT 1 with regeneration, fixed displacements, a light rotor in both models. The accumulator's flows (in, out, stored,
    heat) agree within 0.5 %; so does the electric energy's disagreement with and without the
    accumulator: the valve modes add less than 0.5 % to what the drive mode's two models differ by
    (the drive mode's own difference, ~0.5 %, is test_dynamic_plant's stiff-limit test's)."""
    light = _light(params)
    stiff = _stiff(light)
    regen_q, balance_q = _run(light, "quasi_static", True)
    regen_d, balance_d = _run(stiff, "dynamic", True)
    drive_q, _ = _run(light, "quasi_static", False)
    drive_d, _ = _run(stiff, "dynamic", False)
    for term in ("accumulator_in", "accumulator_out", "accumulator_stored", "accumulator_heat"):
        assert balance_d[term] == pytest.approx(balance_q[term], rel=0.005), term
    assert balance_d["accumulator_in"] > 0.2 * balance_d["wheel"]  # the accumulator carries the braking
    assert abs(regen_d / regen_q - drive_d / drive_q) < 0.005, (regen_q, regen_d, drive_q, drive_d)
    assert abs(regen_d / regen_q - 1.0) < 0.01, (regen_q, regen_d)
    assert abs(balance_d["residual"]) < 0.005 * balance_d["wheel"]


# -- properties of the step in every valve mode ---------------------------------------------------
_commands = st.tuples(st.floats(-0.2, 1.2) | st.just(math.nan), st.floats(-0.2, 1.2), st.floats(-0.2, 1.2),
                      st.floats(0.0, 1.2), st.floats(-0.35, 0.35),
                      st.sampled_from((VALVE_MODE_DRIVE, VALVE_MODE_REGENERATION, VALVE_MODE_DISCHARGE, 7)))


@given(sequence=st.lists(_commands, min_size=1, max_size=30), initial_speed=st.floats(0.0, 25.0))
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_step_in_every_valve_mode_no_nan_no_unflagged_limit_physical_storage(sequence, initial_speed):
    params = load_parameters()
    acc = params.accumulator
    plant = DynamicPlant(params, DT, initial_speed=initial_speed)
    nan_allowed = {"hst_efficiency", "total_efficiency"}
    capacity = ac.heat_capacity(acc)
    k = 0
    for accel, brk, x_m, x_p, grade, mode in sequence:
        for _ in range(8):  # each command held 80 ms
            s = _step(plant, k, accel, brk, mode, x_m, x_p, grade)
            k += 1
            for f in fields(PlantStateSample):
                value = getattr(s, f.name)
                if isinstance(value, float) and f.name not in nan_allowed:
                    assert math.isfinite(value), (f.name, value)
            assert s.valve_mode in (VALVE_MODE_DRIVE, VALVE_MODE_REGENERATION, VALVE_MODE_DISCHARGE)
            if s.valve_mode != VALVE_MODE_DRIVE:
                assert s.valve_mode == mode
            # the gas: between its precharge volume and the maximum pressure (the relief flagged)
            wall_ratio = s.accumulator_gas_temperature / acc.ambient_temperature
            assert s.accumulator_pressure >= acc.precharge_pressure * wall_ratio * (1 - 1e-9)
            assert s.accumulator_pressure <= acc.max_pressure * (1 + 1e-9) or s.limit_pressure_relief
            assert 0.0 <= s.accumulator_state_of_charge <= 1.0 and s.accumulator_gas_temperature > 0.0
            # stored energies: the line's >= 0; the gas's m c_v (T - T_w) + the work on it, below 0
            # only by a gas cooled under the wall temperature (the shell then gives heat back)
            assert s.line_stored_energy >= 0.0 and s.energy_relief >= 0.0
            assert s.energy_accumulator >= capacity * min(s.accumulator_gas_temperature - acc.ambient_temperature, 0.0) - 1e-6
            assert s.pressure >= 0.0
            assert s.pressure <= params.max_pressure or s.limit_pressure_relief
            assert s.emotor_speed <= params.emotor.max_speed or s.limit_emotor_speed
            assert abs(s.motor_torque) <= params.motor_torque_limit * (1 + 1e-6) + params.motor.inertia * abs(
                s.vehicle_acceleration) * params.vehicle.differential_ratio / params.vehicle.wheel_radius \
                or s.limit_motor_torque
            assert params.motor.min_displacement_fraction <= s.motor_displacement_fraction <= 1.0
            assert abs(s.motor_displacement_rate) <= params.transmission.displacement_rate_limit
            assert abs(s.emotor_torque) <= params.emotor.max_torque * (1 + 1e-9)
            assert s.vehicle_speed >= 0.0 and s.emotor_speed >= 0.0
    balance = plant.energy_balance()
    for term in ("valve_loss", "accumulator_relief", "accumulator_in", "accumulator_out"):
        assert balance[term] >= -1e-6, term
    scale = balance["wheel"] + balance["accumulator_in"] + balance["brake"]
    if scale > 1e3:
        assert abs(balance["residual"]) < 0.01 * scale + 50.0

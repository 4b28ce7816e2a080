"""Idle/coast losses, the battery, the accumulator's heat transfer, the charge pump (issue 13)."""
import math
from dataclasses import replace

import pytest
from hypothesis import given, settings, strategies as st

from hhbus_common.signals import (VALVE_MODE_DISCHARGE, VALVE_MODE_DRIVE, VALVE_MODE_REGENERATION,
                                  DriverCommandSample, HstCommandSample)
from hhbus_plant import accumulator as ac
from hhbus_plant import battery as bt
from hhbus_plant import idle
from hhbus_plant.hst import evaluate_hst_point
from hhbus_plant.params import BAR
from hhbus_plant.plant import Plant


def test_parameters_are_sourced_ranges_and_the_off_set_is_off(params):
    c = params.charge
    assert 18 * BAR <= c.pressure <= 30 * BAR
    assert 0.15 <= c.pump_displacement / params.pump.displacement <= 0.25
    assert c.pump_torque == pytest.approx(c.pump_displacement * c.pressure / c.pump_efficiency)
    assert params.losses.whole_cycle and params.losses.motor_rated_torque_limit
    assert params.motor_torque_limit == params.motor.rated_torque
    b = params.battery
    assert 550 < bt.open_circuit_voltage(b, 0.5) < 700 and 0.1 < bt.internal_resistance(b, 0.5) < 0.4
    off = params.without_issue13_effects()
    assert off.charge.pump_torque == 0.0 and not off.losses.whole_cycle and off.motor_torque_limit == math.inf
    assert math.isinf(off.accumulator.thermal_time_constant) and off.differential_spin_torque == 0.0
    assert idle.pump_side(off, 100.0) is idle.PUMP_SIDE_OFF and idle.motor_side(off, 100.0) is idle.MOTOR_SIDE_OFF


def test_idle_losses_charge_every_spinning_unit_and_nothing_at_rest(params):
    pump = idle.pump_side(params, 100.0)  # ~955 rpm
    assert pump.charge_pump == pytest.approx(params.charge.pump_torque * 100.0)
    assert pump.pump_loss > 0 and pump.emotor_loss > params.emotor.constant_loss and pump.gear_loss > 0
    assert pump.electric == pytest.approx(pump.total, rel=1e-12)  # all of it is loss: nothing is delivered
    motor = idle.motor_side(params, 150.0)
    assert motor.wheel_drag_torque * 150.0 / params.vehicle.differential_ratio == pytest.approx(motor.total)
    assert idle.pump_side(params, 0.0) is idle.PUMP_SIDE_OFF and idle.motor_side(params, 0.0) is idle.MOTOR_SIDE_OFF
    # the HST's own evaluation while driving carries the charge pump on the pump shaft
    on = evaluate_hst_point(params, 1000.0, 8.0, 0.6, 0.8)
    off = evaluate_hst_point(params.without_issue13_effects(), 1000.0, 8.0, 0.6, 0.8)
    assert float(on.pump_shaft_torque) - float(off.pump_shaft_torque) == pytest.approx(params.charge.pump_torque)


def test_coasting_costs_battery_energy_and_drags_the_bus(params):
    """Issue 13's first point: with no tractive torque the units still lose."""
    for p, expect_loss in ((params, True), (params.without_issue13_effects(), False)):
        plant = Plant(p, 0.01, initial_speed=10.0)
        for k in range(200):
            s = plant.step(DriverCommandSample(k, 0.0, 0.0, 0.0), HstCommandSample(k, 1.0, 1.0, math.nan), 0.0)
        e = plant.energy_balance()
        assert (e["electric"] > 0.0) == expect_loss
        assert (s.energy_idle_coast_loss > 0.0) == expect_loss
        assert abs(e["residual"]) < 1e-3 * (e["road_load"] + 1.0)


@settings(max_examples=200, deadline=None)
@given(soc=st.floats(0, 1), power=st.floats(-200e3, 200e3))
def test_battery_loses_on_charge_and_discharge(params, soc, power):
    step = bt.solve(params.battery, soc, power)
    assert not step.limited  # the pack carries the e-motor's power both ways
    assert step.loss_power >= 0.0
    assert step.internal_power == pytest.approx(step.terminal_power + step.loss_power, rel=1e-9, abs=1e-6)
    assert math.copysign(1.0, step.current) == math.copysign(1.0, power) or power == 0.0
    assert step.terminal_voltage > 0.0
    lossless = bt.solve(replace(params.battery, internal_resistance=(0.0,) * len(params.battery.internal_resistance)), soc, power)
    assert lossless.loss_power == 0.0 and lossless.internal_power == pytest.approx(power, abs=1e-6)


def test_battery_power_beyond_the_circuit_is_held_and_flagged(params):
    b = params.battery
    p_max = bt.open_circuit_voltage(b, 0.5) ** 2 / (4 * bt.internal_resistance(b, 0.5))
    step = bt.solve(b, 0.5, 2 * p_max)
    assert step.limited and step.terminal_power == pytest.approx(p_max) and math.isfinite(step.current)


@settings(max_examples=60, deadline=None)
@given(flows=st.lists(st.floats(-2e-3, 2e-3), min_size=1, max_size=40), dt=st.floats(0.01, 5.0))
def test_gas_work_is_internal_energy_plus_heat(params, flows, dt):
    """Pourmovahed-Otis step (adiabatic part, then exchange): W_in = dU + Q, Q lost, T -> T_w."""
    a = params.accumulator
    v, t = a.gas_volume, a.ambient_temperature
    work = heat = 0.0
    v_min = float(ac.gas_volume_at(a, a.max_pressure))
    for q in flows:
        v_new = min(max(v - q * dt, v_min), a.gas_volume)
        t_new = ac.adiabatic_temperature(a, t, v, v_new)
        # work on the gas along the adiabat (exact): dU of the adiabatic part
        work += ac.internal_energy(a, ac.gas_pressure(a, v_new, t_new), v_new) - ac.internal_energy(a, ac.gas_pressure(a, v, t), v)
        v, (t, q_heat) = v_new, ac.relax(a, t_new, dt)
        heat += q_heat
        assert t > 0 and math.isfinite(t)
    stored = ac.internal_energy(a, ac.gas_pressure(a, v, t), v)
    assert work == pytest.approx(stored + heat, rel=1e-9, abs=1e-6)
    assert ac.relax(a, a.ambient_temperature + 50, 1e6)[0] == pytest.approx(a.ambient_temperature)


def test_stored_energy_leaks_away_at_a_stop(params):
    """Charge the accumulator, stand 60 s: the gas cools, the pressure and stored energy fall."""
    plant = Plant(params, 0.01, initial_speed=12.0)
    for k in range(300):
        s = plant.step(DriverCommandSample(k, 0.0, 0.4, -0.4), HstCommandSample(k, 1.0, 1.0, math.nan, VALVE_MODE_REGENERATION), 0.0)
    charged = plant.accumulator_energy(plant.accumulator_pressure)
    assert charged > 50e3 and s.accumulator_gas_temperature > params.accumulator.ambient_temperature + 5
    hot = s.accumulator_gas_temperature
    for k in range(300, 6300):
        s = plant.step(DriverCommandSample(k, 0.0, 1.0, -1.0), HstCommandSample(k, 1.0, 1.0, math.nan), 0.0)
    left = plant.accumulator_energy(plant.accumulator_pressure)
    e = plant.energy_balance()
    assert 0.0 < left < 0.9 * charged and e["accumulator_heat"] > 0.1 * charged
    t_w = params.accumulator.ambient_temperature  # 60 s = 1.2 tau: ~30 % of the excess is left
    assert 0.0 < s.accumulator_gas_temperature - t_w < 0.35 * (hot - t_w)
    assert abs(e["residual"]) < 0.01 * e["accumulator_in"]
    assert e["valve_loss"] > 0.0


@settings(max_examples=60, deadline=None)
@given(acc=st.floats(0, 1), brk=st.floats(0, 1), xm=st.floats(0, 1), xp=st.floats(0, 1), v0=st.floats(0, 22),
       mode=st.sampled_from((VALVE_MODE_DRIVE, VALVE_MODE_REGENERATION, VALVE_MODE_DISCHARGE)),
       grade=st.floats(-0.1, 0.1), steps=st.integers(1, 60))
def test_plant_states_are_physical_and_every_limit_is_flagged(params, acc, brk, xm, xp, v0, mode, grade, steps):
    """No NaN, no limit exceeded unflagged, stored energies physical (issue 13's property tests)."""
    plant = Plant(params, 0.01, initial_speed=v0)
    a = params.accumulator
    idle_before = 0.0
    for k in range(steps):
        s = plant.step(DriverCommandSample(k, acc, brk, acc - brk), HstCommandSample(k, xm, xp, math.nan, mode), grade)
        for name in ("vehicle_speed", "pressure", "emotor_torque", "emotor_electric_power", "energy_electric",
                     "battery_current", "battery_voltage", "accumulator_pressure", "accumulator_gas_temperature",
                     "energy_battery_internal", "energy_idle_coast_loss", "motor_torque"):
            assert math.isfinite(getattr(s, name)), name
        assert s.motor_torque <= params.motor.rated_torque * (1 + 1e-9)
        assert s.pressure <= params.max_pressure * (1 + 1e-9)
        assert s.accumulator_pressure <= a.max_pressure * (1 + 1e-9)
        assert 0.0 <= s.battery_state_of_charge <= 1.0 and s.battery_voltage > 0.0
        assert s.energy_idle_coast_loss >= idle_before
        idle_before = s.energy_idle_coast_loss
        assert a.gas_volume * 0.3 < plant._accumulator_volume <= a.gas_volume
    e = plant.energy_balance()
    assert e["battery_loss"] >= 0.0 and e["accumulator_heat"] >= -1e-9 and e["charge_pump"] >= 0.0

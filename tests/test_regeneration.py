"""Regeneration and the accumulator (issue 9): modes, limits, energy accounting that closes."""
import math

import numpy as np
import pytest

from hhbus_driver.cycles import load_cycle
from hhbus_driver.driver import make_driver
from hhbus_hst_ctrl.strategies import make_strategy
from hhbus_plant import accumulator as ac
from hhbus_plant.electric_drive import ElectricDrivePlant, load_electric_drive

from hhbus_plant.plant import Plant
from hhbus_common.signals import (VALVE_MODE_DISCHARGE, VALVE_MODE_DRIVE, VALVE_MODE_REGENERATION,
                                 DriverCommandSample, HstCommandSample)


def _run(plant, params, strategy, cycle):
    driver = make_driver(params, plant.dt)
    state = plant.initial_state()
    states = []
    for k in range(len(cycle)):
        ref = cycle.reference(k)
        command = driver.command(ref, state)
        hst = strategy.command(state) if strategy is not None else HstCommandSample(k, 1.0, 1.0, math.nan)
        state = plant.step(command, hst, ref.road_grade)
        states.append(state)
    return states


@pytest.fixture(scope="module")
def runs(params):
    cycle = load_cycle("sort2", dt=0.01)
    out = {}
    for label, regen in (("drive", False), ("regen", True)):
        plant = Plant(params, 0.01)
        out[label] = (plant, _run(plant, params, make_strategy("fuzzy", params, 0.01, regeneration=regen), cycle))
    plant = ElectricDrivePlant(params, 0.01)
    out["electric"] = (plant, _run(plant, params, None, cycle))
    return out


def test_polytropic_gas_law_and_capacity(params):
    a = params.accumulator
    v = ac.gas_volume_at(a, a.max_pressure)
    assert float(ac.pressure_at(a, v)) == pytest.approx(a.max_pressure)
    assert a.precharge_pressure * a.gas_volume**1.4 == pytest.approx(a.max_pressure * float(v) ** 1.4)  # eq. 5.8
    # stored energy equals the integral of p dV along the polytrope
    volumes = np.linspace(float(v), a.gas_volume, 20001)
    work = -np.trapezoid(ac.pressure_at(a, volumes)[::-1], volumes[::-1]) * -1
    assert ac.capacity(a) == pytest.approx(abs(work), rel=1e-6)
    assert 0.3e6 < ac.capacity(a) < 0.7e6  # sized for the bus's braking energy from 50 km/h
    assert float(ac.state_of_charge(a, a.precharge_pressure)) == 0.0
    assert float(ac.state_of_charge(a, a.max_pressure)) == 1.0


@pytest.mark.parametrize("label", ["drive", "regen", "electric"])
def test_energy_balance_closes_within_half_a_percent_of_wheel_energy(runs, label):
    plant, _ = runs[label]
    e = plant.energy_balance()
    assert abs(e["residual"]) < 0.005 * e["wheel"], e


def test_all_three_modes_run_and_regeneration_replaces_friction_braking(runs, params):
    drive_plant, drive_states = runs["drive"]
    regen_plant, regen_states = runs["regen"]
    modes = {s.valve_mode for s in regen_states}
    assert modes == {VALVE_MODE_DRIVE, VALVE_MODE_REGENERATION, VALVE_MODE_DISCHARGE}
    assert {s.valve_mode for s in drive_states} == {VALVE_MODE_DRIVE}
    e_drive, e_regen = drive_plant.energy_balance(), regen_plant.energy_balance()
    assert e_regen["brake"] < 0.2 * e_drive["brake"]
    assert e_regen["accumulator_in"] > 0.3 * e_drive["brake"]
    assert e_regen["accumulator_out"] > 0
    assert e_regen["electric"] < e_drive["electric"]
    pressures = np.array([s.accumulator_pressure for s in regen_states])
    a = params.accumulator
    assert pressures.min() >= a.precharge_pressure * (1 - 1e-9)
    assert pressures.max() <= a.max_pressure * (1 + 1e-9)
    # speeds tracked as well as without regeneration
    v_d = np.array([s.vehicle_speed for s in drive_states])
    v_r = np.array([s.vehicle_speed for s in regen_states])
    assert np.mean(np.abs(v_d - v_r)) < 0.2


def test_regeneration_refused_when_full_and_discharge_when_empty(params):
    plant = Plant(params, 0.01, initial_speed=10.0)
    empty = plant.step(DriverCommandSample(0, 0.3, 0.0, 0.3), HstCommandSample(0, 1.0, 1.0, math.nan, VALVE_MODE_DISCHARGE), 0.0)
    assert empty.valve_mode == VALVE_MODE_DRIVE  # nothing stored: discharge refused
    a = params.accumulator
    plant._accumulator_volume = float(ac.gas_volume_at(a, a.max_pressure))
    plant._gas_temperature = ac.adiabatic_temperature(a, a.ambient_temperature, a.gas_volume, plant._accumulator_volume)
    full = plant.step(DriverCommandSample(1, 0.0, 0.3, -0.3), HstCommandSample(1, 1.0, 1.0, math.nan, VALVE_MODE_REGENERATION), 0.0)
    assert full.valve_mode == VALVE_MODE_DRIVE and full.friction_brake_force > 0
    bad = plant.step(DriverCommandSample(2, 0.0, 0.3, -0.3), HstCommandSample(2, 1.0, 1.0, math.nan, 7), 0.0)
    assert bad.valve_mode == VALVE_MODE_DRIVE and bad.rejected_commands == 1


def test_electric_bus_regenerates_directly_and_uses_less_energy(runs):
    electric_plant, states = runs["electric"]
    drive_plant, _ = runs["drive"]
    e = electric_plant.energy_balance()
    assert min(s.emotor_electric_power for s in states) < 0  # generating
    assert e["brake"] < 0.1 * drive_plant.energy_balance()["brake"]
    assert e["electric"] < drive_plant.energy_balance()["electric"]


def test_electric_drive_parameters_are_validated(tmp_path):
    (tmp_path / "electric_drive.yaml").write_text("electric_drive:\n  reduction_ratio: -1\n  reduction_efficiency: 0.97\n  min_regeneration_speed: 1\n")
    from hhbus_common.errors import ParameterError
    with pytest.raises(ParameterError, match="electric_drive.reduction_ratio"):
        load_electric_drive(tmp_path)


def test_regeneration_end_vents_the_line_so_the_brake_is_not_answered_by_a_push(params):
    """Valve B moving back to DRIVE (sec. 5.1.2) opens the port that carried the accumulator's pressure
    to the reservoir: the braking bus is not pushed forward by it (it was, by +5.2 kN and a 0.87 m/s^2
    drop of deceleration in one step), and the line's compression energy is booked as a valve loss."""
    from hhbus_plant.dynamic_plant import DynamicPlant
    plant = DynamicPlant(params, 0.01, initial_speed=10.0)
    states, x_m, k = [], 1.0, 0
    for mode, steps in ((VALVE_MODE_REGENERATION, 150), (VALVE_MODE_DRIVE, 5)):
        for _ in range(steps):
            states.append(plant.step(DriverCommandSample(k, 0.0, 0.3, -0.3),
                                     HstCommandSample(k, x_m, 0.2, math.nan, mode), 0.0))
            x_m, k = states[-1].motor_displacement_fraction, k + 1
        if mode == VALVE_MODE_REGENERATION:
            valve_loss_before = plant.energy_balance()["valve_loss"]
    last_regen, first_drive = states[149], states[150]
    assert last_regen.valve_mode == VALVE_MODE_REGENERATION and first_drive.valve_mode == VALVE_MODE_DRIVE
    assert last_regen.pressure > 100e5 and last_regen.line_stored_energy > 100.0
    assert first_drive.pressure < 1e5  # the line starts at the reservoir, not at 160 bar
    brake_force = first_drive.friction_brake_force
    assert all(s.tractive_force < 0.01 * brake_force for s in states[150:])
    jerk = abs(first_drive.vehicle_acceleration - last_regen.vehicle_acceleration) / 0.01
    assert jerk < 10.0, jerk  # the friction brake takes over the same pedal: no lurch
    booked = plant.energy_balance()["valve_loss"] - valve_loss_before
    assert booked == pytest.approx(last_regen.line_stored_energy, rel=0.01)  # the vented C p^2 / 2 (and the 5 steps' own)
    e = plant.energy_balance()
    assert abs(e["residual"]) < 0.005 * abs(e["kinetic_change"]), e

"""The dynamic HST plant (issue 13; hhbus_plant.dynamic_plant, hhbus_plant.components).

Step responses against their linearised analytic solutions, the stiff limit against the
quasi-static plant, the energy balance on every built-in cycle, property tests of the step,
sensor seeding. No ROS.
"""
from __future__ import annotations

import math
from dataclasses import fields, replace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.linalg import expm

from hhbus_common.errors import ParameterError
from hhbus_common.signals import (PLANT_MODEL_DYNAMIC, DriverCommandSample, HstCommandSample,
                                  PlantStateSample)
from hhbus_plant import hydraulic_units as hu
from hhbus_plant.components import step_kernel as kernel
from hhbus_plant.components import wilson
from hhbus_plant.components.sensors import CHANNELS
from hhbus_plant.dynamic_plant import DynamicPlant, make_plant
from hhbus_plant.params import load_parameters
from hhbus_plant.plant import Plant

DT = 0.01


def _ideal(params):
    return replace(params, sensors=replace(params.sensors, ideal=True))


def _command(k, acc, brk, x_m=1.0, x_p=1.0):
    return DriverCommandSample(k, acc, brk, acc - brk), HstCommandSample(k, x_m, x_p, math.nan)


def _drive(plant, steps, acc, brk, x_m=1.0, x_p=1.0, grade=0.0):
    states = []
    for k in range(steps):
        driver, hst = _command(k, acc, brk, x_m, x_p)
        states.append(plant.step(driver, hst, grade))
    return states


# -- composition and parameters -------------------------------------------------------------
def test_make_plant_picks_the_model(params):
    assert isinstance(make_plant(params, DT, "dynamic"), DynamicPlant)
    assert isinstance(make_plant(params, DT, "quasi_static"), Plant)
    assert isinstance(make_plant(params, DT), DynamicPlant if params.plant.model == "dynamic" else Plant)
    with pytest.raises(ParameterError, match="plant model 'stiff'"):
        make_plant(params, DT, "stiff")
    state = make_plant(params, DT, "dynamic").initial_state()
    assert state.plant_model == PLANT_MODEL_DYNAMIC and state.step == 0


def test_bad_dynamics_yaml_names_the_key(tmp_path):
    from hhbus_common.data_directory import default_root
    import shutil

    shutil.copytree(default_root(), tmp_path / "maps")
    path = tmp_path / "maps" / "dynamics.yaml"
    text = path.read_text()
    path.write_text(text.replace("model: quasi_static", "model: stiff").replace("model: dynamic", "model: stiff"))
    with pytest.raises(ParameterError, match=r"dynamics.yaml: key 'plant.model' = 'stiff'"):
        load_parameters(tmp_path / "maps")
    path.write_text(text.replace("hose_bore_mm: 25.4", "hose_bore_mm: -1"))
    with pytest.raises(ParameterError, match=r"key 'line.hose_bore_mm' = -1 is outside"):
        load_parameters(tmp_path / "maps")
    path.unlink()
    with pytest.raises(ParameterError, match="dynamics.yaml: parameter file not found"):
        load_parameters(tmp_path / "maps")


def test_line_volume_and_bulk_modulus_from_the_yaml(params):
    line = params.dynamics.line
    assert line.volume == pytest.approx(line.hose_length * math.pi / 4 * line.hose_bore**2 + line.unit_dead_volume)
    assert 1.0e-3 < line.volume < 5.0e-3  # a few litres on a bus (DESIGN section 9)
    assert 0.5e9 <= line.effective_bulk_modulus <= 1.2e9  # oil + hose + air (DESIGN section 9)
    assert line.effective_bulk_modulus < line.oil_bulk_modulus


@given(pressure=st.floats(0.0, 4.2e7, allow_subnormal=False), speed=st.floats(1e-3, 400.0) | st.just(0.0),
       x=st.floats(0.1, 1.0))
@settings(max_examples=60, deadline=None)
def test_wilson_coefficients_are_the_written_model(pressure, speed, x):
    """components.wilson's coefficients against eq. 5.4-5.7 as the thesis writes them, from the raw
    parameters (C_s, C_v, C_f, T_c, mu, D); eq. 5.5 inverted round trip; the efficiencies' definitions."""
    params = load_parameters()
    for unit in (params.pump, params.motor):
        m = wilson.coefficients(unit)
        d, mu = unit.displacement, unit.oil_viscosity
        loss = unit.viscous_coefficient * mu * d * speed + unit.friction_coefficient * d * pressure + unit.constant_torque_loss
        assert wilson.torque_loss(*m[2:], pressure, speed) == pytest.approx(loss, rel=1e-12)
        assert wilson.leakage_flow(m.leakage_conductance, pressure) == pytest.approx(
            unit.slip_coefficient * d * pressure / mu, rel=1e-12, abs=1e-18)
        torque = float(hu.motor_torque(unit, pressure, x, speed))
        assert wilson.motor_pressure_for_torque(d, *m[2:], torque, x, speed) == pytest.approx(pressure, rel=1e-9, abs=1e-3)
        ideal_q, ideal_t = speed * x * d, x * d * pressure
        vol_p, mech_p = wilson.efficiencies(*m, pressure, x, speed, True)
        if ideal_q > 0.0 and ideal_t > 0.0:
            assert vol_p == pytest.approx(max(0.0, (ideal_q - m.leakage_conductance * pressure) / ideal_q), abs=1e-12)
            assert mech_p == pytest.approx(ideal_t / (ideal_t + loss), rel=1e-9)
        assert all(0.0 <= e <= 1.0 for e in (*wilson.efficiencies(*m, pressure, x, speed, False), vol_p, mech_p))


# -- step responses --------------------------------------------------------------------------
def _line(params, h=1e-3):
    """The kernel's constants (the line's among them) of a plant with substep h."""
    return DynamicPlant(replace(params, dynamics=replace(params.dynamics, substep=h)), DT)


def _line_substeps(plant, pressure, flow, steps):
    """`step_kernel._line_advance` `steps` times at the ideal flow `flow`: (pressure, the ideal work
    int p q dt, the leakage + relief energy, the last substep's mean relief flow)."""
    c, h = plant._constants, plant.h
    work = lost = 0.0
    for _ in range(steps):
        start = pressure
        pressure, mean, relief_flow, leakage, relief = kernel._line_advance(c, start, flow, h)
        work += mean * flow * h
        lost += leakage + relief
    return pressure, work, lost, relief_flow


def test_line_pressure_step_matches_its_exponential_and_energy_is_exact(params):
    plant = _line(params)
    line = plant.line
    g = line.leakage_conductance
    flow = 0.5 * params.transmission.relief_pressure * g  # steady state at half the relief setting
    tau = line.time_constant()
    pressure, work, dissipated, t = 0.0, 0.0, 0.0, 0.0
    while t < 3 * tau:
        pressure, w, lost, relief_flow = _line_substeps(plant, pressure, flow, 1)
        t += plant.h
        work += w
        dissipated += lost
        analytic = flow / g * (1.0 - math.exp(-t / tau))
        assert pressure == pytest.approx(analytic, rel=1e-9)
        assert relief_flow == 0.0
    assert work == pytest.approx(line.stored_energy(pressure) + dissipated, rel=1e-10)


def test_relief_characteristic_and_its_loss(params):
    plant = _line(params)
    line = plant.line
    g = line.leakage_conductance
    flow = 300e-3 / 60.0  # 300 L/min into a blocked line
    pressure, work, lost, relief_flow = _line_substeps(plant, 0.0, flow, 2000)
    p_c, k_r = line.cracking_pressure, line.relief_conductance
    steady = (flow + k_r * p_c) / (g + k_r)  # Q = G p + K_r (p - p_c)
    assert pressure == pytest.approx(steady, rel=1e-9)
    assert relief_flow == pytest.approx(k_r * (steady - p_c), rel=1e-6)
    override = params.dynamics.line.relief_override
    assert p_c < pressure < p_c + override * 1.2  # the override gradient: rated flow at +override
    assert work == pytest.approx(line.stored_energy(pressure) + lost, rel=1e-10)
    # the makeup check valves: no negative pressure difference, the charge circuit fills
    assert _line_substeps(plant, 0.0, -1e-3, 1)[0] == 0.0


def _second_order_step(wn, zeta, t):
    wd = wn * math.sqrt(1.0 - zeta * zeta)
    return 1.0 - math.exp(-zeta * wn * t) * (math.cos(wd * t) + zeta / math.sqrt(1.0 - zeta * zeta) * math.sin(wd * t))


def test_servo_step_response_matches_second_order(params):
    """A small step (no rate limit reached) follows the analytic second-order step response."""
    plant = DynamicPlant(_ideal(params), DT)
    step = -0.05
    for k in range(50):
        driver, hst = _command(k, 0.0, 1.0, x_m=1.0 + step, x_p=1.0 + step)
        state = plant.step(driver, hst, 0.0)
        t = (k + 1) * DT
        for servo, value in ((params.dynamics.motor_servo, state.motor_displacement_fraction),
                             (params.dynamics.pump_servo, state.pump_displacement_fraction)):
            analytic = 1.0 + step * _second_order_step(servo.natural_frequency, servo.damping_ratio, t)
            assert abs(value - analytic) <= 0.05 * abs(step), (k, value, analytic)


def test_servo_rate_and_position_limits(params):
    bus = replace(params, motor=replace(params.motor, min_displacement_fraction=0.1),
                  transmission=replace(params.transmission, displacement_rate_limit=2.5))
    plant = _line(bus)
    c, h = plant._constants, plant.h
    x, v, limited_seen = 1.0, 0.0, False
    for _ in range(1000):
        x_new, v = kernel._servo(c, kernel.C_MOTOR_PHI00, x, v, -5.0)  # far beyond the stop
        assert abs(x_new - x) <= 2.5 * h * (1 + 1e-12) and abs(v) <= 2.5
        assert 0.1 <= x_new <= 1.0
        limited_seen |= abs(x_new - x) == pytest.approx(2.5 * h)
        x = x_new
    assert limited_seen and x == 0.1 and v == 0.0


def test_pressure_step_response_matches_the_linearised_model(params):
    """The bus held by its brakes, an accelerator step: the line pressure rises to the pressure the
    demand asks for as the linear rotor-line-inverter model [p, w_em, T_em] predicts."""
    ideal = _ideal(params)
    plant = DynamicPlant(ideal, DT)
    states = _drive(plant, 100, 0.3, 1.0)
    p_ref = states[-1].pressure_reference
    assert p_ref > 50e5 and states[-1].vehicle_speed == 0.0
    pu, line, rotor = plant.pump_unit, plant.line, plant.rotor
    n, eta = ideal.transmission.gear_ratio, ideal.transmission.gear_efficiency
    a = pu.displacement / n  # pump flow per e-motor rad/s (x_p = 1)
    c, g, j, k_w = line.capacitance, line.leakage_conductance, rotor.rotor_inertia, rotor.speed_gain
    tau = ideal.dynamics.torque_time_constant
    b = g / a  # w_ref = b p
    k_p = (pu.displacement + pu.friction_per_pressure) / (n * eta)  # dT_load/dp
    k_v = pu.viscous_per_speed / n / (n * eta)  # dT_load/dw (cancelled by the feed-forward)
    # x = [p, w, T]: C p' = a w - G p;  J w' = T - L;  tau T' = T_cmd - T, with the pump load
    # L = k_p p + k_v w + L0 and the command T_cmd = (k_p p_ref + k_v w + L0) + J b p' + K (b p - w)
    load0 = (pu.constant + ideal.charge.pump_torque) / (n * eta)
    dp = np.array([-g / c, a / c, 0.0])
    rows = np.array([
        dp,
        [-k_p / j, -k_v / j, 1.0 / j],
        (np.array([k_w * b, k_v - k_w, -1.0]) + j * b * dp) / tau,
    ])
    constant = np.array([0.0, -load0 / j, (k_p * p_ref + load0) / tau])
    aug = np.zeros((4, 4))
    aug[:3, :3] = rows
    aug[:3, 3] = constant
    x0 = np.array([0.0, 0.0, 0.0, 1.0])
    for k, state in enumerate(states[:60]):
        analytic = (expm(aug * (k + 1) * DT) @ x0)[0]
        assert abs(state.pressure - analytic) <= 0.05 * p_ref, (k, state.pressure, analytic)
    assert states[-1].pressure == pytest.approx(p_ref, rel=0.01)


# -- the limit and the energy balance ---------------------------------------------------------
def _stiff(params):
    """Stiff oil, fast servos, a fast inverter, ideal sensors: the quasi-static plant's limit."""
    d = params.dynamics
    return replace(params, sensors=replace(params.sensors, ideal=True), dynamics=replace(
        d, line=replace(d.line, oil_bulk_modulus=1e11, hose_bulk_modulus=1e11, entrained_air_fraction=0.0),
        pump_servo=replace(d.pump_servo, natural_frequency=2 * math.pi * 40),
        motor_servo=replace(d.motor_servo, natural_frequency=2 * math.pi * 40),
        speed_loop_bandwidth=2 * math.pi * 50, torque_time_constant=0.0))


def _closed_loop(params, model, cycle_name, strategy="fixed"):
    """The closed loop of `strategy` on the `model` plant of `params` (make_plant's), the whole cycle,
    on the compiled loop: the plant stepped by its kernel, its states and energy balance equal to
    run_closed_loop's bit for bit (tests/test_compiled_loop.py; 5-10x faster)."""
    from hhbus_analysis.compare import with_plant_model
    from hhbus_analysis.compiled_loop import run_compiled
    from hhbus_driver.cycles import load_cycle

    result = run_compiled(load_cycle(cycle_name), with_plant_model(params, model), DT, variant=strategy).closed_loop()
    assert type(result.plant) is type(make_plant(params, DT, model))
    return result, result.plant.energy_balance()


def test_stiff_limit_cycle_energy_equals_the_quasi_static_plant(params):
    """The thesis' model (no issue-13 effects) with its whole-cycle losses on (the dynamic plant's
    units lose whenever they turn). What remains (~0.4 % on SORT 1, the dynamic plant lower) is
    mostly the rotor's kinetic energy, which the quasi-static plant drops when the HST does not
    drive and the dynamic rotor gives back through the line."""
    base = params.without_issue13_effects()
    base = replace(base, losses=replace(base.losses, whole_cycle=True))
    quasi, _ = _closed_loop(base, "quasi_static", "sort1")
    dynamic, balance = _closed_loop(_stiff(base), "dynamic", "sort1")
    e_q, e_d = quasi.summary()["energy_electric_kwh"], dynamic.summary()["energy_electric_kwh"]
    assert abs(e_d / e_q - 1.0) < 0.005, (e_q, e_d)
    assert abs(balance["residual"]) < 0.005 * balance["wheel"]


# whole cycles here (the dynamic plant's own terms: relief, leakage, line storage); the first
# seconds of every built-in cycle, both models and every variant: tests/test_energy_balance.py
@pytest.mark.parametrize("cycle", ["square", "sort1"])
def test_energy_balance_closes_on_whole_cycles(params, cycle):
    result, balance = _closed_loop(params, "dynamic", cycle)
    assert abs(balance["residual"]) < 0.005 * balance["wheel"], balance
    for term in ("emotor_loss", "gear_loss", "pump_loss", "motor_loss", "differential_loss", "charge_pump",
                 "relief", "leakage", "brake", "line_stored"):
        assert balance[term] >= -1e-6, term
    state = result.states[-1]
    assert state.energy_relief == pytest.approx(balance["relief"])
    assert state.line_stored_energy == pytest.approx(balance["line_stored"])


# -- properties of the step --------------------------------------------------------------------
_commands = st.tuples(st.floats(-0.5, 1.5) | st.just(math.nan), st.floats(-0.5, 1.5),
                      st.floats(-0.2, 1.2) | st.just(math.inf), st.floats(0.0, 1.2), st.floats(-0.35, 0.35))


@given(sequence=st.lists(_commands, min_size=1, max_size=40), initial_speed=st.floats(0.0, 25.0))
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_dynamic_step_no_nan_no_unflagged_limit_physical_storage(sequence, initial_speed):
    params = load_parameters()
    plant = DynamicPlant(params, DT, initial_speed=initial_speed)
    nan_allowed = {"hst_efficiency", "total_efficiency"}
    for k, (acc, brk, x_m, x_p, grade) in enumerate(sequence):
        # hold each command for 5 steps so the dynamics get somewhere
        for j in range(5):
            driver, hst = _command(5 * k + j, acc, brk, x_m, x_p)
            s = plant.step(driver, hst, grade)
            for f in fields(PlantStateSample):
                value = getattr(s, f.name)
                if isinstance(value, float) and f.name not in nan_allowed:
                    assert math.isfinite(value), (f.name, value)
            assert s.pressure >= 0.0 and s.line_stored_energy >= 0.0 and s.energy_relief >= 0.0
            assert s.pressure <= params.max_pressure or s.limit_pressure_relief
            assert s.emotor_speed <= params.emotor.max_speed or s.limit_emotor_speed
            assert s.pump_speed <= params.pump.max_speed or s.limit_pump_speed
            assert params.motor.min_displacement_fraction <= s.motor_displacement_fraction <= 1.0
            assert params.pump.min_displacement_fraction <= s.pump_displacement_fraction <= 1.0
            assert abs(s.motor_displacement_rate) <= params.transmission.displacement_rate_limit
            assert abs(s.emotor_torque) <= params.emotor.max_torque * (1 + 1e-9)
            assert s.vehicle_speed >= 0.0 and s.emotor_speed >= 0.0
    balance = plant.energy_balance()
    if balance["wheel"] > 1e3:
        assert abs(balance["residual"]) < 0.01 * balance["wheel"] + 50.0


def test_bad_commands_are_counted_and_never_reach_the_state(params):
    plant = DynamicPlant(params, DT)
    s = plant.step(DriverCommandSample(0, math.nan, 0.0, 0.0), HstCommandSample(0, math.inf, 2.0, math.nan), 0.0)
    assert s.rejected_commands == 1 and s.accelerator_pedal == 0.0
    assert s.motor_displacement_fraction <= 1.0 and s.pump_displacement_fraction <= 1.0


# -- sensors -------------------------------------------------------------------------------------
def _sensed(params, seed, steps=150):
    plant = DynamicPlant(params, DT, seed=seed)
    states = _drive(plant, steps, 0.4, 0.0, x_m=0.8)
    return np.array([[getattr(s, name) for name in CHANNELS] for s in states]), states


def test_sensor_channels_are_seeded_quantised_and_lagged(params):
    a, states = _sensed(params, 7)
    b, _ = _sensed(params, 7)
    c, _ = _sensed(params, 8)
    assert np.array_equal(a, b)  # the same seed, the same run, bit for bit
    assert not np.array_equal(a, c)
    s = params.sensors
    pressure_lsb = s.pressure_full_scale / 2.0**s.pressure_bits
    sensed_pressure = a[:, CHANNELS.index("sensed_pressure")]
    assert np.allclose(np.round(sensed_pressure / pressure_lsb) * pressure_lsb, sensed_pressure)
    true_pressure = np.array([st_.pressure for st_ in states])
    error = sensed_pressure - true_pressure
    assert 0.0 < np.std(error) < 5 * s.pressure_noise_fraction * s.pressure_full_scale + pressure_lsb
    # the wheel encoder times its pulse period: the reading is pulse / (integer ticks)
    pulse = 2 * math.pi * params.vehicle.wheel_radius / s.wheel_encoder_pulses_per_rev
    sensed_speed = a[:, CHANNELS.index("sensed_vehicle_speed")]
    moving = sensed_speed > 0.0
    ticks = pulse / sensed_speed[moving] * s.encoder_timer_frequency
    assert moving.sum() > 50 and np.allclose(ticks, np.round(ticks), rtol=0, atol=1e-6)
    # the speed channel lags the accelerating bus
    true_speed = np.array([st_.vehicle_speed for st_ in states])
    assert np.mean(sensed_speed[50:] - true_speed[50:]) < 0.0


def test_ideal_sensors_are_the_true_values(params):
    a, states = _sensed(_ideal(params), 7, steps=40)
    true = np.array([[s.vehicle_speed, s.motor_speed, s.emotor_speed, s.pressure, s.motor_displacement_fraction,
                      s.pump_displacement_fraction] for s in states])
    assert np.array_equal(a, true)


def test_dynamic_plant_is_deterministic(params):
    first = _drive(DynamicPlant(params, DT), 80, 0.5, 0.0, x_m=0.7)
    second = _drive(DynamicPlant(params, DT), 80, 0.5, 0.0, x_m=0.7)
    assert first == second

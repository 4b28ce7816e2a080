"""Physics core: road load, unit losses, e-motor, coupled HST evaluation, backward solver, plant."""
import math
import shutil
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from hhbus_plant import emotor as em
from hhbus_plant import hydraulic_units as hu
from hhbus_common.errors import ParameterError
from hhbus_plant.hst import evaluate_hst, max_tractive_torque
from hhbus_plant.params import BAR, RPM, default_parameter_directory, load_parameters
from hhbus_plant.plant import Plant
from hhbus_common.signals import DriverCommandSample, HstCommandSample
from hhbus_plant.solver import solve_backward
from hhbus_plant.vehicle import road_load, tractive_force, tractive_torque


def _cycle(speed, dt=0.1, grade=0.0):
    speed = np.asarray(speed, dtype=float)
    return SimpleNamespace(time=np.arange(speed.size) * dt, speed=speed,
                           acceleration=np.gradient(speed, dt), grade=grade, dt=dt)


def test_constant_speed_on_the_flat_needs_rolling_plus_aero_exactly(params):
    v = params.vehicle
    speed = 12.0
    expected = v.rolling_resistance_coefficient * v.mass * v.gravity + 0.5 * v.air_density * v.drag_coefficient * v.frontal_area * speed**2
    assert float(tractive_force(v, speed, 0.0)) == pytest.approx(expected, rel=1e-12)
    assert float(tractive_torque(v, speed, 0.0)) == pytest.approx(expected * v.wheel_radius, rel=1e-12)


def test_grade_adds_weight_component(params):
    v = params.vehicle
    alpha = math.atan(0.04)
    load = road_load(v, 10.0, alpha)
    assert float(load.grade) == pytest.approx(v.mass * v.gravity * math.sin(alpha))
    assert float(load.rolling) == pytest.approx(v.rolling_resistance_coefficient * v.mass * v.gravity * math.cos(alpha))


def test_wheel_energy_is_the_integral_of_force_times_speed(params):
    t = np.arange(0, 60, 0.05)
    speed = 8.0 * (1 - np.cos(2 * np.pi * t / 60))
    sol = solve_backward(_cycle(speed, 0.05), params)
    assert sol.energy_wheel_positive == pytest.approx(np.sum(np.maximum(sol.tractive_force * speed, 0)) * 0.05)
    # and the net wheel energy equals the road-load work plus the kinetic energy change (zero here)
    net = sol.energy_wheel_positive + sol.energy_wheel_negative
    road_work = np.sum(sol.road_load.total * speed) * 0.05
    assert net == pytest.approx(road_work, rel=1e-2)


def test_eq_5_12_round_trips(params):
    """Pump speed from motor speed (eq. 5.12) and back through the flows (eq. 5.6, 5.7)."""
    pressure, x_m, x_p, w_m = 200 * BAR, 0.6, 0.8, 150.0
    point = evaluate_hst(params, 2000.0, w_m / params.vehicle.differential_ratio * params.vehicle.wheel_radius, x_m, x_p)
    pressure = float(point.pressure)
    eta_vm = hu.motor_efficiency(params.motor, pressure, x_m, w_m).volumetric
    w_p = float(point.pump_speed)
    eta_vp = hu.pump_efficiency(params.pump, pressure, x_p, w_p).volumetric
    eq512 = w_m * (x_m * params.motor.displacement) / (x_p * params.pump.displacement) / (eta_vm * eta_vp)
    assert w_p == pytest.approx(float(eq512), rel=1e-9)
    assert float(hu.pump_flow(params.pump, pressure, x_p, w_p)) == pytest.approx(float(hu.motor_flow(params.motor, pressure, x_m, w_m)), rel=1e-12)


def test_pressure_solution_solves_eq_5_5(params):
    rng = np.random.default_rng(0)
    torque = rng.uniform(0, 800, 500)
    x = rng.uniform(params.motor.min_displacement_fraction, 1, 500)
    w = rng.uniform(0, params.motor.max_speed, 500)
    pressure = hu.solve_motor_pressure(params.motor, torque, x, w)
    eta_m = hu.motor_efficiency(params.motor, pressure, x, w).mechanical
    np.testing.assert_allclose(pressure * x * params.motor.displacement * eta_m, torque, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("unit_name,fn", [("pump", hu.pump_efficiency), ("motor", hu.motor_efficiency)])
def test_unit_efficiency_in_unit_interval_and_falls_with_displacement_at_fixed_torque(params, unit_name, fn):
    unit = getattr(params, unit_name)
    x = np.linspace(unit.min_displacement_fraction + 0.05, 1.0, 40)
    for torque in (100.0, 400.0):
        for speed in (50.0, 150.0):
            pressure = torque / (x * unit.displacement)  # same ideal torque at every displacement
            ok = pressure <= params.max_pressure
            eff = fn(unit, pressure[ok], x[ok], speed)
            assert np.all((eff.total > 0) & (eff.total <= 1))
            assert np.all(np.diff(eff.total) > 0), "efficiency must fall as displacement falls"


def test_unit_peak_efficiency_is_calibrated(params):
    for unit, fn in ((params.pump, hu.pump_efficiency), (params.motor, hu.motor_efficiency)):
        p = np.linspace(20, 350, 120)[:, None, None] * BAR
        x = np.linspace(0.1, 1, 46)[None, :, None]
        w = np.linspace(200, unit.max_speed / RPM, 60)[None, None, :] * RPM
        peak = float(np.max(fn(unit, p, x, w).total))
        assert 0.88 <= peak <= 0.92, (unit.name, peak)


def test_emotor_envelope_and_peak_efficiency(params):
    e = params.emotor
    assert float(em.max_torque(e, 100.0)) == pytest.approx(422.0)
    assert float(em.max_torque(e, 600.0)) == pytest.approx(151e3 / 600.0)
    assert float(em.max_torque(e, e.max_speed * 1.01)) == 0.0
    w = np.linspace(10, e.max_speed, 300)[None, :]
    t = np.minimum(np.linspace(1, 422, 200)[:, None], em.max_torque(e, w))
    eta = em.efficiency(e, t, w)
    assert 0.95 <= float(eta.max()) <= 0.965
    gen = em.efficiency(e, -t, w)
    assert np.all((gen >= 0) & (gen <= 1))
    # generating: battery receives less than the shaft gives
    assert np.all(em.electric_power(e, -t, w) > -t * w)


def test_backward_solver_matches_direct_per_sample_evaluation(params):
    t = np.arange(0, 40, 0.1)
    speed = np.clip(np.minimum(t, 40 - t) * 1.0, 0, 14)
    cycle = _cycle(speed, 0.1)
    sol = solve_backward(cycle, params, 0.7, 1.0, include_inertia=False)
    for k in (5, 50, 100, 150, 300):
        direct = evaluate_hst(params, float(sol.tractive_torque[k]), float(speed[k]), 0.7, 1.0)
        assert float(sol.hst.electric_power[k]) == pytest.approx(float(direct.electric_power), rel=1e-12)
        assert float(sol.hst.pressure[k]) == pytest.approx(float(direct.pressure), rel=1e-12)


def test_backward_solver_reports_limit_violations(params):
    speed = np.full(50, 0.97 * params.top_speed)  # Dm = Dp = 1 overspeeds the pump near top speed
    sol = solve_backward(_cycle(speed), params, 1.0, 1.0)
    assert sol.limit_counts()["limit_pump_speed"] == 50
    steep = solve_backward(_cycle(np.linspace(0, 5, 50), 0.1), params, 0.15, 1.0)
    assert steep.limit_counts()["limit_pressure_relief"] > 0


def test_energy_closes_through_the_chain(params):
    point = evaluate_hst(params, 2500.0, 8.0, 0.8, 1.0)
    wheel = float(point.wheel_power)
    assert 0 < wheel < float(point.emotor_mechanical_power) < float(point.electric_power)
    assert float(point.total_efficiency) == pytest.approx(wheel / float(point.electric_power))


def _write_params(tmp_path, file, old, new):
    src = default_parameter_directory()
    for path in src.glob("*.yaml"):  # every parameter file the loader may read
        shutil.copy(path, tmp_path / path.name)
    path = tmp_path / file
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))
    return tmp_path


@pytest.mark.parametrize("file,old,new,expect", [
    ("vehicle.yaml", "mass: 5600.0", "mass: -5600.0", "'vehicle.mass' = -5600 is outside"),
    ("vehicle.yaml", "mass: 5600.0", "mass: heavy", "'vehicle.mass' must be a number"),
    ("vehicle.yaml", "  mass: 5600.0", "  mas: 5600.0", "unknown key 'vehicle.mas'"),
    ("emotor.yaml", "  max_torque: 422.0", "", "'emotor.max_torque' is missing"),
    ("hydrostatic_transmission.yaml", "gear_ratio: 4.0", "gear_ratio: 6.5", "'transmission.gear_ratio' = 6.5 violates the e-motor speed limit"),
    ("hydrostatic_transmission.yaml", "oil:", "oyl:", "missing section 'oil'"),
])
def test_bad_parameter_files_are_rejected_with_the_key_named(tmp_path, file, old, new, expect):
    directory = _write_params(tmp_path, file, old, new)
    with pytest.raises(ParameterError) as info:
        load_parameters(directory)
    assert expect in str(info.value)
    assert file in str(info.value)


def test_parameter_hash_changes_with_content(tmp_path, params):
    directory = _write_params(tmp_path, "vehicle.yaml", "drag_coefficient: 0.70", "drag_coefficient: 0.71")
    assert load_parameters(directory).source_hash != params.source_hash


def _drive(plant, n, accelerator, brake=0.0, x_m=1.0, x_p=1.0, grade=0.0):
    state = plant.state
    for k in range(n):
        state = plant.step(DriverCommandSample(k, accelerator, brake, accelerator - brake),
                           HstCommandSample(k, x_m, x_p, math.nan), grade)
    return state


def test_plant_enforces_and_flags_limits(params):
    plant = Plant(params, 0.01)
    seen = set()
    state = plant.state
    for k in range(9000):
        state = plant.step(DriverCommandSample(k, 1.0, 0.0, 1.0), HstCommandSample(k, 1.0, 1.0, math.nan), 0.0)
        assert state.pressure <= params.max_pressure * (1 + 1e-9)
        assert state.pump_speed <= params.pump.max_speed * (1 + 1e-6)
        assert state.emotor_torque <= params.emotor.max_torque * (1 + 1e-6)
        assert state.emotor_mechanical_power <= params.emotor.max_power * (1 + 1e-6)
        assert state.motor_torque <= params.motor.rated_torque * (1 + 1e-9)  # issue 13: the rating holds
        seen |= {n for n in ("limit_motor_torque", "limit_pump_speed", "limit_emotor_power") if getattr(state, n)}
    # the pedal's full scale is the motor's 659 N*m rating (it binds before the 350 bar relief, 919 N*m
    # ideal, at Dm = 1): the rating is respected by the demand itself, not hit
    assert seen == {"limit_pump_speed", "limit_emotor_power"}
    assert state.vehicle_speed <= params.top_speed * 1.001
    assert state.limit_violations > 0
    # at half displacement the relief valve binds too (after the demand is held at the rating)
    plant = Plant(params, 0.01)
    flags = set()
    for k in range(300):
        state = plant.step(DriverCommandSample(k, 1.0, 0.0, 1.0), HstCommandSample(k, 0.5, 1.0, math.nan), 0.0)
        assert state.pressure <= params.max_pressure * (1 + 1e-9)
        flags |= {n for n in ("limit_pressure_relief", "limit_motor_torque") if getattr(state, n)}
    assert "limit_pressure_relief" in flags

    # a demand beyond the rating (a bench's pedal scale, say) is held at the rating and flagged
    plant = Plant(params, 0.01)
    plant.pedal_scale = 2.0   # the pedal asks twice the envelope's tractive torque
    for k in range(50):
        state = plant.step(DriverCommandSample(k, 1.0, 0.0, 1.0), HstCommandSample(k, 1.0, 1.0, math.nan), 0.0)
        assert state.limit_motor_torque and state.motor_torque <= params.motor.rated_torque * (1 + 1e-9)
    assert float(max_tractive_torque(params, 1.0)) == pytest.approx(
        params.motor.rated_torque * params.vehicle.differential_ratio * params.vehicle.differential_efficiency)


def test_plant_rejects_nan_and_clamps_out_of_range(params):
    plant = Plant(params, 0.01)
    s = plant.step(DriverCommandSample(0, math.nan, 0.0, 0.0), HstCommandSample(0, math.inf, 2.0, 0.0), 0.0)
    assert s.rejected_commands == 1
    assert all(math.isfinite(getattr(s, f)) for f in ("vehicle_speed", "pressure", "emotor_torque", "energy_electric"))
    assert s.pump_displacement_fraction <= 1.0


def test_plant_brakes_to_rest_and_holds(params):
    plant = Plant(params, 0.01, initial_speed=10.0)
    s = _drive(plant, 800, 0.0, brake=0.3)
    assert s.vehicle_speed == 0.0
    assert s.energy_friction_brake > 0.9 * 0.5 * params.vehicle.mass * 100 * 0.5
    s = _drive(plant, 100, 0.0, brake=0.3, grade=0.05)  # hill hold
    assert s.vehicle_speed == 0.0


@settings(max_examples=60, deadline=None)
@given(acc=st.floats(0, 1), brk=st.floats(0, 1), xm=st.floats(-1, 2), xp=st.floats(-1, 2),
       v0=st.floats(0, 20), grade=st.floats(-0.1, 0.1))
def test_plant_step_never_produces_nan_from_finite_input(params, acc, brk, xm, xp, v0, grade):
    plant = Plant(params, 0.01, initial_speed=v0)
    s = _drive(plant, 5, acc, brk, xm, xp, grade)
    for name in ("vehicle_speed", "vehicle_acceleration", "pressure", "pump_speed", "emotor_speed",
                 "emotor_torque", "emotor_electric_power", "energy_electric", "tractive_torque"):
        assert math.isfinite(getattr(s, name)), name


def test_max_tractive_torque_is_capacity_then_power_limited(params):
    low, high = max_tractive_torque(params, np.array([0.5, 18.0]))
    assert low > high
    w_w = 18.0 / params.vehicle.wheel_radius
    assert float(high) == pytest.approx(params.emotor.max_power / w_w)


def test_scalar_point_evaluation_equals_the_vectorised_one(params):
    from hhbus_plant.hst import LIMIT_NAMES, evaluate_hst_point
    rng = np.random.default_rng(7)
    n = 400
    torque = rng.uniform(-500, 6000, n)
    speed = rng.uniform(0, 1.1 * params.top_speed, n)
    x_m = rng.uniform(0.05, 1, n)
    x_p = rng.uniform(0.1, 1, n)
    acc_m = rng.uniform(-50, 50, n)
    acc_p = rng.uniform(-300, 300, n)
    vec = evaluate_hst(params, torque, speed, x_m, x_p, acc_m, acc_p)
    names = [f for f in vec.__dataclass_fields__]
    for i in range(n):
        pt = evaluate_hst_point(params, float(torque[i]), float(speed[i]), float(x_m[i]), float(x_p[i]), float(acc_m[i]), float(acc_p[i]))
        for name in names:
            a, b = float(getattr(vec, name)[i]), float(getattr(pt, name))
            assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, rel=1e-9, abs=1e-9), (name, i, a, b)
    assert {n for n in LIMIT_NAMES if np.any(getattr(vec, n))} == set(LIMIT_NAMES)


def test_scalar_max_tractive_torque_equals_vectorised(params):
    speeds = np.linspace(0, params.top_speed, 37)
    vec = max_tractive_torque(params, speeds)
    for v, expected in zip(speeds, vec):
        assert max_tractive_torque(params, float(v)) == pytest.approx(float(expected), rel=1e-12)


def test_scalar_road_load_equals_vectorised(params):
    for speed, grade in ((0.0, 0.0), (0.5, 0.03), (12.0, -0.04), (20.0, 0.0)):
        vec = road_load(params.vehicle, np.array(speed), np.array(grade))
        sca = road_load(params.vehicle, speed, grade)
        for name in ("rolling", "aerodynamic", "grade", "total"):
            assert getattr(sca, name) == pytest.approx(float(getattr(vec, name)), rel=1e-12, abs=1e-12)


def test_scalar_unit_losses_equal_vectorised_bit_for_bit(params):
    """hydraulic_units' float path (the plant's per-step calls) is numpy's result exactly, signed zeros,
    negative pressures, NaN and infinities included."""
    from hhbus_plant import hydraulic_units as hu

    values = [0.0, -0.0, 1e-300, -3.5, 2.5e7, 4.2e7, 123.456, math.inf, -math.inf, math.nan]
    with np.errstate(all="ignore"):  # numpy's inf - inf warnings; Python floats give the same NaN silently
        _check_unit_losses(params, hu, values)


def _check_unit_losses(params, hu, values):
    for unit in (params.motor, params.pump):
        for pressure in values:
            for speed in values:
                pairs = [(hu.leakage_flow(unit, pressure), hu.leakage_flow(unit, np.array(pressure))),
                         (hu.torque_loss(unit, pressure, speed), hu.torque_loss(unit, np.array(pressure), np.array(speed))),
                         (hu.motor_torque(unit, pressure, 0.7, speed), hu.motor_torque(unit, np.array(pressure), 0.7, np.array(speed))),
                         (hu.pump_flow(unit, pressure, 0.7, speed), hu.pump_flow(unit, np.array(pressure), 0.7, np.array(speed)))]
                for scalar, vector in pairs:
                    assert type(scalar) is float, (pressure, speed)
                    expected = float(vector)
                    assert (math.isnan(scalar) and math.isnan(expected)) or (
                        scalar == expected and math.copysign(1.0, scalar) == math.copysign(1.0, expected)), \
                        (unit, pressure, speed, scalar, expected)


def test_plant_evaluation_memo_returns_the_point_of_the_same_bits(params):
    """Plant._evaluate gives the last point again only for the same input bits: a run with the memo
    equals one without it state for state (a bus at rest, driving and braking), and a signed zero is
    another input."""
    from dataclasses import astuple

    from hhbus_plant.hst import evaluate_hst_point

    class Unmemoised(Plant):
        def _evaluate(self, torque, speed, x_m, x_p):
            self._last_evaluation = (None, None)
            return Plant._evaluate(self, torque, speed, x_m, x_p)

    runs = []
    for cls in (Plant, Unmemoised):
        plant, states = cls(params, 0.01), []
        for accelerator, brake, n in ((0.0, 1.0, 30), (0.6, 0.0, 200), (0.0, 0.0, 50), (0.0, 0.8, 300), (0.0, 1.0, 30)):
            for _ in range(n):
                states.append(_drive(plant, 1, accelerator, brake))
        runs.append([repr(astuple(s)) for s in states])  # repr: NaN and signed zeros compared too
    assert runs[0] == runs[1]
    plant = Plant(params, 0.01)
    first = plant._evaluate(0.0, 0.0, 1.0, 1.0)
    assert plant._evaluate(0.0, 0.0, 1.0, 1.0) is first
    other = plant._evaluate(-0.0, 0.0, 1.0, 1.0)
    assert other is not first and repr(astuple(other)) == repr(astuple(evaluate_hst_point(params, -0.0, 0.0, 1.0, 1.0)))


def test_plant_survives_denormal_speeds(params):
    """Found by hypothesis: a speed of 5e-324 m/s made a flow underflow to zero (division)."""
    for v0 in (5e-324, 1e-300, 1e-12):
        s = _drive(Plant(params, 0.01, initial_speed=v0), 3, 0.0, 0.0, 0.0, 0.0)
        assert math.isfinite(s.vehicle_speed) and s.vehicle_speed >= 0.0

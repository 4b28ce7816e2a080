"""The dynamic plant's compiled whole step (hhbus_plant.components.step_kernel.plant_step_kernel, with
the substep loop in it; issues 15, 25) against its oracle, the same source run as Python
(`DynamicPlant(..., compiled=False)`: every function of the kernel uncompiled,
`hhbus_common.kernels.uncompiled`): numba's semantics against CPython's on the one source.

Every PlantState field and every energy term of `energy_balance()`, and the plant's whole state
(`state_vector()`, STATE_NAMES), step by step, over whole short runs: a closed loop of sort1 with
regeneration and the freewheel coast policy (DRIVE, REGENERATION, DISCHARGE, the inverter off),
with the accumulator's heat transfer on and off, with the default (noisy) sensors and ideal ones;
scripted runs at the relief valve and at the speed limits; bad and non-float commands; random
command sequences (hypothesis). `step_row`, `replay` and `step` against each other (bit for bit);
the kernel's mode admission against `Plant._admissible_mode` over its input space; the row and
state layouts and the stale-source recompilation. Tolerance 1e-12 relative
plus 1e-12 of the quantity's scale over the run (numba's pow and CPython's may differ in the last
bit); in practice the rows agree bit for bit. Then the kernel run with NUMBA_DISABLE_JIT=1 (in a
subprocess) against the compiled kernel, bit for bit, and the scalar helpers the step uses
against the vectorised functions of the quasi-static plant (bit for bit). No ROS.
"""
from __future__ import annotations

import json
import math
import os
import pickle
import subprocess
import sys
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hhbus_common.signals import (VALVE_MODE_DISCHARGE, VALVE_MODE_DRIVE, VALVE_MODE_REGENERATION,
                                  DriverCommandSample, HstCommandSample, PlantStateSample)
from hhbus_plant.components.step_kernel import ROW_NAMES, STATE_NAMES
from hhbus_plant.dynamic_plant import DynamicPlant, sample_from_row
from hhbus_plant.params import load_parameters

ROOT = Path(__file__).resolve().parents[1]
DT = 0.01
RTOL = 1e-12


@pytest.fixture(scope="module")
def loop_commands(params):
    """The commands of a closed loop (fuzzy driver, fuzzy strategy with regeneration and the
    freewheel coast policy) over sort1's first 80 s (its second launch is assisted by the accumulator:
    a discharge begins above 15 % accelerator and 5 % state of charge, issue 24): (driver, hst, road
    grade) per step."""
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_driver.cycle_node import truncate_cycle
    from hhbus_driver.cycles import load_cycle
    from hhbus_hst_ctrl.strategies import make_strategy

    cycle = truncate_cycle(load_cycle("sort1", dt=DT), 80.0)
    strategy = make_strategy("fuzzy", params, DT, regeneration=True, coast_policy="freewheel")
    r = run_closed_loop(cycle, "fuzzy", params, DT, strategy=strategy)
    return [(d, h, ref.road_grade) for d, h, ref in zip(r.driver_commands, r.hst_commands, r.references)]


def _run(params, commands, compiled, initial_speed=0.0):
    """Step a plant through `commands`: per step (PlantStateSample, energy_balance(), internal states)."""
    plant = DynamicPlant(params, DT, initial_speed=initial_speed, compiled=compiled)
    assert plant.compiled is compiled
    rows = [(plant.initial_state(), plant.energy_balance(), _internal(plant))]
    for driver, hst, grade in commands:
        state = plant.step(driver, hst, grade)
        rows.append((state, plant.energy_balance(), _internal(plant)))
    return rows


def _internal(plant):
    """The plant's whole state by name (the compiled step's array; the Python step's attributes)."""
    return dict(zip(STATE_NAMES, plant.state_vector().tolist()))


def _columns(rows):
    """{quantity: values over the run} of the states' float fields, the energy terms and the
    internal states; and {field: values} of the exact (int and bool) fields."""
    floats, exact = {}, {}
    for state, balance, internal in rows:
        for f in fields(PlantStateSample):
            value = getattr(state, f.name)
            (floats if isinstance(value, float) else exact).setdefault(f.name, []).append(value)
        for name, value in balance.items():
            floats.setdefault(f"energy.{name}", []).append(value)
        for name, value in internal.items():
            floats.setdefault(f"internal.{name}", []).append(value)
    return ({k: np.array(v, dtype=float) for k, v in floats.items()}, exact)


def assert_kernel_equals_oracle(compiled_rows, oracle_rows) -> float:
    """Every quantity within RTOL relative + RTOL of its scale (its largest magnitude over the
    run; the balance residual's, the energy terms' it is the difference of), NaN where the oracle
    has NaN, the exact fields equal; returns the largest relative difference found."""
    assert len(compiled_rows) == len(oracle_rows)
    compiled, compiled_exact = _columns(compiled_rows)
    oracle, oracle_exact = _columns(oracle_rows)
    assert compiled_exact == oracle_exact
    assert compiled.keys() == oracle.keys()
    worst = 0.0
    # the balance residual is a difference of the energy terms: its rounding is theirs, at their scale
    terms = [w for n, w in oracle.items() if n.startswith("energy.") and n != "energy.residual"]
    term_scale = max((float(np.nanmax(np.abs(w), initial=0.0)) for w in terms), default=0.0)
    for name, want in oracle.items():
        got = compiled[name]
        np.testing.assert_array_equal(np.isnan(got), np.isnan(want), err_msg=name)
        finite = ~np.isnan(want)
        scale = float(np.max(np.abs(want[finite]), initial=0.0))
        if name == "energy.residual":
            scale = max(scale, term_scale)
        np.testing.assert_allclose(got[finite], want[finite], rtol=RTOL, atol=RTOL * scale, err_msg=name)
        diff = np.abs(got[finite] - want[finite])
        if diff.any():
            worst = max(worst, float(np.max(diff / np.maximum(np.abs(want[finite]), scale))))
    return worst


def _modes(rows):
    states = [state for state, _, _ in rows[1:]]
    return {mode: sum(s.valve_mode == mode for s in states)
            for mode in (VALVE_MODE_DRIVE, VALVE_MODE_REGENERATION, VALVE_MODE_DISCHARGE)}


# -- whole runs --------------------------------------------------------------------------------------

def test_closed_loop_commands_every_valve_mode_and_freewheel(params, loop_commands):
    compiled, oracle = _run(params, loop_commands, True), _run(params, loop_commands, False)
    worst = assert_kernel_equals_oracle(compiled, oracle)
    modes = _modes(oracle)
    assert all(count > 20 for count in modes.values()), modes       # every valve mode, for a while
    assert sum(not hst.emotor_enabled for _, hst, _ in loop_commands) > 100   # the inverter off
    states = [s for s, _, _ in oracle]
    assert any(s.sensed_pressure != s.pressure for s in states)     # noisy, quantised sensors
    assert max(s.accumulator_state_of_charge for s in states) > 0.05
    assert worst < RTOL
    # one argument type set in every mode (one machine code, the one setup compiles): no run compiles
    from hhbus_plant.components.step_kernel import plant_step_kernel
    _run(params, loop_commands[:50], True, initial_speed=3)              # an int speed, made a float
    assert len(plant_step_kernel.signatures) == 1, plant_step_kernel.signatures
    # the noise's block drawn again every NOISE_BLOCK steps (the run is longer than one)
    from hhbus_plant.components.sensors import NOISE_BLOCK
    assert len(loop_commands) > 2 * NOISE_BLOCK


def test_without_heat_transfer(params, loop_commands):
    adiabatic = replace(params, accumulator=replace(params.accumulator, thermal_time_constant=math.inf))
    compiled, oracle = _run(adiabatic, loop_commands, True), _run(adiabatic, loop_commands, False)
    assert DynamicPlant(adiabatic, DT).accumulator.heat_transfer is False
    assert DynamicPlant(params, DT).accumulator.heat_transfer is True
    assert_kernel_equals_oracle(compiled, oracle)
    assert _modes(oracle)[VALVE_MODE_REGENERATION] > 20
    assert oracle[-1][1]["accumulator_heat"] == 0.0


def _commands(sequence, hold=5):
    """[(accelerator, brake, x_m, x_p, grade, valve mode, e-motor on)] each held `hold` steps."""
    out = []
    for acc, brk, x_m, x_p, grade, mode, enabled in sequence:
        for _ in range(hold):
            k = len(out)
            out.append((DriverCommandSample(k, acc, brk, acc - brk),
                        HstCommandSample(k, x_m, x_p, math.nan, mode, enabled), grade))
    return out


def test_relief_valve_and_the_accumulator_full(params):
    # full pedal at a small motor displacement from rest: the pressure target above the limit and
    # the relief open; then regeneration braking
    drive = [(1.0, 0.0, 0.3, 1.0, 0.0, VALVE_MODE_DRIVE, True)] * 60
    brake = [(0.0, 1.0, 1.0, 0.2, -0.05, VALVE_MODE_REGENERATION, True)] * 40
    commands = _commands(drive + brake)
    compiled, oracle = _run(params, commands, True, initial_speed=0.0), _run(params, commands, False)
    assert_kernel_equals_oracle(compiled, oracle)
    states = [s for s, _, _ in oracle[1:]]
    assert any(s.limit_pressure_relief for s in states[:300])
    assert max(s.relief_flow for s in states) > 0.0 and oracle[-1][1]["relief"] > 0.0
    assert _modes(oracle)[VALVE_MODE_REGENERATION] > 0
    # a long steep downhill, regenerating: the accumulator fills and its relief spills (with the
    # gas's heat transfer and without: the two full-volume rules of AccumulatorBranch.exchange)
    downhill = _commands([(0.0, 0.5, 1.0, 0.2, -0.3, VALVE_MODE_REGENERATION, True)] * 100)
    for bus in (params, replace(params, accumulator=replace(params.accumulator, thermal_time_constant=math.inf))):
        oracle = _run(bus, downhill, False, initial_speed=15.0)
        assert_kernel_equals_oracle(_run(bus, downhill, True, initial_speed=15.0), oracle)
        assert oracle[-1][1]["accumulator_relief"] > 0.0
        assert max(s.accumulator_state_of_charge for s, _, _ in oracle) > 0.999


def test_speed_limits(params):
    # above the motor's top speed (governor), and a small pump displacement at speed (the
    # e-motor's and the pump's limits; the displacement cap acts), then the inverter off
    top = params.top_speed
    commands = _commands([(1.0, 0.0, 1.0, 0.15, 0.0, VALVE_MODE_DRIVE, True)] * 20
                         + [(1.0, 0.0, 1.0, 1.0, 0.1, VALVE_MODE_DRIVE, True)] * 10
                         + [(0.0, 0.0, 0.2, 0.2, 0.0, VALVE_MODE_DRIVE, False)] * 10)
    for initial_speed in (0.6 * top, 1.02 * top):
        oracle = _run(params, commands, False, initial_speed=initial_speed)
        assert_kernel_equals_oracle(_run(params, commands, True, initial_speed=initial_speed), oracle)
        states = [s for s, _, _ in oracle[1:]]
        assert any(s.limit_emotor_speed or s.limit_pump_speed for s in states)
        if initial_speed > top:
            assert any(s.limit_motor_speed for s in states)


def test_bad_commands(params):
    commands = _commands([(math.nan, 0.0, 1.0, 1.0, 0.0, VALVE_MODE_DRIVE, True),
                          (0.7, -0.2, math.inf, 1.5, 0.5, 7, True),
                          (1.3, 0.0, 0.5, 0.5, math.nan, VALVE_MODE_DISCHARGE, True),
                          (0.0, 0.6, 0.5, 0.5, 0.0, VALVE_MODE_REGENERATION, True)], hold=3)
    oracle = _run(params, commands, False, initial_speed=8.0)
    assert_kernel_equals_oracle(_run(params, commands, True, initial_speed=8.0), oracle)
    assert oracle[-1][0].rejected_commands == 9
    # commands that are not floats: an int pedal (taken), None and a word (held, counted), a float
    # or bool valve mode (the mode it equals), an int grade
    odd = [(DriverCommandSample(0, 1, None, 0.0), HstCommandSample(0, 0.5, "x", math.nan, 1.0, 1), 0),
           (DriverCommandSample(1, 0.2, 0, 0.0), HstCommandSample(1, 1, 0.8, math.nan, True, True), 0.01),
           (DriverCommandSample(2, "0.3", 0.0, 0.0), HstCommandSample(2, 0.7, 0.8, math.nan, None, False), -1)]
    oracle = _run(params, odd * 4, False, initial_speed=8.0)
    assert_kernel_equals_oracle(_run(params, odd * 4, True, initial_speed=8.0), oracle)
    assert 0 < oracle[-1][0].rejected_commands < 12


_random_commands = st.tuples(st.floats(0.0, 1.0), st.floats(0.0, 1.0), st.floats(0.0, 1.0), st.floats(0.0, 1.0),
                             st.floats(-0.1, 0.1), st.sampled_from((VALVE_MODE_DRIVE, VALVE_MODE_REGENERATION,
                                                                    VALVE_MODE_DISCHARGE)), st.booleans())


@given(sequence=st.lists(_random_commands, min_size=1, max_size=12), initial_speed=st.floats(0.0, 25.0),
       heat=st.booleans())
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_random_commands(params, sequence, initial_speed, heat):
    if not heat:
        params = replace(params, accumulator=replace(params.accumulator, thermal_time_constant=math.inf))
    commands = _commands(sequence, hold=8)
    assert_kernel_equals_oracle(_run(params, commands, True, initial_speed),
                                _run(params, commands, False, initial_speed))


# -- the kernel run uncompiled ---------------------------------------------------------------------

UNCOMPILED = r"""
import json, pickle, sys
sys.path[:0] = json.loads(sys.argv[1])
import numba
assert numba.config.DISABLE_JIT
from dataclasses import asdict
from hhbus_plant.dynamic_plant import DynamicPlant
from hhbus_plant.params import load_parameters
commands = pickle.loads(sys.stdin.buffer.read())
plant = DynamicPlant(load_parameters(), 0.01)
states = [asdict(plant.step(d, h, g)) for d, h, g in commands]
print(json.dumps({"states": states, "energy": plant.energy_balance()}))
"""


def test_kernel_equals_the_same_code_uncompiled(params, loop_commands):
    commands = loop_commands[:1800]   # DRIVE, freewheel and the first regeneration (from 17.4 s)
    src = [str(p) for p in sorted((ROOT / "ros2_ws" / "src").iterdir()) if p.is_dir()]
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    done = subprocess.run([sys.executable, "-c", UNCOMPILED, json.dumps(src)], input=pickle.dumps(commands),
                          capture_output=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr.decode()[-3000:]
    uncompiled = json.loads(done.stdout)
    plant = DynamicPlant(params, DT)
    states = [plant.step(d, h, g) for d, h, g in commands]
    assert _modes([None] + [(s, None, None) for s in states])[VALVE_MODE_REGENERATION] > 0
    for state, other in zip(states, uncompiled["states"]):
        for f in fields(PlantStateSample):
            a, b = getattr(state, f.name), other[f.name]
            assert a == b or (a != a and b != b), (state.step, f.name, a, b)
    assert plant.energy_balance() == uncompiled["energy"]


# -- the kernel's parts and the scalar helpers --------------------------------------------------------

def test_fsum_is_math_fsum_bit_for_bit():
    from hhbus_plant.components.step_kernel import _fsum

    rng = np.random.default_rng(15)
    cases = [rng.normal(0.0, 1.0, 11) * 10.0 ** rng.integers(-20, 20, 11) for _ in range(3000)]
    cases += [np.array([1e16, 1.0, -1e16, 1e-16]), np.array([1e-16, 1.0, 1e16]), np.zeros(5), np.array([]),
              np.array([0.1] * 10), np.array([1.0, 1e100, 1.0, -1e100]), np.array([-0.0, -0.0])]
    for values in cases:
        assert _fsum(values, len(values)) == math.fsum(values.tolist()), values
        assert _fsum(values, len(values) // 2) == math.fsum(values[:len(values) // 2].tolist())
    assert math.isnan(_fsum(np.array([1.0, math.nan]), 2)) and _fsum(np.array([1.0, math.inf]), 2) == math.inf


def test_scalar_envelope_and_interpolation_equal_numpy(params):
    from hhbus_plant import emotor as em
    from hhbus_plant.battery import interpolate, internal_resistance, open_circuit_voltage

    e = params.emotor
    rng = np.random.default_rng(16)
    w = np.concatenate([rng.uniform(-1.2 * e.max_speed, 1.2 * e.max_speed, 20000),
                        [0.0, -0.0, 1e-12, 1e-9, e.base_speed, np.nextafter(e.base_speed, 0.0), e.max_speed,
                         e.max_speed * (1 + 1e-9), np.nextafter(e.max_speed * (1 + 1e-9), np.inf), np.inf, -np.inf,
                         np.nan]])
    scalar = np.array([em.max_torque(e, float(x)) for x in w])
    assert isinstance(em.max_torque(e, 10.0), float)
    np.testing.assert_array_equal(scalar, em.max_torque(e, w))
    b = params.battery
    xp = b.state_of_charge_points
    x = np.concatenate([rng.uniform(-0.2, 1.2, 5000), xp, np.nextafter(xp, 2.0), np.nextafter(xp, -2.0),
                        [np.nan, np.inf, -np.inf, -0.0]])
    for fp in (b.open_circuit_voltage, b.internal_resistance, tuple(rng.uniform(0.0, 1.0, len(xp)))):
        np.testing.assert_array_equal(np.array([interpolate(float(q), xp, fp) for q in x]), np.interp(x, xp, fp))
    assert open_circuit_voltage(b, 0.5) == float(np.interp(0.5, xp, b.open_circuit_voltage))
    assert internal_resistance(b, np.float32(0.25)) == float(np.interp(0.25, xp, b.internal_resistance))


def test_constants_are_the_components_numbers(params):
    from hhbus_plant.components.step_kernel import CONSTANT_NAMES, N_OUT, OUT_NAMES, pack_constants

    plant = DynamicPlant(params, DT)
    c = dict(zip(CONSTANT_NAMES, plant._constants.tolist()))
    assert len(CONSTANT_NAMES) == len(set(CONSTANT_NAMES)) and N_OUT == len(OUT_NAMES) == len(set(OUT_NAMES))
    assert c["h"] == plant.h and c["line_capacitance"] == plant.line.capacitance
    assert c["pump_phi01"] == plant.pump_servo.phi01 and c["motor_rate_limit"] == plant.motor_servo.rate_limit
    assert c["rotor_inertia"] == plant.rotor.rotor_inertia and c["valve_coefficient"] == plant.accumulator.valve_coefficient
    for name, unit in (("pump", plant.pump_unit), ("motor", plant.motor_unit)):   # wilson.WilsonUnit by field
        assert all(c[f"{name}_{field}"] == value for field, value in unit._asdict().items())
    with pytest.raises(KeyError, match="missing"):
        pack_constants({name: 0.0 for name in CONSTANT_NAMES[1:]})


def test_sensor_noise_drawn_in_blocks_is_the_per_step_stream(params):
    """The plant draws the sensors' noise NOISE_BLOCK steps at a time: the generator's stream, as one
    draw per step would give it; the noise reaches the sensed channels."""
    from hhbus_plant.components.sensors import CHANNELS, NOISE_BLOCK

    plant = DynamicPlant(params, DT)
    assert not plant.sensors.ideal
    rng = np.random.Generator(np.random.PCG64(plant.sensors.seed))
    per_step = np.array([rng.standard_normal(len(CHANNELS)) for _ in range(2 * NOISE_BLOCK)])
    blocks = []
    pressures = set()
    for k in range(2 * NOISE_BLOCK):
        row = plant.step_row(0.0, 1.0, 1.0, 1.0, VALVE_MODE_DRIVE, True, 0.0)
        pressures.add(float(row[ROW_NAMES.index("sensed_pressure")]))
        if k % NOISE_BLOCK == 0:
            blocks.append(plant._noise.copy())
    np.testing.assert_array_equal(np.concatenate(blocks), per_step)
    assert len(pressures) > 10     # the noise reaches the channel


def test_state_sample_equals_the_constructors(params, loop_commands):
    plant = DynamicPlant(params, DT)
    for driver, hst, grade in loop_commands[:300]:
        state = plant.step(driver, hst, grade)
    built = PlantStateSample(**{f.name: getattr(state, f.name) for f in fields(PlantStateSample)})
    assert built == state and hash(built) == hash(state) and repr(built) == repr(state)
    assert set(vars(state)) == set(vars(built))               # signals.from_fields: every field, no other
    assert replace(state, step=-1).step == -1 and pickle.loads(pickle.dumps(state)).step == state.step
    with pytest.raises(AttributeError):
        state.step = 0                                       # frozen


# -- the whole step's parts, its row and its layouts --------------------------------------------------

def test_ideal_sensors(params, loop_commands):
    ideal = replace(params, sensors=replace(params.sensors, ideal=True))
    commands = loop_commands[:600]
    oracle = _run(ideal, commands, False)
    assert_kernel_equals_oracle(_run(ideal, commands, True), oracle)
    assert all(s.sensed_pressure == s.pressure for s, _, _ in oracle)


def test_step_row_equals_step(params, loop_commands):
    """`step_row` (no sample) gives the row of the sample `step` gives, bit for bit, compiled and
    not; the state is the same after either; `sample_from_row` makes the sample of the row."""
    for compiled in (True, False):
        by_step, by_row = DynamicPlant(params, DT, compiled=compiled), DynamicPlant(params, DT, compiled=compiled)
        for driver, hst, grade in loop_commands[:1500]:
            state = by_step.step(driver, hst, grade)
            row = by_row.step_row(*_numbers(driver, hst, grade))
            values = row.tolist()
            want = [float(getattr(state, name)) for name in ROW_NAMES]
            assert all(a == b or (a != a and b != b) for a, b in zip(values, want)), (compiled, state.step)
            rebuilt = sample_from_row(row)
            assert rebuilt == state
            assert [type(getattr(rebuilt, n)) for n in ROW_NAMES] == [type(getattr(state, n)) for n in ROW_NAMES]
        np.testing.assert_array_equal(by_step.state_vector(), by_row.state_vector())
        assert by_step.energy_balance() == by_row.energy_balance()
    # a compiled plant reset mid-run starts again as a fresh one
    plant, fresh = DynamicPlant(params, DT), DynamicPlant(params, DT)
    for driver, hst, grade in loop_commands[:200]:
        plant.step(driver, hst, grade)
    plant.reset()
    for driver, hst, grade in loop_commands[:1200]:
        a, b = plant.step_row(*_numbers(driver, hst, grade)).copy(), fresh.step(driver, hst, grade)
        np.testing.assert_array_equal(a, [float(getattr(b, name)) for name in ROW_NAMES])
    np.testing.assert_array_equal(plant.state_vector(), fresh.state_vector())


def _numbers(driver, hst, grade):
    return (driver.accelerator_pedal, driver.brake_pedal, hst.motor_displacement_fraction,
            hst.pump_displacement_fraction, hst.valve_mode, hst.emotor_enabled, grade)


def test_mode_admission_is_the_quasi_static_plants(params):
    """The dynamic plant's and the quasi-static plant's valve-mode admission (both step_kernel.admitted_mode)
    against the rule of section 5.1 written out here, over the whole input space: every requested
    mode, pedals at and around 0, speeds at the standstill and regeneration thresholds, gas pressures
    at precharge x 1.02 and the maximum x (1 - 1e-6), demands at the accumulator's torque capacity
    (hydraulic_units.motor_torque at full displacement; each at the boundary and one ulp either side),
    and a random sample."""
    from hhbus_plant import hydraulic_units as hu
    from hhbus_plant import quasi_static_kernel as qs
    from hhbus_plant.components.step_kernel import admissible_mode
    from hhbus_plant.plant import STANDSTILL_SPEED, Plant
    from hhbus_plant.vehicle import motor_speed_from_vehicle

    plant = DynamicPlant(params, DT)
    c, a, v = plant._constants, params.accumulator, params.vehicle
    c_qs = Plant(params, DT)._constants

    def rule(requested, acc, brk, speed, demand, p):
        if requested == VALVE_MODE_REGENERATION and brk > 0.0 and speed >= a.min_regeneration_speed \
                and p < a.max_pressure * (1 - 1e-6):
            return VALVE_MODE_REGENERATION
        if requested == VALVE_MODE_DISCHARGE and acc > 0.0 and p > a.precharge_pressure * 1.02 \
                and speed > STANDSTILL_SPEED and 0.0 < demand <= capacity(p, speed):
            return VALVE_MODE_DISCHARGE
        return VALVE_MODE_DRIVE

    def around(x):
        return (np.nextafter(x, -np.inf), x, np.nextafter(x, np.inf))

    def capacity(p, speed):
        w_m = motor_speed_from_vehicle(v, speed)
        return float(hu.motor_torque(params.motor, p, 1.0, w_m)) * v.differential_ratio * v.differential_efficiency

    pedals = (0.0, 5e-324, 0.3, 1.0)
    speeds = (0.0, *around(STANDSTILL_SPEED), *around(a.min_regeneration_speed), 12.0, 30.0)
    pressures = (*around(a.precharge_pressure * 1.02), 0.5 * (a.precharge_pressure + a.max_pressure),
                 *around(a.max_pressure * (1 - 1e-6)), a.max_pressure)
    rng = np.random.default_rng(6)
    cases = []
    for p in pressures:
        for speed in speeds:
            demands = (-1.0, 0.0, 5e-324, *around(capacity(p, speed)), 1e6)
            for requested in (VALVE_MODE_DRIVE, VALVE_MODE_REGENERATION, VALVE_MODE_DISCHARGE):
                cases += [(requested, acc, brk, speed, demand, p) for acc in pedals for brk in pedals
                          for demand in demands]
    for _ in range(20000):
        p = rng.uniform(0.9 * a.precharge_pressure, 1.05 * a.max_pressure)
        speed = rng.uniform(0.0, 25.0)
        cases.append((int(rng.integers(0, 3)), rng.uniform(0.0, 1.0), rng.uniform(0.0, 1.0), speed,
                      capacity(p, speed) * rng.uniform(-0.1, 1.2), p))
    counts = {}
    for requested, acc, brk, speed, demand, p in cases:
        acc, brk, speed, demand, p = float(acc), float(brk), float(speed), float(demand), float(p)
        want = rule(requested, acc, brk, speed, demand, p)
        got = admissible_mode(c, requested, acc, brk, speed, demand, p)
        assert got == want == qs.admissible_mode(c_qs, requested, acc, brk, speed, demand, p), \
            (requested, acc, brk, speed, demand, p)
        counts[(requested, want)] = counts.get((requested, want), 0) + 1
    for requested in (VALVE_MODE_REGENERATION, VALVE_MODE_DISCHARGE):   # admitted and refused, both
        assert counts[(requested, requested)] > 100 and counts[(requested, VALVE_MODE_DRIVE)] > 100


def test_kernel_scalar_parts_equal_the_python_ones(params):
    """The whole step's own helpers against the functions they mirror, bit for bit: the tractive
    limit (hst.max_tractive_torque), the e-motor's envelope, the battery's tables, the gas's stored
    energy; the sensors' kernel table against SensorSet's channels."""
    from hhbus_plant import accumulator as ac
    from hhbus_plant import emotor as em
    from hhbus_plant.battery import interpolate
    from hhbus_plant.components import step_kernel as k
    from hhbus_plant.components.sensors import CHANNELS, SensorSet
    from hhbus_plant.hst import max_tractive_torque

    plant = DynamicPlant(params, DT)
    c = plant._constants
    rng = np.random.default_rng(61)
    speeds = np.concatenate([rng.uniform(0.0, 1.3 * params.top_speed, 5000), [0.0, 1e-12, 1e-9, params.top_speed]])
    for speed in speeds.tolist():
        assert k._max_tractive_torque(c, speed) == max_tractive_torque(params, speed), speed
    e = params.emotor
    for w in np.concatenate([rng.uniform(-1.2 * e.max_speed, 1.2 * e.max_speed, 5000),
                             [0.0, e.base_speed, e.max_speed, e.max_speed * (1 + 1e-9)]]).tolist():
        assert k._envelope(c, w) == em.scalar_max_torque(e, w), w
    b = params.battery
    xp, fp = np.array(b.state_of_charge_points), np.array(b.open_circuit_voltage)
    for x in np.concatenate([rng.uniform(-0.2, 1.2, 3000), xp, np.nextafter(xp, 2.0), [np.nan]]).tolist():
        got, want = k._interpolate(x, xp, fp, len(xp)), interpolate(x, b.state_of_charge_points, b.open_circuit_voltage)
        assert got == want or (got != got and want != want), x
    a = params.accumulator
    for p in rng.uniform(a.precharge_pressure, a.max_pressure, 2000).tolist():
        assert k._adiabatic_stored_energy(c, p) == ac.stored_energy(a, p)
    table = SensorSet(params, DT).kernel_table()
    assert table.shape == (len(CHANNELS), len(k.SENSOR_COLUMNS)) == (k.SENSOR_CHANNELS, 9)
    assert table[:2, k.T_ENCODER].all() and not table[2:, k.T_ENCODER].any()


def test_layouts(params):
    from hhbus_common.signals import PLANT_MODEL_DYNAMIC, VALVE_MODES
    from hhbus_plant.components import step_kernel as k
    from hhbus_plant.components.sensors import CHANNELS
    from hhbus_plant.dynamic_plant import ENERGY_TERMS

    assert ROW_NAMES == tuple(f.name for f in fields(PlantStateSample))       # generated, one place
    assert k.row_layout_key() == k.ROW_LAYOUT_KEY                              # the compiled code's layout
    assert len(set(STATE_NAMES)) == len(STATE_NAMES) == k.N_STATE
    assert all(getattr(k, "R_" + name.upper()) == i for i, name in enumerate(ROW_NAMES))
    assert all(getattr(k, "S_" + name.upper()) == i for i, name in enumerate(STATE_NAMES))
    assert ENERGY_TERMS is k.ENERGY_TERMS and len(CHANNELS) == k.SENSOR_CHANNELS
    assert ROW_NAMES[k.R_SENSED:k.R_SENSED + len(CHANNELS)] == CHANNELS
    assert VALVE_MODES == (0, 1, 2) and PLANT_MODEL_DYNAMIC == 1                # the kernel's literals
    state = DynamicPlant(params, DT).step(DriverCommandSample(0, 0.4, 0.0, 0.4),
                                          HstCommandSample(0, 1.0, 1.0, math.nan, VALVE_MODE_DRIVE))
    assert state.plant_model == PLANT_MODEL_DYNAMIC and type(state.valve_mode) is int
    assert type(state.limit_pressure_relief) is bool and type(state.step) is int and state.step == 1


def _command_array(commands):
    from hhbus_common.signals import VALVE_MODES

    return np.array([(d.accelerator_pedal, d.brake_pedal, h.motor_displacement_fraction, h.pump_displacement_fraction,
                      h.valve_mode if h.valve_mode in VALVE_MODES else -1, float(bool(h.emotor_enabled)), g)
                     for d, h, g in commands], dtype=float)


@pytest.mark.parametrize("ideal", [False, True])
def test_replay_equals_the_steps(params, loop_commands, ideal):
    """`replay` (one compiled loop over a command array, rows out: the plant's half of a compiled
    closed loop) gives the rows of `step_row` one by one, bit for bit, and the plant steps on
    after it as after those steps; across the sensors' noise blocks; the oracle's replay too."""
    if ideal:
        params = replace(params, sensors=replace(params.sensors, ideal=True))
    commands = loop_commands[:2600]
    replayed, stepped = DynamicPlant(params, DT), DynamicPlant(params, DT, compiled=False)
    pieces = [replayed.replay(_command_array(part)) for part in (commands[:700], commands[700:2500])]
    rows = np.concatenate(pieces)
    want = np.array([stepped.step_row(*_numbers(*command)).copy() for command in commands[:2500]])
    assert_rows_close(rows, want)
    for command in commands[2500:]:   # stepping on, both
        assert_rows_close(replayed.step_row(*_numbers(*command))[None], stepped.step_row(*_numbers(*command))[None])
    assert_rows_close(replayed.state_vector()[None], stepped.state_vector()[None])
    again = DynamicPlant(params, DT)
    np.testing.assert_array_equal(again.replay(_command_array(commands[:2500])), rows)   # bit for bit, compiled
    oracle_rows = DynamicPlant(params, DT, compiled=False).replay(_command_array(commands[:300]))
    np.testing.assert_array_equal(oracle_rows, want[:300])
    with pytest.raises(ValueError, match="shape"):
        again.replay(np.zeros((3, 6)))


def assert_rows_close(got, want):
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    scale = np.nanmax(np.abs(want), axis=0, initial=0.0)
    finite = ~np.isnan(want)
    np.testing.assert_array_less(np.abs(got - want)[finite], (RTOL * np.maximum(np.abs(want), scale) + 1e-300)[finite])


def test_stale_sources_recompile(params, monkeypatch):
    """numba's cache follows step_kernel.py only: machine code compiled from other sources (the row's
    layout in signals.py, the Wilson model, hhbus_common.kernels: its row_layout_key() not
    ROW_LAYOUT_KEY) is dropped from the cache, every kernel of the module, and what the process has
    compiled is recompiled, callees first; once per process."""
    from numba.core.dispatcher import Dispatcher

    from hhbus_plant.components import step_kernel as k

    kernels = [v for v in vars(k).values() if isinstance(v, Dispatcher) and v.py_func.__module__ == k.__name__]
    flushed, recompiled = [], []
    for kernel in kernels:
        monkeypatch.setattr(kernel, "recompile", lambda kernel=kernel: recompiled.append(kernel))
        monkeypatch.setattr(kernel._cache, "flush", lambda kernel=kernel: flushed.append(kernel))
    monkeypatch.setattr(k, "_FRESH", False)
    DynamicPlant(params, DT)
    assert recompiled == flushed == []
    monkeypatch.setattr(k, "_FRESH", False)
    monkeypatch.setattr(k, "ROW_LAYOUT_KEY", k.ROW_LAYOUT_KEY + 1)
    DynamicPlant(params, DT)
    assert flushed == kernels and k._plant_step in kernels and k.wilson.torque_loss not in kernels
    assert k.plant_step_kernel in recompiled and k.row_layout_key in recompiled
    assert recompiled == [kernel for kernel in kernels if kernel in recompiled]   # callees first
    DynamicPlant(params, DT)
    assert flushed == kernels                                                  # once per process

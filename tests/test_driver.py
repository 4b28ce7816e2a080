"""Fuzzy driver (thesis section 7.3): pedal maps, maps/driver.fis (fig 7.11), closed loop."""
import math
import re
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hhbus_driver import pedal_maps as pm
from hhbus_driver.cycles import load_cycle
from hhbus_common.data_directory import DataDirectory
from hhbus_driver.driver import FuzzyDriver, make_driver
from hhbus_fuzzy.fis import read_fis
from hhbus_plant.hst import max_tractive_torque
from hhbus_plant.params import load_parameters
from hhbus_plant.plant import Plant
from hhbus_common.signals import CycleReferenceSample

ROOT = Path(__file__).resolve().parents[1]
FIS = ROOT / "maps" / "driver.fis"


@pytest.fixture(scope="module")
def params():
    return load_parameters().with_plant("quasi_static")  # the quasi-static plant's numbers, whatever the default


@pytest.fixture(scope="module")
def system():
    return read_fis(FIS)


# Fig 7.11 transcribed from the thesis text (section 7.3): acceleration row -> consequent per
# velocity column VeryLow, Low, LowHigh, MedLow, Med, MedHigh, HighLow, High, VeryHigh.
VEL = ["VeryLow", "Low", "LowHigh", "MedLow", "Med", "MedHigh", "HighLow", "High", "VeryHigh"]
ACC = ["NegVeryHigh", "NegHigh", "NegMed", "NegLow", "NegVeryLow", "Zero",
       "PosVeryLow", "PosLow", "PosMed", "PosHigh", "PosVeryHigh"]
TABLE_TEXT = """
NegVeryHigh BrakeVeryLow BrakeVeryLow BrakeVeryLow BrakeVeryLow BrakeVeryLow BrakeVeryLow BrakeVeryLow BrakeVeryLow BrakeVeryLow
NegHigh BrakeVeryLow BrakeVeryLow BrakeVeryLow BrakeVeryLow BrakeVeryLow BrakeVeryLow BrakeVeryLow BrakeVeryLow BrakeVeryLow
NegMed BrakeVeryLow BrakeVeryLow BrakeVeryLow BrakeVeryLow BrakeVeryLow BrakeVeryLow BrakeVeryLow BrakeVeryLow BrakeVeryLow
NegLow Zero Zero Zero Zero Zero Zero Zero Zero Zero
NegVeryLow Zero Zero Zero Zero Zero Zero Zero Zero Zero
Zero Zero Zero Zero AccVeryLow AccLow AccLow AccMed AccHigh AccVeryHigh
PosVeryLow AccVeryLow AccVeryLow AccVeryLow AccVeryLow AccLow AccMed AccHigh AccVeryHigh AccVeryHigh
PosLow AccLow AccLow AccLow AccMed AccHigh AccVeryHigh AccVeryHigh AccVeryHigh AccVeryHigh
PosMed AccMed AccMed AccMed AccHigh AccVeryHigh AccVeryHigh AccVeryHigh AccVeryHigh AccVeryHigh
PosHigh AccHigh AccHigh AccHigh AccVeryHigh AccVeryHigh AccVeryHigh AccVeryHigh AccVeryHigh AccVeryHigh
PosVeryHigh AccVeryHigh AccVeryHigh AccVeryHigh AccVeryHigh AccVeryHigh AccVeryHigh AccVeryHigh AccVeryHigh AccVeryHigh
"""
TABLE = {row.split()[0]: row.split()[1:] for row in TABLE_TEXT.strip().splitlines()}


def test_transcribed_table_shape():
    assert list(TABLE) == ACC and all(len(v) == 9 for v in TABLE.values())


def _raw_fis(path):
    """Term names per variable and rule rows, parsed straight from the .fis text."""
    text = path.read_text()
    sections = re.split(r"^\[(\w+)\]\s*$", text, flags=re.M)[1:]
    variables, rules = [], []
    for name, body in zip(sections[::2], sections[1::2]):
        if name.startswith(("Input", "Output")):
            variables.append(re.findall(r"^MF\d+='([^']+)'", body, flags=re.M))
        elif name == "Rules":
            for line in body.strip().splitlines():
                ante, cons = line.split(",")
                cons, _, _ = cons.partition("(")
                rules.append(([int(x) for x in ante.split()], [int(x) for x in cons.split()]))
    return variables, rules


def test_fig_7_11_rules_present_exactly():
    (acc_terms, vel_terms, err_terms, out_terms), rules = _raw_fis(FIS)
    assert acc_terms == ACC and vel_terms == VEL
    table_rules = {}
    error_rules = []
    for ante, cons in rules:
        if ante[1]:
            assert ante[0] and ante[2] == 0, "fig 7.11 rules do not depend on the error"
            key = (acc_terms[ante[0] - 1], vel_terms[ante[1] - 1])
            assert key not in table_rules, f"duplicate rule for {key}"
            table_rules[key] = out_terms[cons[0] - 1]
        else:
            assert ante[1] == 0 and ante[2] > 0
            error_rules.append((acc_terms[ante[0] - 1] if ante[0] else None, err_terms[ante[2] - 1],
                                out_terms[cons[0] - 1]))
    assert len(table_rules) == 99
    for acc, row in TABLE.items():
        for vel, label in zip(VEL, row):
            assert table_rules[(acc, vel)] == label, (acc, vel)
    # error rules: too slow (error < 0) -> accelerator, too fast -> brake; never the other pedal than
    # the reference's acceleration allows (issue 24: no brake-to-accelerator jab at the end of a stop)
    assert error_rules
    for acc, err, label in error_rules:
        assert (err.startswith("Neg") and label.startswith("Acc")) or (err.startswith("Pos") and label.startswith("Brake"))
        if label.startswith("Acc"):
            assert acc is not None and ACC.index(acc) >= ACC.index("NegVeryLow"), (acc, err, label)
        else:
            assert acc is not None and ACC.index(acc) <= ACC.index("Zero"), (acc, err, label)


def test_fis_loads_and_matches_generator(params, system):
    assert system.input_names == ("acceleration", "velocity", "error")
    assert system.output_names == ("pedal",)
    assert (system.outputs[0].lo, system.outputs[0].hi) == (-1.0, 1.5)  # above 1: the AccFull shoulder only
    assert len(system.rules) == 99 + 22
    sys.path.insert(0, str(ROOT / "tools"))
    try:
        import make_driver_fis
    finally:
        sys.path.remove(str(ROOT / "tools"))
    fresh = make_driver_fis.build(params)
    thesis, committed = make_driver_fis.build_thesis(params), read_fis(ROOT / "maps" / "driver_thesis.fis")
    assert len(committed.rules) == 99  # fig 7.11 alone
    assert [r.antecedent + r.consequent for r in thesis.rules] == [r.antecedent + r.consequent for r in committed.rules]
    assert [r.antecedent + r.consequent for r in fresh.rules] == [r.antecedent + r.consequent for r in system.rules]
    for a, b in zip(fresh.inputs + fresh.outputs, system.inputs + system.outputs):
        assert a.term_names == b.term_names
        for ta, tb in zip(a.terms, b.terms):
            assert ta.kind == tb.kind and np.allclose(ta.params, tb.params, atol=1e-9), (a.name, ta.name)
    assert DataDirectory.resolve().driver_fis.resolve() == FIS.resolve()


def _road_force(params, v):
    veh = params.vehicle
    return (veh.rolling_resistance_coefficient * veh.mass * veh.gravity * (v > 1e-3)
            + 0.5 * veh.air_density * veh.drag_coefficient * veh.frontal_area * v * v)


def test_pedal_maps_hand_calculation(params):
    veh = params.vehicle
    # 40 km/h, 0.6 m/s^2 (the thesis' example: ~50 % in fig 7.5, 45 kW over its 122 hp diesel):
    # ours ~41 %, 45 kW over the 110 kW the HST gives there at the motor's rated torque
    v, a = 40 / 3.6, 0.6
    f_t = veh.mass * a + _road_force(params, v)
    p_avail = float(max_tractive_torque(params, v)) * v / veh.wheel_radius
    assert float(pm.accelerator_power(params, v, a)) == pytest.approx(f_t * v / p_avail, rel=1e-12)
    assert 0.38 < float(pm.accelerator_power(params, v, a)) < 0.44
    assert f_t * v / (122 * 745.7) == pytest.approx(0.495, abs=0.005)  # the thesis' denominator
    t_t = f_t * veh.wheel_radius + veh.wheel_inertia * a / veh.wheel_radius
    assert float(pm.accelerator_linear(params, v, a)) == pytest.approx(t_t / float(max_tractive_torque(params, v)))
    # 60 km/h: power-limited, available power = the e-motor's 151 kW
    v = 60 / 3.6
    assert float(pm.available_power(params, v)) == pytest.approx(151e3, rel=1e-9)
    assert float(pm.accelerator_power(params, v, 0.5)) == pytest.approx(
        (veh.mass * 0.5 + _road_force(params, v)) * v / 151e3, rel=1e-12)
    # brake: 30 km/h at -1 m/s^2
    v = 30 / 3.6
    expected = (veh.mass * 1.0 - _road_force(params, v)) / (veh.brake_friction_coefficient * veh.mass * veh.gravity)
    assert float(pm.brake(params, v, -1.0)) == pytest.approx(expected, rel=1e-12)
    # zero-brake region: decelerations up to what rolling + drag give alone need no brake (a
    # little accelerator below it, neither pedal at it, the brake beyond it)
    d0 = float(pm.zero_brake_deceleration(params, v))
    assert 0.08 < d0 < 0.2
    assert float(pm.brake(params, v, -0.9 * d0)) == 0.0 and 0 < float(pm.accelerator_power(params, v, -0.9 * d0)) < 0.01
    assert float(pm.brake(params, v, -d0)) == pytest.approx(0.0, abs=1e-12)
    assert float(pm.accelerator_power(params, v, -d0)) == pytest.approx(0.0, abs=1e-12)
    assert float(pm.brake(params, v, -1.1 * d0)) > 0.0 and float(pm.accelerator_power(params, v, -1.1 * d0)) == 0.0
    # at rest: no rolling resistance, finite linear-model pedal, zero power map
    assert float(pm.accelerator_power(params, 0.0, 1.0)) == 0.0
    assert np.isfinite(pm.accelerator_linear(params, 0.0, 1.0)) and float(pm.accelerator_linear(params, 0.0, 1.0)) > 0.3
    maps = pm.pedal_maps(params)
    assert maps.brake.shape == (81, 81) and np.all(np.isfinite(maps.accelerator_linear))
    assert np.all((maps.brake == 0) | (maps.accelerator_power == 0))


def test_output_sets_follow_the_map_in_the_constant_torque_region(params, system):
    """In the pressure-capped region (< 40 km/h, table columns 1-3 equal) the feedforward (error 0)
    is within 0.2 pedal (measured 0.18) of the linear-model map at the acceleration set centres (fig 7.11's labels
    are means over its cells; the pedal's full scale capped at the motor's rating steepened the map)."""
    acc_centres = [t.params[1] for t in system.inputs[0].terms[1:-1]]
    for a in acc_centres:
        for v_kmh in (0.0, 14.0, 28.0):
            ff = system.evaluate([a, v_kmh, 0.0])[0]
            assert abs(ff - float(pm.signed_pedal(params, v_kmh / 3.6, a))) < 0.2, (a, v_kmh)


def _state(params, speed):
    return replace(Plant(params, 0.01).initial_state(), vehicle_speed=speed)


def test_error_safe_at_standstill(params):
    driver = make_driver(params, 0.01)
    cmd = driver.command(CycleReferenceSample(0, 0.0, 0.0, 0.0), _state(params, 0.0))
    assert cmd.step == 0 and cmd.accelerator_pedal == 0.0 and math.isfinite(cmd.brake_pedal)
    cmd = driver.command(CycleReferenceSample(1, math.nan, math.inf, 0.0), _state(params, math.nan))
    assert all(math.isfinite(x) for x in (cmd.accelerator_pedal, cmd.brake_pedal, cmd.pedal_compression))


def test_error_sign_drives_the_pedal(params):
    """Too slow -> more accelerator, too fast -> brake (the error rules)."""
    ref = CycleReferenceSample(3, 8.0, 0.0, 0.0)
    slow = make_driver(params, 0.01, tau=0.0).command(ref, _state(params, 7.0))
    ok = make_driver(params, 0.01, tau=0.0).command(ref, _state(params, 8.0))
    fast = make_driver(params, 0.01, tau=0.0).command(ref, _state(params, 9.0))
    assert slow.accelerator_pedal > ok.accelerator_pedal
    assert fast.brake_pedal > 0.0 and fast.accelerator_pedal == 0.0
    assert slow.step == 3


def test_a_stop_is_braked_to_standstill_below_the_sensors_range(params):
    """Braking to a stop, the wheel-speed sensor reads 0 under one pulse per timeout (~0.2 m/s) while
    the reference still moves: a 0 is no speed to close a gap to, so the driver keeps the cycle's
    deceleration (e = 0). Before, "too slow" released the brake there (0.13 -> 0 in 3 steps, 45 m/s^3)
    and the bus rolled on unbraked. A launch (a_ref > 0) and the thesis driver keep their error."""
    from hhbus_driver.kernels import driver_inputs
    acceleration, _, error = driver_inputs(0.4, -0.83, 0.0, 0.2, 2.0, False, 10.0, 9.81, 0.0)
    assert error == 0.0 and acceleration == pytest.approx(-0.83)
    assert driver_inputs(0.4, 0.8, 0.0, 0.2, 2.0, False, 10.0, 9.81, 0.0)[2] < 0.0       # a launch: too slow
    assert driver_inputs(0.4, -0.83, 0.0, 0.0, 2.0, True, 0.0, 0.0, 0.0)[2] < 0.0        # eq. 7.1 as printed
    assert driver_inputs(0.4, -0.83, 0.05, 0.2, 2.0, False, 10.0, 9.81, 0.0)[2] < 0.0    # a reading: its gap
    ref = CycleReferenceSample(3, 0.4, -0.83, 0.0)
    braking = make_driver(params, 0.01, tau=0.0).command(ref, _state(params, 0.0))
    assert braking.brake_pedal > 0.05 and braking.accelerator_pedal == 0.0


def test_every_stop_of_a_cycle_is_braked_to_standstill():
    """On the dynamic plant (its wheel-speed sensor), each of sort1's stops: from the step the sensor
    reads 0 to the one the bus stands (speed < 0.1 m/s), the brake stays pressed (before: released
    at the sensor's 0, the bus rolling on unbraked for up to 2 s)."""
    from hhbus_analysis.compare import run_variant
    a = run_variant("fuzzy", "sort1", keep_run=True).run.arrays()
    v, sensed, brake, t = a["vehicle_speed"], a["sensed_vehicle_speed"], a["brake_pedal"], a["time"]
    stops = np.flatnonzero((v[:-1] >= 0.1) & (v[1:] < 0.1)) + 1
    assert len(stops) >= 3
    for k in stops:
        blind = np.flatnonzero(sensed[:k] > 0.0)[-1] + 1  # the first step of the sensor's 0
        assert k - blind >= 5, f"the stop at {t[k]:.2f} s: {k - blind} steps below the sensor's range"
        assert np.all(brake[blind:k] > 0.05), f"the brake released below the sensor's range before the stop at {t[k]:.2f} s"


def test_driver_presses_the_whole_pedal(params):
    """The AccFull shoulder (issue 14): far too slow on a hard launch -> most of the accelerator, past
    the table's top (AccVeryHigh 0.55). Issue 24: the rule pulls with weight 0.3, so 0.88 here; at
    weight 1 the launches rang (5 accelerator reversals on bogota_urban: docs/driver.md)."""
    ref = CycleReferenceSample(3, 10.0, 1.1, 0.0)
    cmd = make_driver(params, 0.01, tau=0.0).command(ref, _state(params, 7.0))
    assert cmd.accelerator_pedal > 0.85 and cmd.brake_pedal == 0.0
    # the thesis' driver cannot: fig 7.11's top is its limit
    thesis = make_driver(params, 0.01, tau=0.0, variant="thesis").command(ref, _state(params, 7.0))
    assert thesis.accelerator_pedal < 0.6
    # on the table alone (error zero) the pedal stays where fig 7.11 puts it
    assert make_driver(params, 0.01, tau=0.0, lookahead=0.0).command(ref, _state(params, 10.0)).accelerator_pedal < 0.6


def test_thesis_driver_is_fig_7_11_alone(params):
    """The thesis driver: eq. 7.1 error (over the actual speed), no look-ahead, no error rule, so the
    pedal is the table's feed-forward whatever the bus's speed."""
    driver = make_driver(params, 0.01, variant="thesis", tau=0.0)
    assert driver.lookahead == 0.0 and driver.error_form == "actual" and len(driver.system.rules) == 99
    ref = CycleReferenceSample(3, 8.0, 0.3, 0.0)
    pedals = {make_driver(params, 0.01, variant="thesis", tau=0.0).command(ref, _state(params, v)).accelerator_pedal
              for v in (4.0, 8.0, 12.0)}
    assert len(pedals) == 1 and pedals.pop() > 0.0
    with pytest.raises(ValueError, match="unknown driver"):
        make_driver(params, 0.01, variant="human")


@settings(max_examples=200, deadline=None)
@given(v_ref=st.floats(-5, 60, allow_nan=False), a_ref=st.floats(-5, 5, allow_nan=False),
       v=st.floats(0, 60, allow_nan=False), steps=st.integers(1, 5))
def test_pedals_finite_in_range_never_both(params, system, v_ref, a_ref, v, steps):
    driver = FuzzyDriver(0.01, system)
    state = _state(params, v)
    for k in range(steps):
        cmd = driver.command(CycleReferenceSample(k, v_ref, a_ref, 0.0), state)
        assert 0.0 <= cmd.accelerator_pedal <= 1.0 and 0.0 <= cmd.brake_pedal <= 1.0
        assert cmd.accelerator_pedal == 0.0 or cmd.brake_pedal == 0.0
        assert -1.0 <= cmd.pedal_compression <= 1.0


def test_deterministic(params, system):
    cycle = load_cycle("sort1", dt=0.01)
    outs = []
    for _ in range(2):
        driver = FuzzyDriver(0.01, system)
        plant = Plant(params, 0.01)
        from hhbus_common.signals import HstCommandSample
        state, seq = plant.initial_state(), []
        for k in range(1500):
            ref = cycle.reference(k)
            cmd = driver.command(ref, state)
            state = plant.step(cmd, HstCommandSample(k, 1.0, 1.0, math.nan), ref.road_grade)
            seq.append((cmd.accelerator_pedal, cmd.brake_pedal, state.vehicle_speed))
        outs.append(seq)
    assert outs[0] == outs[1]
    assert max(s[2] for s in outs[0]) > 3.0  # the bus did move


@pytest.mark.parametrize("cycle_name", ["sort2", "square"])
def test_closed_loop_speed_error(params, cycle_name):
    """Driver speed error <= 3 % (thesis ~7 %) with the fixed HST (Dm = Dp = 1) at dt = 0.01."""
    from hhbus_analysis.simulation import run_closed_loop
    result = run_closed_loop(load_cycle(cycle_name), "fixed", params, dt=0.01)
    summary = result.summary()
    assert summary["speed_error_pct"] <= 3.0, summary["speed_error_pct"]
    v = result.series("vehicle_speed")
    ref = np.array([r.reference_speed for r in result.references])
    assert np.max(np.abs(v[1:] - ref)) < 1.5  # m/s: never far off the reference
    commands = result.driver_commands
    assert all(c.accelerator_pedal == 0.0 or c.brake_pedal == 0.0 for c in commands)
    assert result.states[-1].rejected_commands == 0

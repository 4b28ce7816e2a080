"""The power-split transmission (issue 17): the mechanical point, the power flows, the plant's
energy balance on every built-in cycle, the map and the strategy."""
import math
from dataclasses import replace

import numpy as np
import pytest

from hhbus_analysis.simulation import run_closed_loop
from hhbus_common.errors import MapError, ParameterError
from hhbus_common.signals import VALVE_MODE_REGENERATION, DriverCommandSample, HstCommandSample
from hhbus_driver.cycles import list_cycles, load_cycle
from hhbus_hst_ctrl.power_split_strategy import PowerSplitStrategy
from hhbus_hst_ctrl.strategies import make_strategy
from hhbus_plant import power_split as ps_model
from hhbus_plant.maps import read_map
from hhbus_plant.maps.power_split import (build_power_split_map, default_power_split_map_path,
                                          load_power_split_map, power_split_staleness, split_axes)

from hhbus_plant.power_split_plant import PowerSplitPlant


@pytest.fixture(scope="module")
def split(params):
    return ps_model.load_power_split(params.source_directory)


def _losses(point):
    return (point.gear_loss + point.pump_loss + point.motor_loss + point.charge_pump + point.differential_loss)


def test_mechanical_point_efficiency_is_the_gear_trains(params, split):
    """Variator at zero flow (lock-up): wheel power / e-motor shaft power = planetary x reduction x
    differential, the planetary's from Willis and Mueller's basic efficiency, worked out here."""
    k, eta0 = split.ring_to_sun_teeth_ratio, split.basic_efficiency
    # sun held, carrier in, ring out: w_R = (1 + k)/k w_C; T_R = k eta0 T_S (the sun drives in the
    # carrier frame), T_C = -(T_S + T_R): eta = -T_R w_R / (T_C w_C) = k eta0 (1 + k)/k / (1 + k eta0)
    planetary = eta0 * (1 + k) / (1 + k * eta0)
    gear_train = planetary * split.output_efficiency * params.vehicle.differential_efficiency
    torque, speed = np.linspace(100.0, 6000.0, 7)[:, None], np.linspace(0.5, 20.0, 9)[None, :]
    point = ps_model.evaluate_lockup(params, split, torque, speed)
    np.testing.assert_allclose(point.wheel_power / point.emotor_mechanical_power, gear_train, rtol=1e-12)
    assert ps_model.gear_train_efficiency(split, params) == pytest.approx(gear_train, rel=1e-12)
    assert np.all(point.sun_speed == 0.0) and np.all(point.hydraulic_power == 0.0)
    np.testing.assert_allclose(point.emotor_speed, np.broadcast_to(speed, point.emotor_speed.shape) / params.vehicle.wheel_radius
                               * ps_model.mechanical_ratio(split, params), rtol=1e-12)


def test_scalar_lockup_point_equals_the_vectorised_one(params, split):
    """The plant's float path (`evaluate_lockup_point`) against `evaluate_lockup`, limits included."""
    rng = np.random.default_rng(3)
    for _ in range(300):
        t, v, acc = rng.uniform(-9000, 9000), rng.uniform(0, 25), rng.choice([0.0, rng.uniform(-300, 300)])
        t = 0.0 if rng.random() < 0.05 else t
        a, b = ps_model.evaluate_lockup(params, split, t, v, acc), ps_model.evaluate_lockup_point(params, split, t, v, acc)
        for name in a.__dataclass_fields__:
            x, y = float(getattr(a, name)), float(getattr(b, name))
            assert (math.isnan(x) and math.isnan(y)) or x == pytest.approx(y, rel=1e-12, abs=1e-9), (name, t, v, acc)


def test_split_tends_to_the_mechanical_point_as_unit_a_closes(params, split):
    """Without leakage the variator's flow -> 0 as unit A's displacement -> 0: the sun stops, the
    e-motor turns at the mechanical ratio and the hydraulic share vanishes."""
    tight = replace(params, pump=replace(params.pump, slip_coefficient=0.0), motor=replace(params.motor, slip_coefficient=0.0))
    for x_a in (1e-3, 1e-5, 1e-7):
        point = ps_model.evaluate_split(tight, split, 1500.0, 8.0, 0.6, x_a)
        ratio = float(point.emotor_speed) / (8.0 / params.vehicle.wheel_radius)
        assert ratio == pytest.approx(ps_model.mechanical_ratio(split, params), rel=3 * x_a)
        assert abs(float(point.hydraulic_power_fraction)) < 3 * x_a


@pytest.mark.parametrize("torque,speed", [(300.0, 3.0), (1200.0, 10.0), (3000.0, 6.0), (800.0, 19.0)])
def test_every_watt_is_accounted_for(params, split, torque, speed):
    """E-motor shaft power = wheel power + every loss of the point, over a grid of (unit B, unit A)."""
    xb, xa = np.meshgrid(np.linspace(0.15, 1.0, 12), np.linspace(0.1, 1.0, 12))
    point = ps_model.evaluate_split(params, split, torque, speed, xb, xa)
    np.testing.assert_allclose(point.emotor_mechanical_power, point.wheel_power + _losses(point), rtol=1e-10)
    np.testing.assert_allclose(point.pump_flow, point.motor_flow, rtol=1e-12)  # Q_A = Q_B
    assert np.all(_losses(point) > 0.0)


def test_hydraulic_share_follows_kress_and_circulating_power_is_refused(params, split):
    """P_h / P_ring = 1 - nu_m/nu on the splitting side (up to the units' leakage); the circulating
    side (nu < nu_m, P_h < 0) is not reachable with these units and is flagged."""
    xb, xa = np.meshgrid(np.linspace(0.2, 1.0, 9), np.linspace(0.1, 1.0, 9))
    point = ps_model.evaluate_split(params, split, 1000.0, 10.0, xb, xa)
    w_ring = 10.0 / params.vehicle.wheel_radius * params.vehicle.differential_ratio * split.output_ratio
    nu = w_ring / point.emotor_speed
    kress = ps_model.hydraulic_power_fraction(split, nu)
    np.testing.assert_allclose(point.hydraulic_power_fraction, kress / split.basic_efficiency, rtol=1e-12)  # meshes' loss
    ideal = ps_model.evaluate_split(params, replace(split, basic_efficiency=1.0), 1000.0, 10.0, xb, xa)
    np.testing.assert_allclose(ideal.hydraulic_power_fraction,
                               ps_model.hydraulic_power_fraction(split, w_ring / ideal.emotor_speed), rtol=1e-12)
    assert np.all((point.hydraulic_power_fraction > 0) & (point.hydraulic_power_fraction < 1))
    assert np.all(ps_model.hydraulic_power_fraction(split, [0.5 * split.mechanical_point]) < 0)  # circulating
    creeping = ps_model.evaluate_split(params, split, 3000.0, 0.01, 1.0, 0.1)  # leakage outruns the ratio
    assert bool(creeping.limit_circulating) and not bool(creeping.feasible)


def test_power_split_yaml_errors_name_the_key(tmp_path, params):
    from pathlib import Path
    text = (Path(params.source_directory) / "power_split.yaml").read_text()
    (tmp_path / "power_split.yaml").write_text(text.replace("basic_efficiency: 0.98", "basic_efficiency: 1.3"))
    with pytest.raises(ParameterError, match="power_split.basic_efficiency' = 1.3 is outside"):
        ps_model.load_power_split(tmp_path)
    (tmp_path / "power_split.yaml").write_text(text.replace("coupling: input", "coupling: output"))
    with pytest.raises(ParameterError, match="power_split.coupling' = 'output'"):
        ps_model.load_power_split(tmp_path)
    (tmp_path / "power_split.yaml").write_text(text.replace("  output_ratio: 4.62", "  output_ratio: [4.62]"))
    with pytest.raises(ParameterError, match="power_split.output_ratio' must be a number"):
        ps_model.load_power_split(tmp_path)


def _run(params, cycle, regeneration, dt=0.01):
    plant = PowerSplitPlant(params, dt)
    strategy = PowerSplitStrategy(params, dt, regeneration=regeneration)
    result = run_closed_loop(cycle, "power_split", params, dt, strategy=strategy, plant=plant)
    return result, plant.energy_balance()


@pytest.mark.parametrize("name", list_cycles())
def test_energy_balance_closes_on_every_built_in_cycle(params, name):
    """Residual within 0.5 % of the wheel energy, regenerating (the harder case), at 100 Hz; the
    first 300 s of each built-in cycle (the whole cycles: docs/power_split.md's table). On the
    compiled loop (the PowerSplitPlant and PowerSplitStrategy _run builds, stepped by their kernels:
    equal to run_closed_loop of them bit for bit, tests/test_compiled_loop.py; 5-7x faster)."""
    from hhbus_analysis.compiled_loop import run_compiled

    cycle = load_cycle(name, dt=0.01)
    n = min(len(cycle), 30001)
    cycle = replace(cycle, time=cycle.time[:n], speed=cycle.speed[:n], acceleration=cycle.acceleration[:n],
                    grade=cycle.grade[:n])
    result = run_compiled(cycle, params, 0.01, variant="power_split+regen").closed_loop()
    assert type(result.plant) is PowerSplitPlant
    balance = result.plant.energy_balance()
    assert balance["wheel"] > 0.0
    assert abs(balance["residual"]) <= 0.005 * balance["wheel"], (name, balance["residual"] / balance["wheel"])
    assert balance["electric"] < balance["wheel"] + sum(balance[k] for k in ("gear_loss", "emotor_loss", "differential_loss",
                                                                              "pump_loss", "motor_loss", "charge_pump"))
    assert result.states[-1].limit_violations == 0


def test_plant_at_the_mechanical_point_delivers_the_gear_trains_efficiency(params, split):
    plant = PowerSplitPlant(params, 0.01, initial_speed=10.0)
    state = plant.step(DriverCommandSample(step=0, accelerator_pedal=0.3, brake_pedal=0.0, pedal_compression=0.0),
                       HstCommandSample(step=0, motor_displacement_fraction=1.0, pump_displacement_fraction=0.0,
                                        reference_emotor_speed=math.nan, valve_mode=0), 0.0)
    assert state.pump_displacement_fraction == 0.0 and state.pump_speed == 0.0 and state.motor_speed == 0.0
    wheel = state.tractive_torque * 10.0 / params.vehicle.wheel_radius  # no acceleration before the first step
    assert wheel / state.emotor_mechanical_power == pytest.approx(ps_model.gear_train_efficiency(split, params), rel=1e-12)


def test_committed_map_is_current_and_its_optimum_is_the_best_candidate(params, split):
    omap = load_power_split_map(params, split)  # refuses a stale map
    assert omap.metadata["transmission"] == "power_split"
    rng = np.random.default_rng(17)
    xb, xa = split_axes(params, len(omap.motor_fractions), len(omap.pump_fractions) - 1)
    np.testing.assert_array_equal(xa, omap.pump_fractions)
    for i, j in zip(rng.integers(0, len(omap.torque), 25), rng.integers(0, len(omap.speed), 25)):
        t, v = float(omap.torque[i]), float(omap.speed[j])
        cand = ps_model.evaluate_split(params, split, t, v, xb[:, None], xa[None, 1:])
        pe = np.where(cand.feasible, cand.electric_power, np.inf)
        lock = ps_model.evaluate_lockup(params, split, t, v)
        best = min(pe.min(), float(lock.electric_power) if bool(lock.feasible) else np.inf)
        if not omap.feasible[i, j]:
            assert best == np.inf
            continue
        assert omap.fields["electric_power"][i, j] == pytest.approx(best, rel=1e-9)


def test_map_wins_over_the_hst_map_everywhere_both_are_feasible(params):
    from hhbus_plant.maps import load_map
    split_map, hst_map = load_power_split_map(params), load_map(None, params)
    np.testing.assert_array_equal(split_map.torque, hst_map.torque)
    both = split_map.feasible & hst_map.feasible
    assert both.sum() > 0.5 * both.size
    assert np.all(split_map.fields["total_efficiency"][both] > hst_map.fields["total_efficiency"][both])


def test_stale_power_split_map_is_refused(params, split, tmp_path):
    small = build_power_split_map(params, split, 6, 5, 4, 4)
    from hhbus_plant.maps import save_map
    save_map(small, tmp_path / "power_split_map.npz")
    assert power_split_staleness(read_map(tmp_path / "power_split_map.npz").metadata, params, split) == []
    changed = replace(split, source_hash="0" * 64)
    with pytest.raises(MapError, match="power-split map is stale"):
        load_power_split_map(params, changed, path=tmp_path / "power_split_map.npz")
    assert default_power_split_map_path(params.source_directory).name == "power_split_map.npz"


def test_strategy_follows_the_map_and_is_registered(params):
    strategy = make_strategy("power_split", params, 0.01, regeneration=True)
    assert isinstance(strategy, PowerSplitStrategy)
    omap = strategy.reference.map
    result, _ = _run(params, load_cycle("square", dt=0.01), regeneration=True)
    hst = result.hst_commands
    locked = [c.pump_displacement_fraction == 0.0 for c in hst]
    states = result.states[1:]
    driving = [s.tractive_torque_demand > 0 for s in result.states[:-1]]
    lockup_everywhere = bool(np.all(omap.fields["pump_displacement_fraction"][omap.feasible] == 0.0))
    if lockup_everywhere:  # the map's answer on this bus (docs/power_split.md): the strategy never splits
        assert all(locked)
    assert any(c.valve_mode == VALVE_MODE_REGENERATION for c in hst)
    assert any(s.valve_mode == VALVE_MODE_REGENERATION and s.emotor_electric_power < 0 for s in states)
    assert any(driving)

"""Control quality of our fuzzy controller and driver against the spec of docs/controller.md ("The
design from the loop analysis", issue 24), and proof that these checks fail on the controller and
the driver of before the fix (tests/data/hst_controller_hunting.fis, tests/data/driver_ringing.fis:
the committed .fis files of e97e9ac, with their step arithmetic of then: unscheduled, integral only;
no error acceleration, grade or pedal dwell, a 0.3 s look-ahead).

The cruise ripple per strategy is tests/test_control_quality.py's test_cruise_ripple_per_strategy.
"""
from __future__ import annotations

import math
from pathlib import Path

import pytest

from hhbus_analysis import control_quality as cq
from hhbus_analysis.simulation import run_closed_loop
from hhbus_driver.cycles import load_cycle
from hhbus_driver.driver import FuzzyDriver, make_driver
from hhbus_fuzzy.fis import read_fis
from hhbus_hst_ctrl import kernels
from hhbus_hst_ctrl.strategies import make_strategy


DT = 0.01
DATA = Path(__file__).resolve().parent / "data"
BAR = 1e5
# the spec (docs/controller.md)
EM_RIPPLE_PCT, POWER_RIPPLE_PCT = 0.3, 1.0
LAUNCH_REVERSALS, LAUNCH_PRESSURE_P2P_BAR = 1, 120.0
EM_LOOP_PM_DEG, EM_LOOP_GM, EM_LOOP_OVERSHOOT_PCT, EM_LOOP_SETTLING_S = 40.0, 2.0, 40.0, 1.5
SPEED_LOOP_PM_DEG, SPEED_LOOP_OVERSHOOT_PCT, SPEED_LOOP_SETTLING_S = 45.0, 10.0, 12.0


def _quality(result) -> dict:
    """control_quality's figures of an in-process run (state k+1 with the commands of step k)."""
    states, refs = result.states[1:], result.references
    col = lambda name: [getattr(s, name) for s in states]  # noqa: E731
    return cq.control_quality(
        time=col("time"), reference_speed=[r.reference_speed for r in refs], vehicle_speed=col("vehicle_speed"),
        emotor_speed=col("emotor_speed"), optimal_emotor_speed=[c.reference_emotor_speed for c in result.hst_commands],
        emotor_electric_power=col("emotor_electric_power"), pressure=col("pressure"),
        motor_displacement_fraction=col("motor_displacement_fraction"),
        pump_displacement_fraction=col("pump_displacement_fraction"),
        accelerator_pedal=[c.accelerator_pedal for c in result.driver_commands],
        brake_pedal=[c.brake_pedal for c in result.driver_commands], distance=col("distance"),
        tractive_torque=col("tractive_torque"), valve_mode=col("valve_mode"))


def _hunting_strategy(params):
    """Today's controller before issue 24: its surface, Dm += rate x R x dt (no schedule, no P)."""
    strategy = make_strategy("fuzzy", params, DT, fis_path=DATA / "hst_controller_hunting.fis")
    strategy.schedule_fraction, strategy.proportional_gain, strategy.coast_delay = 0.0, 0.0, 0.0
    strategy._command_constants = kernels.strategy_constants(strategy)
    return strategy


def _ringing_driver(params):
    """The driver before issue 24: its .fis, the error rules alone, 0.3 s look-ahead, no dwell."""
    return FuzzyDriver(DT, read_fis(DATA / "driver_ringing.fis"), lookahead=0.3, error_acceleration=0.0,
                       pedal_dwell=0.0, gravity=0.0)


def _bogota(seconds: float):
    return load_cycle("bogota_urban", dt=DT).head(seconds)


def test_the_cruise_check_catches_the_hunting_controller(params):
    """The check of test_cruise_ripple_per_strategy fails on the controller of before the fix, and
    passes on ours, with the same driver and plant (bogota_urban's first 90 s)."""
    cycle = _bogota(90.0)
    before = _quality(run_closed_loop(cycle, "fuzzy", params, DT, strategy=_hunting_strategy(params)))
    after = _quality(run_closed_loop(cycle, "fuzzy", params, DT))
    assert before["cruise_s"] > 20.0
    assert before["em_speed_ripple_pct"] > EM_RIPPLE_PCT and before["power_ripple_pct"] > POWER_RIPPLE_PCT, before
    assert after["em_speed_ripple_pct"] <= EM_RIPPLE_PCT and after["power_ripple_pct"] <= POWER_RIPPLE_PCT, after


def test_launch_and_stop(params):
    """bogota_urban's first 70 s (a launch at 10 s, a cruise, a stop at ~61 s): the accelerator
    rises to its plateau with at most one overshoot, the pressure's peak-to-peak over the launch's
    first 2.5 s is within the spec, no pedal flip at the stop, and the pressure never reaches the
    relief valve's cracking pressure."""
    result = run_closed_loop(_bogota(70.0), "fuzzy", params, DT)
    q = _quality(result)
    assert q["launches"] >= 1
    assert q["launch_accelerator_reversals_max"] <= LAUNCH_REVERSALS, q
    assert q["launch_pressure_p2p_bar_max"] <= LAUNCH_PRESSURE_P2P_BAR, q
    assert q["pedal_flips"] == 0, q
    peak = max(s.pressure for s in result.states)
    assert peak < params.transmission.relief_pressure, (peak / BAR, params.transmission.relief_pressure / BAR)
    assert not any(s.limit_pressure_relief for s in result.states)


def test_the_launch_check_catches_the_ringing_driver(params):
    """The launch and stop checks fail on the driver of before the fix (same plant and controller)."""
    result = run_closed_loop(_bogota(70.0), "fuzzy", params, DT, driver=_ringing_driver(params))
    q = _quality(result)
    assert q["launch_accelerator_reversals_max"] > LAUNCH_REVERSALS or q["pedal_flips"] > 0, q


def test_pedal_reversal_waits_for_the_dwell(params):
    """A brake-to-accelerator reversal: both pedals released PEDAL_DWELL s first (the foot moving)."""
    from hhbus_common.signals import CycleReferenceSample
    from hhbus_plant.plant import Plant
    from dataclasses import replace

    driver = make_driver(params, DT)
    state = replace(Plant(params, DT).initial_state(), vehicle_speed=8.0)
    pedals = []
    for k in range(60):  # far too fast for 20 steps (brake), then far too slow (accelerator)
        v_ref = 4.0 if k < 20 else 14.0
        cmd = driver.command(CycleReferenceSample(k, v_ref, 0.0, 0.0), state)
        pedals.append((cmd.accelerator_pedal, cmd.brake_pedal))
    braking = [k for k, (a, b) in enumerate(pedals) if b > 0.0]
    pressing = [k for k, (a, b) in enumerate(pedals) if a > 0.0]
    assert braking and pressing and max(braking) < min(pressing)
    assert (min(pressing) - max(braking) - 1) * DT >= driver.pedal_dwell - 1e-9
    # the thesis' driver has no dwell (as published)
    assert make_driver(params, DT, variant="thesis").pedal_dwell == 0.0


@pytest.fixture(scope="module")
def loops(params):
    from hhbus_analysis.loop_analysis import LoopAnalyser

    analyser = LoopAnalyser(params, "fuzzy", "ours")
    # the worst grid point of `./hhbus loops --grid 6x6` and two cruise points (bogota_urban 32 km/h,
    # sort2 50 km/h) with their tractive torque
    points = {"worst grid": (1994.2, 12.377), "bogota_urban 32 km/h": (223.0, 32.0 / 3.6),
              "sort2 50 km/h": (289.0, 50.0 / 3.6)}
    return {name: analyser.analyse(torque, speed, label=name) for name, (torque, speed) in points.items()}


def test_emotor_speed_loop_margins_and_step(loops):
    for name, point in loops.items():
        assert point is not None, name
        m = point.loops["emotor_speed"]
        assert m.phase_margin_deg >= EM_LOOP_PM_DEG, (name, m.phase_margin_deg)
        assert m.gain_margin >= EM_LOOP_GM, (name, m.gain_margin)
        assert m.overshoot_pct <= EM_LOOP_OVERSHOOT_PCT, (name, m.overshoot_pct)
        assert m.settling_time_s <= EM_LOOP_SETTLING_S, (name, m.settling_time_s)
        assert point.spectral_radius < 1.0, name  # both loops closed: stable


def test_speed_loop_margins_and_step_at_cruise(loops):
    for name, point in loops.items():
        if "km/h" not in name:
            continue
        m = point.loops["vehicle_speed"]
        assert m.phase_margin_deg >= SPEED_LOOP_PM_DEG, (name, m.phase_margin_deg)
        assert m.overshoot_pct <= SPEED_LOOP_OVERSHOOT_PCT, (name, m.overshoot_pct)
        assert math.isfinite(m.settling_time_s) and m.settling_time_s <= SPEED_LOOP_SETTLING_S, (name, m.settling_time_s)

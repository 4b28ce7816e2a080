"""The control transients left after issue 26's stroke-back work (docs/controller.md "The launch
assist's start and re-entry, and pi's torque floor"), each against the behaviour before it, which the
strategy's attributes restore (bench/valve_modes.py BEFORE):

- a launch-assist DISCHARGE begins only below ASSIST_START_SPEED (bogota_urban 250-257 s: begun in a
  42 km/h cruise it emptied the accumulator and stepped the e-motor power 5 -> 97 kW);
- a DISCHARGE is given up at once where the plant refuses it, and not begun again for
  ASSIST_REENTRY_HOLD s after it ended (vecto_urban_9m's wavering launches);
- pi's torque floor at PI_FLOOR_PRESSURE_MARGIN (vecto_urban_9m 1779.3 s: 340.6 bar);
- `destroke` re-engages at the driver's released pedal, which rests at ~1e-18, not 0;
- a DISCHARGE's valve opens once Dm carries the demand at the accumulator's pressure, a REGENERATION's
  once Dm brakes with the driver's brake torque (the pre-stroke);
  at 1 m/s a REGENERATION opened at once made a 30-50 ms limit cycle with the line's trapped pressure.

On the compiled loop (equal to the in-process loop bit for bit: tests/test_compiled_loop.py). No ROS.
"""
from __future__ import annotations

import numpy as np
import pytest

from hhbus_analysis.compiled_loop import build_loop, run_compiled
from hhbus_common.signals import VALVE_MODE_DISCHARGE, VALVE_MODE_DRIVE
from hhbus_driver.cycles import load_cycle
from hhbus_hst_ctrl import kernels
from hhbus_hst_ctrl.constants import (ASSIST_ACCELERATOR, ASSIST_REENTRY_HOLD, ASSIST_START_SPEED,
                                      COAST_DELAY, LAUNCH_ASSIST_SPEED, MODE_DWELL, PI_FLOOR_PRESSURE_MARGIN,
                                      PRESSURE_MARGIN)
from hhbus_hst_ctrl.strategies import make_strategy


DT = 0.01
DRIVE, DISCHARGE = VALVE_MODE_DRIVE, VALVE_MODE_DISCHARGE
BEFORE = {"assist_start_speed": LAUNCH_ASSIST_SPEED, "assist_min_speed": -np.inf, "assist_reentry_hold": 0.0,
          "refused_ends_request": False, "floor_pressure_margin": PRESSURE_MARGIN, "reengage_brake_released": 0.0,
          "prestroke_tolerance": np.inf, "equalised_pressure_ratio": 0.0}
ACCUMULATOR = 250e5   # Pa: a charged accumulator that carries a light demand


@pytest.fixture(scope="module")
def k(params):
    return make_strategy("fuzzy", params, DT, regeneration=True).modes._constants


def _wanted(k, requested, speed, accelerator=0.3):
    return kernels.wanted_mode(k, requested, 0.0, accelerator, 0.5, speed, 500.0, ACCUMULATOR)


def test_a_discharge_begins_only_at_a_launch(k):
    between = 0.5 * (ASSIST_START_SPEED + LAUNCH_ASSIST_SPEED)
    assert _wanted(k, DRIVE, 0.5 * ASSIST_START_SPEED) == DISCHARGE      # a launch
    assert _wanted(k, DRIVE, between) == DRIVE                           # a cruise: not begun
    assert _wanted(k, DISCHARGE, between) == DISCHARGE                   # a launch's discharge goes on
    assert _wanted(k, DISCHARGE, LAUNCH_ASSIST_SPEED + 0.1) == DRIVE


def _select(k, requested, since, blocked_discharge, state_mode, accelerator, speed=1.0, motor_fraction=None):
    """valve_mode_select's (requested, since, blocked regeneration, blocked discharge); the measured Dm
    by default at the pre-stroke's (a discharge may begin at once)."""
    demand = accelerator * 3000.0
    if motor_fraction is None:
        motor_fraction = kernels.prestroke_motor_fraction(k, demand, ACCUMULATOR, speed)
    return kernels.valve_mode_select(k, requested, since, 0.0, blocked_discharge, state_mode, 0.0, accelerator,
                                     0.5, speed, demand, ACCUMULATOR, motor_fraction, ACCUMULATOR, False)[:4]


def test_a_discharge_ended_is_not_begun_again_at_once(k):
    off = 0.5 * ASSIST_ACCELERATOR[1]   # below the off threshold: a dip of the launch's pedal
    assert _select(k, DISCHARGE, 0.5 * MODE_DWELL, 0.0, DISCHARGE, off)[0] == DISCHARGE   # within the dwell
    requested, since, _, blocked = _select(k, DISCHARGE, MODE_DWELL, 0.0, DISCHARGE, off)
    assert requested == DRIVE and blocked == ASSIST_REENTRY_HOLD          # ended by the pedal, then held off
    assert _select(k, requested, 1.0, blocked, DRIVE, 0.5)[0] == DRIVE      # pressed again at once: not begun
    assert _select(k, DRIVE, 1.0, 0.0, DRIVE, 0.5)[0] == DISCHARGE          # (unblocked it would be)


def test_a_refused_discharge_is_given_up_at_once(k):
    requested, _, _, blocked = _select(k, DISCHARGE, 5 * DT, 0.0, DRIVE, 0.5)   # the plant ran DRIVE
    assert requested == DRIVE and blocked >= ASSIST_REENTRY_HOLD


def test_a_discharge_begins_with_a_prestroke(k):
    """Valve A opens only once the measured Dm carries the demand at the accumulator's pressure; until
    then DRIVE stays requested and the selector returns that Dm for the strategy to command."""
    demand, speed = 0.3 * 3000.0, 1.0
    target = kernels.prestroke_motor_fraction(k, demand, ACCUMULATOR, speed)
    assert 0.0 < target < 0.5    # the accumulator's pressure is several times a light launch's
    args = (k, DRIVE, 1.0, 0.0, 0.0, DRIVE, 0.0, 0.3, 0.5, speed, demand, ACCUMULATOR)
    requested, *_, prestroke = kernels.valve_mode_select(*args, 0.8, ACCUMULATOR, False)   # the drive loop's Dm
    assert requested == DRIVE and prestroke == target
    requested, *_, prestroke = kernels.valve_mode_select(*args, 1.1 * target, ACCUMULATOR, False)  # within tolerance
    assert requested == DISCHARGE and np.isnan(prestroke)                     # the valve opens: the plant's Dm
    assert np.isnan(kernels.valve_mode_select(k, DRIVE, 1.0, 0.0, 0.0, DRIVE, 0.0, 0.05, 0.5, speed, demand,
                                              ACCUMULATOR, 0.8, ACCUMULATOR, False)[4])   # no discharge wanted: none


def test_a_discharge_opens_once_the_line_is_at_the_accumulators_pressure(k):
    """Stroked, valve A still waits for the line to reach EQUALISED_PRESSURE_RATIO x the accumulator's
    pressure (the torque steps by Dm (p_acc - p_line) as it opens), unless the e-motor is at its
    envelope and DRIVE can raise the pressure no further."""
    from hhbus_hst_ctrl.constants import EQUALISED_PRESSURE_RATIO
    demand, speed = 0.3 * 3000.0, 1.0
    target = kernels.prestroke_motor_fraction(k, demand, ACCUMULATOR, speed)
    args = (k, DRIVE, 1.0, 0.0, 0.0, DRIVE, 0.0, 0.3, 0.5, speed, demand, ACCUMULATOR, target)
    low = 0.99 * EQUALISED_PRESSURE_RATIO * ACCUMULATOR
    requested, *_, prestroke = kernels.valve_mode_select(*args, low, False)   # the line still rising
    assert requested == DRIVE and prestroke == target                          # DRIVE at the stroked Dm
    requested, *_, prestroke = kernels.valve_mode_select(*args, low, True)    # the e-motor can give no more
    assert requested == DISCHARGE and np.isnan(prestroke)
    requested, *_, prestroke = kernels.valve_mode_select(*args, EQUALISED_PRESSURE_RATIO * ACCUMULATOR, False)
    assert requested == DISCHARGE and np.isnan(prestroke)


def test_the_prestroke_opens_the_valve_at_the_demanded_torque(params):
    """fuzzy+regen, bogota_urban 700-722 s (a creep at 3.3 m/s behind a full accumulator): opened at the
    drive loop's Dm the tractive torque rose to 5.4 x the demand and the driver lifted off, every 2.3 s;
    with the pre-stroke the torque at each opening stays within 1.5 x the demand."""
    worst = {}
    for label, policy in (("at once", {"prestroke_tolerance": np.inf, "equalised_pressure_ratio": 0.0}),
                          ("prestroke", {})):
        run = _run(params, "bogota_urban", 722.0, "fuzzy+regen", policy)
        t, mode = run.series("time"), run.series("valve_mode")
        torque, demand = run.series("tractive_torque"), run.series("tractive_torque_demand")
        opened = np.flatnonzero((np.diff(mode) != 0) & (mode[1:] == DISCHARGE) & (t[1:] >= 700.0)) + 1
        worst[label] = (len(opened), max(float(torque[i] / max(demand[i - 1], 1.0)) for i in opened))
    assert worst["at once"][1] > 3.0, worst
    assert worst["prestroke"][0] >= 1 and worst["prestroke"][1] < 1.5, worst


def test_destroke_reengages_at_the_drivers_resting_pedal(params):
    strategy = make_strategy("fuzzy", params, DT)
    k, speed = strategy._command_constants, 8.0
    x_m = kernels.strategy_command(k, 0.1, 1.0, 0.0, speed, 1e-18, COAST_DELAY + DT)[0]
    assert x_m == kernels.ready_motor_fraction(k, speed) > params.motor.min_displacement_fraction
    assert kernels.strategy_command(k, 0.1, 1.0, 0.0, speed, 0.01, COAST_DELAY + DT)[0] == \
        params.motor.min_displacement_fraction                          # still braking: destroked


def test_pi_floor_has_the_servo_headroom(params):
    strategy = make_strategy("pi", params, DT)
    k, demand, speed = strategy._command_constants, 2000.0, 3.0
    x_m = kernels.pi_motor_fraction(k, 0.5, 0.5, 0.1, demand, speed)    # the error asks to destroke
    assert x_m > kernels.torque_floor(k, demand, speed)                 # PRESSURE_MARGIN's floor: more
    assert x_m == pytest.approx(kernels.torque_floor(k, demand, speed) * PRESSURE_MARGIN / PI_FLOOR_PRESSURE_MARGIN,
                                rel=0.05)   # the floor's Dm goes as 1 / pressure (the loss aside)


def _run(params, cycle_name, head, name, policy):
    cycle = load_cycle(cycle_name, dt=DT).head(head)
    loop = build_loop(cycle, params, DT, variant=name)
    for attribute, value in policy.items():
        setattr(loop[2], attribute, value)
    return run_compiled(cycle, params, DT, variant=name, loop=loop)


def test_no_cruise_discharge_and_no_power_step_on_bogota_urban(params):
    """fuzzy+regen, bogota_urban 249-275 s: before, DISCHARGE began at 42 km/h and its end stepped the
    e-motor power by ~100 kW in 10 ms; now no discharge there and the power moves < 10 kW a step."""
    figures = {}
    for label, policy in (("before", BEFORE), ("after", {})):
        run = _run(params, "bogota_urban", 275.0, "fuzzy+regen", policy)
        t, power = run.series("time"), run.series("emotor_electric_power")
        window = t[:-1] >= 249.0
        figures[label] = (bool((run.hst_commands[window, 4] == DISCHARGE).any()),
                          float(np.abs(np.diff(power[t >= 249.0])).max()) / 1e3)
    assert figures["before"][0] and figures["before"][1] > 50.0, figures   # 101 kW
    assert not figures["after"][0] and figures["after"][1] < 10.0, figures  # 3.8 kW


def _short_discharges(run, seconds=2.0):
    requested = run.hst_commands[:, 4]
    changes = np.flatnonzero(np.diff(requested) != 0) + 1
    gaps = np.diff(np.concatenate((changes, [len(requested)])))
    return int(((requested[changes] == DISCHARGE) & (gaps * DT < seconds)).sum()), int(len(changes))


def test_vecto_launch_discharges_no_longer_chatter(params):
    """fuzzy+regen, vecto_urban_9m's first 600 s: discharges of less than 2 s (begun, then ended by a
    pedal dip or refused) and all requested changes, before and after."""
    before = _short_discharges(_run(params, "vecto_urban_9m", 600.0, "fuzzy+regen", BEFORE))
    after = _short_discharges(_run(params, "vecto_urban_9m", 600.0, "fuzzy+regen", {}))
    assert after[0] <= 0.6 * before[0] and after[1] < before[1], (before, after)


def test_pi_pressure_after_a_fade_on_vecto(params):
    """pi, vecto_urban_9m up to 1790 s (the fade at 1778.9 s and the press at 1779.05 s)."""
    highest = {label: float(_run(params, "vecto_urban_9m", 1790.0, "pi", policy).series("pressure").max()) / 1e5
               for label, policy in (("before", BEFORE), ("after", {}))}
    assert highest["before"] > 335.0 and highest["after"] < 320.0, highest   # 340.6 -> ~300 bar


def test_a_regeneration_begins_with_a_prestroke_to_the_brake_torque(k):
    from hhbus_common.signals import VALVE_MODE_REGENERATION as REGEN
    speed, brake = 5.0, 0.05       # a light pedal at 18 km/h
    target = kernels.regeneration_motor_fraction(k, brake, ACCUMULATOR, speed)
    assert 0.0 < target < 0.5
    args = (k, DRIVE, 1.0, 0.0, 0.0, DRIVE, brake, 0.0, 0.5, speed, 0.0, ACCUMULATOR)
    requested, *_, stroke = kernels.valve_mode_select(*args, 0.9, 0.0, False)  # the drive loop's Dm: stroking
    assert requested == DRIVE and stroke == target
    requested, *_, stroke = kernels.valve_mode_select(*args, target, 0.0, False)  # there: it opens (line at 0)
    assert requested == REGEN and np.isnan(stroke)
    stronger = kernels.regeneration_motor_fraction(k, 2 * brake, ACCUMULATOR, speed)
    assert stronger > target       # the brake torque's Dm rises with the pedal


def test_no_regeneration_limit_cycle_at_its_minimum_speed_on_vecto(params):
    """fuzzy+regen, vecto_urban_9m 1317-1319 s: the bus at 1 m/s with the brake on. Opened at once, a
    REGENERATION began at 1.01 m/s, braked the bus below 1.0 in a step, ended, and the line's trapped
    pressure drove it back above 1.0: a change every 30-50 ms, the acceleration -2.6 / +1.1 m/s^2.
    Two remedies each hold it off now: with the pre-stroke it does not begin there, and the plant
    vents the line at valve B's switch, so opened at once it begins and ends once or twice (there
    is no trapped pressure left to drive the bus back above 1.0)."""
    changes = {}
    for label, policy in (("before", {"prestroke_tolerance": np.inf}), ("after", {})):
        run = _run(params, "vecto_urban_9m", 1319.0, "fuzzy+regen", policy)
        t, mode = run.series("time"), run.series("valve_mode")
        window = t[1:] >= 1317.0
        changes[label] = int((np.diff(mode)[window] != 0).sum())
    assert changes["before"] <= 3 and changes["after"] == 0, changes

"""Re-engagement (issue 26, the issue-24 leftover): under `destroke`, below REENGAGE_SPEED a released
brake strokes the motor back to `ready_motor_fraction` (the Dm carrying REENGAGE_POWER at the
pressure margin), so the accelerator pressed after a braking meets a stroked motor.

Before any re-engagement, bogota_urban's re-accelerations from ~3.2 m/s after a braking (111, 477,
708 s) met Dm = 0.1 rate-limited against the demand: the pressure reached 330-341 bar (relief 350).
Stroked back to 1 (476290b), a brake released in cruise spun the e-motor up ten-fold with no
demand (bogota_urban 797 s: 34 -> 288 rad/s, 30 kW); to the ready Dm it rises to ~150 rad/s, the
speed a ready Dm gives at any vehicle speed. On the compiled loop (equal to the in-process loop bit
for bit: tests/test_compiled_loop.py). No ROS.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from hhbus_analysis.compiled_loop import build_loop, run_compiled
from hhbus_driver.cycles import load_cycle
from hhbus_hst_ctrl import kernels
from hhbus_hst_ctrl.constants import (COAST_DELAY, DESTROKE_MIN_SPEED, PRESSURE_MARGIN,
                                      REENGAGE_POWER, REENGAGE_SPEED)
from hhbus_hst_ctrl.strategies import make_strategy


DT = 0.01


def _settled(params, policy):
    strategy = make_strategy("fuzzy", params, DT, coast_policy=policy)
    return strategy._command_constants, COAST_DELAY + DT   # a coast that has lasted past COAST_DELAY


@pytest.mark.parametrize("speed, brake, expected", [
    (0.5 * (DESTROKE_MIN_SPEED + REENGAGE_SPEED), 0.0, "ready"),   # released at an urban speed: stroked back
    (0.5 * (DESTROKE_MIN_SPEED + REENGAGE_SPEED), 0.2, "min"),     # still braking: destroked
    (REENGAGE_SPEED + 1.0, 0.0, "min"),                             # coasting at speed: destroked
    (0.5 * DESTROKE_MIN_SPEED, 0.2, "one"),                         # slowing to a stop: 1 as before
])
def test_destroke_strokes_back_once_the_brake_is_released_at_low_speed(params, speed, brake, expected):
    k, coast_for = _settled(params, "destroke")
    x_m, _x_p, enabled, _ = kernels.strategy_command(k, 0.3, 0.8, 0.0, speed, brake, coast_for)
    ready = kernels.ready_motor_fraction(k, speed)
    assert x_m == {"ready": ready, "min": params.motor.min_displacement_fraction, "one": 1.0}[expected]
    assert enabled
    if expected == "ready":
        assert params.motor.min_displacement_fraction < ready < 0.5   # at 13.5 m/s: stroked, not to 1


def _emotor_speed(params, x_m, speed):
    """The kinematic e-motor speed with the pump at full stroke, rad/s (eq. 5.12, 5.19)."""
    w_m = speed / params.vehicle.wheel_radius * params.vehicle.differential_ratio
    return params.transmission.gear_ratio * x_m * params.motor.displacement * w_m / params.pump.displacement


def test_the_ready_displacement_carries_its_power_and_holds_the_emotor_speed(params):
    """The ready Dm is the torque floor of REENGAGE_POWER at the present speed (the pressure for
    that power at PRESSURE_MARGIN x the limit); over the urban speeds where it is below 1 it keeps the
    e-motor at 140-195 rad/s (the motor's loss grows with its speed), where a full stroke's speed
    grows with the bus', 4-fold from 5 to 20 m/s."""
    k, _ = _settled(params, "destroke")
    speeds = np.linspace(5.0, 20.0, 7)
    ready = np.array([kernels.ready_motor_fraction(k, v) for v in speeds])
    for x_m, v in zip(ready, speeds):
        demand = REENGAGE_POWER * params.vehicle.wheel_radius / v
        assert x_m == pytest.approx(kernels.torque_floor(k, demand, v), rel=1e-12)
    assert np.all(np.diff(ready) < 0.0) and ready[0] < 1.0
    w_ready = _emotor_speed(params, ready, speeds)
    assert w_ready.max() / w_ready.min() < 1.5 and 120.0 < w_ready.min() and w_ready.max() < 210.0, w_ready
    assert _emotor_speed(params, 1.0, 8.3) > 300.0           # what the full stroke gave at 30 km/h
    assert k[kernels.K_FLOOR_PRESSURE] == PRESSURE_MARGIN * params.max_pressure
    # the bounds: 0 W no re-engagement, inf the full stroke
    k0, kinf = k.copy(), k.copy()
    k0[kernels.K_REENGAGE_POWER], kinf[kernels.K_REENGAGE_POWER] = 0.0, math.inf
    assert kernels.ready_motor_fraction(k0, 8.3) == params.motor.min_displacement_fraction
    assert kernels.ready_motor_fraction(kinf, 8.3) == 1.0


def test_freewheel_and_hold_are_not_reengaged(params):
    speed = 0.5 * (DESTROKE_MIN_SPEED + REENGAGE_SPEED)
    k, coast_for = _settled(params, "freewheel")
    x_m, _, enabled, _ = kernels.strategy_command(k, 0.3, 0.8, 0.0, speed, 0.0, coast_for)
    assert x_m == params.motor.min_displacement_fraction and not enabled
    k, coast_for = _settled(params, "hold")
    assert kernels.strategy_command(k, 0.3, 0.8, 0.0, speed, 0.0, coast_for)[0] == 0.3


def _max_pressure_bar(params, reengage_speed=None) -> float:
    cycle = load_cycle("bogota_urban", dt=DT).head(115.0)   # its first re-acceleration after a braking, 111 s
    loop = build_loop(cycle, params, DT, variant="fuzzy")
    if reengage_speed is not None:
        loop[2].reengage_speed = reengage_speed
    run = run_compiled(cycle, params, DT, variant="fuzzy", loop=loop)
    return float(run.series("pressure").max()) / 1e5


def test_the_pressure_spike_after_a_braking_is_gone(params):
    before, after = _max_pressure_bar(params, reengage_speed=0.0), _max_pressure_bar(params)
    assert before > 300.0, before     # the spike the re-engagement removes (331 bar at 111.5 s)
    assert after < 250.0, after       # 201 bar


def _release_in_cruise(params, reengage_power=None):
    """bogota_urban's brake release at 8.3 m/s (796.9 s), no drive demand for the pedal dwell after
    it: (the e-motor's speed at the release, its peak and its peak electric power until the
    accelerator, W), fuzzy on the compiled loop."""
    cycle = load_cycle("bogota_urban", dt=DT).head(799.0)
    loop = build_loop(cycle, params, DT, variant="fuzzy")
    if reengage_power is not None:
        loop[2].reengage_power = reengage_power
    run = run_compiled(cycle, params, DT, variant="fuzzy", loop=loop)
    brake, demand = run.series("brake_pedal"), run.series("tractive_torque_demand")
    w, power = run.series("emotor_speed"), run.series("emotor_electric_power")
    start = int(round(790.0 / DT))
    pressed = brake > 0.0
    release = start + int(np.flatnonzero(pressed[start:-1] & ~pressed[start + 1:])[0]) + 1
    end = release + int(np.flatnonzero(demand[release:] > 0.0)[0])
    assert 796.0 < release * DT < 798.0 and end > release + 10, (release * DT, end * DT)
    return float(w[release]), float(w[release:end].max()), float(power[release:end].max())


def test_a_brake_released_in_cruise_does_not_spin_the_emotor_up(params):
    w0, full_peak, full_power = _release_in_cruise(params, reengage_power=math.inf)   # 476290b's stroke to 1
    assert w0 < 50.0 and full_peak > 250.0 and full_power > 25e3, (w0, full_peak, full_power)   # 34 -> 288 rad/s, 30 kW
    w0, peak, power = _release_in_cruise(params)
    assert peak < 170.0, peak         # ~151 rad/s: the ready speed
    assert power < 15e3, power        # ~11 kW

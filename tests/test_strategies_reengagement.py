"""Re-engagement (issue 26, the issue-24 leftover): under `destroke`, below REENGAGE_SPEED a released
brake strokes the motor back to 1, so the accelerator pressed after a braking meets a stroked motor.

Before it, bogota_urban's re-accelerations from ~3.2 m/s after a braking (111, 477, 708 s) met
Dm = 0.1 rate-limited against the demand: the pressure reached 330-341 bar (relief 350). On the
compiled loop (equal to the in-process loop bit for bit: tests/test_compiled_loop.py). No ROS.
"""
from __future__ import annotations

import pytest

from hhbus_analysis.compiled_loop import build_loop, run_compiled
from hhbus_driver.cycles import load_cycle
from hhbus_hst_ctrl import kernels
from hhbus_hst_ctrl.constants import COAST_DELAY, DESTROKE_MIN_SPEED, REENGAGE_SPEED
from hhbus_hst_ctrl.strategies import make_strategy
from hhbus_plant.params import load_parameters

DT = 0.01


@pytest.fixture(scope="module")
def params():
    return load_parameters()


def _settled(params, policy):
    strategy = make_strategy("fuzzy", params, DT, coast_policy=policy)
    return strategy._command_constants, COAST_DELAY + DT   # a coast that has lasted past COAST_DELAY


@pytest.mark.parametrize("speed, brake, expected", [
    (0.5 * (DESTROKE_MIN_SPEED + REENGAGE_SPEED), 0.0, 1.0),   # released at low speed: stroked back
    (0.5 * (DESTROKE_MIN_SPEED + REENGAGE_SPEED), 0.2, None),  # still braking: destroked
    (REENGAGE_SPEED + 1.0, 0.0, None),                          # coasting at speed: destroked
    (0.5 * DESTROKE_MIN_SPEED, 0.2, 1.0),                       # slowing to a stop: 1 as before
])
def test_destroke_strokes_back_once_the_brake_is_released_at_low_speed(params, speed, brake, expected):
    k, coast_for = _settled(params, "destroke")
    x_m, _x_p, enabled, _ = kernels.strategy_command(k, 0.3, 0.8, 0.0, speed, brake, coast_for)
    assert x_m == (params.motor.min_displacement_fraction if expected is None else expected)
    assert enabled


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

"""The fuzzy driver's per-step arithmetic as numba kernels (issue 15: the compiled closed loop).

`FuzzyDriver.command` (hhbus_driver.driver, thesis section 7.3, eq. 7.1 made safe at standstill)
split around its one fuzzy evaluation, which the caller makes (the loop owns the fuzzy kernel
calls): `driver_inputs` gives the fuzzy system's input vector (reference acceleration, reference
speed in km/h, the error), `driver_pedals` the pedals from its crisp output and the foot's lag.
`FuzzyDriver.command` calls these very kernels (one implementation: the class, the node and the
compiled loop share them); Python's `max`/`min` tie rule kept (`_max`, `_min`). Their uncompiled
oracle is `.py_func` (or NUMBA_DISABLE_JIT=1). njit(cache=True), no fastmath.
"""
from __future__ import annotations

import math

from numba import njit

from hhbus_common.kernels import _max, _min   # Python's max/min tie rule

KMH_PER_MPS = 3.6


@njit(cache=True)
def _finite(x):
    """driver._finite for a float: x, or 0.0 when it is NaN or infinite."""
    return x if math.isfinite(x) else 0.0


@njit(cache=True)
def driver_inputs(reference_speed, reference_acceleration, measured_speed, lookahead, v_floor, error_actual,
                  error_acceleration, gravity, road_grade):
    """The fuzzy system's inputs (acceleration m/s^2, velocity km/h, error) of FuzzyDriver.command:
    e = (v - v_target) / max(v_ref, v_floor) (`error_actual` False, ours) or / max(v, v_floor)
    (eq. 7.1 as printed), v_target = v_ref + a_ref t_lookahead; `measured_speed` the wheel-speed
    sensor's reading (signals.measured). The acceleration input is the one the driver asks for
    (issue 24): a_ref + g sin(alpha) - K_e e: the cycle's acceleration, the grade the driver sees
    ahead (fig 7.5's pedal map is the flat road's; eq. 5.9's grade force over the mass; `gravity` 0:
    none) and K_e = `error_acceleration` (m/s^2 per unit relative error: below v_floor the speed gap
    is closed in v_floor / K_e s, above it the gain falls as 1 / v_ref like the error's); a_ref alone
    when both are 0 (the thesis' driver). Ours, braking to a stop (a_ref < 0) with the sensor at 0
    (below its range, or stopped): e = 0, the cycle's deceleration alone (docs/driver.md)."""
    v_ref = _max(_finite(reference_speed), 0.0)
    a_ref = _finite(reference_acceleration)
    v = _max(_finite(measured_speed), 0.0)
    target = _max(v_ref + a_ref * lookahead, 0.0)
    error = (v - target) / _max(v if error_actual else v_ref, v_floor)
    if not error_actual and v == 0.0 and a_ref < 0.0:
        # braking to a stop below the wheel-speed sensor's range (it reads 0 under one pulse per
        # timeout, ~0.2 m/s): a 0 is no speed the driver can close a gap to, so the driver follows
        # the cycle's deceleration (e = 0), where "too slow" released the brake 0.2 m/s before
        # every stop (a 40-54 m/s^3 step, the bus rolling on unbraked)
        error = 0.0
    acceleration = a_ref + gravity * math.sin(_finite(road_grade)) - error_acceleration * error
    return acceleration, v_ref * KMH_PER_MPS, error


@njit(cache=True)
def driver_pedals(fuzzy_pedal, lagged_pedal, alpha, brake_gain, dwell, side, released_for, dt):
    """(accelerator, brake, pedal compression, the lag's new state, the pedal side, the time both
    pedals have been released) from the system's crisp pedal: the first-order lag u += alpha
    (u_fuzzy - u), u clipped to [-1, 1], split into the pedals. A reversal (brake to accelerator or
    back) waits until both pedals have been released `dwell` s (the foot moving across; 0: none):
    until then both are 0 and the lag restarts from 0."""
    lagged_pedal += alpha * (fuzzy_pedal - lagged_pedal)
    u = _min(_max(lagged_pedal, -1.0), 1.0)
    wanted = 1.0 if u > 0.0 else (-1.0 if u < 0.0 else 0.0)
    if dwell > 0.0 and wanted != 0.0 and side != 0.0 and wanted != side and released_for < dwell:
        return 0.0, 0.0, 0.0, 0.0, side, released_for + dt
    if wanted == 0.0:
        released_for += dt
    else:
        side, released_for = wanted, 0.0
    accelerator = _max(u, 0.0)
    brake = _min(brake_gain * _max(-u, 0.0), 1.0)
    return accelerator, brake, u, lagged_pedal, side, released_for


def warm_up() -> None:
    """Compile (or load from numba's on-disk cache) both kernels."""
    driver_pedals(0.5, 0.0, 0.1, 1.0, 0.3, 0.0, 0.0, 0.01)
    driver_inputs(1.0, 0.1, 0.9, 0.3, 2.0, False, 10.0, 9.81, 0.0)


__all__ = ["driver_inputs", "driver_pedals", "warm_up"]

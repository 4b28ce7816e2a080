"""The fuzzy driver's per-step arithmetic as numba kernels (issue 15: the compiled closed loop).

`FuzzyDriver.command` (hhbus_driver.driver, thesis section 7.3, eq. 7.1 made safe at standstill)
split around its one fuzzy evaluation, which the caller makes (the loop owns the fuzzy kernel
calls): `driver_inputs` gives the fuzzy system's input vector (reference acceleration, reference
speed in km/h, the error), `driver_pedals` the pedals from its crisp output and the foot's lag.
The same operations in the same order as the Python class, Python's `max`/`min` tie rule kept
(`_max`, `_min`), so the two agree bit for bit; `FuzzyDriver` stays the oracle
(tests/test_compiled_loop.py). njit(cache=True), no fastmath.
"""
from __future__ import annotations

import math

from numba import njit

from hhbus_plant.components.step_kernel import _max, _min   # Python's max/min tie rule

KMH_PER_MPS = 3.6


@njit(cache=True)
def _finite(x):
    """driver._finite for a float: x, or 0.0 when it is NaN or infinite."""
    return x if math.isfinite(x) else 0.0


@njit(cache=True)
def driver_inputs(reference_speed, reference_acceleration, measured_speed, lookahead, v_floor, error_actual):
    """The fuzzy system's inputs (acceleration m/s^2, velocity km/h, error) of FuzzyDriver.command:
    e = (v - v_target) / max(v_ref, v_floor) (`error_actual` False, ours) or / max(v, v_floor)
    (eq. 7.1 as printed), v_target = v_ref + a_ref t_lookahead; `measured_speed` the wheel-speed
    sensor's reading (signals.measured)."""
    v_ref = _max(_finite(reference_speed), 0.0)
    a_ref = _finite(reference_acceleration)
    v = _max(_finite(measured_speed), 0.0)
    target = _max(v_ref + a_ref * lookahead, 0.0)
    error = (v - target) / _max(v if error_actual else v_ref, v_floor)
    return a_ref, v_ref * KMH_PER_MPS, error


@njit(cache=True)
def driver_pedals(fuzzy_pedal, lagged_pedal, alpha, brake_gain):
    """(accelerator, brake, pedal compression, the lag's new state) from the system's crisp pedal:
    the first-order lag u += alpha (u_fuzzy - u), u clipped to [-1, 1], split into the pedals."""
    lagged_pedal += alpha * (fuzzy_pedal - lagged_pedal)
    u = _min(_max(lagged_pedal, -1.0), 1.0)
    accelerator = _max(u, 0.0)
    brake = _min(brake_gain * _max(-u, 0.0), 1.0)
    return accelerator, brake, u, lagged_pedal


def warm_up() -> None:
    """Compile (or load from numba's on-disk cache) both kernels."""
    driver_pedals(0.5, 0.0, 0.1, 1.0)
    driver_inputs(1.0, 0.1, 0.9, 0.3, 2.0, False)


__all__ = ["driver_inputs", "driver_pedals", "warm_up"]

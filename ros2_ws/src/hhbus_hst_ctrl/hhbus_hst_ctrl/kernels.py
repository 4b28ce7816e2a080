"""The fuzzy displacement strategy's per-step arithmetic as numba kernels (issue 15: the compiled
closed loop).

`Strategy.command` with `FuzzyStrategy._displacements` (hhbus_hst_ctrl.strategies, thesis section
7.4; eq. 5.5 for the torque floor, eq. 5.13-5.15 for the motor speed) split around its one fuzzy
evaluation, which the caller makes: `strategy_reference` (the map's optimum, `_Reference.at`, by
the map's compiled `lookup_kernel`), `fuzzy_strategy_inputs` (the controller's input vector),
`fuzzy_motor_fraction` (the rate integrated with the Dm_opt schedule and the proportional path,
limited by the torque floor: FuzzyStrategy calls this very kernel, so it has one implementation) and `strategy_command`
(the coast policy and the units' ranges). No regeneration (no ValveModeSelector: the valve mode is
DRIVE). The same operations in the same order as the Python classes, Python's `max`/`min` kept, so
they agree bit for bit; the classes stay the oracle (tests/test_compiled_loop.py).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from hhbus_plant.maps.kernels import lookup_kernel
from hhbus_plant.components.step_kernel import _max, _min   # Python's max/min tie rule

# strategy_constants' slots
(K_MOTOR_MIN_FRACTION, K_PUMP_MIN_FRACTION, K_RATE_LIMIT, K_DT, K_WHEEL_RADIUS, K_DIFFERENTIAL_RATIO,
 K_DIFFERENTIAL_EFFICIENCY, K_FLOOR_PRESSURE, K_MOTOR_DISPLACEMENT, K_VISCOUS_COEFFICIENT, K_OIL_VISCOSITY,
 K_FRICTION_COEFFICIENT, K_CONSTANT_TORQUE_LOSS, K_COAST_POLICY, K_DESTROKE_MIN_SPEED, K_EMOTOR_SPEED_FLOOR,
 K_SCHEDULE_FRACTION, K_PROPORTIONAL_GAIN, K_COAST_DELAY, N_CONSTANTS) = range(20)
COAST_POLICY_CODES = {"hold": 0, "destroke": 1, "freewheel": 2}   # strategies.COAST_POLICIES


def strategy_constants(strategy) -> np.ndarray:
    """The constants the kernels read off a `_SpeedTracker` strategy (its parameters, dt, policy)."""
    from hhbus_hst_ctrl.strategies import (COAST_DELAY, DESTROKE_MIN_SPEED, EMOTOR_SPEED_FLOOR, PRESSURE_MARGIN,
                                           FuzzyStrategy)

    p = strategy.params
    k = np.empty(N_CONSTANTS)
    k[K_MOTOR_MIN_FRACTION], k[K_PUMP_MIN_FRACTION] = p.motor.min_displacement_fraction, p.pump.min_displacement_fraction
    k[K_RATE_LIMIT], k[K_DT] = p.transmission.displacement_rate_limit, strategy.dt
    k[K_WHEEL_RADIUS], k[K_DIFFERENTIAL_RATIO] = p.vehicle.wheel_radius, p.vehicle.differential_ratio
    k[K_DIFFERENTIAL_EFFICIENCY] = p.vehicle.differential_efficiency
    k[K_FLOOR_PRESSURE] = PRESSURE_MARGIN * p.max_pressure
    k[K_MOTOR_DISPLACEMENT], k[K_VISCOUS_COEFFICIENT] = p.motor.displacement, p.motor.viscous_coefficient
    k[K_OIL_VISCOSITY], k[K_FRICTION_COEFFICIENT] = p.motor.oil_viscosity, p.motor.friction_coefficient
    k[K_CONSTANT_TORQUE_LOSS] = p.motor.constant_torque_loss
    k[K_COAST_POLICY] = COAST_POLICY_CODES[strategy.coast_policy]
    k[K_DESTROKE_MIN_SPEED], k[K_EMOTOR_SPEED_FLOOR] = DESTROKE_MIN_SPEED, EMOTOR_SPEED_FLOOR
    k[K_SCHEDULE_FRACTION] = getattr(strategy, "schedule_fraction", FuzzyStrategy.schedule_fraction)
    k[K_PROPORTIONAL_GAIN] = getattr(strategy, "proportional_gain", FuzzyStrategy.proportional_gain)
    k[K_COAST_DELAY] = getattr(strategy, "coast_delay", COAST_DELAY)
    return k


@njit(cache=True)
def strategy_reference(demand, measured_speed, map_ints, map_floats):
    """_Reference.at: (driving, optimal e-motor speed, Dm, Dp) at the demanded tractive torque and
    the measured speed, the nearest feasible node where the interpolation is infeasible; driving
    False (NaN values) when the demand is not positive or a value is not finite."""
    nan = math.nan
    if not (demand > 0.0) or not math.isfinite(demand) or not math.isfinite(measured_speed):
        return False, nan, nan, nan
    emotor_speed, motor_fraction, pump_fraction, _, _ = lookup_kernel(demand, measured_speed, map_ints, map_floats)
    return True, emotor_speed, motor_fraction, pump_fraction


@njit(cache=True)
def fuzzy_strategy_inputs(k, demand, measured_speed, measured_emotor_speed, optimal_emotor_speed):
    """The controller's inputs (tractive torque N*m, velocity km/h, relative e-motor speed error
    (w - w_opt) / max(w_opt, EMOTOR_SPEED_FLOOR); 0 for a non-finite resolver reading)."""
    if not math.isfinite(measured_emotor_speed):
        error = 0.0
    else:
        error = (measured_emotor_speed - optimal_emotor_speed) / _max(optimal_emotor_speed, k[K_EMOTOR_SPEED_FLOOR])
    return demand, measured_speed * 3.6, error


@njit(cache=True)
def torque_floor(k, demand, measured_speed):
    """_SpeedTracker.torque_floor: the smallest Dm carrying the demand at PRESSURE_MARGIN x the
    pressure limit (eq. 5.5 solved for x), the motor's torque loss at that pressure."""
    if not demand > 0.0:
        return k[K_MOTOR_MIN_FRACTION]
    pressure = k[K_FLOOR_PRESSURE]
    w_m = measured_speed / k[K_WHEEL_RADIUS] * k[K_DIFFERENTIAL_RATIO]
    hydraulic = demand / (k[K_DIFFERENTIAL_RATIO] * k[K_DIFFERENTIAL_EFFICIENCY])
    displacement = k[K_MOTOR_DISPLACEMENT]
    loss = (k[K_VISCOUS_COEFFICIENT] * k[K_OIL_VISCOSITY] * displacement * abs(w_m)
            + k[K_FRICTION_COEFFICIENT] * displacement * (0.0 if pressure <= 0.0 else pressure)
            + k[K_CONSTANT_TORQUE_LOSS])
    return (hydraulic + loss) / (displacement * pressure)


@njit(cache=True)
def fuzzy_motor_fraction(k, rate, motor_fraction, demand, measured_speed, optimal_motor_fraction, error,
                         previous_error):
    """FuzzyStrategy's Dm (the only implementation; the class calls it): the held Dm plus the fuzzy
    rate x the rate limit x dt, minus a proportional path on the error's change, both scheduled by
    Dm_opt (the loop's gain is d e / d Dm = 1 / Dm_opt, eq. 5.12, 5.19; docs/controller.md "Loop
    analysis"), within [max(min fraction, torque floor), 1]:
        dDm = (Dm_opt / SCHEDULE_FRACTION) rate R dt - Kp Dm_opt (e - e_prev)
    `previous_error` NaN (the first driving step) gives no proportional step; SCHEDULE_FRACTION 0 and
    Kp 0 are the controller before issue 24 (unscheduled, integral only: tests/test_control_loops.py)."""
    scheduled = k[K_SCHEDULE_FRACTION] > 0.0   # 0: unscheduled (the surface's rate as it is)
    schedule = optimal_motor_fraction if scheduled and math.isfinite(optimal_motor_fraction) else 1.0
    delta = rate * k[K_RATE_LIMIT] * k[K_DT] * (schedule / k[K_SCHEDULE_FRACTION] if scheduled else 1.0)
    if math.isfinite(previous_error):
        delta -= k[K_PROPORTIONAL_GAIN] * schedule * (error - previous_error)
    low = _max(k[K_MOTOR_MIN_FRACTION], torque_floor(k, demand, measured_speed))
    return _min(_max(motor_fraction + delta, low), 1.0)


@njit(cache=True)
def strategy_command(k, x_m, x_p, demand, measured_speed, coast_for):
    """Strategy.command after `_displacements` (the only implementation; the class calls it):
    (Dm, Dp, e-motor enabled, the time coasting so far) with the coast policy and the units' ranges.
    Coasting is no drive demand; the policy acts once it has lasted COAST_DELAY (a lift-off of the
    pedal in cruise is not a coast: issue 24): destroke/freewheel take the motor to its minimum
    above DESTROKE_MIN_SPEED and to 1 below it, freewheel also switches the inverter off."""
    coasting = not demand > 0.0
    coast_for = coast_for + k[K_DT] if coasting else 0.0
    settled = coasting and coast_for >= k[K_COAST_DELAY]
    x_m_min = k[K_MOTOR_MIN_FRACTION]
    policy = k[K_COAST_POLICY]
    if policy != 0.0 and settled:
        x_m = x_m_min if measured_speed > k[K_DESTROKE_MIN_SPEED] else 1.0
    x_m = _min(_max(x_m, x_m_min), 1.0)
    x_p = _min(_max(x_p, k[K_PUMP_MIN_FRACTION]), 1.0)
    return x_m, x_p, not (settled and policy == 2.0), coast_for


__all__ = ["strategy_constants", "strategy_reference", "fuzzy_strategy_inputs", "torque_floor",
           "fuzzy_motor_fraction", "strategy_command", "COAST_POLICY_CODES"]

"""The displacement strategies' per-step arithmetic as numba kernels (issue 15, 26: the compiled
closed loop), their one implementation: the Python classes (hhbus_hst_ctrl.strategies, .fuzzy_thesis,
.estimator), the node and the compiled loop (hhbus_analysis.compiled_loop) call these very kernels.

`Strategy.command` is split around its one fuzzy evaluation, which the caller makes:
- `strategy_reference`: the map's optimum (`_Reference.at`, the map's compiled `lookup_kernel`);
- the strategy's displacements (`_displacements`, thesis section 7.4; eq. 5.5 for the torque floor,
  eq. 5.13-5.15 for the motor speed): `ideal_displacements`; `pi_motor_fraction`;
  `fuzzy_strategy_inputs` then `fuzzy_motor_fraction` (the rate integrated with the Dm_opt schedule
  and the proportional path, limited by the torque floor); `estimator_update` (eq. 5.9, 5.11) and
  `thesis_inputs` (fuzzy_thesis: the fuzzy output is Dm itself);
- `strategy_command`: the coast policy (hold, destroke, freewheel) and the units' ranges;
- `valve_mode_select`: the ValveModeSelector (regeneration, launch assist; section 5.1).
The compiled loop picks the strategy by `STRATEGY_CODES` (a code switch). One constants array
(`strategy_constants`, slots K_*) holds every strategy's constants. The same operations in the same
order as the classes did, Python's `max`/`min` kept, so every loop agrees bit for bit; the uncompiled
oracle is `.py_func` (or NUMBA_DISABLE_JIT=1).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from hhbus_common.signals import VALVE_MODE_DISCHARGE, VALVE_MODE_DRIVE, VALVE_MODE_REGENERATION
from hhbus_hst_ctrl import constants as C
from hhbus_common.kernels import _max, _min   # Python's max/min tie rule
from hhbus_plant.components.wilson import coefficients, torque_loss
from hhbus_plant.maps.kernels import lookup_kernel

# strategy_constants' slots
(K_MOTOR_MIN_FRACTION, K_PUMP_MIN_FRACTION, K_RATE_LIMIT, K_DT, K_WHEEL_RADIUS, K_DIFFERENTIAL_RATIO,
 K_DIFFERENTIAL_EFFICIENCY, K_FLOOR_PRESSURE, K_MOTOR_DISPLACEMENT, K_VISCOUS_PER_SPEED,
 K_FRICTION_PER_PRESSURE, K_CONSTANT_TORQUE_LOSS, K_COAST_POLICY, K_DESTROKE_MIN_SPEED, K_EMOTOR_SPEED_FLOOR,
 K_SCHEDULE_FRACTION, K_PROPORTIONAL_GAIN, K_COAST_DELAY, K_INTEGRAL_GAIN,
 # the acceleration torque estimator (fuzzy_thesis): eq. 5.9, 5.11 with the nominal mass, flat road
 K_MASS, K_GRAVITY, K_ROLLING_COEFFICIENT, K_AIR_DENSITY, K_DRAG_COEFFICIENT, K_FRONTAL_AREA, K_WHEEL_INERTIA,
 K_ESTIMATOR_ALPHA,
 # the valve-mode selector
 K_MIN_REGENERATION_SPEED, K_LAUNCH_ASSIST_SPEED, K_ASSIST_MIN_SOC, K_ASSIST_START_SOC, K_ASSIST_ACCELERATOR_ON,
 K_ASSIST_ACCELERATOR_OFF, K_ASSIST_MARGIN_ON, K_ASSIST_MARGIN_OFF, K_MODE_DWELL, K_REFUSED_HOLD,
 K_REGENERATION_MAX_SOC, K_REGENERATION_RESUME_SOC, K_BRAKE_DEADBAND, K_REGENERATION_BRAKE_ON,
 K_REENGAGE_SPEED, K_REENGAGE_POWER,
 # the power split's strategy
 K_MAP_MAX_TORQUE, K_REGENERATE,
 # the transients (docs/controller.md "The launch assist's start and re-entry, and pi's torque floor")
 K_ASSIST_START_SPEED, K_ASSIST_MIN_SPEED, K_ASSIST_REENTRY_HOLD, K_REFUSED_ENDS, K_PI_FLOOR_PRESSURE, K_REENGAGE_BRAKE, K_PRESTROKE_TOLERANCE, K_MAX_BRAKING_FORCE,
 K_EQUALISED_PRESSURE_RATIO,
 N_CONSTANTS) = range(55)
COAST_POLICY_CODES = {name: code for code, name in enumerate(C.COAST_POLICIES)}   # hold 0, destroke 1, freewheel 2
STRATEGY_CODES = {"fixed": 0, "ideal": 1, "fuzzy": 2, "pi": 3, "fuzzy_thesis": 4,   # the compiled loop's switch
                  "power_split": 5}
FIXED, IDEAL, FUZZY, PI, FUZZY_THESIS, POWER_SPLIT = range(6)

# a strategy's state in the compiled loop (strategy_state's slots)
(S_MOTOR_FRACTION, S_PUMP_FRACTION, S_PREVIOUS_ERROR, S_COAST_FOR, S_ESTIMATOR_SPEED, S_ESTIMATOR_ACCELERATION,
 S_REQUESTED_MODE, S_SINCE_CHANGE, S_BLOCKED_REGENERATION, S_BLOCKED_DISCHARGE, S_LOCKED, S_LOCK_SINCE,
 N_STATE) = range(13)


def strategy_constants(strategy) -> np.ndarray:
    """The constants the kernels read off a strategy (its parameters, dt, coast policy, gains)."""
    p, v = strategy.params, strategy.params.vehicle
    k = np.zeros(N_CONSTANTS)
    k[K_MOTOR_MIN_FRACTION], k[K_PUMP_MIN_FRACTION] = p.motor.min_displacement_fraction, p.pump.min_displacement_fraction
    k[K_RATE_LIMIT], k[K_DT] = p.transmission.displacement_rate_limit, strategy.dt
    k[K_WHEEL_RADIUS], k[K_DIFFERENTIAL_RATIO] = v.wheel_radius, v.differential_ratio
    k[K_DIFFERENTIAL_EFFICIENCY] = v.differential_efficiency
    k[K_FLOOR_PRESSURE] = C.PRESSURE_MARGIN * p.max_pressure
    wilson = coefficients(p.motor)   # the motor's Wilson coefficients (components.wilson: the model, once)
    k[K_MOTOR_DISPLACEMENT], k[K_VISCOUS_PER_SPEED] = wilson.displacement, wilson.viscous_per_speed
    k[K_FRICTION_PER_PRESSURE], k[K_CONSTANT_TORQUE_LOSS] = wilson.friction_per_pressure, wilson.constant
    k[K_COAST_POLICY] = COAST_POLICY_CODES[getattr(strategy, "coast_policy", "hold")]
    k[K_DESTROKE_MIN_SPEED], k[K_EMOTOR_SPEED_FLOOR] = C.DESTROKE_MIN_SPEED, C.EMOTOR_SPEED_FLOOR
    k[K_SCHEDULE_FRACTION] = getattr(strategy, "schedule_fraction", C.FUZZY_SCHEDULE_FRACTION)
    k[K_PROPORTIONAL_GAIN] = getattr(strategy, "proportional_gain", C.FUZZY_PROPORTIONAL_GAIN)
    k[K_INTEGRAL_GAIN] = getattr(strategy, "integral_gain", 0.0)
    k[K_COAST_DELAY] = getattr(strategy, "coast_delay", C.COAST_DELAY)
    k[K_REENGAGE_SPEED] = getattr(strategy, "reengage_speed", C.REENGAGE_SPEED)
    k[K_REENGAGE_POWER] = getattr(strategy, "reengage_power", C.REENGAGE_POWER)
    k[K_MASS], k[K_GRAVITY], k[K_ROLLING_COEFFICIENT] = v.mass, v.gravity, v.rolling_resistance_coefficient
    k[K_AIR_DENSITY], k[K_DRAG_COEFFICIENT], k[K_FRONTAL_AREA] = v.air_density, v.drag_coefficient, v.frontal_area
    k[K_WHEEL_INERTIA] = v.wheel_inertia
    estimator = getattr(strategy, "estimator", None)
    k[K_ESTIMATOR_ALPHA] = estimator.alpha if estimator is not None else getattr(strategy, "alpha", 1.0)
    k[K_MIN_REGENERATION_SPEED] = p.accumulator.min_regeneration_speed
    k[K_LAUNCH_ASSIST_SPEED] = C.LAUNCH_ASSIST_SPEED
    k[K_ASSIST_MIN_SOC], k[K_ASSIST_START_SOC] = C.ASSIST_MIN_STATE_OF_CHARGE, C.ASSIST_START_STATE_OF_CHARGE
    k[K_ASSIST_ACCELERATOR_ON], k[K_ASSIST_ACCELERATOR_OFF] = C.ASSIST_ACCELERATOR
    k[K_ASSIST_MARGIN_ON], k[K_ASSIST_MARGIN_OFF] = C.ASSIST_TORQUE_MARGIN
    k[K_MODE_DWELL], k[K_REFUSED_HOLD] = C.MODE_DWELL, C.REFUSED_HOLD
    k[K_REGENERATION_MAX_SOC] = C.REGENERATION_MAX_STATE_OF_CHARGE
    # the pedal's and the state of charge's hysteresis (0, 0 and REGENERATION_MAX_STATE_OF_CHARGE: none)
    k[K_BRAKE_DEADBAND] = getattr(strategy, "brake_deadband", C.BRAKE_PEDAL_DEADBAND)
    k[K_REGENERATION_BRAKE_ON] = getattr(strategy, "regeneration_brake_on", C.REGENERATION_BRAKE_ON)
    k[K_REGENERATION_RESUME_SOC] = getattr(strategy, "regeneration_resume_soc", C.REGENERATION_RESUME_STATE_OF_CHARGE)
    reference = getattr(strategy, "reference", None)
    k[K_MAP_MAX_TORQUE] = (float(reference.map.torque[-1]) if reference is not None and reference.map is not None
                           else math.inf)
    k[K_REGENERATE] = 1.0 if getattr(strategy, "regenerate", False) else 0.0
    # the launch assist begins at a launch, once moving, and not again soon after it ended; a refused mode is
    # given up at once; pi's torque floor; the re-engagement's released pedal (the strategy's attributes:
    # bench/valve_modes.py BEFORE sets the behaviour before them)
    k[K_ASSIST_START_SPEED] = getattr(strategy, "assist_start_speed", C.ASSIST_START_SPEED)
    k[K_ASSIST_MIN_SPEED] = getattr(strategy, "assist_min_speed", C.ASSIST_MIN_SPEED)
    k[K_ASSIST_REENTRY_HOLD] = getattr(strategy, "assist_reentry_hold", C.ASSIST_REENTRY_HOLD)
    k[K_REFUSED_ENDS] = 1.0 if getattr(strategy, "refused_ends_request", True) else 0.0
    k[K_PI_FLOOR_PRESSURE] = getattr(strategy, "floor_pressure_margin", C.PRESSURE_MARGIN) * p.max_pressure
    k[K_REENGAGE_BRAKE] = getattr(strategy, "reengage_brake_released", C.REENGAGE_BRAKE_RELEASED)
    # the pre-stroke: valve A opens once Dm is within this share of the Dm the mode begins at (inf: at once)
    k[K_PRESTROKE_TOLERANCE] = getattr(strategy, "prestroke_tolerance", C.PRESTROKE_TOLERANCE)
    k[K_MAX_BRAKING_FORCE] = v.max_braking_force   # N at a full brake pedal (mu m g): the regeneration's pre-stroke
    # a DISCHARGE's valve A opens once the line is at this share of the accumulator's pressure (0: at any)
    k[K_EQUALISED_PRESSURE_RATIO] = getattr(strategy, "equalised_pressure_ratio", C.EQUALISED_PRESSURE_RATIO)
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
def relative_error(k, measured_emotor_speed, optimal_emotor_speed):
    """(w - w_opt) / max(w_opt, EMOTOR_SPEED_FLOOR): positive when the e-motor turns too fast; 0 for a
    non-finite resolver reading or optimum (no reference, no valid measurement: no correction)."""
    if not (math.isfinite(measured_emotor_speed) and math.isfinite(optimal_emotor_speed)):
        return 0.0
    return (measured_emotor_speed - optimal_emotor_speed) / _max(optimal_emotor_speed, k[K_EMOTOR_SPEED_FLOOR])


@njit(cache=True)
def fuzzy_strategy_inputs(k, demand, measured_speed, measured_emotor_speed, optimal_emotor_speed):
    """The controller's inputs (tractive torque N*m, velocity km/h, relative e-motor speed error)."""
    return demand, measured_speed * 3.6, relative_error(k, measured_emotor_speed, optimal_emotor_speed)


@njit(cache=True)
def motor_torque_loss(k, pressure, speed):
    """The motor's Wilson torque loss at `pressure` and shaft `speed` (components.wilson.torque_loss
    with the controller's datasheet parameters), N*m."""
    return torque_loss(k[K_VISCOUS_PER_SPEED], k[K_FRICTION_PER_PRESSURE], k[K_CONSTANT_TORQUE_LOSS], pressure, speed)


@njit(cache=True)
def motor_fraction_carrying(k, demand, pressure, measured_speed):
    """The Dm whose torque at `pressure` carries the tractive torque `demand` (eq. 5.5 solved for x:
    the demand through the differential plus the motor's torque loss there, over D_m p)."""
    w_m = measured_speed / k[K_WHEEL_RADIUS] * k[K_DIFFERENTIAL_RATIO]
    hydraulic = demand / (k[K_DIFFERENTIAL_RATIO] * k[K_DIFFERENTIAL_EFFICIENCY])
    return (hydraulic + motor_torque_loss(k, pressure, w_m)) / (k[K_MOTOR_DISPLACEMENT] * pressure)


@njit(cache=True)
def torque_floor(k, demand, measured_speed):
    """The smallest Dm carrying the demand at PRESSURE_MARGIN x the pressure limit (eq. 5.5 solved
    for x at that pressure, the motor's torque loss there). At standstill the e-motor speed does not
    depend on Dm, so speed feedback alone cannot open the motor for a launch: this floor does."""
    if not demand > 0.0:
        return k[K_MOTOR_MIN_FRACTION]
    return motor_fraction_carrying(k, demand, k[K_FLOOR_PRESSURE], measured_speed)


@njit(cache=True)
def _limited(k, x_m, demand, measured_speed, floor_pressure):
    """Dm within [max(min fraction, the torque floor at `floor_pressure`), 1] (`torque_floor` at
    that pressure: the Dm carrying the demand there, eq. 5.5)."""
    low = k[K_MOTOR_MIN_FRACTION]
    if demand > 0.0:
        low = _max(low, motor_fraction_carrying(k, demand, floor_pressure, measured_speed))
    return _min(_max(x_m, low), 1.0)


@njit(cache=True)
def ideal_displacements(driving, optimal_motor_fraction, optimal_pump_fraction, motor_fraction, pump_fraction):
    """`ideal`: the map's optimal (Dm, Dp) while driving, else the held ones."""
    if not driving:
        return motor_fraction, pump_fraction
    return optimal_motor_fraction, optimal_pump_fraction


@njit(cache=True)
def pi_motor_fraction(k, error, previous_error, motor_fraction, demand, measured_speed):
    """`pi`: the velocity-form PI on the relative e-motor speed error, dDm = -(Kp de + Ki e dt),
    within [max(min fraction, torque floor), 1], its torque floor at its own pressure margin
    (PI_FLOOR_PRESSURE_MARGIN x the limit; `torque_floor`'s eq. 5.5 at that pressure). As a pedal
    fades at a low speed the PI follows the map's optimum down to Dm ~0.3; a hard press then leaves
    it on the floor, which rises with the demand faster than the servo strokes, so the pressure
    overshoots the floor's: at 0.9 x 350 bar that was 340.6 bar (vecto_urban_9m 1779.3 s)."""
    delta = -(k[K_PROPORTIONAL_GAIN] * (error - previous_error) + k[K_INTEGRAL_GAIN] * error * k[K_DT])
    return _limited(k, motor_fraction + delta, demand, measured_speed, k[K_PI_FLOOR_PRESSURE])


@njit(cache=True)
def fuzzy_motor_fraction(k, rate, motor_fraction, demand, measured_speed, optimal_motor_fraction, error,
                         previous_error):
    """FuzzyStrategy's Dm: the held Dm plus the fuzzy rate x the rate limit x dt, minus a
    proportional path on the error's change, both scheduled by Dm_opt (the loop's gain is
    d e / d Dm = 1 / Dm_opt, eq. 5.12, 5.19; docs/controller.md "Loop analysis"), within
    [max(min fraction, torque floor), 1]:
        dDm = (Dm_opt / SCHEDULE_FRACTION) rate R dt - Kp Dm_opt (e - e_prev)
    `previous_error` NaN (the first driving step) gives no proportional step; SCHEDULE_FRACTION 0 and
    Kp 0 are the controller before issue 24 (unscheduled, integral only: tests/test_control_loops.py)."""
    scheduled = k[K_SCHEDULE_FRACTION] > 0.0   # 0: unscheduled (the surface's rate as it is)
    schedule = optimal_motor_fraction if scheduled and math.isfinite(optimal_motor_fraction) else 1.0
    delta = rate * k[K_RATE_LIMIT] * k[K_DT] * (schedule / k[K_SCHEDULE_FRACTION] if scheduled else 1.0)
    if math.isfinite(previous_error):
        delta -= k[K_PROPORTIONAL_GAIN] * schedule * (error - previous_error)
    return _limited(k, motor_fraction + delta, demand, measured_speed, k[K_FLOOR_PRESSURE])


@njit(cache=True)
def tractive_torque_estimate(k, speed, acceleration):
    """T_T = F_T R_w + I_w a / R_w (eq. 5.9, 5.11) on a flat road with the nominal mass (what the
    controller knows; the plant's load and grade it does not), N*m at the wheels."""
    weight = k[K_MASS] * k[K_GRAVITY]
    rolling = k[K_ROLLING_COEFFICIENT] * weight * math.cos(0.0) if speed > 1e-3 else 0.0
    aerodynamic = 0.5 * k[K_AIR_DENSITY] * k[K_DRAG_COEFFICIENT] * k[K_FRONTAL_AREA] * speed * speed
    force = k[K_MASS] * acceleration + (rolling + aerodynamic + weight * math.sin(0.0))
    return force * k[K_WHEEL_RADIUS] + k[K_WHEEL_INERTIA] * (acceleration / k[K_WHEEL_RADIUS])


@njit(cache=True)
def estimator_update(k, measured_speed, last_speed, acceleration):
    """AccelerationTorqueEstimator.update: (T_T, the speed kept, the filtered acceleration) from the
    measured speed differentiated over one step and smoothed by the first-order filter
    (K_ESTIMATOR_ALPHA); `last_speed` NaN before the first finite reading. A non-finite reading keeps
    the state and gives the torque at the last speed (0 before any)."""
    if not math.isfinite(measured_speed):
        return tractive_torque_estimate(k, 0.0 if math.isnan(last_speed) else last_speed, acceleration), \
            last_speed, acceleration
    if not math.isnan(last_speed):
        raw = (measured_speed - last_speed) / k[K_DT]
        acceleration += k[K_ESTIMATOR_ALPHA] * (raw - acceleration)
    return tractive_torque_estimate(k, measured_speed, acceleration), measured_speed, acceleration


@njit(cache=True)
def thesis_inputs(k, torque, measured_speed, measured_emotor_speed, map_ints, map_floats):
    """fuzzy_thesis' inputs (section 7.4 as published): (max(T_T estimate, 0), velocity km/h, e) with
    e = (w - w_opt(T_T, v)) / max(w_opt, floor), w_opt the optimisation's e-motor speed map at the
    ESTIMATED torque (fig 7.21; NaN reference, e = 0, where the estimate is not positive)."""
    reference = math.nan
    if torque > 0.0 and math.isfinite(measured_speed):
        reference = lookup_kernel(torque, measured_speed, map_ints, map_floats)[0]
    return _max(torque, 0.0), measured_speed * 3.6, relative_error(k, measured_emotor_speed, reference)


@njit(cache=True)
def ready_motor_fraction(k, measured_speed):
    """The Dm a released brake strokes the motor back to (`destroke`'s re-engagement): the torque
    floor of REENGAGE_POWER at the present speed (T = P R_w / v), the smallest Dm whose flow
    carries that wheel power at PRESSURE_MARGIN x the pressure limit (p Q = P / eta, eq. 5.5, 5.12),
    within [min fraction, 1]. With the pump at full stroke the e-motor then turns at about
    g P / (eta p D_p) whatever the speed (w_p = w_m Dm D_m / (Dp D_p), eq. 5.12, 5.19; a little more
    as the motor's loss grows with its speed): 140-195 rad/s from 18 to 72 km/h for 40 kW, where a
    full stroke's kinematic speed grows with the bus' (~320 rad/s at 30 km/h). REENGAGE_POWER
    0: no re-engagement (the motor stays at its minimum); inf: full stroke (1)."""
    demand = k[K_REENGAGE_POWER] * k[K_WHEEL_RADIUS] / measured_speed
    return _min(_max(torque_floor(k, demand, measured_speed), k[K_MOTOR_MIN_FRACTION]), 1.0)


@njit(cache=True)
def strategy_command(k, x_m, x_p, demand, measured_speed, brake_pedal, coast_for):
    """Strategy.command after `_displacements`: (Dm, Dp, e-motor enabled, the time coasting so far)
    with the coast policy and the units' ranges (an interpolated optimum can be 1 + 1 ulp). Coasting
    is no drive demand; the policy acts once it has lasted COAST_DELAY (a lift-off of the pedal in
    cruise is not a coast: issue 24): destroke/freewheel take the motor to its minimum above
    DESTROKE_MIN_SPEED and to 1 below it, freewheel also switches the inverter off. Re-engagement
    (issue 26, destroke): below REENGAGE_SPEED with the brake pedal released the motor is stroked
    back to `ready_motor_fraction` (REENGAGE_POWER's torque floor), so that the accelerator pressed
    after a braking (at least the driver's pedal dwell later) meets a motor stroked for the next
    demand, not Dm ~ 0.1 rate-limited against it (the pressure spike to 330-341 bar on bogota_urban
    at 111, 477 and 708 s); not to 1, which spun the e-motor up ten-fold in cruise with no demand
    (34 -> 324 rad/s, 26 kW, at 797 s). Not under freewheel: there the launch is the plant's spin-up
    of the de-energised e-motor, whose target speed a stroked motor would raise ten-fold."""
    coasting = not demand > 0.0
    coast_for = coast_for + k[K_DT] if coasting else 0.0
    settled = coasting and coast_for >= k[K_COAST_DELAY]
    x_m_min = k[K_MOTOR_MIN_FRACTION]
    policy = k[K_COAST_POLICY]
    if policy != 0.0 and settled:
        # released: at or below REENGAGE_BRAKE_RELEASED (the driver's pedal rests at ~1e-18, not 0)
        reengage = (policy == 1.0 and not brake_pedal > k[K_REENGAGE_BRAKE]
                    and not measured_speed > k[K_REENGAGE_SPEED])
        if not measured_speed > k[K_DESTROKE_MIN_SPEED]:
            x_m = 1.0
        elif reengage:
            x_m = ready_motor_fraction(k, measured_speed)
        else:
            x_m = x_m_min
    x_m = _min(_max(x_m, x_m_min), 1.0)
    x_p = _min(_max(x_p, k[K_PUMP_MIN_FRACTION]), 1.0)
    return x_m, x_p, not (settled and policy == 2.0), coast_for


@njit(cache=True)
def assist_capacity(k, accumulator_pressure, measured_speed):
    """Tractive torque the accumulator can give at its pressure, full motor displacement (eq. 5.5)."""
    w_m = measured_speed / k[K_WHEEL_RADIUS] * k[K_DIFFERENTIAL_RATIO]
    torque = 1.0 * k[K_MOTOR_DISPLACEMENT] * accumulator_pressure - motor_torque_loss(k, accumulator_pressure, w_m)
    return torque * k[K_DIFFERENTIAL_RATIO] * k[K_DIFFERENTIAL_EFFICIENCY]


@njit(cache=True)
def wanted_mode(k, requested, brake_pedal, accelerator_pedal, state_of_charge, measured_speed, demand,
                accumulator_pressure):
    """The valve mode the rules ask for (docs/regeneration.md): braking above the minimum
    regeneration speed with room in the accumulator -> REGENERATION, with hysteresis on the pedal
    (it begins past REGENERATION_BRAKE_ON, ends at BRAKE_PEDAL_DEADBAND) and on the state of charge
    (once full, REGENERATION_MAX_STATE_OF_CHARGE, it resumes below
    REGENERATION_RESUME_STATE_OF_CHARGE); a launch (begun once moving, above ASSIST_MIN_SPEED, and
    below ASSIST_START_SPEED; going on below
    the launch-assist speed) with energy in the accumulator and a demand it can carry -> DISCHARGE
    (with hysteresis while discharging); otherwise DRIVE."""
    regenerating = requested == VALVE_MODE_REGENERATION
    if (brake_pedal > (k[K_BRAKE_DEADBAND] if regenerating else k[K_REGENERATION_BRAKE_ON])
            and measured_speed >= k[K_MIN_REGENERATION_SPEED]
            and state_of_charge < (k[K_REGENERATION_MAX_SOC] if regenerating else k[K_REGENERATION_RESUME_SOC])):
        return VALVE_MODE_REGENERATION
    discharging = requested == VALVE_MODE_DISCHARGE
    if (accelerator_pedal > (k[K_ASSIST_ACCELERATOR_OFF] if discharging else k[K_ASSIST_ACCELERATOR_ON])
            and measured_speed < (k[K_LAUNCH_ASSIST_SPEED] if discharging else k[K_ASSIST_START_SPEED])
            and (discharging or measured_speed > k[K_ASSIST_MIN_SPEED])
            and state_of_charge > (k[K_ASSIST_MIN_SOC] if discharging else k[K_ASSIST_START_SOC])
            and demand < assist_capacity(k, accumulator_pressure, measured_speed) * (
                k[K_ASSIST_MARGIN_OFF] if discharging else k[K_ASSIST_MARGIN_ON])):
        return VALVE_MODE_DISCHARGE
    return VALVE_MODE_DRIVE


@njit(cache=True)
def _blocked_after(time_left, dt):
    """A refused mode's hold after one more step (0: no longer blocked)."""
    if not time_left > 0.0:
        return 0.0
    left = time_left - dt
    return left if left > 0.0 else 0.0


@njit(cache=True)
def prestroke_motor_fraction(k, demand, accumulator_pressure, measured_speed):
    """The Dm a DISCHARGE begins at: the one carrying the demand at the accumulator's pressure (at
    most PRESSURE_MARGIN x the limit: the line reaches that pressure in DRIVE before the valve opens),
    within [min fraction, 1]."""
    pressure = _min(accumulator_pressure, k[K_FLOOR_PRESSURE])
    x_m = motor_fraction_carrying(k, _max(demand, 0.0), pressure, measured_speed)
    return _min(_max(x_m, k[K_MOTOR_MIN_FRACTION]), 1.0)


@njit(cache=True)
def regeneration_motor_fraction(k, brake_pedal, accumulator_pressure, measured_speed):
    """The Dm a REGENERATION begins at: the one whose pumping torque at the accumulator's pressure is
    the driver's brake torque (the pedal x mu m g at the wheels, through the differential: the plant's
    own target in REGENERATION, docs/dynamic_plant.md), eq. 5.5 with the torque loss on the shaft's
    side, within [min fraction, 1]."""
    w_m = measured_speed / k[K_WHEEL_RADIUS] * k[K_DIFFERENTIAL_RATIO]
    wanted = brake_pedal * k[K_MAX_BRAKING_FORCE] * k[K_WHEEL_RADIUS] * k[K_DIFFERENTIAL_EFFICIENCY] / k[
        K_DIFFERENTIAL_RATIO]
    pressure = _max(accumulator_pressure, 1.0)
    x_m = (wanted - motor_torque_loss(k, pressure, w_m)) / (k[K_MOTOR_DISPLACEMENT] * pressure)
    return _min(_max(x_m, k[K_MOTOR_MIN_FRACTION]), 1.0)


@njit(cache=True)
def valve_mode_select(k, requested, since_change, blocked_regeneration, blocked_discharge, state_mode, brake_pedal,
                      accelerator_pedal, state_of_charge, measured_speed, demand, accumulator_pressure,
                      motor_fraction, line_pressure, emotor_limited):
    """ValveModeSelector.select: (the mode requested, the time since it changed, the time each of
    REGENERATION and DISCHARGE stays blocked). A mode is held MODE_DWELL s (a change of the brake
    pedal's regeneration aside); one the plant refused (`state_mode` not the mode requested a step
    before) is not requested again for REFUSED_HOLD s and is given up at once. A DISCHARGE that
    ended is not begun again for ASSIST_REENTRY_HOLD s (a launch's wavering pedal toggled it every
    0.5-2 s on vecto_urban_9m).

    A DISCHARGE or a REGENERATION begins with a pre-stroke: while the measured `motor_fraction` is
    more than PRESTROKE_TOLERANCE (relative; at least PRESTROKE_MIN_BAND) from the Dm the mode begins
    at (`prestroke_motor_fraction`, `regeneration_motor_fraction`), DRIVE stays requested and the
    last value returned is that Dm for the strategy to command (NaN otherwise: the valve opens, and
    in DISCHARGE the plant sets Dm for the pedal's torque), so that the line
    is at about the accumulator's pressure, and the motor's torque the demand, when valve A opens.
    A DISCHARGE's valve also waits for the line's pressure (`line_pressure`, measured) to reach
    EQUALISED_PRESSURE_RATIO x the accumulator's (the lower of it and the pressure margin the
    pre-stroke's Dm is for), unless the e-motor is at its envelope (`emotor_limited`: DRIVE can
    raise it no further): the torque steps by Dm (p_acc - p_line) as it opens, and at a launch the
    line was still at 178 of 326 bar (bogota_urban 682.00 s: 1.63 -> 2.82 kN m in one step).
    Opened at the drive loop's Dm (0.78 at 56 bar, bogota_urban 710.6 s), the accumulator's 298 bar
    gave 5.4 x the demanded torque, the bus lurched at 1.1 m/s^2, the driver lifted off and the
    discharge ended 0.2 s later, every 2.3 s. A REGENERATION opened at the drive loop's Dm braked
    with 4 x a light pedal's torque (vecto_urban_9m 204.57 s: 0.34 -> 1.31 m/s^2), and at 1.01 m/s
    it braked the bus below the minimum regeneration speed in one step; the selector ended it, the
    line's trapped pressure drove the bus back above it, and it began again, every 30-50 ms
    (vecto_urban_9m 1317.4 s: -2.6 / +1.1 m/s^2 while the driver braked)."""
    dt = k[K_DT]
    since_change += dt
    blocked_regeneration = _blocked_after(blocked_regeneration, dt)
    blocked_discharge = _blocked_after(blocked_discharge, dt)
    refused = requested != VALVE_MODE_DRIVE and state_mode != requested and since_change > dt
    if refused:   # the plant refused it
        if requested == VALVE_MODE_REGENERATION:
            blocked_regeneration = k[K_REFUSED_HOLD]
        else:
            blocked_discharge = k[K_REFUSED_HOLD]
    wanted = wanted_mode(k, requested, brake_pedal, accelerator_pedal, state_of_charge, measured_speed, demand,
                         accumulator_pressure)
    if ((wanted == VALVE_MODE_REGENERATION and blocked_regeneration > 0.0)
            or (wanted == VALVE_MODE_DISCHARGE and blocked_discharge > 0.0)):
        wanted = VALVE_MODE_DRIVE
    pedal_changed = (wanted == VALVE_MODE_REGENERATION) != (requested == VALVE_MODE_REGENERATION)
    change = wanted != requested and (since_change >= k[K_MODE_DWELL] or pedal_changed
                                      or (refused and k[K_REFUSED_ENDS] != 0.0))
    prestroke = math.nan
    if change and requested == VALVE_MODE_DRIVE and wanted != VALVE_MODE_DRIVE:
        if wanted == VALVE_MODE_DISCHARGE:
            target = prestroke_motor_fraction(k, demand, accumulator_pressure, measured_speed)
        else:
            target = regeneration_motor_fraction(k, brake_pedal, accumulator_pressure, measured_speed)
        if abs(motor_fraction - target) > _max(k[K_PRESTROKE_TOLERANCE] * target, C.PRESTROKE_MIN_BAND):
            # not there yet: DRIVE, stroking
            change, prestroke = False, target
        elif (wanted == VALVE_MODE_DISCHARGE and not emotor_limited
              and line_pressure < k[K_EQUALISED_PRESSURE_RATIO] * _min(accumulator_pressure, k[K_FLOOR_PRESSURE])):
            # stroked, the line not yet at the accumulator's pressure: DRIVE raises it at the stroked Dm
            change, prestroke = False, target
    if change:
        if requested == VALVE_MODE_DISCHARGE:
            blocked_discharge = _max(blocked_discharge, k[K_ASSIST_REENTRY_HOLD])
        requested, since_change = wanted, 0.0
    return requested, since_change, blocked_regeneration, blocked_discharge, prestroke


@njit(cache=True)
def power_split_displacements(k, driving, optimal_b, optimal_a, demand, fraction_b, fraction_a, locked, since_change):
    """PowerSplitStrategy._displacements: (unit B, unit A, locked up, time since the mode changed).
    The lock-up is wanted without an optimum, above the map's torque range or where the optimum's
    unit A is below its minimum; a change of mode is held MODE_DWELL s; locked up: B held, A = 0;
    split: the optimum within the units' ranges (B held, A held without an optimum)."""
    since_change += k[K_DT]
    if not driving or demand > k[K_MAP_MAX_TORQUE]:
        wanted = True
    else:
        wanted = optimal_a < k[K_PUMP_MIN_FRACTION]
    if wanted != locked and since_change >= k[K_MODE_DWELL]:
        locked, since_change = wanted, 0.0
    if locked:
        return fraction_b, 0.0, locked, since_change
    if not driving:
        return fraction_b, fraction_a, locked, since_change
    return (_min(_max(optimal_b, k[K_MOTOR_MIN_FRACTION]), 1.0), _min(_max(optimal_a, k[K_PUMP_MIN_FRACTION]), 1.0),
            locked, since_change)


@njit(cache=True)
def power_split_valve_mode(k, brake_pedal):
    """PowerSplitStrategy's valve mode: REGENERATION through the locked-up train while the brake
    pedal is pressed (with regeneration), else DRIVE."""
    return VALVE_MODE_REGENERATION if k[K_REGENERATE] != 0.0 and brake_pedal > 0.0 else VALVE_MODE_DRIVE


__all__ = ["power_split_displacements", "power_split_valve_mode", "strategy_constants", "strategy_reference", "relative_error", "fuzzy_strategy_inputs",
           "motor_torque_loss", "motor_fraction_carrying", "torque_floor", "prestroke_motor_fraction", "regeneration_motor_fraction", "ideal_displacements", "pi_motor_fraction", "fuzzy_motor_fraction",
           "tractive_torque_estimate", "estimator_update", "thesis_inputs", "ready_motor_fraction", "strategy_command", "assist_capacity",
           "wanted_mode", "valve_mode_select", "COAST_POLICY_CODES", "STRATEGY_CODES"]

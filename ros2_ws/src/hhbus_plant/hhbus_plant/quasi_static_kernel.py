"""The quasi-static HST plant's step compiled (thesis section 7.3/7.4; issue 26 part 1b).

`qs_step_kernel` is the whole of `Plant.step` (hhbus_plant.plant's docstring: the physics and its
limits): the frame of `plant_kernels` around the HST in its admissible valve mode (section 5.1):
DRIVE at the commanded displacements through the actuators' rate limit, the speed-limiting cap of the
motor displacement (pump and e-motor speed, flagged), the operating point (`hst_point.evaluate_point`,
eq. 5.1-5.7, 5.12-5.20, over `components.wilson`; the maps' too), the deliverable torque
(the motor's rated torque, the relief pressure, the e-motor's envelope by Brent's method: flagged),
the idle and coast losses of the spinning units (`hhbus_plant.idle`), the inverter off and the
e-motor's spin-up (`idle.spin_up`); REGENERATION and DISCHARGE through valve A into the accumulator
(eq. 5.8, its relief, valve A's k Q^2, the gas's adiabatic change: `Plant._accumulator_exchange`).
`brentq_excess` is scipy.optimize.brentq's algorithm (plant_kernels.brent_step), so the same root.
"""
from __future__ import annotations

import math
import sys

from numba import njit

from hhbus_common import signals
from hhbus_common.kernels import _max, _min, sources_key
from hhbus_plant import idle, plant_kernels
from hhbus_plant.components import step_kernel, wilson
from hhbus_plant.components.wilson import efficiencies, leakage_flow, torque_loss
from hhbus_plant import hst_point
from hhbus_plant.hst_point import (CONSTANT_NAMES, C_ACC_MAX_PRESSURE, C_CAP_LEAKAGE, C_CHARGE_PRESSURE,
                                   C_CHARGE_TORQUE, C_CP_M, C_CP_P, C_CW_M, C_CW_P, C_D_M, C_D_P, C_EM_BASE_SPEED,
                                   C_EM_ENVELOPE_SPEED, C_EM_INERTIA, C_EM_MAX_POWER, C_EM_MAX_SPEED,
                                   C_EM_MAX_TORQUE, C_ETA_DIF, C_ETA_G, C_GEAR, C_G_M, C_G_P, C_K_CU, C_K_FE,
                                   C_K_VALVE, C_K_W, C_MIN_REGENERATION_SPEED, C_MOTOR_INERTIA, C_MOTOR_MAX_SPEED,
                                   C_MOTOR_TORQUE_LIMIT, C_N_DIF, C_PUMP_INERTIA, C_PUMP_SPEED_BOUND,
                                   C_PUMP_SPEED_LIMIT, C_P_0, C_RATE_STEP, C_ROTOR_INERTIA, C_TC_M, C_TC_P,
                                   C_V_FULL_ADIABATIC, C_WHOLE_CYCLE, EVAL_NAMES, E_ELECTRIC_POWER,
                                   E_EMOTOR_EFFICIENCY, E_EMOTOR_MECHANICAL_POWER, E_EMOTOR_SPEED, E_EMOTOR_TORQUE,
                                   E_HST_EFFICIENCY, E_LIMIT_MOTOR_TORQUE, E_LIMIT_PRESSURE_RELIEF, E_MOTOR_FLOW,
                                   E_MOTOR_MECHANICAL, E_MOTOR_SHAFT_TORQUE, E_MOTOR_SPEED, E_MOTOR_VOLUMETRIC,
                                   E_PRESSURE, E_PUMP_HYDRAULIC_TORQUE, E_PUMP_MECHANICAL, E_PUMP_SHAFT_TORQUE,
                                   E_PUMP_SPEED, E_PUMP_VOLUMETRIC, E_TOTAL_EFFICIENCY, F_DT, F_GAS_VOLUME_FULL,
                                   F_HEAT_TRANSFER, F_MAX_BRAKING_FORCE, F_MAX_PRESSURE, F_PEDAL_SCALE,
                                   F_POLYTROPIC_EXPONENT, F_PRECHARGE_PRESSURE, F_WHEEL_RADIUS, F_X_MIN_M, N_EVAL,
                                   constants, evaluate_point, evaluate_points)
from hhbus_plant.plant_kernels import (BRENT_ITERATIONS, STANDSTILL_SPEED, S_ACCELERATION, S_FREE_ROTOR_SPEED,
                                       S_EMOTOR_ENABLED, S_GAS_TEMPERATURE, S_GAS_VOLUME, S_PRESSURE,
                                       S_PUMP_ACCELERATION, S_PUMP_SPEED, S_SPEED, S_STEP, S_X_M, S_X_P, X_IDLE_POWER,
                                       X_LIMIT_EMOTOR_POWER, X_LIMIT_EMOTOR_SPEED, X_LIMIT_EMOTOR_TORQUE,
                                       X_LIMIT_MOTOR_SPEED, X_LIMIT_MOTOR_TORQUE, X_LIMIT_PRESSURE_RELIEF,
                                       X_LIMIT_PUMP_SPEED, X_POINT, X_POWER_ACCUMULATOR_IN,
                                       X_POWER_ACCUMULATOR_OUT, X_POWER_ACCUMULATOR_RELIEF, X_POWER_CHARGE_PUMP,
                                       X_POWER_DIFFERENTIAL_LOSS, X_POWER_ELECTRIC, X_POWER_EMOTOR_LOSS,
                                       X_POWER_GEAR_LOSS, X_POWER_MOTOR_LOSS, X_POWER_PUMP_LOSS,
                                       X_POWER_ROTOR_INERTIA, X_POWER_VALVE_LOSS, accumulator_pressure,
                                       brent_step, clear, commands, emotor_max_torque, emotor_power_loss, finish)

SPIN_UP_INTERVALS = idle.SPIN_UP_INTERVALS

# the row's point fields (plant_kernels.POINT_NAMES order) from the evaluation (Plant._POINT_FIELDS)
_POINT_FROM = (E_PRESSURE, E_MOTOR_SPEED, E_MOTOR_FLOW, E_MOTOR_VOLUMETRIC, E_MOTOR_MECHANICAL, E_PUMP_SPEED,
               E_MOTOR_FLOW, E_PUMP_VOLUMETRIC, E_PUMP_MECHANICAL, E_EMOTOR_SPEED, E_EMOTOR_TORQUE,
               E_EMOTOR_EFFICIENCY, E_ELECTRIC_POWER, E_EMOTOR_MECHANICAL_POWER, E_HST_EFFICIENCY,
               E_TOTAL_EFFICIENCY, E_PUMP_SHAFT_TORQUE, E_MOTOR_SHAFT_TORQUE)
(P_PRESSURE, P_MOTOR_SPEED, P_MOTOR_FLOW, P_MOTOR_VOLUMETRIC, P_MOTOR_MECHANICAL, P_PUMP_SPEED, P_PUMP_FLOW,
 P_PUMP_VOLUMETRIC, P_PUMP_MECHANICAL, P_EMOTOR_SPEED, P_EMOTOR_TORQUE, P_EMOTOR_EFFICIENCY, P_ELECTRIC_POWER,
 P_EMOTOR_MECHANICAL_POWER, P_HST_EFFICIENCY, P_TOTAL_EFFICIENCY, P_PUMP_SHAFT_TORQUE,
 P_MOTOR_TORQUE) = range(X_POINT, X_POINT + len(_POINT_FROM))
# the sources this module's machine code embeds (hhbus_common.kernels.sources_key)
SOURCE_KEY = sources_key(sys.modules[__name__], hst_point, plant_kernels, step_kernel, wilson, signals, _max)


@njit(cache=True)
def source_key():
    """SOURCE_KEY as compiled."""
    return SOURCE_KEY


@njit(cache=True)
def _excess(c, ev, torque, speed, x_m, x_p, motor_acc, pump_acc):
    """Plant._emotor_excess of the point at `torque`: the e-motor torque beyond its envelope (N*m)."""
    evaluate_point(c, ev, torque, speed, x_m, x_p, motor_acc, pump_acc)
    return ev[E_EMOTOR_TORQUE] - emotor_max_torque(c[C_EM_MAX_POWER], c[C_EM_MAX_TORQUE], c[C_EM_ENVELOPE_SPEED],
                                                   ev[E_EMOTOR_SPEED])


@njit(cache=True)
def brentq_excess(c, ev, xa, xb, xtol, speed, x_m, x_p, motor_acc, pump_acc):
    """scipy.optimize.brentq(excess, xa, xb, xtol) (plant_kernels.brent_step) for the root of
    `_excess` in torque; f(xa) and f(xb) of opposite signs (scipy raises otherwise)."""
    xpre, xcur = xa, xb
    fpre = _excess(c, ev, xpre, speed, x_m, x_p, motor_acc, pump_acc)
    fcur = _excess(c, ev, xcur, speed, x_m, x_p, motor_acc, pump_acc)
    if fpre == 0.0:
        return xpre
    if fcur == 0.0:
        return xcur
    xblk = fblk = spre = scur = 0.0
    for _ in range(BRENT_ITERATIONS):
        done, xpre, xcur, xblk, fpre, fcur, fblk, spre, scur = brent_step(xpre, xcur, xblk, fpre, fcur, fblk,
                                                                          spre, scur, xtol)
        if done:
            break
        fcur = _excess(c, ev, xcur, speed, x_m, x_p, motor_acc, pump_acc)
    return xcur


@njit(cache=True)
def _rate_limited(c, current, target):
    """Plant._rate_limited: the actuator's slew within the step."""
    step = c[C_RATE_STEP]
    return current + _min(_max(target - current, -step), step)


@njit(cache=True)
def _speed_capped(c, x_m, x_p, motor_speed):
    """Plant._speed_limited_motor_displacement: (x_m capped, pump bound, e-motor bound)."""
    motor_flow_at_full = c[C_D_M] * motor_speed
    if not motor_flow_at_full > 0.0:
        return x_m, False, False
    x_max = (c[C_PUMP_SPEED_LIMIT] * x_p * c[C_D_P] - c[C_CAP_LEAKAGE]) / motor_flow_at_full
    if x_m <= x_max:
        return x_m, False, False
    pump_bound = c[C_PUMP_SPEED_BOUND] != 0.0
    return _max(c[F_X_MIN_M], x_max), pump_bound, not pump_bound


@njit(cache=True)
def _deliverable(c, scratch, demand, speed, x_m, x_p, motor_acc, pump_acc):
    """Plant._deliverable: the tractive torque the HST delivers (<= demand), its point left in the
    work slots, the limits that bound it flagged."""
    evaluate_point(c, scratch, demand, speed, x_m, x_p, motor_acc, pump_acc)
    if demand <= 0.0:
        return 0.0
    if scratch[E_LIMIT_MOTOR_TORQUE] != 0.0:   # the motor's rated shaft torque
        scratch[X_LIMIT_MOTOR_TORQUE] = 1.0
        demand = c[C_MOTOR_TORQUE_LIMIT] * c[C_N_DIF] * c[C_ETA_DIF]
        evaluate_point(c, scratch, demand, speed, x_m, x_p, motor_acc, pump_acc)
    if scratch[E_LIMIT_PRESSURE_RELIEF] != 0.0:   # Plant._torque_at_pressure_limit
        scratch[X_LIMIT_PRESSURE_RELIEF] = 1.0
        w_m = speed / c[F_WHEEL_RADIUS] * c[C_N_DIF]
        p_max = c[F_MAX_PRESSURE]
        hydraulic = x_m * c[C_D_M] * p_max - torque_loss(c[C_CW_M], c[C_CP_M], c[C_TC_M], p_max, w_m)
        shaft = hydraulic - c[C_MOTOR_INERTIA] * motor_acc
        demand = _max(shaft * c[C_N_DIF] * c[C_ETA_DIF], 0.0)
        evaluate_point(c, scratch, demand, speed, x_m, x_p, motor_acc, pump_acc)
    envelope = emotor_max_torque(c[C_EM_MAX_POWER], c[C_EM_MAX_TORQUE], c[C_EM_ENVELOPE_SPEED], scratch[E_EMOTOR_SPEED])
    if demand > 0.0 and scratch[E_EMOTOR_TORQUE] - envelope > 1e-9:
        power_bound = scratch[E_EMOTOR_SPEED] > c[C_EM_BASE_SPEED]
        if _excess(c, scratch, 1e-9, speed, x_m, x_p, motor_acc, pump_acc) >= 0.0:
            demand = 0.0
        else:
            demand = brentq_excess(c, scratch, 1e-9, demand, 1e-6, speed, x_m, x_p, motor_acc, pump_acc)
        if power_bound:
            scratch[X_LIMIT_EMOTOR_POWER] = 1.0
        else:
            scratch[X_LIMIT_EMOTOR_TORQUE] = 1.0
        evaluate_point(c, scratch, demand, speed, x_m, x_p, motor_acc, pump_acc)
    return demand


@njit(cache=True)
def _copy_point(scratch):
    """The evaluated point into the row's point slots (Plant._make_state's point, before the overrides)."""
    for k in range(len(_POINT_FROM)):
        scratch[X_POINT + k] = scratch[_POINT_FROM[k]]


@njit(cache=True)
def _pump_side_idle(c, state, scratch, enabled, target):
    """Plant._pump_side_idle with `free` = (enabled, target): the e-motor off or spinning up
    (Plant._free_rotor, idle.spin_up) while state[S_FREE_ROTOR_SPEED] is a speed, else the idle
    pump turned by the energised e-motor (idle.pump_side). Returns whether the e-motor's and the
    pump's speeds were set (off or spinning up)."""
    free = state[S_FREE_ROTOR_SPEED]
    if free == free:   # not NaN: the e-motor off or spinning up
        if not enabled:
            state[S_FREE_ROTOR_SPEED] = 0.0
            scratch[P_EMOTOR_SPEED] = scratch[P_EMOTOR_TORQUE] = scratch[P_ELECTRIC_POWER] = 0.0
            scratch[P_EMOTOR_MECHANICAL_POWER] = scratch[P_EMOTOR_EFFICIENCY] = scratch[P_PUMP_SPEED] = 0.0
            scratch[P_PUMP_FLOW] = scratch[P_PUMP_SHAFT_TORQUE] = 0.0
            return True
        # idle.spin_up(params, free, target, dt)
        dt, j = c[F_DT], c[C_ROTOR_INERTIA]
        w0, w_target = _max(free, 0.0), _min(target, c[C_EM_MAX_SPEED])
        if not w_target > w0:
            speed, used, done, kinetic, loss = w0, 0.0, True, 0.0, 0.0
        else:
            dw = (w_target - w0) / SPIN_UP_INTERVALS
            used = loss = 0.0
            w, done = w0, True
            for i in range(SPIN_UP_INTERVALS):
                w_mid = w + 0.5 * dw
                torque = emotor_max_torque(c[C_EM_MAX_POWER], c[C_EM_MAX_TORQUE], c[C_EM_ENVELOPE_SPEED], w_mid)
                if not torque > 0.0:
                    done = False
                    break
                t = j * dw / torque
                if used + t > dt:
                    part = (dt - used) * torque / j
                    loss += emotor_power_loss(c[C_K_CU], c[C_K_FE], c[C_K_W], c[C_P_0], torque, w + 0.5 * part) \
                        * (dt - used)
                    used, w, done = dt, w + part, False
                    break
                loss += emotor_power_loss(c[C_K_CU], c[C_K_FE], c[C_K_W], c[C_P_0], torque, w_mid) * t
                used += t
                w = w_target if i == SPIN_UP_INTERVALS - 1 else w0 + (i + 1) * dw
            kinetic = 0.5 * j * (w * w - w0 * w0)
            speed = w
        electric = kinetic + loss
        overridden = False
        if used > 0.0:
            mean_speed = 0.5 * (free + speed)
            torque = kinetic / (mean_speed * used) if mean_speed > 0.0 else 0.0
            scratch[X_POWER_ELECTRIC] += electric / dt
            scratch[X_POWER_ROTOR_INERTIA] += kinetic / dt
            scratch[X_POWER_EMOTOR_LOSS] += loss / dt
            scratch[X_IDLE_POWER] += electric / dt
            scratch[P_EMOTOR_SPEED], scratch[P_EMOTOR_TORQUE] = speed, torque
            scratch[P_ELECTRIC_POWER], scratch[P_EMOTOR_MECHANICAL_POWER] = electric / dt, kinetic / dt
            scratch[P_EMOTOR_EFFICIENCY], scratch[P_PUMP_SPEED] = kinetic / electric, speed / c[C_GEAR]
            scratch[P_PUMP_SHAFT_TORQUE] = 0.0
            overridden = True
        state[S_FREE_ROTOR_SPEED] = math.nan if done else speed
        return overridden
    # idle.pump_side(params, point.pump_speed)
    w_p = abs(scratch[E_PUMP_SPEED])
    if c[C_WHOLE_CYCLE] == 0.0 or not w_p > 0.0:
        return False
    gear, eta_g = c[C_GEAR], c[C_ETA_G]
    pump_loss_torque = torque_loss(c[C_CW_P], c[C_CP_P], c[C_TC_P], c[C_CHARGE_PRESSURE], w_p)
    shaft = pump_loss_torque + c[C_CHARGE_TORQUE]
    t_em = shaft / (gear * eta_g)
    w_em = gear * w_p
    p_e = t_em * w_em + emotor_power_loss(c[C_K_CU], c[C_K_FE], c[C_K_W], c[C_P_0], t_em, w_em)
    emotor_loss = p_e - t_em * w_em
    gear_loss = shaft * w_p * (1.0 / eta_g - 1.0)
    pump_loss = pump_loss_torque * w_p
    charge_pump = c[C_CHARGE_TORQUE] * w_p
    scratch[X_POWER_ELECTRIC] += p_e
    scratch[X_POWER_EMOTOR_LOSS] += emotor_loss
    scratch[X_POWER_GEAR_LOSS] += gear_loss
    scratch[X_POWER_PUMP_LOSS] += pump_loss
    scratch[X_POWER_CHARGE_PUMP] += charge_pump
    scratch[X_IDLE_POWER] += emotor_loss + gear_loss + pump_loss + charge_pump
    scratch[P_EMOTOR_TORQUE], scratch[P_ELECTRIC_POWER] = t_em, p_e
    scratch[P_EMOTOR_MECHANICAL_POWER] = t_em * scratch[E_EMOTOR_SPEED]
    scratch[P_PUMP_SHAFT_TORQUE] = shaft
    return False


@njit(cache=True)
def _exchange(c, state, flow_in, pressure, dt):
    """Plant._accumulator_exchange: `flow_in` (m^3/s, < 0 out) into the gas for dt, the relief valve
    spilling what would exceed the maximum pressure: (accepted flow, relieved flow)."""
    volume_0, n = state[S_GAS_VOLUME], c[F_POLYTROPIC_EXPONENT]
    heat = c[F_HEAT_TRANSFER] != 0.0
    if heat:
        v_full = _min(volume_0 * (accumulator_pressure(c, volume_0, state[S_GAS_TEMPERATURE])
                                  / c[C_ACC_MAX_PRESSURE]) ** (1.0 / n), volume_0)
    else:
        v_full = c[C_V_FULL_ADIABATIC]
    volume = volume_0 - flow_in * dt
    relieved = 0.0
    if volume < v_full:
        relieved = (v_full - volume) / dt
        volume = v_full
    volume = _min(volume, c[F_GAS_VOLUME_FULL])
    accepted = (volume_0 - volume) / dt
    if heat:   # accumulator.adiabatic_temperature
        state[S_GAS_TEMPERATURE] = state[S_GAS_TEMPERATURE] * (volume_0 / volume) ** (n - 1.0)
    state[S_GAS_VOLUME] = volume
    return accepted, relieved


@njit(cache=True)
def admissible_mode(c, requested, accelerator, brake, speed, demand, pressure):
    """Plant._admissible_mode at the gas pressure `pressure`: step_kernel.admitted_mode with the
    quasi-static plant's constants (the regeneration limit just below the accumulator's maximum,
    the discharge threshold 2 % above its precharge)."""
    return step_kernel.admitted_mode(requested, accelerator, brake, speed, demand, pressure,
                                     c[C_MIN_REGENERATION_SPEED], c[C_ACC_MAX_PRESSURE] * (1 - 1e-6),
                                     c[F_PRECHARGE_PRESSURE] * 1.02, STANDSTILL_SPEED, c[F_WHEEL_RADIUS], c[C_N_DIF],
                                     c[C_ETA_DIF], 1.0 * c[C_D_M], c[C_CW_M], c[C_CP_M], c[C_TC_M])


@njit(cache=True)
def max_tractive_torque(c, speed):
    """hst.max_tractive_torque's scalar path: the e-motor's power through a lossless transmission,
    capped by the HST's capacity at the pressure limit and the motor's rating (N*m at the wheels)."""
    w_w = speed / c[F_WHEEL_RADIUS]
    w_m = w_w * c[C_N_DIF]
    loss = torque_loss(c[C_CW_M], c[C_CP_M], c[C_TC_M], c[F_MAX_PRESSURE], w_m)
    capacity = _min(c[C_D_M] * c[F_MAX_PRESSURE] - loss, c[C_MOTOR_TORQUE_LIMIT]) * c[C_N_DIF] * c[C_ETA_DIF]
    return _min(capacity, c[C_EM_MAX_POWER] / _max(w_w, 1e-9))


@njit(cache=True)
def qs_step_kernel(c, n, sensor_table, battery_table, noise, state, row, scratch,
                   accelerator, brake, x_m_cmd, x_p_cmd, valve_mode, enabled, road_grade):
    """One quasi-static Plant.step (the module docstring; plant_kernels for the arguments: `n`,
    `sensor_table` and `noise` unused). `state` advanced in place, the step's row into `row`."""
    acc, brk, x_m_cmd, x_p_cmd, grade, requested = commands(c, state, accelerator, brake, x_m_cmd, x_p_cmd,
                                                            valve_mode, road_grade)
    clear(scratch)
    dt, r_w, n_dif, eta_dif = c[F_DT], c[F_WHEEL_RADIUS], c[C_N_DIF], c[C_ETA_DIF]
    speed = state[S_SPEED]
    motor_speed = speed / r_w * n_dif
    overspeed = motor_speed > c[C_MOTOR_MAX_SPEED]
    demand = acc * max_tractive_torque(c, speed) * c[F_PEDAL_SCALE]
    if overspeed:
        demand = 0.0   # governor
    brake_command = brk * c[F_MAX_BRAKING_FORCE]
    state[S_EMOTOR_ENABLED] = 1.0 if enabled else 0.0
    if not enabled and state[S_FREE_ROTOR_SPEED] != state[S_FREE_ROTOR_SPEED]:
        state[S_FREE_ROTOR_SPEED] = 0.0   # inverter off: the e-motor taken as stopped
    # -- Plant._powertrain
    w_w = speed / r_w
    motor_acc = state[S_ACCELERATION] / r_w * n_dif
    pump_acc = state[S_PUMP_ACCELERATION]
    if overspeed:
        scratch[X_LIMIT_MOTOR_SPEED] = 1.0
    gas_volume, gas_temperature = state[S_GAS_VOLUME], state[S_GAS_TEMPERATURE]
    mode = admissible_mode(c, requested, acc, brk, speed, demand, accumulator_pressure(c, gas_volume, gas_temperature))
    x_p = _rate_limited(c, state[S_X_P], x_p_cmd)
    torque = 0.0
    d_m, d_p = c[C_D_M], c[C_D_P]
    if mode == 0:
        target, pump_limited, emotor_limited = _speed_capped(c, x_m_cmd, x_p, motor_speed)
        x_m = _rate_limited(c, state[S_X_M], target)
        x_m, slew_pump, slew_emotor = _speed_capped(c, x_m, x_p, motor_speed)
        if pump_limited or slew_pump:
            scratch[X_LIMIT_PUMP_SPEED] = 1.0
        if emotor_limited or slew_emotor:
            scratch[X_LIMIT_EMOTOR_SPEED] = 1.0
        free = state[S_FREE_ROTOR_SPEED] == state[S_FREE_ROTOR_SPEED]   # no HST torque before the spin-up ends
        torque = _deliverable(c, scratch, 0.0 if free else demand, speed, x_m, x_p, motor_acc, pump_acc)
        _copy_point(scratch)
        if torque > 0.0:
            pressure = scratch[E_PRESSURE]
            w_p, w_em = scratch[E_PUMP_SPEED], scratch[E_EMOTOR_SPEED]
            t_em, p_e = scratch[E_EMOTOR_TORQUE], scratch[E_ELECTRIC_POWER]
            gear, eta_g = c[C_GEAR], c[C_ETA_G]
            scratch[X_POWER_ELECTRIC] = p_e
            scratch[X_POWER_EMOTOR_LOSS] = p_e - t_em * w_em
            scratch[X_POWER_ROTOR_INERTIA] = (c[C_EM_INERTIA] * gear * pump_acc * w_em
                                              + c[C_PUMP_INERTIA] * pump_acc * w_p
                                              + c[C_MOTOR_INERTIA] * motor_acc * motor_speed)
            pump_shaft_hydraulic = scratch[E_PUMP_HYDRAULIC_TORQUE] * w_p
            charge_pump = c[C_CHARGE_TORQUE] * w_p
            scratch[X_POWER_GEAR_LOSS] = pump_shaft_hydraulic * (1.0 / eta_g - 1.0) \
                + c[C_PUMP_INERTIA] * pump_acc * w_p * (1.0 / eta_g - 1.0) + charge_pump * (1.0 / eta_g - 1.0)
            scratch[X_POWER_CHARGE_PUMP] = charge_pump
            scratch[X_POWER_PUMP_LOSS] = torque_loss(c[C_CW_P], c[C_CP_P], c[C_TC_P], pressure, w_p) * w_p \
                + pressure * leakage_flow(c[C_G_P], pressure)
            scratch[X_POWER_MOTOR_LOSS] = torque_loss(c[C_CW_M], c[C_CP_M], c[C_TC_M], pressure, motor_speed) \
                * motor_speed + pressure * leakage_flow(c[C_G_M], pressure)
            scratch[X_POWER_DIFFERENTIAL_LOSS] = torque * w_w * (1.0 / eta_dif - 1.0)
            rotor_set = False
        else:   # coasting, braking or standing: the units idle at the charge pressure (idle.py)
            target = c[C_GEAR] * motor_speed * x_m * d_m / (x_p * d_p)
            rotor_set = _pump_side_idle(c, state, scratch, enabled, target)
            w_idle = abs(motor_speed)   # idle.motor_side
            if c[C_WHOLE_CYCLE] != 0.0 and w_idle > 0.0 and speed > STANDSTILL_SPEED:
                loss_torque = torque_loss(c[C_CW_M], c[C_CP_M], c[C_TC_M], c[C_CHARGE_PRESSURE], w_idle)
                drag = loss_torque * n_dif / eta_dif
                motor_loss = loss_torque * w_idle
                differential_loss = loss_torque * w_idle * (1.0 / eta_dif - 1.0)
                torque = -drag
                brake_command = _max(brake_command + torque / r_w, 0.0)
                scratch[X_POWER_MOTOR_LOSS] = motor_loss
                scratch[X_POWER_DIFFERENTIAL_LOSS] = differential_loss
                scratch[X_IDLE_POWER] += motor_loss + differential_loss
                scratch[P_MOTOR_TORQUE] = -loss_torque
    else:
        a_pressure = accumulator_pressure(c, gas_volume, gas_temperature)
        k_valve = c[C_K_VALVE]
        x_m_old = state[S_X_M]
        evaluate_point(c, scratch, 0.0, speed, x_m_old, x_p, motor_acc, pump_acc)   # pump and e-motor idle
        _copy_point(scratch)
        losses = torque_loss(c[C_CW_M], c[C_CP_M], c[C_TC_M], a_pressure, motor_speed)
        if mode == 1:   # brake blending: the unit (as a pump) takes what it can at the accumulator pressure
            wanted = brake_command * r_w * eta_dif / n_dif
            target = (wanted - losses) / (d_m * a_pressure)
            x_m = _rate_limited(c, x_m_old, _min(_max(target, c[F_X_MIN_M]), 1.0))
            estimate = motor_speed * x_m * d_m - leakage_flow(c[C_G_M], a_pressure)
            unit_pressure = a_pressure + k_valve * estimate * abs(estimate)
            unit_torque = x_m * d_m * unit_pressure + torque_loss(c[C_CW_M], c[C_CP_M], c[C_TC_M], unit_pressure,
                                                                  motor_speed)
            flow = motor_speed * x_m * d_m - leakage_flow(c[C_G_M], unit_pressure)
            losses = torque_loss(c[C_CW_M], c[C_CP_M], c[C_TC_M], unit_pressure, motor_speed)
            accepted, relieved = _exchange(c, state, flow, a_pressure, dt)
            if relieved > 0.0:
                scratch[X_LIMIT_PRESSURE_RELIEF] = 1.0
            torque = -unit_torque * n_dif / eta_dif
            brake_command = _max(brake_command + torque / r_w, 0.0)
            scratch[X_POWER_MOTOR_LOSS] = losses * motor_speed + unit_pressure * leakage_flow(c[C_G_M], unit_pressure)
            scratch[X_POWER_DIFFERENTIAL_LOSS] = -torque * w_w * (1.0 - eta_dif)
            scratch[X_POWER_VALVE_LOSS] = (unit_pressure - a_pressure) * flow
            scratch[X_POWER_ACCUMULATOR_IN] = a_pressure * accepted
            scratch[X_POWER_ACCUMULATOR_RELIEF] = a_pressure * relieved
            scratch[P_MOTOR_TORQUE], scratch[P_MOTOR_FLOW] = -unit_torque, flow
        else:   # DISCHARGE: the motor's displacement sets the torque at the accumulator pressure
            hydraulic = demand / (n_dif * eta_dif) + c[C_MOTOR_INERTIA] * motor_acc
            target = (hydraulic + losses) / (d_m * a_pressure)
            x_m = _rate_limited(c, x_m_old, _min(_max(target, c[F_X_MIN_M]), 1.0))
            estimate = motor_speed * x_m * d_m + leakage_flow(c[C_G_M], a_pressure)
            unit_pressure = _max(a_pressure - k_valve * estimate * abs(estimate), 0.0)
            shaft = x_m * d_m * unit_pressure - torque_loss(c[C_CW_M], c[C_CP_M], c[C_TC_M], unit_pressure,
                                                            motor_speed) - c[C_MOTOR_INERTIA] * motor_acc
            torque = _max(shaft, 0.0) * n_dif * eta_dif
            flow = motor_speed * x_m * d_m + leakage_flow(c[C_G_M], unit_pressure)
            losses = torque_loss(c[C_CW_M], c[C_CP_M], c[C_TC_M], unit_pressure, motor_speed)
            accepted, relieved = _exchange(c, state, -flow, a_pressure, dt)
            scratch[X_POWER_VALVE_LOSS] = (a_pressure - unit_pressure) * flow
            scratch[X_POWER_MOTOR_LOSS] = losses * motor_speed + unit_pressure * leakage_flow(c[C_G_M], unit_pressure)
            scratch[X_POWER_ROTOR_INERTIA] = c[C_MOTOR_INERTIA] * motor_acc * motor_speed
            scratch[X_POWER_DIFFERENTIAL_LOSS] = torque * w_w * (1.0 / eta_dif - 1.0)
            scratch[X_POWER_ACCUMULATOR_OUT] = -a_pressure * accepted
            scratch[P_MOTOR_TORQUE], scratch[P_MOTOR_FLOW] = _max(shaft, 0.0), flow
        # the pump side idles behind valve B (or is off / spinning up)
        target = c[C_GEAR] * motor_speed * x_m * d_m / (x_p * d_p)
        rotor_set = _pump_side_idle(c, state, scratch, enabled, target)
        volumetric, mechanical = efficiencies(d_m, c[C_G_M], c[C_CW_M], c[C_CP_M], c[C_TC_M], unit_pressure, x_m,
                                              motor_speed, mode == 1)
        scratch[P_PRESSURE] = a_pressure
        scratch[P_MOTOR_VOLUMETRIC], scratch[P_MOTOR_MECHANICAL] = volumetric, mechanical
    # eq. 5.18 on the kinematic pump speed (Plant._powertrain's note)
    kinematic = motor_speed * x_m * d_m / (x_p * d_p)
    if rotor_set:   # the e-motor off or spinning up: its own speed
        state[S_PUMP_ACCELERATION], state[S_PUMP_SPEED] = 0.0, scratch[P_PUMP_SPEED]
        if state[S_FREE_ROTOR_SPEED] != state[S_FREE_ROTOR_SPEED]:   # spun up: flow-matched from here on
            state[S_PUMP_SPEED] = kinematic
    else:
        state[S_PUMP_ACCELERATION] = (kinematic - state[S_PUMP_SPEED]) / dt if state[S_STEP] > 0.0 else 0.0
        state[S_PUMP_SPEED] = kinematic
    if mode == 0:
        pressure = scratch[E_PRESSURE]
        state[S_PRESSURE] = pressure if math.isfinite(pressure) else c[F_MAX_PRESSURE]
    state[S_X_M], state[S_X_P] = x_m, x_p
    finish(c, battery_table, state, row, scratch, torque, brake_command, demand, grade, acc, brk, mode)


@njit(cache=True)
def qs_replay_kernel(c, n, sensor_table, battery_table, noise, state, commands_, rows, scratch):
    """`qs_step_kernel` over the rows of `commands_` (step_kernel.COMMAND_NAMES), step k's row into rows[k]."""
    for k in range(commands_.shape[0]):
        cmd = commands_[k]
        qs_step_kernel(c, n, sensor_table, battery_table, noise, state, rows[k], scratch, cmd[0], cmd[1], cmd[2],
                       cmd[3], int(cmd[4]), cmd[5] != 0.0, cmd[6])


__all__ = ["CONSTANT_NAMES", "SOURCE_KEY", "admissible_mode", "brentq_excess", "constants", "evaluate_point",
           "evaluate_points", "max_tractive_torque", "qs_replay_kernel", "qs_step_kernel", "source_key"]

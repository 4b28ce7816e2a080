"""The power-split bus's step compiled (issue 17, the thesis' future work 7; issue 26 part 1b).

`ps_step_kernel` is the whole of `PowerSplitPlant.step`: the frame of `plant_kernels` around the
input-coupled power split of `hhbus_plant.power_split` (its docstring: Willis kinematics, Mueller's
basic-efficiency torques, the exact flow balance Q_A = Q_B, eq. 5.4-5.7 over `components.wilson`,
eq. 5.1 at the e-motor): unit B's and unit A's fractions through the actuators' rate limit; the
split at those fractions (`split_point`; power_split.evaluate_split runs it over arrays) unless unit A is
below the lock-up fraction, a speed limit (flagged) or circulating power lock the train up
(`lockup_point`, power_split.evaluate_lockup); the largest torque within pressure, unit B's rating and the
e-motor's envelope (PowerSplitPlant._largest: flagged, scipy's brentq by plant_kernels.brent_step);
braking in REGENERATION through the locked train; coasting locked up, the e-motor energised.
numpy's semantics where the Python path is vectorised: `np.maximum` as `_np_maximum` (NaN first).
"""
from __future__ import annotations

import math
import sys

import numpy as np
from numba import njit

from hhbus_common import signals
from hhbus_common.kernels import _max, _min, sources_key
from hhbus_plant import plant_kernels
from hhbus_plant.components import step_kernel, wilson
from hhbus_plant.components.wilson import efficiencies, leakage_flow, motor_pressure_for_torque, torque_loss
from hhbus_plant.hydraulic_units import unit_model
from hhbus_plant.plant_kernels import (BRENT_ITERATIONS, FRAME_CONSTANTS, S_ACCELERATION, S_MODE, S_PRESSURE,
                                       S_RATIO, S_SPEED, S_X_M, S_X_P, X_IDLE_POWER, X_LIMIT_EMOTOR_POWER,
                                       X_LIMIT_EMOTOR_SPEED, X_LIMIT_EMOTOR_TORQUE, X_LIMIT_MOTOR_SPEED,
                                       X_LIMIT_MOTOR_TORQUE, X_LIMIT_PRESSURE_RELIEF, X_LIMIT_PUMP_SPEED, X_POINT,
                                       X_POWER_CHARGE_PUMP, X_POWER_DIFFERENTIAL_LOSS, X_POWER_ELECTRIC,
                                       X_POWER_EMOTOR_LOSS, X_POWER_GEAR_LOSS, X_POWER_MOTOR_LOSS, X_POWER_PUMP_LOSS,
                                       X_POWER_ROTOR_INERTIA, X_WORK, brent_step, clear, commands, emotor_max_torque,
                                       finish, frame_constants, scalar_efficiency)

CONSTANT_NAMES = FRAME_CONSTANTS + (
    "k", "eta0", "output_ratio", "output_efficiency", "sun_ratio", "sun_efficiency", "lockup_below",
    "min_regeneration_speed", "mechanical_point", "mechanical_ratio", "drive_factor", "brake_factor",
    "d_a", "g_a", "cw_a", "cp_a", "tc_a", "a_max_speed",        # unit A (the pump)
    "d_b", "g_b", "cw_b", "cp_b", "tc_b", "b_max_speed",        # unit B (the motor)
    "motor_max_speed", "gear_ratio", "gear_efficiency", "differential_ratio", "differential_efficiency",
    "motor_torque_limit", "charge_torque",
    "em_max_power", "em_max_torque", "em_envelope_speed", "em_max_speed", "em_inertia", "k_cu", "k_fe", "k_w",
    "p_0", "whole_cycle", "rate_step",
)
(C_K, C_ETA0, C_OUT_RATIO, C_OUT_EFF, C_SUN_RATIO, C_SUN_EFF, C_LOCKUP_BELOW, C_MIN_REGENERATION_SPEED,
 C_MECHANICAL_POINT, C_MECHANICAL_RATIO, C_DRIVE_FACTOR, C_BRAKE_FACTOR,
 C_D_A, C_G_A, C_CW_A, C_CP_A, C_TC_A, C_A_MAX_SPEED, C_D_B, C_G_B, C_CW_B, C_CP_B, C_TC_B, C_B_MAX_SPEED,
 C_MOTOR_MAX_SPEED, C_GEAR, C_ETA_G, C_N_DIF, C_ETA_DIF, C_MOTOR_TORQUE_LIMIT, C_CHARGE_TORQUE,
 C_EM_MAX_POWER, C_EM_MAX_TORQUE, C_EM_ENVELOPE_SPEED, C_EM_MAX_SPEED, C_EM_INERTIA, C_K_CU, C_K_FE, C_K_W,
 C_P_0, C_WHOLE_CYCLE, C_RATE_STEP) = range(len(FRAME_CONSTANTS), len(CONSTANT_NAMES))
F_DT, F_MAX_BRAKING_FORCE, F_WHEEL_RADIUS, F_MAX_PRESSURE, F_PEDAL_SCALE = (FRAME_CONSTANTS.index(n) for n in (
    "dt", "max_braking_force", "wheel_radius", "max_pressure", "pedal_scale"))
LIMIT_TOLERANCE = 1.0 + 1e-9   # hst.LIMIT_TOLERANCE

# the point of `split_point` / `lockup_point` in the scratch's work slots
EVAL_NAMES = ("lockup", "pressure", "motor_speed", "motor_shaft_torque", "motor_flow", "motor_volumetric",
              "motor_mechanical", "pump_speed", "pump_shaft_torque", "pump_flow", "pump_volumetric", "pump_mechanical",
              "emotor_speed", "emotor_torque", "emotor_efficiency", "electric_power", "emotor_mechanical_power",
              "hst_efficiency", "total_efficiency", "gear_loss", "pump_loss", "motor_loss", "charge_pump",
              "differential_loss", "limit_pressure_relief", "limit_motor_speed", "limit_pump_speed",
              "limit_motor_torque", "limit_emotor_torque", "limit_emotor_power", "limit_emotor_speed",
              "limit_circulating", "driving", "wheel_speed", "motor_hydraulic_torque", "pump_hydraulic_torque",
              "wheel_power", "sun_speed", "ring_torque", "hydraulic_power", "hydraulic_power_fraction",
              "planetary_loss")
(E_LOCKUP, E_PRESSURE, E_MOTOR_SPEED, E_MOTOR_SHAFT_TORQUE, E_MOTOR_FLOW, E_MOTOR_VOLUMETRIC, E_MOTOR_MECHANICAL,
 E_PUMP_SPEED, E_PUMP_SHAFT_TORQUE, E_PUMP_FLOW, E_PUMP_VOLUMETRIC, E_PUMP_MECHANICAL, E_EMOTOR_SPEED,
 E_EMOTOR_TORQUE, E_EMOTOR_EFFICIENCY, E_ELECTRIC_POWER, E_EMOTOR_MECHANICAL_POWER, E_HST_EFFICIENCY,
 E_TOTAL_EFFICIENCY, E_GEAR_LOSS, E_PUMP_LOSS, E_MOTOR_LOSS, E_CHARGE_PUMP, E_DIFFERENTIAL_LOSS,
 E_LIMIT_PRESSURE_RELIEF, E_LIMIT_MOTOR_SPEED, E_LIMIT_PUMP_SPEED, E_LIMIT_MOTOR_TORQUE, E_LIMIT_EMOTOR_TORQUE,
 E_LIMIT_EMOTOR_POWER, E_LIMIT_EMOTOR_SPEED, E_LIMIT_CIRCULATING, E_DRIVING, E_WHEEL_SPEED, E_MOTOR_HYDRAULIC_TORQUE,
 E_PUMP_HYDRAULIC_TORQUE, E_WHEEL_POWER, E_SUN_SPEED, E_RING_TORQUE, E_HYDRAULIC_POWER, E_HYDRAULIC_POWER_FRACTION,
 E_PLANETARY_LOSS) = range(X_WORK, X_WORK + len(EVAL_NAMES))
N_EVAL = len(EVAL_NAMES)
if len(EVAL_NAMES) > plant_kernels.WORK_SIZE:
    raise ImportError("power_split_kernel: the point needs more work slots than plant_kernels.WORK_SIZE")
# the row's point fields (plant_kernels.POINT_NAMES order) from the point (Plant._POINT_FIELDS)
_POINT_FROM = (E_PRESSURE, E_MOTOR_SPEED, E_MOTOR_FLOW, E_MOTOR_VOLUMETRIC, E_MOTOR_MECHANICAL, E_PUMP_SPEED,
               E_PUMP_FLOW, E_PUMP_VOLUMETRIC, E_PUMP_MECHANICAL, E_EMOTOR_SPEED, E_EMOTOR_TORQUE,
               E_EMOTOR_EFFICIENCY, E_ELECTRIC_POWER, E_EMOTOR_MECHANICAL_POWER, E_HST_EFFICIENCY,
               E_TOTAL_EFFICIENCY, E_PUMP_SHAFT_TORQUE, E_MOTOR_SHAFT_TORQUE)
P_ELECTRIC_POWER = X_POINT + plant_kernels.POINT_NAMES.index("electric_power")
SOURCE_KEY = sources_key(sys.modules[__name__], plant_kernels, step_kernel, wilson, signals, _max)


@njit(cache=True)
def source_key():
    """SOURCE_KEY as compiled."""
    return SOURCE_KEY


def constants(plant) -> dict:
    """The constants of a PowerSplitPlant by CONSTANT_NAMES (its parameters, its split, its dt)."""
    return split_constants(plant.params, plant.split, plant.dt, plant._mechanical_ratio)


def split_constants(params, ps, dt: float, mechanical_ratio: float) -> dict:
    """The constants by CONSTANT_NAMES of BusParameters `params`, PowerSplitParameters `ps`, the step
    `dt` and the e-motor/wheel speed ratio at the mechanical point (power_split.mechanical_ratio)."""
    a, b = unit_model(params.pump), unit_model(params.motor)
    e, v, gear = params.emotor, params.vehicle, params.transmission
    k, eta0 = ps.ring_to_sun_teeth_ratio, ps.basic_efficiency
    eta = v.differential_efficiency * ps.output_efficiency
    base = v.differential_ratio * ps.output_ratio
    values = frame_constants(params, dt, x_min_p=0.0)
    values.update(
        k=k, eta0=eta0, output_ratio=ps.output_ratio, output_efficiency=ps.output_efficiency,
        sun_ratio=ps.sun_gear_ratio, sun_efficiency=ps.sun_gear_efficiency, lockup_below=ps.lockup_below_fraction,
        min_regeneration_speed=ps.min_regeneration_speed, mechanical_point=ps.mechanical_point,
        mechanical_ratio=mechanical_ratio,
        drive_factor=(1.0 + 1.0 / (k * eta0)) / (eta * base), brake_factor=(1.0 + eta0 / k) * eta / base,
        d_a=params.pump.displacement, g_a=a.leakage_conductance, cw_a=a.viscous_per_speed, cp_a=a.friction_per_pressure,
        tc_a=a.constant, a_max_speed=params.pump.max_speed, d_b=params.motor.displacement, g_b=b.leakage_conductance,
        cw_b=b.viscous_per_speed, cp_b=b.friction_per_pressure, tc_b=b.constant, b_max_speed=params.motor.max_speed,
        motor_max_speed=params.motor.max_speed, gear_ratio=gear.gear_ratio, gear_efficiency=gear.gear_efficiency,
        differential_ratio=v.differential_ratio, differential_efficiency=v.differential_efficiency,
        motor_torque_limit=params.motor_torque_limit, charge_torque=params.charge.pump_torque,
        em_max_power=e.max_power, em_max_torque=e.max_torque, em_envelope_speed=e.max_speed * (1 + 1e-9),
        em_max_speed=e.max_speed, em_inertia=e.inertia, k_cu=e.copper_loss_coefficient, k_fe=e.iron_loss_coefficient,
        k_w=e.windage_loss_coefficient, p_0=e.constant_loss, whole_cycle=1.0 if params.losses.whole_cycle else 0.0,
        rate_step=gear.displacement_rate_limit * dt)
    return values


@njit(cache=True)
def _np_maximum(a, b):
    """np.maximum(a, b) of two floats: a if a >= b or a is NaN, else b."""
    return a if (a >= b or a != a) else b


@njit(cache=True)
def _electric_power(c, torque, speed):
    """emotor.electric_power (numpy's grouping): T w + k_cu T^2 + k_fe |w|^1.5 + k_w |w|^3 + P_0."""
    w = abs(speed)
    return torque * speed + (c[C_K_CU] * (torque * torque) + c[C_K_FE] * w ** 1.5 + c[C_K_W] * w ** 3.0 + c[C_P_0])


@njit(cache=True)
def lockup_point(c, ev, t, speed, em_acc):
    """The locked-up train (sun braked, unit A declutched) at tractive torque `t` (N*m), vehicle `speed`
    (m/s) and e-motor acceleration (rad/s^2), into the work slots `ev` (EVAL_NAMES): the plant's step
    and power_split.evaluate_lockup / evaluate_lockup_point."""
    k, eta0 = c[C_K], c[C_ETA0]
    w_w = speed / c[F_WHEEL_RADIUS]
    w_r = w_w * c[C_N_DIF] * c[C_OUT_RATIO]
    w_c = w_r / c[C_MECHANICAL_POINT]
    forward = t >= 0.0
    eta = c[C_ETA_DIF] * c[C_OUT_EFF]
    t_ring = (t / eta if forward else t * eta) / (c[C_N_DIF] * c[C_OUT_RATIO])
    t_r = -t_ring
    t_s = t_r / (k * (eta0 if (t_r / k) * (0.0 - w_c) >= 0.0 else 1.0 / eta0))
    t_c = -(t_s + t_r)
    driving, active = t > 0.0, t != 0.0
    t_em = t_c + c[C_EM_INERTIA] * em_acc
    a_w = abs(w_c)
    p_loss = c[C_K_CU] * t_em * t_em + c[C_K_FE] * a_w ** 1.5 + c[C_K_W] * a_w ** 3.0 + c[C_P_0]
    p_mech = t_em * w_c
    electric = p_mech + p_loss
    p_elec = electric if active else 0.0
    if p_mech > 0:
        eta_em = _min(_max(p_mech / electric, 0.0), 1.0) if electric > 0 else 0.0
    elif p_mech < 0:
        eta_em = _min(_max(electric / p_mech, 0.0), 1.0)
    else:
        eta_em = 0.0
    wheel_power = t * w_w if driving else 0.0
    ring_power = -t_r * w_r
    planetary_loss = t_r * w_r + t_c * w_c
    output_loss = abs(ring_power) * ((1.0 - c[C_OUT_EFF]) if forward else (1.0 / c[C_OUT_EFF] - 1.0))
    differential_loss = abs(t * w_w) * ((1.0 / c[C_ETA_DIF] - 1.0) if forward else (1.0 - c[C_ETA_DIF]))
    for j in range(X_WORK, X_WORK + len(EVAL_NAMES)):
        ev[j] = 0.0
    ev[E_LOCKUP] = 1.0
    ev[E_EMOTOR_SPEED], ev[E_EMOTOR_TORQUE], ev[E_EMOTOR_EFFICIENCY] = w_c, t_em, eta_em
    ev[E_ELECTRIC_POWER], ev[E_EMOTOR_MECHANICAL_POWER] = p_elec, p_mech
    ev[E_HST_EFFICIENCY] = math.nan
    ev[E_TOTAL_EFFICIENCY] = wheel_power / p_elec if driving and p_elec > 0 else math.nan
    ev[E_GEAR_LOSS], ev[E_DIFFERENTIAL_LOSS] = planetary_loss + output_loss, differential_loss
    w_s = 0.0 * w_c
    hydraulic = t_s * w_s
    ev[E_DRIVING], ev[E_WHEEL_SPEED], ev[E_WHEEL_POWER] = 1.0 if driving else 0.0, w_w, wheel_power
    ev[E_SUN_SPEED], ev[E_RING_TORQUE], ev[E_HYDRAULIC_POWER] = w_s, -t_r, hydraulic
    ev[E_HYDRAULIC_POWER_FRACTION] = hydraulic / ring_power if ring_power != 0.0 else 0.0
    ev[E_PLANETARY_LOSS] = hydraulic + planetary_loss
    tol = LIMIT_TOLERANCE
    ev[E_LIMIT_EMOTOR_TORQUE] = 1.0 if driving and abs(t_em) > c[C_EM_MAX_TORQUE] * tol else 0.0
    ev[E_LIMIT_EMOTOR_POWER] = 1.0 if driving and abs(p_mech) > c[C_EM_MAX_POWER] * tol else 0.0
    ev[E_LIMIT_EMOTOR_SPEED] = 1.0 if driving and a_w > c[C_EM_MAX_SPEED] * tol else 0.0


@njit(cache=True)
def _planetary(c, ring_torque, sun_speed, carrier_speed):
    """(T_S, T_R, T_C) applied to the set for the ring delivering `ring_torque` (N*m), Mueller's method."""
    k, eta0 = c[C_K], c[C_ETA0]
    t_r = -ring_torque
    sun_drives = (t_r / k) * (sun_speed - carrier_speed) >= 0.0
    t_s = t_r / (k * (eta0 if sun_drives else 1.0 / eta0))
    return t_s, t_r, -(t_s + t_r)


@njit(cache=True)
def split_point(c, ev, t, speed, x_b, x_a, em_acc):
    """The power-splitting mode at tractive torque `t`, unit B's and unit A's fractions (the module
    docstring's exact flow balance, eq. 5.4-5.7, 5.1), into the work slots `ev` (EVAL_NAMES): the
    plant's step and power_split.evaluate_split."""
    k, eta0, g = c[C_K], c[C_ETA0], c[C_SUN_RATIO]
    gear = c[C_GEAR]
    driving = t > 0.0
    w_w = speed / c[F_WHEEL_RADIUS]
    w_r = w_w * c[C_N_DIF] * c[C_OUT_RATIO]
    tt = t if driving else 0.0   # the ring torque of a driving torque only
    eta = c[C_ETA_DIF] * c[C_OUT_EFF]
    t_ring = (tt / eta if tt >= 0.0 else tt * eta) / (c[C_N_DIF] * c[C_OUT_RATIO])
    t_s = -t_ring / (k * eta0)
    b_torque = abs(t_s) / (g * c[C_SUN_EFF])
    kv = c[C_CW_B]
    eff_d = x_b * c[C_D_B] - c[C_CP_B]
    lam = c[C_G_A] + c[C_G_B]
    safe = eff_d if eff_d > 0.0 else 1.0
    p0 = (b_torque + c[C_TC_B]) / safe
    alpha = x_b * c[C_D_B] + lam * kv / safe
    w_c = (alpha * g * k * w_r + lam * p0) / (x_a * c[C_D_A] / gear + alpha * g * (1.0 + k))
    w_b_signed = g * (k * w_r - (1.0 + k) * w_c)
    circulating = driving and not (w_b_signed >= 0.0)
    w_b = _np_maximum(w_b_signed, 0.0)
    pressure = motor_pressure_for_torque(c[C_D_B], c[C_CW_B], c[C_CP_B], c[C_TC_B], b_torque, x_b, w_b) \
        if driving else 0.0
    finite_p = _np_maximum(pressure, 0.0) if math.isfinite(pressure) else c[F_MAX_PRESSURE]
    q_b = w_b * x_b * c[C_D_B] + leakage_flow(c[C_G_B], finite_p)
    w_a = (q_b + leakage_flow(c[C_G_A], finite_p)) / (x_a * c[C_D_A]) if driving else 0.0
    if driving:
        w_c = w_a * gear
    w_s = -w_b / g
    a_hydraulic = x_a * c[C_D_A] * finite_p + torque_loss(c[C_CW_A], c[C_CP_A], c[C_TC_A], finite_p, w_a) \
        if driving else 0.0
    charge = c[C_CHARGE_TORQUE] if driving else 0.0
    a_shaft = a_hydraulic + charge
    t_a_em = a_shaft / (gear * c[C_ETA_G])
    t_s, t_r, t_c = _planetary(c, t_ring, w_s, w_c)
    if driving:
        pump_loss = torque_loss(c[C_CW_A], c[C_CP_A], c[C_TC_A], finite_p, w_a) * w_a \
            + finite_p * leakage_flow(c[C_G_A], finite_p)
        motor_loss = torque_loss(c[C_CW_B], c[C_CP_B], c[C_TC_B], finite_p, w_b) * w_b \
            + finite_p * leakage_flow(c[C_G_B], finite_p)
    else:
        pump_loss = motor_loss = 0.0
    unit_gear_loss = a_shaft * w_a * (1.0 / c[C_ETA_G] - 1.0) + b_torque * w_b * (1.0 - c[C_SUN_EFF])
    tol = LIMIT_TOLERANCE
    motor_volumetric, motor_mechanical = efficiencies(c[C_D_B], c[C_G_B], c[C_CW_B], c[C_CP_B], c[C_TC_B], finite_p,
                                                      x_b, w_b, False)
    pump_volumetric, pump_mechanical = efficiencies(c[C_D_A], c[C_G_A], c[C_CW_A], c[C_CP_A], c[C_TC_A], finite_p,
                                                    x_a, w_a, True)
    # power_split._point (active = driving, lockup False)
    t_em = (t_c + t_a_em if driving else 0.0) + c[C_EM_INERTIA] * em_acc
    p_elec = _electric_power(c, t_em, w_c) if driving else 0.0
    p_mech = t_em * w_c
    wheel_power = t * w_w if driving else 0.0
    ring_power = -t_r * w_r
    planetary_loss = t_s * w_s + t_r * w_r + t_c * w_c
    forward = t >= 0.0
    output_loss = abs(ring_power) * ((1.0 - c[C_OUT_EFF]) if forward else (1.0 / c[C_OUT_EFF] - 1.0))
    differential_loss = abs(t * w_w) * ((1.0 / c[C_ETA_DIF] - 1.0) if forward else (1.0 - c[C_ETA_DIF]))
    shaft_b = b_torque if driving else 0.0
    ev[E_LOCKUP] = 0.0
    ev[E_PRESSURE], ev[E_MOTOR_SPEED], ev[E_MOTOR_SHAFT_TORQUE] = pressure, w_b, shaft_b
    ev[E_MOTOR_FLOW] = ev[E_PUMP_FLOW] = q_b if driving else 0.0
    ev[E_MOTOR_VOLUMETRIC], ev[E_MOTOR_MECHANICAL] = motor_volumetric, motor_mechanical
    ev[E_PUMP_SPEED], ev[E_PUMP_SHAFT_TORQUE] = w_a, a_shaft
    ev[E_PUMP_VOLUMETRIC], ev[E_PUMP_MECHANICAL] = pump_volumetric, pump_mechanical
    ev[E_EMOTOR_SPEED], ev[E_EMOTOR_TORQUE] = w_c, t_em
    ev[E_EMOTOR_EFFICIENCY] = scalar_efficiency(p_mech, _electric_power(c, t_em, w_c))
    ev[E_ELECTRIC_POWER], ev[E_EMOTOR_MECHANICAL_POWER] = p_elec, p_mech
    ev[E_HST_EFFICIENCY] = shaft_b * w_b / (a_shaft * w_a) if driving and a_shaft * w_a > 0 else math.nan
    ev[E_TOTAL_EFFICIENCY] = wheel_power / p_elec if driving and p_elec > 0 else math.nan
    ev[E_GEAR_LOSS] = planetary_loss + output_loss + unit_gear_loss
    ev[E_PUMP_LOSS], ev[E_MOTOR_LOSS], ev[E_CHARGE_PUMP] = pump_loss, motor_loss, charge * w_a
    ev[E_DIFFERENTIAL_LOSS] = differential_loss
    ev[E_DRIVING], ev[E_WHEEL_SPEED], ev[E_WHEEL_POWER] = 1.0 if driving else 0.0, w_w, wheel_power
    ev[E_MOTOR_HYDRAULIC_TORQUE], ev[E_PUMP_HYDRAULIC_TORQUE] = shaft_b, a_hydraulic
    ev[E_SUN_SPEED], ev[E_RING_TORQUE], ev[E_HYDRAULIC_POWER] = w_s, -t_r, t_s * w_s
    ev[E_HYDRAULIC_POWER_FRACTION] = t_s * w_s / ring_power if ring_power != 0.0 else 0.0
    ev[E_PLANETARY_LOSS] = planetary_loss
    ev[E_LIMIT_PRESSURE_RELIEF] = 1.0 if driving and not pressure <= c[F_MAX_PRESSURE] * tol else 0.0
    ev[E_LIMIT_MOTOR_SPEED] = 1.0 if driving and w_b > c[C_B_MAX_SPEED] * tol else 0.0
    ev[E_LIMIT_PUMP_SPEED] = 1.0 if driving and w_a > c[C_A_MAX_SPEED] * tol else 0.0
    ev[E_LIMIT_MOTOR_TORQUE] = 1.0 if driving and b_torque > c[C_MOTOR_TORQUE_LIMIT] * tol else 0.0
    ev[E_LIMIT_CIRCULATING] = 1.0 if circulating else 0.0
    ev[E_LIMIT_EMOTOR_SPEED] = 1.0 if driving and abs(w_c) > c[C_EM_MAX_SPEED] * tol else 0.0
    ev[E_LIMIT_EMOTOR_TORQUE] = 1.0 if driving and abs(t_em) > c[C_EM_MAX_TORQUE] * tol else 0.0
    ev[E_LIMIT_EMOTOR_POWER] = 1.0 if driving and abs(p_mech) > c[C_EM_MAX_POWER] * tol else 0.0


@njit(cache=True)
def evaluate_points(c, locked, torque, speed, x_b, x_a, em_acc, out):
    """`lockup_point` (`locked`) or `split_point` at every k of the 1-D inputs: out[j, k] the j-th of
    EVAL_NAMES (power_split.evaluate_split / evaluate_lockup over arrays)."""
    ev = np.zeros(X_WORK + N_EVAL)
    for k in range(torque.size):
        if locked:
            lockup_point(c, ev, torque[k], speed[k], em_acc[k])
        else:
            split_point(c, ev, torque[k], speed[k], x_b[k], x_a[k], em_acc[k])
        for j in range(N_EVAL):
            out[j, k] = ev[X_WORK + j]


@njit(cache=True)
def _evaluate(c, ev, locked, t, speed, x_b, x_a, em_acc):
    """The split or, `locked`, the locked-up point at tractive torque `t`."""
    if locked:
        lockup_point(c, ev, t, speed, em_acc)
    else:
        split_point(c, ev, t, speed, x_b, x_a, em_acc)


@njit(cache=True)
def _excess(c, ev, locked, t, speed, x_b, x_a, em_acc):
    """PowerSplitPlant._largest's excess: the largest margin beyond the e-motor's envelope and, split,
    the pressure limit and unit B's rating (> 0: beyond)."""
    _evaluate(c, ev, locked, t, speed, x_b, x_a, em_acc)
    envelope = emotor_max_torque(c[C_EM_MAX_POWER], c[C_EM_MAX_TORQUE], c[C_EM_ENVELOPE_SPEED], ev[E_EMOTOR_SPEED])
    margin = abs(ev[E_EMOTOR_TORQUE]) / _max(envelope, 1e-9) - 1.0
    if ev[E_LOCKUP] == 0.0:
        margin = _max(margin, ev[E_PRESSURE] / c[F_MAX_PRESSURE] - 1.0)
        margin = _max(margin, ev[E_MOTOR_SHAFT_TORQUE] / c[C_MOTOR_TORQUE_LIMIT] - 1.0)
    return margin


@njit(cache=True)
def _largest(c, scratch, locked, demand, speed, x_b, x_a, em_acc):
    """PowerSplitPlant._largest: the largest tractive torque <= demand within the torque limits, its
    point left in the work slots, the limits that bound it flagged."""
    _evaluate(c, scratch, locked, demand, speed, x_b, x_a, em_acc)
    relief, rating = scratch[E_LIMIT_PRESSURE_RELIEF] != 0.0, scratch[E_LIMIT_MOTOR_TORQUE] != 0.0
    em_torque, em_power = scratch[E_LIMIT_EMOTOR_TORQUE] != 0.0, scratch[E_LIMIT_EMOTOR_POWER] != 0.0
    if not (relief or rating or em_torque or em_power):
        return demand
    if relief:
        scratch[X_LIMIT_PRESSURE_RELIEF] = 1.0
    if rating:
        scratch[X_LIMIT_MOTOR_TORQUE] = 1.0
    if em_torque:
        scratch[X_LIMIT_EMOTOR_TORQUE] = 1.0
    if em_power:
        scratch[X_LIMIT_EMOTOR_POWER] = 1.0
    if _excess(c, scratch, locked, 1e-9, speed, x_b, x_a, em_acc) >= 0.0:
        _evaluate(c, scratch, locked, 0.0, speed, x_b, x_a, em_acc)
        return 0.0
    # scipy.optimize.brentq(excess, 1e-9, demand, xtol=1e-6)
    xpre, xcur = 1e-9, demand
    fpre = _excess(c, scratch, locked, xpre, speed, x_b, x_a, em_acc)
    fcur = _excess(c, scratch, locked, xcur, speed, x_b, x_a, em_acc)
    if fpre == 0.0:
        xcur = xpre
    elif fcur != 0.0:
        xblk = fblk = spre = scur = 0.0
        for _ in range(BRENT_ITERATIONS):
            done, xpre, xcur, xblk, fpre, fcur, fblk, spre, scur = brent_step(xpre, xcur, xblk, fpre, fcur, fblk,
                                                                              spre, scur, 1e-6)
            if done:
                break
            fcur = _excess(c, scratch, locked, xcur, speed, x_b, x_a, em_acc)
    _evaluate(c, scratch, locked, xcur, speed, x_b, x_a, em_acc)
    return xcur


@njit(cache=True)
def max_tractive_torque(c, speed, braking):
    """power_split.lockup_tractive_capacity: the e-motor's envelope through the locked-up train
    (N*m at the wheels, >= 0), driving or `braking`."""
    w_c = speed / c[F_WHEEL_RADIUS] * c[C_MECHANICAL_RATIO]
    envelope = emotor_max_torque(c[C_EM_MAX_POWER], c[C_EM_MAX_TORQUE], c[C_EM_ENVELOPE_SPEED], w_c)
    factor = c[C_BRAKE_FACTOR] if braking else c[C_DRIVE_FACTOR]
    return envelope / factor if math.isfinite(envelope) else 0.0


@njit(cache=True)
def _rate_limited(c, current, target):
    """Plant._rate_limited: the actuator's slew within the step."""
    step = c[C_RATE_STEP]
    return current + _min(_max(target - current, -step), step)


@njit(cache=True)
def ps_step_kernel(c, n, sensor_table, battery_table, noise, state, row, scratch,
                   accelerator, brake, x_m_cmd, x_p_cmd, valve_mode, enabled, road_grade):
    """One PowerSplitPlant.step (the module docstring; plant_kernels for the arguments: `n`,
    `sensor_table`, `noise` and `enabled` unused). `state` advanced in place, the step's row into `row`."""
    acc, brk, x_m_cmd, x_p_cmd, grade, requested = commands(c, state, accelerator, brake, x_m_cmd, x_p_cmd,
                                                            valve_mode, road_grade)
    clear(scratch)
    r_w = c[F_WHEEL_RADIUS]
    speed = state[S_SPEED]
    demand = acc * max_tractive_torque(c, speed, False) * c[F_PEDAL_SCALE]
    if speed / r_w * c[C_N_DIF] > c[C_MOTOR_MAX_SPEED]:
        demand = 0.0   # governor (Plant._overspeed: the HST motor's speed at the bus's speed)
    brake_command = brk * c[F_MAX_BRAKING_FORCE]
    # -- PowerSplitPlant._powertrain
    w_w = speed / r_w
    x_b = _rate_limited(c, state[S_X_M], x_m_cmd)
    x_a = _rate_limited(c, state[S_X_P], x_p_cmd)
    em_acc = state[S_ACCELERATION] / r_w * state[S_RATIO]
    mode = 0
    torque = 0.0
    if demand > 0.0:
        locked = True
        if x_a >= c[C_LOCKUP_BELOW]:
            split_point(c, scratch, demand, speed, x_b, x_a, em_acc)
            motor_speed, pump_speed = scratch[E_LIMIT_MOTOR_SPEED] != 0.0, scratch[E_LIMIT_PUMP_SPEED] != 0.0
            emotor_speed = scratch[E_LIMIT_EMOTOR_SPEED] != 0.0
            if motor_speed or pump_speed or emotor_speed or scratch[E_LIMIT_CIRCULATING] != 0.0:
                if motor_speed:   # the overspeed control locks the train up for the step
                    scratch[X_LIMIT_MOTOR_SPEED] = 1.0
                if pump_speed:
                    scratch[X_LIMIT_PUMP_SPEED] = 1.0
                if emotor_speed:
                    scratch[X_LIMIT_EMOTOR_SPEED] = 1.0
            else:
                locked = False
                torque = _largest(c, scratch, False, demand, speed, x_b, x_a, em_acc)
        if locked:
            torque = _largest(c, scratch, True, demand, speed, x_b, x_a, em_acc)
        w_em, t_em = scratch[E_EMOTOR_SPEED], scratch[E_EMOTOR_TORQUE]
        electric = scratch[E_ELECTRIC_POWER]
        scratch[X_POWER_EMOTOR_LOSS] = electric - t_em * w_em
        scratch[X_POWER_ROTOR_INERTIA] = c[C_EM_INERTIA] * em_acc * w_em
        scratch[X_POWER_GEAR_LOSS], scratch[X_POWER_PUMP_LOSS] = scratch[E_GEAR_LOSS], scratch[E_PUMP_LOSS]
        scratch[X_POWER_MOTOR_LOSS], scratch[X_POWER_CHARGE_PUMP] = scratch[E_MOTOR_LOSS], scratch[E_CHARGE_PUMP]
        scratch[X_POWER_DIFFERENTIAL_LOSS] = scratch[E_DIFFERENTIAL_LOSS]
    elif requested == 1 and brake_command > 0.0 and speed >= c[C_MIN_REGENERATION_SPEED]:
        braking = _min(brake_command * r_w, max_tractive_torque(c, speed, True))
        lockup_point(c, scratch, -braking, speed, 0.0)
        torque = -braking
        brake_command = _max(brake_command - braking / r_w, 0.0)
        electric = scratch[E_ELECTRIC_POWER]
        scratch[X_POWER_EMOTOR_LOSS] = electric - scratch[E_EMOTOR_TORQUE] * scratch[E_EMOTOR_SPEED]
        scratch[X_POWER_GEAR_LOSS], scratch[X_POWER_PUMP_LOSS] = scratch[E_GEAR_LOSS], scratch[E_PUMP_LOSS]
        scratch[X_POWER_MOTOR_LOSS], scratch[X_POWER_CHARGE_PUMP] = scratch[E_MOTOR_LOSS], scratch[E_CHARGE_PUMP]
        scratch[X_POWER_DIFFERENTIAL_LOSS] = scratch[E_DIFFERENTIAL_LOSS]
        mode = 1
    else:   # coasting or standing: locked up, the energised e-motor turns with the wheels (idle.emotor_spinning)
        lockup_point(c, scratch, 0.0, speed, 0.0)
        w = abs(scratch[E_EMOTOR_SPEED])
        if c[C_WHOLE_CYCLE] == 0.0 or not w > 0.0:
            electric = 0.0
        else:
            electric = c[C_K_CU] * (0.0 * 0.0) + c[C_K_FE] * w ** 1.5 + c[C_K_W] * w ** 3.0 + c[C_P_0]
        scratch[X_POWER_EMOTOR_LOSS] = electric
        scratch[X_IDLE_POWER] += electric
    scratch[X_POWER_ELECTRIC] = electric
    if w_w > 0.0:
        state[S_RATIO] = scratch[E_EMOTOR_SPEED] / w_w
    state[S_X_M], state[S_X_P] = x_b, x_a
    state[S_MODE] = mode
    state[S_PRESSURE] = scratch[E_PRESSURE]
    for k in range(len(_POINT_FROM)):
        scratch[X_POINT + k] = scratch[_POINT_FROM[k]]
    if not demand > 0.0:
        scratch[P_ELECTRIC_POWER] = electric
    finish(c, battery_table, state, row, scratch, torque, brake_command, demand, grade, acc, brk, mode)


@njit(cache=True)
def ps_replay_kernel(c, n, sensor_table, battery_table, noise, state, commands_, rows, scratch):
    """`ps_step_kernel` over the rows of `commands_` (step_kernel.COMMAND_NAMES), step k's row into rows[k]."""
    for k in range(commands_.shape[0]):
        cmd = commands_[k]
        ps_step_kernel(c, n, sensor_table, battery_table, noise, state, rows[k], scratch, cmd[0], cmd[1], cmd[2],
                       cmd[3], int(cmd[4]), cmd[5] != 0.0, cmd[6])


__all__ = ["CONSTANT_NAMES", "SOURCE_KEY", "constants", "lockup_point", "max_tractive_torque", "ps_replay_kernel",
           "ps_step_kernel", "source_key", "split_point"]

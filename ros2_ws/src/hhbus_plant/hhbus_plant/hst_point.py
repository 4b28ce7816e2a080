"""The quasi-static HST's operating point, once (thesis section 5.3, eq. 5.1-5.7, 5.12-5.20; issue 25).

`evaluate_point` is the point the quasi-static plant's step (`quasi_static_kernel`) solves, and over
arrays (`evaluate_points`) the one `hst.evaluate_hst` gives the maps and the backward solver. Its
constants are the quasi-static plant's (`CONSTANT_NAMES`, `constants`). The module is small on
purpose: the maps' provenance (`maps.CODE_MODULES`) hashes it, so an edit of the plant's step
elsewhere leaves the maps current.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from hhbus_common.kernels import _max
from hhbus_plant import accumulator as ac
from hhbus_plant import idle, plant_kernels
from hhbus_plant.components.wilson import efficiencies, leakage_flow, motor_pressure_for_torque, torque_loss
from hhbus_plant.hydraulic_units import unit_model
from hhbus_plant.plant_kernels import FRAME_CONSTANTS, X_WORK, frame_constants, scalar_efficiency

CONSTANT_NAMES = FRAME_CONSTANTS + (
    "d_m", "g_m", "cw_m", "cp_m", "tc_m", "motor_max_speed", "motor_inertia",      # the motor (Wilson)
    "d_p", "g_p", "cw_p", "cp_p", "tc_p", "pump_max_speed", "pump_inertia",        # the pump
    "gear_ratio", "gear_efficiency", "differential_ratio", "differential_efficiency", "motor_torque_limit",
    "em_max_power", "em_max_torque", "em_envelope_speed", "em_max_speed", "em_base_speed", "em_inertia",
    "k_cu", "k_fe", "k_w", "p_0", "charge_pressure", "charge_torque", "whole_cycle",
    "pump_speed_limit", "pump_speed_bound", "cap_leakage", "rate_step",           # Plant.__init__'s, per step
    "min_regeneration_speed", "accumulator_max_pressure", "valve_coefficient", "full_volume_adiabatic",
    "rotor_inertia",                                                              # idle.rotor_inertia
)
(C_D_M, C_G_M, C_CW_M, C_CP_M, C_TC_M, C_MOTOR_MAX_SPEED, C_MOTOR_INERTIA,
 C_D_P, C_G_P, C_CW_P, C_CP_P, C_TC_P, C_PUMP_MAX_SPEED, C_PUMP_INERTIA,
 C_GEAR, C_ETA_G, C_N_DIF, C_ETA_DIF, C_MOTOR_TORQUE_LIMIT,
 C_EM_MAX_POWER, C_EM_MAX_TORQUE, C_EM_ENVELOPE_SPEED, C_EM_MAX_SPEED, C_EM_BASE_SPEED, C_EM_INERTIA,
 C_K_CU, C_K_FE, C_K_W, C_P_0, C_CHARGE_PRESSURE, C_CHARGE_TORQUE, C_WHOLE_CYCLE,
 C_PUMP_SPEED_LIMIT, C_PUMP_SPEED_BOUND, C_CAP_LEAKAGE, C_RATE_STEP,
 C_MIN_REGENERATION_SPEED, C_ACC_MAX_PRESSURE, C_K_VALVE, C_V_FULL_ADIABATIC,
 C_ROTOR_INERTIA) = range(len(FRAME_CONSTANTS), len(CONSTANT_NAMES))
(F_DT, F_X_MIN_M, F_MAX_BRAKING_FORCE, F_WHEEL_RADIUS, F_MAX_PRESSURE, F_HEAT_TRANSFER, F_GAS_VOLUME_FULL,
 F_PRECHARGE_PRESSURE, F_POLYTROPIC_EXPONENT, F_PEDAL_SCALE) = (FRAME_CONSTANTS.index(n) for n in (
    "dt", "x_min_m", "max_braking_force", "wheel_radius", "max_pressure", "heat_transfer", "gas_volume_full",
    "precharge_pressure", "polytropic_exponent", "pedal_scale"))
LIMIT_TOLERANCE = 1.0 + 1e-9   # hst.LIMIT_TOLERANCE
# the operating point of `evaluate_point` in the scratch's work slots
EVAL_NAMES = ("driving", "pressure", "motor_speed", "motor_shaft_torque", "motor_flow", "motor_volumetric",
              "motor_mechanical", "pump_speed", "pump_hydraulic_torque", "pump_shaft_torque", "pump_volumetric",
              "pump_mechanical", "emotor_speed", "emotor_torque", "emotor_efficiency", "electric_power",
              "emotor_mechanical_power", "hst_efficiency", "total_efficiency", "limit_pressure_relief",
              "limit_motor_torque", "wheel_speed", "motor_hydraulic_torque", "wheel_power", "limit_motor_speed",
              "limit_pump_speed", "limit_emotor_torque", "limit_emotor_power", "limit_emotor_speed")
(E_DRIVING, E_PRESSURE, E_MOTOR_SPEED, E_MOTOR_SHAFT_TORQUE, E_MOTOR_FLOW, E_MOTOR_VOLUMETRIC, E_MOTOR_MECHANICAL,
 E_PUMP_SPEED, E_PUMP_HYDRAULIC_TORQUE, E_PUMP_SHAFT_TORQUE, E_PUMP_VOLUMETRIC, E_PUMP_MECHANICAL, E_EMOTOR_SPEED,
 E_EMOTOR_TORQUE, E_EMOTOR_EFFICIENCY, E_ELECTRIC_POWER, E_EMOTOR_MECHANICAL_POWER, E_HST_EFFICIENCY,
 E_TOTAL_EFFICIENCY, E_LIMIT_PRESSURE_RELIEF, E_LIMIT_MOTOR_TORQUE, E_WHEEL_SPEED, E_MOTOR_HYDRAULIC_TORQUE,
 E_WHEEL_POWER, E_LIMIT_MOTOR_SPEED, E_LIMIT_PUMP_SPEED, E_LIMIT_EMOTOR_TORQUE, E_LIMIT_EMOTOR_POWER,
 E_LIMIT_EMOTOR_SPEED) = range(X_WORK, X_WORK + len(EVAL_NAMES))
N_EVAL = len(EVAL_NAMES)
if N_EVAL > plant_kernels.WORK_SIZE:
    raise ImportError("hst_point: EVAL_NAMES exceed plant_kernels.WORK_SIZE")

def constants(params, dt: float) -> dict:
    """The constants of a quasi-static `Plant` by CONSTANT_NAMES: its parameters (BusParameters), its
    step `dt` (s), the speed cap's constants (the pump's speed limit, the leakage at the pressure limit)."""
    m, p = unit_model(params.motor), unit_model(params.pump)
    pump_speed_limit = min(params.pump.max_speed, params.emotor.max_speed / params.transmission.gear_ratio)
    pump_speed_bound = params.pump.max_speed <= params.emotor.max_speed / params.transmission.gear_ratio
    cap_leakage = leakage_flow(m.leakage_conductance, params.max_pressure) + leakage_flow(p.leakage_conductance,
                                                                                          params.max_pressure)
    e, v, gear, a = params.emotor, params.vehicle, params.transmission, params.accumulator
    values = frame_constants(params, dt)
    values.update(
        d_m=params.motor.displacement, g_m=m.leakage_conductance, cw_m=m.viscous_per_speed,
        cp_m=m.friction_per_pressure, tc_m=m.constant, motor_max_speed=params.motor.max_speed,
        motor_inertia=params.motor.inertia, d_p=params.pump.displacement, g_p=p.leakage_conductance,
        cw_p=p.viscous_per_speed, cp_p=p.friction_per_pressure, tc_p=p.constant, pump_max_speed=params.pump.max_speed,
        pump_inertia=params.pump.inertia, gear_ratio=gear.gear_ratio, gear_efficiency=gear.gear_efficiency,
        differential_ratio=v.differential_ratio, differential_efficiency=v.differential_efficiency,
        motor_torque_limit=params.motor_torque_limit, em_max_power=e.max_power, em_max_torque=e.max_torque,
        em_envelope_speed=e.max_speed * (1 + 1e-9), em_max_speed=e.max_speed, em_base_speed=e.base_speed,
        em_inertia=e.inertia, k_cu=e.copper_loss_coefficient, k_fe=e.iron_loss_coefficient,
        k_w=e.windage_loss_coefficient, p_0=e.constant_loss, charge_pressure=params.charge.pressure,
        charge_torque=params.charge.pump_torque, whole_cycle=1.0 if params.losses.whole_cycle else 0.0,
        pump_speed_limit=pump_speed_limit, pump_speed_bound=1.0 if pump_speed_bound else 0.0,
        cap_leakage=cap_leakage, rate_step=gear.displacement_rate_limit * dt,
        min_regeneration_speed=a.min_regeneration_speed, accumulator_max_pressure=a.max_pressure,
        valve_coefficient=a.valve_loss_coefficient, full_volume_adiabatic=float(ac.gas_volume_at(a, a.max_pressure)),
        rotor_inertia=idle.rotor_inertia(params))
    return values


@njit(cache=True)
def evaluate_point(c, ev, t_t, speed, x_m, x_p, motor_acc, pump_acc):
    """The HST's quasi-static operating point (thesis section 5.3, eq. 5.1-5.7, 5.12-5.20, Wilson's losses
    of components.wilson) at tractive torque `t_t` (N*m, > 0 driving), vehicle `speed` (m/s),
    displacements and shaft accelerations (rad/s^2), into the work slots `ev` (EVAL_NAMES): the plant's
    step, and over arrays (`evaluate_points`) hst.evaluate_hst, the maps and the backward solver."""
    driving = t_t > 0.0
    w_w = speed / c[F_WHEEL_RADIUS]
    w_m = w_w * c[C_N_DIF]
    aw_m = abs(w_m)
    shaft_m = (t_t if driving else 0.0) / (c[C_N_DIF] * c[C_ETA_DIF])
    hydraulic_m = shaft_m + c[C_MOTOR_INERTIA] * motor_acc
    if driving:
        pressure = _max(motor_pressure_for_torque(c[C_D_M], c[C_CW_M], c[C_CP_M], c[C_TC_M], hydraulic_m, x_m, aw_m),
                        0.0)
    else:
        pressure = 0.0
    p = pressure if math.isfinite(pressure) else c[F_MAX_PRESSURE]
    q_m = w_m * x_m * c[C_D_M] + leakage_flow(c[C_G_M], p)
    vol_m, mech_m = efficiencies(c[C_D_M], c[C_G_M], c[C_CW_M], c[C_CP_M], c[C_TC_M], p, x_m, w_m, False)
    w_p = (q_m + leakage_flow(c[C_G_P], p)) / (x_p * c[C_D_P])
    loss_p = torque_loss(c[C_CW_P], c[C_CP_P], c[C_TC_P], p, w_p)
    hydraulic_p = x_p * c[C_D_P] * p + loss_p if driving else 0.0
    shaft_p = hydraulic_p + c[C_CHARGE_TORQUE] + c[C_PUMP_INERTIA] * pump_acc if driving else 0.0
    vol_p, mech_p = efficiencies(c[C_D_P], c[C_G_P], c[C_CW_P], c[C_CP_P], c[C_TC_P], p, x_p, w_p, True)
    gear = c[C_GEAR]
    w_em = gear * w_p
    t_em = (shaft_p / (gear * c[C_ETA_G]) + c[C_EM_INERTIA] * gear * pump_acc) if driving else 0.0
    p_mech = t_em * w_em
    aw_em = abs(w_em)
    em_loss = c[C_K_CU] * t_em * t_em + c[C_K_FE] * aw_em ** 1.5 + c[C_K_W] * aw_em ** 3.0 + c[C_P_0]
    electric_all = p_mech + em_loss
    p_elec = electric_all if driving else 0.0
    wheel_power = t_t * w_w if driving else 0.0
    ev[E_DRIVING] = 1.0 if driving else 0.0
    ev[E_PRESSURE], ev[E_MOTOR_SPEED], ev[E_MOTOR_SHAFT_TORQUE], ev[E_MOTOR_FLOW] = pressure, w_m, shaft_m, q_m
    ev[E_MOTOR_VOLUMETRIC], ev[E_MOTOR_MECHANICAL] = vol_m, mech_m
    ev[E_PUMP_SPEED], ev[E_PUMP_HYDRAULIC_TORQUE], ev[E_PUMP_SHAFT_TORQUE] = w_p, hydraulic_p, shaft_p
    ev[E_PUMP_VOLUMETRIC], ev[E_PUMP_MECHANICAL] = vol_p, mech_p
    ev[E_EMOTOR_SPEED], ev[E_EMOTOR_TORQUE] = w_em, t_em
    ev[E_EMOTOR_EFFICIENCY] = scalar_efficiency(p_mech, electric_all)
    ev[E_ELECTRIC_POWER], ev[E_EMOTOR_MECHANICAL_POWER] = p_elec, p_mech
    ev[E_HST_EFFICIENCY] = shaft_m * w_m / (shaft_p * w_p) if driving and shaft_p * w_p > 0 else math.nan
    ev[E_TOTAL_EFFICIENCY] = wheel_power / p_elec if driving and p_elec > 0 else math.nan
    ev[E_LIMIT_PRESSURE_RELIEF] = 1.0 if driving and not pressure <= c[F_MAX_PRESSURE] * LIMIT_TOLERANCE else 0.0
    ev[E_LIMIT_MOTOR_TORQUE] = 1.0 if driving and shaft_m > c[C_MOTOR_TORQUE_LIMIT] * LIMIT_TOLERANCE else 0.0
    ev[E_WHEEL_SPEED], ev[E_MOTOR_HYDRAULIC_TORQUE], ev[E_WHEEL_POWER] = w_w, hydraulic_m, wheel_power
    ev[E_LIMIT_MOTOR_SPEED] = 1.0 if aw_m > c[C_MOTOR_MAX_SPEED] * LIMIT_TOLERANCE else 0.0
    ev[E_LIMIT_PUMP_SPEED] = 1.0 if driving and abs(w_p) > c[C_PUMP_MAX_SPEED] * LIMIT_TOLERANCE else 0.0
    ev[E_LIMIT_EMOTOR_TORQUE] = 1.0 if driving and abs(t_em) > c[C_EM_MAX_TORQUE] * LIMIT_TOLERANCE else 0.0
    ev[E_LIMIT_EMOTOR_POWER] = 1.0 if driving and abs(p_mech) > c[C_EM_MAX_POWER] * LIMIT_TOLERANCE else 0.0
    ev[E_LIMIT_EMOTOR_SPEED] = 1.0 if driving and aw_em > c[C_EM_MAX_SPEED] * LIMIT_TOLERANCE else 0.0


@njit(cache=True)
def evaluate_points(c, torque, speed, x_m, x_p, motor_acc, pump_acc, out):
    """`evaluate_point` at every k of the 1-D inputs: out[j, k] the j-th of EVAL_NAMES."""
    ev = np.zeros(X_WORK + N_EVAL)
    for k in range(torque.size):
        evaluate_point(c, ev, torque[k], speed[k], x_m[k], x_p[k], motor_acc[k], pump_acc[k])
        for j in range(N_EVAL):
            out[j, k] = ev[X_WORK + j]

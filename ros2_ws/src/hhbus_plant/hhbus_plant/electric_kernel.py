"""The electric comparison bus's step compiled (thesis future work 5; issue 26 part 1b).

`electric_step_kernel` is the whole of `ElectricDrivePlant.step`: the frame of `plant_kernels`
(commands, road load, speed, energies, battery, row) around the e-motor on a fixed reduction
(reduction x differential, eq. 5.13-5.15 with the reduction's ratio): the pedal's demand scaled by
the e-motor's envelope through the reduction, the governor above the e-motor's speed limit, the
envelope (eq. 5.1: torque below base speed, power above; flagged), the rotor's inertia carried with
the previous step's acceleration, regenerative braking first (above the drive's
min_regeneration_speed, within the envelope), the friction brakes for the rest, the e-motor's loss
model (hhbus_plant.emotor), and its no-load losses while coasting (idle.emotor_spinning). The
valve and displacement commands are checked and counted like every plant's, then ignored.
"""
from __future__ import annotations

import math
import sys

from numba import njit

from hhbus_common import signals
from hhbus_common.kernels import _max, _min, sources_key
from hhbus_plant import plant_kernels
from hhbus_plant.components import step_kernel
from hhbus_plant.plant_kernels import (FRAME_CONSTANTS, X_IDLE_POWER,
                                       X_LIMIT_EMOTOR_POWER, X_LIMIT_EMOTOR_SPEED, X_LIMIT_EMOTOR_TORQUE,
                                       X_POINT_ELECTRIC_POWER, X_POINT_EMOTOR_EFFICIENCY,
                                       X_POINT_EMOTOR_MECHANICAL_POWER, X_POINT_EMOTOR_SPEED, X_POINT_EMOTOR_TORQUE,
                                       X_POINT_HST_EFFICIENCY, X_POINT_TOTAL_EFFICIENCY, X_POWER_DIFFERENTIAL_LOSS,
                                       X_POWER_ELECTRIC, X_POWER_EMOTOR_LOSS, X_POWER_ROTOR_INERTIA, S_ACCELERATION,
                                       S_SPEED, clear, commands, emotor_max_torque, emotor_power_loss, finish,
                                       frame_constants, scalar_efficiency)

CONSTANT_NAMES = FRAME_CONSTANTS + (
    "ratio", "efficiency", "min_regeneration_speed",    # the reduction x the differential
    "em_max_power", "em_max_torque", "em_envelope_speed", "em_max_speed", "em_base_speed", "em_inertia",
    "k_cu", "k_fe", "k_w", "p_0", "whole_cycle",
)
(C_RATIO, C_EFFICIENCY, C_MIN_REGENERATION_SPEED, C_EM_MAX_POWER, C_EM_MAX_TORQUE, C_EM_ENVELOPE_SPEED,
 C_EM_MAX_SPEED, C_EM_BASE_SPEED, C_EM_INERTIA, C_K_CU, C_K_FE, C_K_W, C_P_0,
 C_WHOLE_CYCLE) = range(len(FRAME_CONSTANTS), len(CONSTANT_NAMES))
F_WHEEL_RADIUS, F_MAX_BRAKING_FORCE, F_PEDAL_SCALE = (FRAME_CONSTANTS.index(n) for n in (
    "wheel_radius", "max_braking_force", "pedal_scale"))
# the sources this module's machine code embeds (hhbus_common.kernels.sources_key; the row's layout is signals')
SOURCE_KEY = sources_key(sys.modules[__name__], plant_kernels, step_kernel, signals, _max)


@njit(cache=True)
def source_key():
    """SOURCE_KEY as compiled."""
    return SOURCE_KEY


def constants(params, dt: float, drive) -> dict:
    """The constants of ElectricDrivePlant(params, dt, drive) by CONSTANT_NAMES (the class's own
    expressions: overall_ratio, overall_efficiency, the envelope's speed bound)."""
    e = params.emotor
    values = frame_constants(params, dt)
    values.update(ratio=drive.reduction_ratio * params.vehicle.differential_ratio,
                  efficiency=drive.reduction_efficiency * params.vehicle.differential_efficiency,
                  min_regeneration_speed=drive.min_regeneration_speed, em_max_power=e.max_power,
                  em_max_torque=e.max_torque, em_envelope_speed=e.max_speed * (1 + 1e-9), em_max_speed=e.max_speed,
                  em_base_speed=e.base_speed, em_inertia=e.inertia, k_cu=e.copper_loss_coefficient,
                  k_fe=e.iron_loss_coefficient, k_w=e.windage_loss_coefficient, p_0=e.constant_loss,
                  whole_cycle=1.0 if params.losses.whole_cycle else 0.0)
    return values


@njit(cache=True)
def max_tractive_torque(c, speed):
    """ElectricDrivePlant.max_tractive_torque: the envelope through the reduction (N*m at the wheels)."""
    w = speed / c[F_WHEEL_RADIUS] * c[C_RATIO]
    return emotor_max_torque(c[C_EM_MAX_POWER], c[C_EM_MAX_TORQUE], c[C_EM_ENVELOPE_SPEED], w) * c[C_RATIO] \
        * c[C_EFFICIENCY]


@njit(cache=True)
def electric_step_kernel(c, n, sensor_table, battery_table, noise, state, row, scratch,
                         accelerator, brake, x_m_cmd, x_p_cmd, valve_mode, enabled, road_grade):
    """One ElectricDrivePlant.step (the module docstring; plant_kernels for the arguments: `n`,
    `sensor_table`, `noise` and `enabled` unused). `state` advanced in place, the step's row into `row`."""
    acc, brk, x_m_cmd, x_p_cmd, grade, requested = commands(c, state, accelerator, brake, x_m_cmd, x_p_cmd,
                                                            valve_mode, road_grade)
    clear(scratch)
    speed = state[S_SPEED]
    r_w, ratio, eff = c[F_WHEEL_RADIUS], c[C_RATIO], c[C_EFFICIENCY]
    w_w = speed / r_w
    w_em = w_w * ratio
    overspeed = w_em > c[C_EM_MAX_SPEED]
    demand = acc * max_tractive_torque(c, speed) * c[F_PEDAL_SCALE]
    if overspeed:
        demand = 0.0   # governor
        scratch[X_LIMIT_EMOTOR_SPEED] = 1.0
    brake_command = brk * c[F_MAX_BRAKING_FORCE]
    em_acc = state[S_ACCELERATION] / r_w * ratio
    envelope = emotor_max_torque(c[C_EM_MAX_POWER], c[C_EM_MAX_TORQUE], c[C_EM_ENVELOPE_SPEED], w_em)
    inertia = c[C_EM_INERTIA]
    torque, t_em = 0.0, 0.0
    if demand > 0.0:
        t_em = demand / (ratio * eff) + inertia * em_acc
        if t_em > envelope * (1 + 1e-9):
            if w_em > c[C_EM_BASE_SPEED]:
                scratch[X_LIMIT_EMOTOR_POWER] = 1.0
            else:
                scratch[X_LIMIT_EMOTOR_TORQUE] = 1.0
            t_em = envelope
        torque = _max(t_em - inertia * em_acc, 0.0) * ratio * eff
        scratch[X_POWER_ROTOR_INERTIA] = inertia * em_acc * w_em
        scratch[X_POWER_DIFFERENTIAL_LOSS] = torque * w_w * (1.0 / eff - 1.0)
    elif brake_command > 0.0 and speed >= c[C_MIN_REGENERATION_SPEED]:
        wheel_braking = _min(brake_command * r_w, envelope * ratio / eff)
        t_em = -wheel_braking * eff / ratio
        torque = -wheel_braking
        brake_command = _max(brake_command - wheel_braking / r_w, 0.0)
        scratch[X_POWER_DIFFERENTIAL_LOSS] = wheel_braking * w_w * (1.0 - eff)
    if t_em != 0.0:
        p_elec = t_em * w_em + emotor_power_loss(c[C_K_CU], c[C_K_FE], c[C_K_W], c[C_P_0], t_em, w_em)
        scratch[X_POWER_EMOTOR_LOSS] = p_elec - t_em * w_em
    else:   # coasting or standing: the energised machine's no-load losses while it turns (idle.emotor_spinning)
        w = abs(w_em)
        if c[C_WHOLE_CYCLE] == 0.0 or not w > 0.0:
            p_elec = 0.0
        else:
            p_elec = emotor_power_loss(c[C_K_CU], c[C_K_FE], c[C_K_W], c[C_P_0], 0.0, w)
        scratch[X_POWER_EMOTOR_LOSS] = p_elec
        scratch[X_IDLE_POWER] += p_elec
    scratch[X_POWER_ELECTRIC] = p_elec
    wheel_power = torque * w_w
    mechanical = t_em * w_em
    scratch[X_POINT_EMOTOR_SPEED], scratch[X_POINT_EMOTOR_TORQUE] = w_em, t_em
    scratch[X_POINT_EMOTOR_EFFICIENCY] = scalar_efficiency(mechanical, p_elec)
    scratch[X_POINT_ELECTRIC_POWER], scratch[X_POINT_EMOTOR_MECHANICAL_POWER] = p_elec, mechanical
    scratch[X_POINT_HST_EFFICIENCY] = math.nan
    scratch[X_POINT_TOTAL_EFFICIENCY] = wheel_power / p_elec if demand > 0.0 and p_elec > 0 else math.nan
    finish(c, battery_table, state, row, scratch, torque, brake_command, demand, grade, acc, brk, 0)


@njit(cache=True)
def electric_replay_kernel(c, n, sensor_table, battery_table, noise, state, commands_, rows, scratch):
    """`electric_step_kernel` over the rows of `commands_` (step_kernel.COMMAND_NAMES), step k's row
    into rows[k]."""
    for k in range(commands_.shape[0]):
        cmd = commands_[k]
        electric_step_kernel(c, n, sensor_table, battery_table, noise, state, rows[k], scratch, cmd[0], cmd[1],
                             cmd[2], cmd[3], int(cmd[4]), cmd[5] != 0.0, cmd[6])


__all__ = ["CONSTANT_NAMES", "SOURCE_KEY", "constants", "source_key", "electric_replay_kernel", "electric_step_kernel", "max_tractive_torque"]

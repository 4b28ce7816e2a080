"""The dynamic plant's step, the one source of its physics (numba; issues 15, 25; docs/dynamic_plant.md).

`plant_step_kernel` is the whole of `DynamicPlant.step`: the command checks (NaN/inf held, out of
range clamped, counted: the quasi-static plant's `_sanitize` rules), the governor and the tractive
limit (`hst.max_tractive_torque`), the valve mode's admission (`admissible_mode`, the quasi-static
plant's rules, `Plant._admissible_mode`, pinned to it by a test over its input space), the
displacement cap or the valve-open displacement, the substep loop (`_substeps`: the servos
`_servo`, the line's exact exponential update `_line_advance`, valve A and the gas `_gas_pressure`
`_unit_flow` `_exchange`, the inverter and rotor `_torque_command` `_load_torque` `_advance_speed`
`_freewheel_loss_torque`, the e-motor's losses `_power_loss`, the units' Wilson losses
`components.wilson`, the vehicle's forces, every energy of the substep), the flags, every energy
term, the gas's heat exchange, the battery (the Rint circuit on the SoC tables), the sensors
(`_sense`: lag, the noise from the block the plant draws ahead, encoders, quantisation) and the
step's PlantStateSample (`_write_row`) written into one float64 row (ROW_NAMES, generated from
`dataclasses.fields(PlantStateSample)`). The plant's state is one float64 array (STATE_NAMES).
The parameters come from the components' records (`components.line`, `servo`, `rotor`,
`accumulator_branch`, `wilson`), packed by name (`pack_constants`, `DynamicPlant._kernel_constants`).
`DynamicPlant(compiled=False)` runs this very source as Python (`hhbus_common.kernels.uncompiled`).

Python's `max`/`min` keep the first argument on a tie (`_max`/`_min`, hhbus_common.kernels, do the
same, so a signed zero comes out as in Python), and `math.fsum` is `_fsum` (Shewchuk's exact
partials with CPython's final rounding: a correctly rounded sum, so the same bits uncompiled).

Constants: one float64 array built once (`pack_constants`, `DynamicPlant.__init__`), indexed by
the names below; the substep loop takes the states and the step's commands as scalars and fills a
preallocated float64 array indexed by the `O_*` names (`OUT_NAMES` order). numba compiles at the
first call (`DynamicPlant.__init__`, before any node's gate opens) and caches the machine code
beside this file; tools/setup.sh compiles it at setup (`dynamic_plant.warm_up`). numba's cache
follows this file only: the row's layout comes from signals.py and the Wilson model and the scalar
helpers from their own files, so `row_layout_key()` returns the key of the sources the machine code
was compiled from (ROW_LAYOUT_KEY) and `fresh()` (DynamicPlant's construction) recompiles this
module's kernels on a mismatch (and setup's kernel stamp covers those files).
"""
from __future__ import annotations

import math
import zlib
from dataclasses import fields

import numpy as np
from numba import njit
from numba.core.dispatcher import Dispatcher

from hhbus_common import kernels as scalar_kernels, signals as _signals
from hhbus_common.kernels import _max, _min, sources_key   # Python's max/min tie rule
from hhbus_common.signals import PlantStateSample
from hhbus_plant.components import wilson
from hhbus_plant.components.wilson import efficiencies, leakage_flow, motor_pressure_for_torque, torque_loss

# -- the constants array: index names ---------------------------------------------------------------
CONSTANT_NAMES = (
    "h",                     # s, the substep
    "pump_phi00", "pump_phi01", "pump_phi10", "pump_phi11",    # the pump servo's transition matrix
    "pump_rate_limit", "pump_position_min", "pump_position_max",
    "motor_phi00", "motor_phi01", "motor_phi10", "motor_phi11",
    "motor_rate_limit", "motor_position_min", "motor_position_max",
    "line_capacitance", "line_leakage_conductance", "relief_conductance", "cracking_pressure",
    "pump_displacement", "pump_viscous_per_speed", "pump_friction_per_pressure", "pump_constant",  # wilson.WilsonUnit
    "motor_displacement", "motor_viscous_per_speed", "motor_friction_per_pressure", "motor_constant",
    "motor_leakage_conductance",
    "gear_ratio", "gear_efficiency", "differential_efficiency", "motor_ratio", "motor_mass",
    "effective_mass", "max_pressure", "motor_inertia_ratio", "charge_torque", "spin_force",
    "pump_leakage_share", "standstill_speed",
    "rotor_inertia", "speed_gain", "emotor_max_speed", "torque_decay", "torque_mean_weight",
    "copper_loss", "iron_loss", "windage_loss", "constant_loss",              # hhbus_plant.emotor
    "heat_transfer", "valve_coefficient", "precharge_pressure", "precharge_volume",
    "ambient_temperature", "polytropic_exponent", "accumulator_max_pressure", "full_volume",
    # the whole step's (plant_step_kernel): DynamicPlant.step around the loop
    "dt", "motor_min_fraction", "pump_min_fraction", "motor_max_speed", "pump_max_speed", "pump_speed_bound",
    "pump_speed_limit", "leakage_at_max_pressure", "max_braking_force", "hydraulic_ratio", "wheel_radius",
    "differential_ratio", "motor_inertia", "pump_leakage_conductance", "motor_torque_limit",
    "emotor_base_speed", "emotor_max_torque", "emotor_max_power", "emotor_envelope_speed",
    "motor_torque_at_max_pressure", "min_regeneration_speed", "regeneration_pressure_limit",
    "discharge_pressure_threshold", "rolling_weight", "weight", "drag_at_unit_speed", "wheel_inertia",
    "wheel_radius_squared", "relax_decay", "gas_heat_capacity", "accumulator_capacity", "battery_capacity",
    "sensors_ideal",
)
(C_H, C_PUMP_PHI00, C_PUMP_PHI01, C_PUMP_PHI10, C_PUMP_PHI11, C_PUMP_RATE, C_PUMP_MIN, C_PUMP_MAX,
 C_MOTOR_PHI00, C_MOTOR_PHI01, C_MOTOR_PHI10, C_MOTOR_PHI11, C_MOTOR_RATE, C_MOTOR_MIN, C_MOTOR_MAX,
 C_LINE_C, C_LINE_G, C_RELIEF_K, C_CRACKING,
 C_D_P, C_CW_P, C_CP_P, C_TC_P, C_D_M, C_CW_M, C_CP_M, C_TC_M, C_G_M,
 C_GEAR, C_ETA_G, C_ETA_D, C_RATIO, C_MOTOR_MASS, C_M_EFF, C_P_MAX, C_J_M_RATIO, C_T_CHARGE, C_SPIN,
 C_SHARE, C_STANDSTILL,
 C_J_ROTOR, C_SPEED_GAIN, C_EM_MAX_SPEED, C_TORQUE_DECAY, C_TORQUE_MEAN,
 C_K_CU, C_K_FE, C_K_W, C_P_0,
 C_HEAT, C_K_VALVE, C_P_0_GAS, C_V_0, C_T_0, C_N_GAS, C_P_MAX_GAS, C_V_FULL,
 C_DT, C_MOTOR_MIN_FRACTION, C_PUMP_MIN_FRACTION, C_MOTOR_MAX_SPEED, C_PUMP_MAX_SPEED, C_PUMP_SPEED_BOUND,
 C_PUMP_SPEED_LIMIT, C_LEAK_AT_P_MAX, C_MAX_BRAKING_FORCE, C_HYDRAULIC_RATIO, C_WHEEL_RADIUS,
 C_DIFFERENTIAL_RATIO, C_MOTOR_INERTIA, C_G_P, C_MOTOR_TORQUE_LIMIT,
 C_EM_BASE_SPEED, C_EM_MAX_TORQUE, C_EM_MAX_POWER, C_EM_ENVELOPE_SPEED,
 C_MOTOR_TORQUE_P_MAX, C_MIN_REGENERATION_SPEED, C_REGENERATION_PRESSURE_LIMIT,
 C_DISCHARGE_PRESSURE_THRESHOLD, C_ROLLING_WEIGHT, C_WEIGHT, C_DRAG, C_WHEEL_INERTIA,
 C_WHEEL_RADIUS_SQUARED, C_RELAX_DECAY, C_GAS_HEAT_CAPACITY, C_ACC_CAPACITY, C_BATTERY_CAPACITY,
 C_SENSORS_IDEAL) = range(len(CONSTANT_NAMES))

# -- the output array ----------------------------------------------------------------------------
OUT_NAMES = (
    "x_m", "x_p", "v_m", "v_p", "pressure", "w_em", "t_em", "acceleration", "speed", "w_ref",
    "p_ref", "brake_force", "resisting", "tractive_force", "t_hm",
    "relief_reached", "emotor_limited", "motor_torque_limited", "peak_emotor_speed",
    "wheel", "brake", "road", "diff", "spin_loss", "gear_loss", "charge", "pump_loss", "motor_loss",
    "leakage", "relief", "valve", "acc_relief", "acc_in", "acc_out", "idle_coast",
    "pump_shaft_energy", "relief_volume", "distance", "gas_volume", "gas_temperature",
    "electric", "emotor_loss", "emotor_efficiency",
)
N_OUT = len(OUT_NAMES)


def pack_constants(values: dict, names: tuple = CONSTANT_NAMES) -> np.ndarray:
    """A kernel's constants array from {name: value} over exactly `names` (default this kernel's
    CONSTANT_NAMES; every plant's kernel packs through this one; a missing or extra name is a
    programming error, raised)."""
    if set(values) != set(names):
        raise KeyError(f"plant kernel constants: missing {sorted(set(names) - set(values))}, "
                       f"unknown {sorted(set(values) - set(names))}")
    return np.array([float(values[name]) for name in names], dtype=np.float64)


# -- Python's scalar built-ins, exactly (max/min: hhbus_common.kernels) ---------------------------------

@njit(cache=True)
def _fsum(values, count):
    """math.fsum(values[:count]) (`_fsum_into` with its own partials)."""
    return _fsum_into(values, count, np.empty(count + 1))


@njit(cache=True)
def _fsum_into(values, count, partials):
    """math.fsum(values[:count]) for finite values: Shewchuk's partials (in `partials`, at least
    count + 1 long) and CPython's half-even correction across them (mathmodule.c), so the correctly
    rounded sum, the same bits; a non-finite value gives the plain sum (inf or NaN, as fsum's value
    or its error would)."""
    n = 0
    for k in range(count):
        x = values[k]
        if not math.isfinite(x):
            total = 0.0
            for q in range(count):
                total += values[q]
            return total
        i = 0
        for j in range(n):
            y = partials[j]
            if abs(x) < abs(y):
                x, y = y, x
            hi = x + y
            lo = y - (hi - x)
            if lo != 0.0:
                partials[i] = lo
                i += 1
            x = hi
        n = i
        if x != 0.0:
            partials[n] = x
            n += 1
    hi = 0.0
    if n > 0:
        n -= 1
        hi = partials[n]
        lo = 0.0
        while n > 0:
            x = hi
            n -= 1
            y = partials[n]
            hi = x + y
            lo = y - (hi - x)
            if lo != 0.0:
                break
        if n > 0 and ((lo < 0.0 and partials[n - 1] < 0.0) or (lo > 0.0 and partials[n - 1] > 0.0)):
            y = lo * 2.0
            x = hi + y
            if y == x - hi:
                hi = x
    return hi


# -- the components (their parameters: components.servo, line, accumulator_branch, rotor) -------------

@njit(cache=True)
def _servo(c, base, position, velocity, command):
    """One substep of a displacement servo (components.servo: exact linear update, then the rate
    limit and the stops): (position, velocity); the servo's constants from `base`
    (C_PUMP_PHI00 or C_MOTOR_PHI00: phi00, phi01, phi10, phi11, rate limit, min, max)."""
    p00, p01, p10, p11 = c[base], c[base + 1], c[base + 2], c[base + 3]
    rate, low, high, h = c[base + 4], c[base + 5], c[base + 6], c[C_H]
    error = position - command
    x = command + p00 * error + p01 * velocity
    v = p10 * error + p11 * velocity
    if abs(v) > rate or abs(x - position) > rate * h:
        v = _max(-rate, _min(rate, v))
        step = rate * h
        x = position + _max(-step, _min(step, x - position))
    if x < low:
        x, v = low, 0.0
    elif x > high:
        x, v = high, 0.0
    return x, v


@njit(cache=True)
def _line_advance(c, pressure, ideal_flow, h):
    """The line's exact update over h at the ideal flow q held (components.line: C dp/dt = q - G p
    - Q_relief, p >= 0; exponential segments split at the relief's cracking pressure and at zero):
    (end pressure, mean pressure, mean relief flow, leakage energy, relief energy)."""
    cap, g, k_r, p_c = c[C_LINE_C], c[C_LINE_G], c[C_RELIEF_K], c[C_CRACKING]
    p, left = pressure, h
    int_p = int_p2 = int_relief_p = int_relief_p2 = relief_time = 0.0
    for _ in range(4):
        if left <= 0.0:
            break
        relief = p > p_c or (p == p_c and ideal_flow - g * p_c > 0.0)
        if p <= 0.0 and ideal_flow <= 0.0:
            p = 0.0
            break
        b = g + (k_r if relief else 0.0)
        a = ideal_flow + (k_r * p_c if relief else 0.0)
        if b > 0.0:
            p_inf = a / b
            k = b / cap
            has_boundary = True
            boundary = 0.0
            if (relief and p_inf < p_c) or (not relief and p_inf > p_c and p < p_c):
                boundary = p_c
            elif not relief and p_inf < 0.0:
                boundary = 0.0
            else:
                has_boundary = False
            tau = left
            if has_boundary and (p - p_inf) != 0.0:
                ratio = (boundary - p_inf) / (p - p_inf)
                if 0.0 < ratio < 1.0:
                    tau = _min(left, -math.log(ratio) / k)
            decay = math.exp(-k * tau)
            amp = p - p_inf
            seg_int = p_inf * tau + amp * (1.0 - decay) / k
            seg_int2 = (p_inf * p_inf * tau + 2.0 * p_inf * amp * (1.0 - decay) / k
                        + amp * amp * (1.0 - decay * decay) / (2.0 * k))
            p_end = boundary if tau < left else p_inf + amp * decay
        else:
            slope = a / cap
            tau = left
            if slope < 0.0 and p + slope * left < 0.0:
                tau = -p / slope
            elif slope > 0.0 and p < p_c < p + slope * left:
                tau = (p_c - p) / slope
            seg_int = p * tau + 0.5 * slope * tau * tau
            seg_int2 = p * p * tau + p * slope * tau * tau + slope * slope * tau ** 3.0 / 3.0
            p_end = p + slope * tau
        int_p += seg_int
        int_p2 += seg_int2
        if relief:
            int_relief_p += seg_int
            int_relief_p2 += seg_int2
            relief_time += tau
        p = _max(p_end, 0.0)
        left -= tau
    relief_energy = k_r * (int_relief_p2 - p_c * int_relief_p)
    return p, int_p / h, k_r * (int_relief_p - p_c * relief_time) / h, g * int_p2, relief_energy


@njit(cache=True)
def _motor_pressure_for_torque(c, hydraulic_torque, displacement_fraction, speed):
    """The motor's `wilson.motor_pressure_for_torque` (eq. 5.5 inverted), Pa; inf where x D <= c_p."""
    return motor_pressure_for_torque(c[C_D_M], c[C_CW_M], c[C_CP_M], c[C_TC_M], hydraulic_torque,
                                     displacement_fraction, speed)


@njit(cache=True)
def _gas_pressure(c, volume, temperature):
    """The gas pressure at (volume, temperature), Pa: p0 (T/T0)(V0/V) with heat transfer, else the
    adiabat p0 (V0/V)^n (eq. 5.8; accumulator.gas_pressure, accumulator.pressure_at)."""
    if c[C_HEAT] != 0.0:
        return c[C_P_0_GAS] * (temperature / c[C_T_0]) * (c[C_V_0] / volume)
    return c[C_P_0_GAS] * (c[C_V_0] / volume) ** c[C_N_GAS]


@njit(cache=True)
def _unit_flow(c, flow, conductance):
    """Valve A's flow Q solving Q = c - G k Q|Q| (components.accumulator_branch: the node falls by G
    per Pa of p_u = p_a +- k Q|Q|), the monotone quadratic's root in its cancellation-free form, m^3/s."""
    gk = conductance * c[C_K_VALVE]
    return 2.0 * flow / (1.0 + math.sqrt(1.0 + 4.0 * gk * abs(flow)))


@njit(cache=True)
def _exchange(c, volume, temperature, volume_in, pressure):
    """`volume_in` (m^3, negative out) into the gas at `pressure`, adiabatically; the relief spills
    what would exceed the maximum pressure, an empty accumulator gives no more: (accepted, relieved,
    new volume, new temperature)."""
    n = c[C_N_GAS]
    heat = c[C_HEAT] != 0.0
    if heat:
        v_full = _min(volume * (pressure / c[C_P_MAX_GAS]) ** (1.0 / n), volume)
    else:
        v_full = c[C_V_FULL]
    new = volume - volume_in
    relieved = 0.0
    if new < v_full:
        relieved = v_full - new
        new = v_full
    if new > c[C_V_0]:
        new = c[C_V_0]
    if heat:
        temperature = temperature * (volume / new) ** (n - 1.0)
    return volume - new, relieved, new, temperature


@njit(cache=True)
def _torque_command(c, feedforward, speed_reference, speed, envelope):
    """The inverter's torque command T_ff + K (w_ref - w), no drive torque at the speed limit, held to
    the envelope (components.rotor): (command, held by the envelope)."""
    raw = feedforward + c[C_SPEED_GAIN] * (speed_reference - speed)
    if speed >= c[C_EM_MAX_SPEED]:
        raw = _min(raw, 0.0)
    limited = _min(_max(raw, -envelope), envelope)
    return limited, limited != raw


@njit(cache=True)
def _load_torque(c, pump_torque):
    """The pump shaft torque referred to the e-motor through the gear (eta_g against the flow of power), N*m."""
    if pump_torque >= 0.0:
        return pump_torque / (c[C_GEAR] * c[C_ETA_G])
    return pump_torque * c[C_ETA_G] / c[C_GEAR]


@njit(cache=True)
def _advance_speed(c, speed, mean_torque, load):
    """w after one substep, rad/s: J_eq dw/dt = T - load (semi-implicit Euler); at rest the rotor
    stays until the drive overcomes the load, and it does not turn backwards."""
    if speed <= 0.0 and mean_torque <= load:
        return 0.0
    new = speed + c[C_H] * (mean_torque - load) / c[C_J_ROTOR]
    return new if new > 0.0 else 0.0


@njit(cache=True)
def _freewheel_loss_torque(c, speed):
    """Drag of the de-energised machine: its iron and windage loss k_fe w^1.5 + k_w w^3 over w, N*m."""
    if not speed > 0.0:
        return 0.0
    return c[C_K_FE] * math.sqrt(speed) + c[C_K_W] * speed * speed


@njit(cache=True)
def _power_loss(c, torque, speed):
    """hhbus_plant.emotor.power_loss at one point, W."""
    speed = abs(speed)
    return c[C_K_CU] * (torque * torque) + c[C_K_FE] * speed ** 1.5 + c[C_K_W] * speed ** 3.0 + c[C_P_0]


@njit(cache=True)
def _scalar_efficiency(mechanical, electric):
    """The e-motor's efficiency at one point from its powers (W): T w / P_e motoring, P_e / (T w)
    generating, 0 where no mechanical power flows; held to 0..1 (`hhbus_plant.emotor.efficiency` at a point)."""
    if mechanical > 0.0:
        eta = mechanical / electric if electric > 0.0 else 0.0
    elif mechanical < 0.0:
        eta = electric / mechanical
    else:
        eta = 0.0
    return _min(_max(eta, 0.0), 1.0)


# -- the loop --------------------------------------------------------------------------------------

WORK_ROWS = 5   # the substeps' work array: mean torques, mid speeds, loss powers, coasting (1/0), fsum's partials


@njit(cache=True)
def _substeps(c, n, x_m_cmd, x_p_cmd, open_valve, regenerating, enabled, hyd_demand, motor_torque_limit, envelope,
              brake_command, rolling, drag, grade_force, x_m, x_p, v_m, v_p, pressure, w_em, t_em, acceleration,
              speed, w_ref, gas_volume, gas_temperature, out, work):
    """The n substeps of one plant step: the constants `c`, the step's commands and the states at
    its start in; `out` (N_OUT) filled with the states at its end, the flags (1.0/0.0), every energy
    of the step and its electric energy (OUT_NAMES); `work` a (WORK_ROWS, >= n + 1) array from the
    caller (no allocation per step)."""
    h = c[C_H]
    d_p, d_m = c[C_D_P], c[C_D_M]
    cw_p, cp_p, tc_p = c[C_CW_P], c[C_CP_P], c[C_TC_P]
    cw_m, cp_m, tc_m = c[C_CW_M], c[C_CP_M], c[C_TC_M]
    leak_g = c[C_LINE_G]
    gear, eta_g, eta_d = c[C_GEAR], c[C_ETA_G], c[C_ETA_D]
    ratio, motor_mass, m_eff = c[C_RATIO], c[C_MOTOR_MASS], c[C_M_EFF]
    p_max, j_m_ratio, t_charge, j_rotor = c[C_P_MAX], c[C_J_M_RATIO], c[C_T_CHARGE], c[C_J_ROTOR]
    spin, share, standstill = c[C_SPIN], c[C_SHARE], c[C_STANDSTILL]
    decay, mean_weight = c[C_TORQUE_DECAY], c[C_TORQUE_MEAN]
    k_valve, g_m, c_line = c[C_K_VALVE], c[C_G_M], c[C_LINE_C]
    fill = c_line / h
    v_empty = c[C_V_0]
    torques, speeds, losses, coasting, partials = work[0], work[1], work[2], work[3], work[4]
    wheel = brake = road = diff = spin_loss = gear_loss = charge = pump_loss = motor_loss = leakage = relief = 0.0
    idle = 0.0
    pump_shaft_energy = relief_volume = distance = 0.0
    p_ref = brake_force = resisting = tractive_force = t_hm = 0.0
    relief_reached = emotor_limited = motor_torque_limited = False
    valve = acc_relief = acc_in = acc_out = 0.0
    t_spin = 0.0
    t_mean = 0.0
    peak_emotor_speed = w_em
    for i in range(n):
        x_p, v_p = _servo(c, C_PUMP_PHI00, x_p, v_p, x_p_cmd)
        x_m, v_m = _servo(c, C_MOTOR_PHI00, x_m, v_m, x_m_cmd)
        w_p = w_em / gear
        w_m = speed * ratio
        if open_valve:
            p_a = _gas_pressure(c, gas_volume, gas_temperature)
            q_ideal = x_m * d_m * w_m
            g_node = leakage_flow(g_m, 1.0) + fill   # the unit's leakage per Pa (linear: wilson.linear_conductance)
            if regenerating:
                q_valve = _unit_flow(c, q_ideal + fill * pressure - g_node * p_a, g_node)
                p_new = p_a + k_valve * q_valve * abs(q_valve)
                if p_new < 0.0:
                    p_new, q_valve = 0.0, -math.sqrt(p_a / k_valve)
                q = q_ideal - leakage_flow(g_m, p_new)   # the unit's flow (p_new >= 0)
                node_work = p_new * q * h
                asked = q_valve * h
            else:
                q_valve = _unit_flow(c, q_ideal - fill * pressure + g_node * p_a, g_node)
                p_new = p_a - k_valve * q_valve * abs(q_valve)
                if p_new < 0.0:
                    p_new, q_valve = 0.0, math.sqrt(p_a / k_valve)
                q = q_ideal + leakage_flow(g_m, p_new)
                node_work = -p_new * q * h
                asked = -q_valve * h
            accepted, relieved, gas_volume, gas_temperature = _exchange(c, gas_volume, gas_temperature, asked, p_a)
            p_mean = p_new
            if accepted > asked and gas_volume == v_empty:
                p_new = pressure + ((q if regenerating else -q) * h - accepted) / c_line
                if p_new < 0.0:
                    p_new = 0.0
                p_mean = 0.5 * (pressure + p_new)
                node_work = (p_mean if regenerating else -p_mean) * q * h
            if relieved > 0.0:
                relief_reached = True
            gas_work = p_a * (accepted + relieved)
            valve += node_work - 0.5 * c_line * (p_new * p_new - pressure * pressure) - gas_work
            acc_relief += p_a * relieved
            if accepted > 0.0:
                acc_in += p_a * accepted
            else:
                acc_out -= p_a * accepted
            q_relief = sub_relief = 0.0
            sub_leakage = leakage_flow(g_m, p_mean) * p_mean * h
            pump_leak_share = 0.0
            p_pump = 0.0
        else:
            p_new, p_mean, q_relief, sub_leakage, sub_relief = _line_advance(
                c, pressure, x_p * d_p * w_p - x_m * d_m * w_m, h)
            if q_relief > 0.0:
                relief_reached = True
            pump_leak_share = share
            p_pump = p_mean
        if hyd_demand > 0.0:
            p_ref = _motor_pressure_for_torque(c, hyd_demand + j_m_ratio * acceleration, x_m, w_m)
            if p_ref > p_max:
                p_ref = p_max
                relief_reached = True
            elif p_ref < 0.0:
                p_ref = 0.0
            if motor_torque_limit < math.inf:
                p_rated = _motor_pressure_for_torque(c, motor_torque_limit, x_m, w_m)
                if p_ref > p_rated:
                    p_ref, motor_torque_limited = p_rated, True
        else:
            p_ref = 0.0
        loss_pump_ref = torque_loss(cw_p, cp_p, tc_p, p_ref, w_p)
        t_ff = (x_p * d_p * p_ref + loss_pump_ref + t_charge) / (gear * eta_g)
        w_ref_prev = w_ref
        w_ref = gear * (x_m * d_m * w_m + (0.0 if open_valve else leak_g * pressure)) / (x_p * d_p)   # the line's G p
        t_ff += j_rotor * (w_ref - w_ref_prev) / h
        if enabled:
            t_cmd, limited = _torque_command(c, t_ff, w_ref, w_em, envelope)
            if limited and t_cmd > 0.0:
                emotor_limited = True
            t_mean = t_cmd + (t_em - t_cmd) * mean_weight      # the current loop: first order, exact over h
            t_em = t_cmd + (t_em - t_cmd) * decay
        else:
            t_em = t_mean = 0.0
            t_spin = _freewheel_loss_torque(c, w_em)
        loss_pump = torque_loss(cw_p, cp_p, tc_p, p_pump, w_p)
        pump_torque = x_p * d_p * p_pump + loss_pump + t_charge
        load = _load_torque(c, pump_torque)
        w_em_new = _advance_speed(c, w_em, t_mean, load + t_spin)
        loss_motor = torque_loss(cw_m, cp_m, tc_m, p_mean, w_m)
        if regenerating:
            t_hm = -(x_m * d_m * p_mean + loss_motor)
        else:
            t_hm = x_m * d_m * p_mean - loss_motor
        if abs(t_hm) > motor_torque_limit * (1.0 + 1e-9):
            motor_torque_limited = True
        wheel_force = t_hm * ratio * (eta_d if t_hm >= 0.0 else 1.0 / eta_d)
        friction_command = brake_command + wheel_force if regenerating else brake_command
        if friction_command < 0.0:
            friction_command = 0.0
        moving = speed > standstill
        road_force = (rolling if moving else 0.0) + drag * speed * speed + grade_force
        resisting = road_force + (spin if moving else 0.0)
        drive_force = wheel_force - resisting
        if not moving and drive_force <= friction_command:
            acceleration, brake_force = 0.0, (drive_force if drive_force > 0.0 else 0.0)
        else:
            acceleration = (drive_force - friction_command) / m_eff
            brake_force = friction_command
            if speed + acceleration * h < 0.0:
                acceleration = -speed / h
                brake_force = _max(drive_force - m_eff * acceleration, 0.0)
        new_speed = speed + acceleration * h
        if new_speed < 0.0:
            new_speed = 0.0
        v_mid = 0.5 * (speed + new_speed)
        w_m_mid = v_mid * ratio
        w_em_mid = 0.5 * (w_em + w_em_new)
        w_p_mid = w_em_mid / gear
        torques[i], speeds[i] = t_mean, w_em_mid
        coasting[i] = 0.0
        if not enabled:
            losses[i] = t_spin * w_em_mid
        tractive_force = wheel_force - motor_mass * acceleration
        if tractive_force > 0.0:
            wheel += tractive_force * v_mid * h
        brake += brake_force * v_mid * h
        road += road_force * v_mid * h
        substep_diff = (t_hm * w_m_mid - wheel_force * v_mid) * h
        substep_spin = (resisting - road_force) * v_mid * h
        substep_gear = (load * w_em_mid - pump_torque * w_p_mid) * h
        substep_charge = t_charge * w_p_mid * h
        substep_pump = loss_pump * w_p_mid * h + pump_leak_share * sub_leakage
        substep_motor = loss_motor * w_m_mid * h + (1.0 - pump_leak_share) * sub_leakage
        if open_valve:
            coasting[i] = 1.0
            idle += substep_gear + substep_charge + substep_pump
        elif t_hm <= 0.0:
            coasting[i] = 1.0
            idle += (substep_diff + substep_spin + substep_gear + substep_charge + substep_pump
                     + substep_motor + sub_relief)
        diff += substep_diff
        spin_loss += substep_spin
        gear_loss += substep_gear
        charge += substep_charge
        pump_loss += substep_pump
        motor_loss += substep_motor
        leakage += sub_leakage
        relief += sub_relief
        pump_shaft_energy += pump_torque * w_p_mid * h
        relief_volume += q_relief * h
        distance += v_mid * h
        pressure, w_em, speed = p_new, w_em_new, new_speed
        if w_em > peak_emotor_speed:
            peak_emotor_speed = w_em
    # the electric energy: shaft power + emotor.power_loss at the substeps' mean torques and mid speeds
    # (inverter off: nothing, the drag's losses)
    if enabled:
        for i in range(n):
            losses[i] = _power_loss(c, torques[i], speeds[i])
        end_loss = _power_loss(c, t_em, w_em)
        emotor_loss = _fsum_into(losses, n, partials) * h
        for i in range(n):
            torques[i] = torques[i] * speeds[i]
        electric = _fsum_into(torques, n, partials) * h + emotor_loss
        mechanical = t_em * w_em
        efficiency = _scalar_efficiency(mechanical, mechanical + end_loss)
    else:
        emotor_loss = _fsum_into(losses, n, partials) * h
        electric = efficiency = 0.0
    count = 0
    for i in range(n):
        if coasting[i] != 0.0:
            speeds[count] = losses[i]
            count += 1
    idle_coast = idle + _fsum_into(speeds, count, partials) * h
    # OUT_NAMES order, in two tuples (CPython builds a longer one from a list, which numba refuses)
    states = (x_m, x_p, v_m, v_p, pressure, w_em, t_em, acceleration, speed, w_ref,
              p_ref, brake_force, resisting, tractive_force, t_hm,
              1.0 if relief_reached else 0.0, 1.0 if emotor_limited else 0.0,
              1.0 if motor_torque_limited else 0.0, peak_emotor_speed)
    energies = (wheel, brake, road, diff, spin_loss, gear_loss, charge, pump_loss, motor_loss,
                leakage, relief, valve, acc_relief, acc_in, acc_out, idle_coast,
                pump_shaft_energy, relief_volume, distance, gas_volume, gas_temperature,
                electric, emotor_loss, efficiency)
    for k in range(len(states)):
        out[k] = states[k]
    for k in range(len(energies)):
        out[len(states) + k] = energies[k]


# -- the whole step (DynamicPlant.step compiled) -------------------------------------------------------
#
# The plant's state is one float64 array (STATE_NAMES: every state DynamicPlant.step reads and
# writes, the energy totals included) and the step's PlantStateSample one float64 row (ROW_NAMES:
# dataclasses.fields(PlantStateSample) in order; ints and bools as floats). Their column indices,
# S_<NAME> and R_<FIELD>, are generated below from those names: the one place of each layout.

ENERGY_TERMS = ("electric", "wheel", "brake", "road_load", "emotor_loss", "gear_loss", "pump_loss",
                "motor_loss", "differential_loss", "differential_spin", "charge_pump", "relief", "leakage",
                "battery_loss", "battery_internal", "idle_coast",
                # the accumulator behind valve A (components.accumulator_branch): valve A's throttling,
                # the gas's heat to the shell, the accumulator relief's spill; the gas's work in and out
                "valve_loss", "accumulator_heat", "accumulator_relief", "accumulator_in", "accumulator_out")
SENSOR_CHANNELS = 6   # components.sensors.CHANNELS
STATE_NAMES = (
    "step", "speed", "acceleration", "distance", "pressure", "x_m", "x_p", "v_m", "v_p", "mode",
    "pump_pressure", "gas_volume", "gas_temperature", "emotor_speed", "emotor_torque", "emotor_efficiency",
    "last_accelerator", "last_brake", "last_x_m", "last_x_p", "violations", "rejected", "relief_flow",
    "pressure_reference", "speed_reference", "electric_power", "wheel_power", "pump_shaft_power",
    "battery_state_of_charge", "battery_current", "battery_voltage", "battery_terminal_power",
    "battery_internal_power", "battery_loss_power", "battery_limited",
) + tuple(f"filtered_{k}" for k in range(SENSOR_CHANNELS)) + ("noise_index",) + tuple(
    f"energy_{term}" for term in ENERGY_TERMS)
N_STATE = len(STATE_NAMES)
ROW_NAMES = tuple(f.name for f in fields(PlantStateSample))
N_ROW = len(ROW_NAMES)
for _prefix, _names in (("S_", STATE_NAMES), ("R_", ROW_NAMES), ("O_", OUT_NAMES)):
    globals().update({_prefix + _name.upper(): _k for _k, _name in enumerate(_names)})
S_FILTERED, S_ENERGY = STATE_NAMES.index("filtered_0"), STATE_NAMES.index(f"energy_{ENERGY_TERMS[0]}")
R_SENSED = ROW_NAMES.index("sensed_vehicle_speed")
if ROW_NAMES[R_SENSED:R_SENSED + SENSOR_CHANNELS] != tuple(f"sensed_{n}" for n in (
        "vehicle_speed", "motor_speed", "emotor_speed", "pressure", "motor_displacement_fraction",
        "pump_displacement_fraction")):
    raise ImportError("PlantStateSample's sensed_* fields are not together in components.sensors.CHANNELS order")
# the sources the machine code was compiled from: numba's cache tracks this file only, not the row's
# layout (signals.py) nor the files it calls into (the Wilson model, the scalar helpers)
ROW_LAYOUT_KEY = zlib.crc32(",".join(ROW_NAMES).encode(), sources_key(wilson, scalar_kernels, _signals))
# the sensor table's columns (components.sensors.SensorSet.kernel_table), one row per channel
SENSOR_COLUMNS = ("keep", "sigma", "encoder", "pulse", "tick", "slowest", "quantum", "low", "high")
(T_KEEP, T_SIGMA, T_ENCODER, T_PULSE, T_TICK, T_SLOWEST, T_QUANTUM, T_LOW, T_HIGH) = range(len(SENSOR_COLUMNS))


@njit(cache=True)
def row_layout_key():
    """ROW_LAYOUT_KEY as compiled (a stale cache after a change of PlantStateSample's fields, of the
    Wilson model or of hhbus_common.kernels differs: `fresh` recompiles)."""
    return ROW_LAYOUT_KEY


def fresh() -> None:
    """When this module's cached machine code was compiled from other sources than ROW_LAYOUT_KEY
    names now: drop the on-disk cache of every kernel of the module (the callees a caller's cached
    code was loaded with have no compiled signature in the process) and recompile those compiled in
    this process, callees first (definition order). Once per process."""
    global _FRESH
    if _FRESH:
        return
    _FRESH = True
    if not hasattr(row_layout_key, "recompile") or row_layout_key() == ROW_LAYOUT_KEY:
        return
    kernels = [value for value in list(globals().values())
               if isinstance(value, Dispatcher) and value.py_func.__module__ == __name__]
    for kernel in kernels:
        kernel._cache.flush()
    for kernel in kernels:
        if kernel.signatures:
            kernel.recompile()


_FRESH = False


@njit(cache=True)
def _interpolate(x, xp, fp, count):
    """hhbus_plant.battery.interpolate (np.interp at one point) over xp[:count], fp[:count]."""
    if x != x:
        return x
    last = count - 1
    if x < xp[0]:
        return fp[0]
    if x > xp[last]:
        return fp[last]
    j = 0
    while j < last and xp[j + 1] <= x:   # bisect_right(xp, x) - 1
        j += 1
    if j == last or xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    value = slope * (x - xp[j]) + fp[j]
    if value != value:
        value = slope * (x - xp[j + 1]) + fp[j + 1]
        if value != value and fp[j] == fp[j + 1]:
            value = fp[j]
    return value


@njit(cache=True)
def _clamped(value, low, high):
    """hhbus_plant.plant._clamped: (min(max(value, low), high), whether it moved)."""
    clamped = _min(_max(value, low), high)
    return clamped, clamped != value


@njit(cache=True)
def _held(value, last):
    """hhbus_plant.plant._finite_or for a float: (value, False) if finite, else (last, True)."""
    if math.isfinite(value):
        return value, False
    return last, True


@njit(cache=True)
def checked_commands(accelerator, brake, x_m_cmd, x_p_cmd, valve_mode, road_grade, x_m_min, x_p_min,
                     last_accelerator, last_brake, last_x_m, last_x_p):
    """Every plant's command check (Plant/DynamicPlant._sanitize): the commands in range as they are;
    NaN/inf held at the last valid one (the grade at 0), out of range clamped, a valve mode outside
    VALVE_MODES (0, 1, 2; the callers pass -1) DRIVE. Returns (accelerator, brake, x_m_cmd, x_p_cmd,
    grade, mode, rejected)."""
    if (0.0 <= accelerator <= 1.0 and 0.0 <= brake <= 1.0 and x_m_min <= x_m_cmd <= 1.0
            and x_p_min <= x_p_cmd <= 1.0 and -0.3 <= road_grade <= 0.3 and 0 <= valve_mode <= 2):
        return accelerator, brake, x_m_cmd, x_p_cmd, road_grade, valve_mode, False
    acc, bad_a = _held(accelerator, last_accelerator)
    brk, bad_b = _held(brake, last_brake)
    acc, clip_a = _clamped(acc, 0.0, 1.0)
    brk, clip_b = _clamped(brk, 0.0, 1.0)
    x_m_cmd, bad_m = _held(x_m_cmd, last_x_m)
    x_p_cmd, bad_p = _held(x_p_cmd, last_x_p)
    x_m_cmd, clip_m = _clamped(x_m_cmd, x_m_min, 1.0)
    x_p_cmd, clip_p = _clamped(x_p_cmd, x_p_min, 1.0)
    bad_v = not 0 <= valve_mode <= 2
    requested = 0 if bad_v else valve_mode
    grade, bad_g = _held(road_grade, 0.0)
    grade, clip_g = _clamped(grade, -0.3, 0.3)
    rejected = bad_a or bad_b or clip_a or clip_b or bad_m or bad_p or clip_m or clip_p or bad_g or clip_g or bad_v
    return acc, brk, x_m_cmd, x_p_cmd, grade, requested, rejected


@njit(cache=True)
def _max_tractive_torque(c, speed):
    """hhbus_plant.hst.max_tractive_torque's scalar path, N*m."""
    w_w = speed / c[C_WHEEL_RADIUS]
    w_m = w_w * c[C_DIFFERENTIAL_RATIO]
    loss = torque_loss(c[C_CW_M], c[C_CP_M], c[C_TC_M], c[C_P_MAX], w_m)
    capacity = _min(c[C_MOTOR_TORQUE_P_MAX] - loss, c[C_MOTOR_TORQUE_LIMIT]) * c[C_DIFFERENTIAL_RATIO] * c[C_ETA_D]
    return _min(capacity, c[C_EM_MAX_POWER] / _max(w_w, 1e-9))


@njit(cache=True)
def admitted_mode(requested, accelerator, brake, speed, demand, pressure, min_regeneration_speed,
                  regeneration_pressure_limit, discharge_pressure_threshold, standstill, wheel_radius,
                  differential_ratio, differential_efficiency, d_m, cw_m, cp_m, tc_m):
    """Every HST plant's valve-mode admission (Plant._admissible_mode) at the gas pressure `pressure`
    (Pa): REGENERATION while braking above the minimum speed below the accumulator's limit, DISCHARGE
    while driving above the threshold and standstill when the motor at full displacement carries the
    demand (eq. 5.5); the requested mode if admitted, else DRIVE (0)."""
    if requested == 1:   # VALVE_MODE_REGENERATION
        if brake > 0.0 and speed >= min_regeneration_speed and pressure < regeneration_pressure_limit:
            return 1
    elif requested == 2:   # VALVE_MODE_DISCHARGE
        if accelerator > 0.0 and pressure > discharge_pressure_threshold and speed > standstill:
            w_m = speed / wheel_radius * differential_ratio
            loss = torque_loss(cw_m, cp_m, tc_m, pressure, w_m)
            capacity = (d_m * pressure - loss) * differential_ratio * differential_efficiency
            if 0.0 < demand <= capacity:
                return 2
    return 0


@njit(cache=True)
def admissible_mode(c, requested, accelerator, brake, speed, demand, pressure):
    """`admitted_mode` with the dynamic plant's constants."""
    return admitted_mode(requested, accelerator, brake, speed, demand, pressure, c[C_MIN_REGENERATION_SPEED],
                         c[C_REGENERATION_PRESSURE_LIMIT], c[C_DISCHARGE_PRESSURE_THRESHOLD], c[C_STANDSTILL],
                         c[C_WHEEL_RADIUS], c[C_DIFFERENTIAL_RATIO], c[C_ETA_D], c[C_D_M], c[C_CW_M], c[C_CP_M],
                         c[C_TC_M])


@njit(cache=True)
def _envelope(c, speed):
    """hhbus_plant.emotor.scalar_max_torque, N*m."""
    speed = abs(speed)
    torque = c[C_EM_MAX_POWER] / (speed if speed > 1e-9 else 1e-9)
    if not torque < c[C_EM_MAX_TORQUE]:
        torque = c[C_EM_MAX_TORQUE]
    return torque if speed <= c[C_EM_ENVELOPE_SPEED] else 0.0


@njit(cache=True)
def _adiabatic_stored_energy(c, pressure):
    """hhbus_plant.accumulator.stored_energy at `pressure`, J."""
    n = c[C_N_GAS]
    if n == 1.0:
        return c[C_P_0_GAS] * c[C_V_0] * math.log(pressure / c[C_P_0_GAS])
    volume = c[C_V_0] * (c[C_P_0_GAS] / pressure) ** (1.0 / n)
    return (pressure * volume - c[C_P_0_GAS] * c[C_V_0]) / (n - 1.0)


@njit(cache=True)
def _flag(value):
    """A flag as a float: 1.0 or 0.0."""
    return 1.0 if value else 0.0


@njit(cache=True)
def _rint(x):
    """Python's round(x) (half to even) as a float, +0.0 for a zero (round gives the int 0)."""
    return np.rint(x) + 0.0


@njit(cache=True)
def plant_step_kernel(c, n, sensor_table, battery_table, noise, state, row, scratch,
                      accelerator, brake, x_m_cmd, x_p_cmd, valve_mode, enabled, road_grade):
    """One whole DynamicPlant.step: `_plant_step` with its own work array (see there)."""
    _plant_step(c, n, sensor_table, battery_table, noise, state, row, scratch, np.empty((WORK_ROWS, n + 1)),
                accelerator, brake, x_m_cmd, x_p_cmd, valve_mode, enabled, road_grade)


@njit(cache=True)
def _plant_step(c, n, sensor_table, battery_table, noise, state, row, scratch, work,
                accelerator, brake, x_m_cmd, x_p_cmd, valve_mode, enabled, road_grade):
    """One whole DynamicPlant.step (`compiled=False`: this source run as Python): the
    commands' checks, the governor and the tractive limit, the valve mode's admission, the
    displacement cap or the valve-open displacement, the n substeps (`_substeps`, into
    `scratch`), the flags, the energies, the gas's heat exchange, the battery, the sensors (the
    noise's row state[S_NOISE_INDEX] of `noise`; the caller draws the next block when it is
    used up) and the step's PlantStateSample into `row`. `state` (STATE_NAMES) is advanced in
    place. `valve_mode` is -1 for a mode outside VALVE_MODES; `work` the substeps' (WORK_ROWS,
    >= n + 1) work array."""
    # -- the commands (DynamicPlant._sanitize: NaN/inf held, out of range clamped, counted)
    x_m_min = c[C_MOTOR_MIN_FRACTION]
    acc, brk, x_m_cmd, x_p_cmd, grade, requested, rejected = checked_commands(
        accelerator, brake, x_m_cmd, x_p_cmd, valve_mode, road_grade, x_m_min,
        c[C_PUMP_MIN_FRACTION], state[S_LAST_ACCELERATOR], state[S_LAST_BRAKE], state[S_LAST_X_M], state[S_LAST_X_P])
    state[S_LAST_ACCELERATOR], state[S_LAST_BRAKE] = acc, brk
    state[S_LAST_X_M], state[S_LAST_X_P] = x_m_cmd, x_p_cmd
    if rejected:
        state[S_REJECTED] += 1.0
    f_relief = f_motor_speed = f_pump_speed = f_em_torque = f_em_power = f_em_speed = f_motor_torque = False
    speed = state[S_SPEED]
    motor_speed = speed * c[C_RATIO]
    demand = acc * _max_tractive_torque(c, speed)
    if motor_speed > c[C_MOTOR_MAX_SPEED]:
        f_motor_speed = True
        demand = 0.0   # governor
    gas_volume, gas_temperature = state[S_GAS_VOLUME], state[S_GAS_TEMPERATURE]
    mode = admissible_mode(c, requested, acc, brk, speed, demand, _gas_pressure(c, gas_volume, gas_temperature))
    open_valve = mode != 0
    regenerating = mode == 1
    brake_command = brk * c[C_MAX_BRAKING_FORCE]
    w_em0 = state[S_EMOTOR_SPEED]
    envelope = _envelope(c, w_em0)
    hyd_demand = demand / c[C_HYDRAULIC_RATIO]
    motor_torque_limit = c[C_MOTOR_TORQUE_LIMIT]
    motor_torque_limited = False
    if not open_valve:   # DynamicPlant._motor_displacement_cap
        motor_flow_at_full = c[C_D_M] * motor_speed
        if not motor_flow_at_full > 0.0:
            cap = 1.0
        else:
            cap = (c[C_PUMP_SPEED_LIMIT] * x_p_cmd * c[C_D_P] - c[C_LEAK_AT_P_MAX]) / motor_flow_at_full
        if x_m_cmd > cap:
            x_m_cmd = _max(cap, x_m_min)
            if c[C_PUMP_SPEED_BOUND] != 0.0:
                f_pump_speed = True
            else:
                f_em_speed = True
    else:
        p_gas = _gas_pressure(c, gas_volume, gas_temperature)
        unit_loss = torque_loss(c[C_CW_M], c[C_CP_M], c[C_TC_M], p_gas, motor_speed)
        if regenerating:
            wanted = brake_command * c[C_WHEEL_RADIUS] * c[C_ETA_D] / c[C_DIFFERENTIAL_RATIO]
        else:
            wanted = hyd_demand + c[C_MOTOR_INERTIA] * c[C_RATIO] * state[S_ACCELERATION]
        if wanted > motor_torque_limit:
            wanted, motor_torque_limited = motor_torque_limit, True
        target = (wanted - unit_loss if regenerating else wanted + unit_loss) / (c[C_D_M] * p_gas)
        x_m_cmd = _min(_max(target, x_m_min), 1.0)
        hyd_demand = 0.0
    if not enabled:
        hyd_demand = 0.0
    line_pressure = state[S_PRESSURE]
    if regenerating != (state[S_MODE] == 1.0):
        # valve B moves (sec. 5.1.2, fig. 5.1-5.2): the motor's pressurised port changes sides. Its
        # inlet carries the line in DRIVE and DISCHARGE, its outlet (to valve A) in REGENERATION;
        # the port left is opened to the reservoir and the one taken starts there, so the line's
        # compression energy is throttled away (a valve loss): the pressure a regeneration leaves
        # in the line never drives the motor forward in the DRIVE after it
        state[S_ENERGY_VALVE_LOSS] += 0.5 * c[C_LINE_C] * line_pressure * line_pressure
        line_pressure = 0.0
    # road load of the grade (hhbus_plant.vehicle.road_load at 1 m/s: rolling, drag coefficient, grade)
    rolling = c[C_ROLLING_WEIGHT] * math.cos(grade)
    grade_force = c[C_WEIGHT] * math.sin(grade)
    _substeps(c, n, x_m_cmd, x_p_cmd, open_valve, regenerating, enabled, hyd_demand, motor_torque_limit,
              envelope, brake_command, rolling, c[C_DRAG], grade_force, state[S_X_M], state[S_X_P],
              state[S_V_M], state[S_V_P], line_pressure, w_em0, state[S_EMOTOR_TORQUE],
              state[S_ACCELERATION], speed, state[S_SPEED_REFERENCE], gas_volume, gas_temperature, scratch, work)
    o = scratch
    w_em = o[O_W_EM]
    if o[O_RELIEF_REACHED] != 0.0:
        f_relief = True
    if motor_torque_limited or o[O_MOTOR_TORQUE_LIMITED] != 0.0:
        f_motor_torque = True
    peak = o[O_PEAK_EMOTOR_SPEED]
    if peak > c[C_EM_MAX_SPEED]:
        f_em_speed = True
    if peak / c[C_GEAR] > c[C_PUMP_MAX_SPEED]:
        f_pump_speed = True
    if o[O_EMOTOR_LIMITED] != 0.0:
        if w_em > c[C_EM_BASE_SPEED]:
            f_em_power = True
        else:
            f_em_torque = True
    dt = c[C_DT]
    state[S_ENERGY_WHEEL] += o[O_WHEEL]
    state[S_ENERGY_BRAKE] += o[O_BRAKE]
    state[S_ENERGY_ROAD_LOAD] += o[O_ROAD]
    state[S_ENERGY_DIFFERENTIAL_LOSS] += o[O_DIFF]
    state[S_ENERGY_DIFFERENTIAL_SPIN] += o[O_SPIN_LOSS]
    state[S_ENERGY_GEAR_LOSS] += o[O_GEAR_LOSS]
    state[S_ENERGY_CHARGE_PUMP] += o[O_CHARGE]
    state[S_ENERGY_PUMP_LOSS] += o[O_PUMP_LOSS]
    state[S_ENERGY_MOTOR_LOSS] += o[O_MOTOR_LOSS]
    state[S_ENERGY_LEAKAGE] += o[O_LEAKAGE]
    state[S_ENERGY_RELIEF] += o[O_RELIEF]
    state[S_ENERGY_VALVE_LOSS] += o[O_VALVE]
    state[S_ENERGY_ACCUMULATOR_RELIEF] += o[O_ACC_RELIEF]
    state[S_ENERGY_ACCUMULATOR_IN] += o[O_ACC_IN]
    state[S_ENERGY_ACCUMULATOR_OUT] += o[O_ACC_OUT]
    gas_volume, gas_temperature = o[O_GAS_VOLUME], o[O_GAS_TEMPERATURE]
    heat = 0.0
    if c[C_HEAT] != 0.0:   # accumulator.relax: the gas's heat to the shell over the step
        t_new = c[C_T_0] + (gas_temperature - c[C_T_0]) * c[C_RELAX_DECAY]
        heat = c[C_GAS_HEAT_CAPACITY] * (gas_temperature - t_new)
        gas_temperature = t_new
    state[S_ENERGY_ACCUMULATOR_HEAT] += heat
    electric = o[O_ELECTRIC]
    state[S_ENERGY_ELECTRIC] += electric
    state[S_ENERGY_EMOTOR_LOSS] += o[O_EMOTOR_LOSS]
    state[S_ENERGY_IDLE_COAST] += o[O_IDLE_COAST]
    # the battery at its terminals (hhbus_plant.battery.Battery.step: the Rint circuit, then SoC)
    count = battery_table.shape[1]
    soc = state[S_BATTERY_STATE_OF_CHARGE]
    v_oc = _interpolate(soc, battery_table[0], battery_table[1], count)
    r = _interpolate(soc, battery_table[0], battery_table[2], count)
    power, limited = electric / dt, False
    if r == 0.0:
        current = power / v_oc
    else:
        p_max = v_oc * v_oc / (4.0 * r)
        if power > p_max:
            power, limited = p_max, True
        current = 2.0 * power / (v_oc + math.sqrt(_max(v_oc * v_oc - 4.0 * r * power, 0.0)))
    loss = r * current * current
    state[S_BATTERY_CURRENT], state[S_BATTERY_VOLTAGE] = current, v_oc - r * current
    state[S_BATTERY_TERMINAL_POWER], state[S_BATTERY_INTERNAL_POWER] = power, v_oc * current
    state[S_BATTERY_LOSS_POWER], state[S_BATTERY_LIMITED] = loss, 1.0 if limited else 0.0
    state[S_BATTERY_STATE_OF_CHARGE] = _min(_max(soc - current * dt / c[C_BATTERY_CAPACITY], 0.0), 1.0)
    state[S_ENERGY_BATTERY_LOSS] += loss * dt
    state[S_ENERGY_BATTERY_INTERNAL] += v_oc * current * dt
    # the states at the end of the step
    x_m, x_p, pressure = o[O_X_M], o[O_X_P], o[O_PRESSURE]
    speed, acceleration = o[O_SPEED], o[O_ACCELERATION]
    state[S_X_M], state[S_X_P], state[S_V_M], state[S_V_P] = x_m, x_p, o[O_V_M], o[O_V_P]
    state[S_PRESSURE], state[S_EMOTOR_SPEED], state[S_EMOTOR_TORQUE] = pressure, w_em, o[O_T_EM]
    state[S_EMOTOR_EFFICIENCY] = o[O_EMOTOR_EFFICIENCY]
    pump_pressure = 0.0 if open_valve else pressure
    state[S_MODE], state[S_PUMP_PRESSURE] = mode, pump_pressure
    state[S_SPEED], state[S_ACCELERATION] = speed, acceleration
    state[S_DISTANCE] += o[O_DISTANCE]
    state[S_RELIEF_FLOW] = o[O_RELIEF_VOLUME] / dt
    state[S_PRESSURE_REFERENCE], state[S_SPEED_REFERENCE] = o[O_P_REF], o[O_W_REF]
    wheel_power, pump_shaft_power = o[O_WHEEL] / dt, o[O_PUMP_SHAFT_ENERGY] / dt
    electric_power = electric / dt
    state[S_ELECTRIC_POWER], state[S_WHEEL_POWER], state[S_PUMP_SHAFT_POWER] = electric_power, wheel_power, \
        pump_shaft_power
    state[S_GAS_VOLUME], state[S_GAS_TEMPERATURE] = gas_volume, gas_temperature
    state[S_STEP] += 1.0
    if f_relief or f_motor_speed or f_pump_speed or f_em_torque or f_em_power or f_em_speed or f_motor_torque:
        state[S_VIOLATIONS] += 1.0
    # the sensors: the true channels at the end of the step through their models (`_sense`)
    _sense(c, sensor_table, noise, state, row, False)
    _write_row(c, state, row, demand, acc, brk, grade, o[O_TRACTIVE_FORCE], o[O_T_HM], o[O_BRAKE_FORCE],
               o[O_RESISTING], (f_relief, f_motor_speed, f_pump_speed, f_em_torque, f_em_power, f_em_speed,
                                f_motor_torque))


@njit(cache=True)
def _sensed(t, value):
    """One channel's reading of `value` (lag and noise applied; t: its sensor_table row): the pulse
    encoder's period timing (2 pi / (ppr T), T to the timer's tick; 0 below one pulse per timeout),
    the quantisation (round to the step) and the range (components.sensors)."""
    if t[T_ENCODER] != 0.0:
        if value < t[T_SLOWEST]:
            return 0.0
        pulses = _rint(t[T_PULSE] / value / t[T_TICK])
        value = t[T_PULSE] / ((pulses if pulses > 1.0 else 1.0) * t[T_TICK])
    if t[T_QUANTUM] > 0.0:
        value = _rint(value / t[T_QUANTUM]) * t[T_QUANTUM]
    value = t[T_LOW] if t[T_LOW] > value else value   # min(max(value, low), high), ties to the first
    return t[T_HIGH] if t[T_HIGH] < value else value


@njit(cache=True)
def _sense(c, sensor_table, noise, state, row, settled):
    """The sensed_* columns of `row` from the true channels of `state`: first-order lag (exact at
    dt), then the noise row state[S_NOISE_INDEX] of `noise` (advanced), then `_sensed`; ideal
    sensors pass the truth. `settled`: every filter starts at the true value, no noise (reset)."""
    speed, x_m, x_p = state[S_SPEED], state[S_X_M], state[S_X_P]
    truth = (speed, speed * c[C_RATIO], state[S_EMOTOR_SPEED], state[S_PRESSURE], x_m, x_p)
    if settled:
        for k in range(SENSOR_CHANNELS):
            state[S_FILTERED + k] = truth[k]
    if c[C_SENSORS_IDEAL] != 0.0:
        for k in range(SENSOR_CHANNELS):
            row[R_SENSED + k] = truth[k]
        return
    z = int(state[S_NOISE_INDEX])
    if not settled:
        state[S_NOISE_INDEX] = z + 1
    for k in range(SENSOR_CHANNELS):
        t = sensor_table[k]
        if settled:
            filtered, z_k = truth[k], 0.0
        else:
            last = state[S_FILTERED + k]
            filtered = truth[k] + (last - truth[k]) * t[T_KEEP]
            state[S_FILTERED + k] = filtered
            z_k = noise[z, k]
        row[R_SENSED + k] = _sensed(t, filtered + t[T_SIGMA] * z_k)


@njit(cache=True)
def _write_row(c, state, row, demand, acc, brk, grade, tractive_force, t_hm, brake_force, resisting, flags):
    """The step's PlantStateSample but its sensed_* columns into `row`, from the state at the step's
    end and the step's own values (the pedals, the demand, the forces, the limit flags: relief,
    motor speed, pump speed, e-motor torque, power, speed, motor torque)."""
    f_relief, f_motor_speed, f_pump_speed, f_em_torque, f_em_power, f_em_speed, f_motor_torque = flags
    dt = c[C_DT]
    speed, acceleration, pressure = state[S_SPEED], state[S_ACCELERATION], state[S_PRESSURE]
    x_m, x_p, w_em, t_em = state[S_X_M], state[S_X_P], state[S_EMOTOR_SPEED], state[S_EMOTOR_TORQUE]
    mode, pump_pressure = state[S_MODE], state[S_PUMP_PRESSURE]
    gas_volume, gas_temperature = state[S_GAS_VOLUME], state[S_GAS_TEMPERATURE]
    electric_power, wheel_power, pump_shaft_power = state[S_ELECTRIC_POWER], state[S_WHEEL_POWER], \
        state[S_PUMP_SHAFT_POWER]
    regenerating = mode == 1.0
    w_m = speed * c[C_RATIO]
    w_p = w_em / c[C_GEAR]
    d_m, d_p, g_m = c[C_D_M], c[C_D_P], c[C_G_M]
    pump_volumetric, pump_mechanical = efficiencies(d_p, c[C_G_P], c[C_CW_P], c[C_CP_P], c[C_TC_P],
                                                    pump_pressure, x_p, w_p, True)
    motor_volumetric, motor_mechanical = efficiencies(d_m, g_m, c[C_CW_M], c[C_CP_M], c[C_TC_M],
                                                      pressure, x_m, w_m, regenerating)
    driving = wheel_power > 0.0 and mode == 0.0
    heat_transfer = c[C_HEAT] != 0.0
    acc_pressure = _gas_pressure(c, gas_volume, gas_temperature)
    soc_fraction = _adiabatic_stored_energy(c, acc_pressure) / c[C_ACC_CAPACITY]
    if heat_transfer:
        stored = (acc_pressure * gas_volume - c[C_P_0_GAS] * c[C_V_0]) / (c[C_N_GAS] - 1.0)
    else:
        stored = _adiabatic_stored_energy(c, acc_pressure)
    motor_leak = leakage_flow(g_m, pressure)
    pump_leak = leakage_flow(c[C_G_P], pump_pressure)
    step = state[S_STEP]
    row[R_STEP], row[R_TIME] = step, step * dt
    row[R_VEHICLE_SPEED], row[R_VEHICLE_ACCELERATION] = speed, acceleration
    row[R_DISTANCE], row[R_ROAD_GRADE] = state[S_DISTANCE], grade
    row[R_ACCELERATOR_PEDAL], row[R_BRAKE_PEDAL] = acc, brk
    row[R_TRACTIVE_FORCE] = tractive_force - c[C_WHEEL_INERTIA] * acceleration / c[C_WHEEL_RADIUS_SQUARED]
    row[R_TRACTIVE_TORQUE] = tractive_force * c[C_WHEEL_RADIUS]
    row[R_TRACTIVE_TORQUE_DEMAND] = demand
    row[R_FRICTION_BRAKE_FORCE], row[R_ROAD_LOAD_FORCE] = brake_force, resisting
    row[R_MOTOR_SPEED] = w_m
    row[R_MOTOR_TORQUE] = t_hm - c[C_MOTOR_INERTIA] * acceleration * c[C_RATIO]
    row[R_MOTOR_DISPLACEMENT_FRACTION] = x_m
    row[R_MOTOR_FLOW] = x_m * d_m * w_m + (-motor_leak if regenerating else motor_leak)
    row[R_MOTOR_VOLUMETRIC_EFFICIENCY], row[R_MOTOR_MECHANICAL_EFFICIENCY] = motor_volumetric, motor_mechanical
    row[R_PUMP_SPEED] = w_p
    row[R_PUMP_TORQUE] = (x_p * d_p * pump_pressure + torque_loss(c[C_CW_P], c[C_CP_P], c[C_TC_P], pump_pressure, w_p)
                          + c[C_T_CHARGE])
    row[R_PUMP_DISPLACEMENT_FRACTION] = x_p
    row[R_PUMP_FLOW] = x_p * d_p * w_p - pump_leak
    row[R_PUMP_VOLUMETRIC_EFFICIENCY], row[R_PUMP_MECHANICAL_EFFICIENCY] = pump_volumetric, pump_mechanical
    row[R_PRESSURE], row[R_EMOTOR_SPEED], row[R_EMOTOR_TORQUE] = pressure, w_em, t_em
    row[R_EMOTOR_EFFICIENCY] = state[S_EMOTOR_EFFICIENCY]
    row[R_EMOTOR_ELECTRIC_POWER], row[R_EMOTOR_MECHANICAL_POWER] = electric_power, t_em * w_em
    row[R_HST_EFFICIENCY] = wheel_power / pump_shaft_power if driving and pump_shaft_power > 0.0 else math.nan
    row[R_TOTAL_EFFICIENCY] = wheel_power / electric_power if driving and electric_power > 0.0 else math.nan
    row[R_VALVE_MODE], row[R_ACCUMULATOR_PRESSURE] = mode, acc_pressure
    row[R_ACCUMULATOR_STATE_OF_CHARGE] = _min(_max(soc_fraction, 0.0), 1.0)
    row[R_ENERGY_ELECTRIC], row[R_ENERGY_WHEEL_POSITIVE] = state[S_ENERGY_ELECTRIC], state[S_ENERGY_WHEEL]
    row[R_ENERGY_FRICTION_BRAKE], row[R_ENERGY_ACCUMULATOR] = state[S_ENERGY_BRAKE], stored
    row[R_LIMIT_PRESSURE_RELIEF], row[R_LIMIT_MOTOR_SPEED] = _flag(f_relief), _flag(f_motor_speed)
    row[R_LIMIT_PUMP_SPEED], row[R_LIMIT_EMOTOR_TORQUE] = _flag(f_pump_speed), _flag(f_em_torque)
    row[R_LIMIT_EMOTOR_POWER], row[R_LIMIT_EMOTOR_SPEED] = _flag(f_em_power), _flag(f_em_speed)
    row[R_LIMIT_VIOLATIONS], row[R_REJECTED_COMMANDS] = state[S_VIOLATIONS], state[S_REJECTED]
    row[R_LIMIT_MOTOR_TORQUE] = _flag(f_motor_torque)
    row[R_BATTERY_STATE_OF_CHARGE] = state[S_BATTERY_STATE_OF_CHARGE]
    row[R_BATTERY_VOLTAGE], row[R_BATTERY_CURRENT] = state[S_BATTERY_VOLTAGE], state[S_BATTERY_CURRENT]
    row[R_ACCUMULATOR_GAS_TEMPERATURE] = gas_temperature
    row[R_ENERGY_BATTERY_INTERNAL], row[R_ENERGY_IDLE_COAST_LOSS] = state[S_ENERGY_BATTERY_INTERNAL], state[S_ENERGY_IDLE_COAST]
    row[R_PLANT_MODEL] = 1.0   # PLANT_MODEL_DYNAMIC
    row[R_PRESSURE_REFERENCE], row[R_RELIEF_FLOW] = state[S_PRESSURE_REFERENCE], state[S_RELIEF_FLOW]
    row[R_LINE_STORED_ENERGY] = 0.5 * c[C_LINE_C] * pressure * pressure
    row[R_ENERGY_RELIEF] = state[S_ENERGY_RELIEF]
    row[R_MOTOR_DISPLACEMENT_RATE], row[R_PUMP_DISPLACEMENT_RATE] = state[S_V_M], state[S_V_P]
    row[R_EMOTOR_SPEED_REFERENCE] = state[S_SPEED_REFERENCE]


@njit(cache=True)
def initial_row_kernel(c, sensor_table, state, row):
    """The PlantStateSample of the state at rest (DynamicPlant.reset: no step yet, no pedal, no
    force, no flag) into `row`; every sensor filter settled at its true value."""
    _sense(c, sensor_table, np.zeros((1, SENSOR_CHANNELS)), state, row, True)
    _write_row(c, state, row, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
               (False, False, False, False, False, False, False))


COMMAND_NAMES = ("accelerator", "brake", "x_m_cmd", "x_p_cmd", "valve_mode", "enabled", "road_grade")


@njit(cache=True)
def replay_kernel(c, n, sensor_table, battery_table, noise, state, commands, rows, scratch):
    """`plant_step_kernel` over the rows of `commands` (COMMAND_NAMES: the valve mode -1 outside
    VALVE_MODES, enabled 1.0 or 0.0), step k's row into rows[k]: the plant's half of a compiled
    closed loop, arrays in and out. `noise` holds a row for every step from state[S_NOISE_INDEX]."""
    work = np.empty((WORK_ROWS, n + 1))
    for k in range(commands.shape[0]):
        cmd = commands[k]
        _plant_step(c, n, sensor_table, battery_table, noise, state, rows[k], scratch, work, cmd[0], cmd[1], cmd[2],
                    cmd[3], int(cmd[4]), cmd[5] != 0.0, cmd[6])

__all__ = ["plant_step_kernel", "replay_kernel", "COMMAND_NAMES", "admissible_mode", "admitted_mode",
           "checked_commands", "pack_constants", "CONSTANT_NAMES",
           "OUT_NAMES", "N_OUT", "STATE_NAMES", "N_STATE", "ROW_NAMES", "N_ROW", "ENERGY_TERMS", "SENSOR_COLUMNS",
           "ROW_LAYOUT_KEY", "row_layout_key", "fresh", "initial_row_kernel"]

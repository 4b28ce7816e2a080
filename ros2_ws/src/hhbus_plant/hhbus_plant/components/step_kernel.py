"""The dynamic plant's substep loop compiled (numba, issue 15; docs/dynamic_plant.md "The kernel").

`substeps_kernel` is the `for i in range(n)` loop of `DynamicPlant.step` with what it calls, the
same operations in the same order and grouping, so it gives the same numbers as the plain-Python
loop (`DynamicPlant(..., compiled=False)`, the oracle; tests/test_plant_kernel.py holds them
together). It mirrors, and the components' docstrings say so:

- `components.servo.DisplacementServo.advance` (both servos, `_servo`);
- `components.line.HydraulicLine.advance` (the exact exponential update, `_line_advance`);
- `components.rotor.EMotorRotor`: `torque_command`, `advance_torque`, `advance_speed`,
  `load_torque`, `freewheel_loss_torque`, `electric_energy`;
- `components.accumulator_branch.AccumulatorBranch`: `pressure`, `unit_flow`, `exchange` (with
  and without heat transfer; `relax` stays in Python, once per step);
- `components.units.AffineUnit.motor_pressure_for_torque`;
- `hhbus_plant.emotor.power_loss` per substep and `emotor.scalar_efficiency`;
- the vehicle's forces and every energy sum of the step.

Python's `max`/`min` keep the first argument on a tie (`_max`/`_min` here do the same, so a
signed zero comes out as in Python), and `math.fsum` is `_fsum` (Shewchuk's exact partials with
CPython's final rounding: a correctly rounded sum, so the same bits). Where numba's `**` and numpy's
could round differently in the last bit (the e-motor loss `|w|^1.5`, `|w|^3`) the test bounds the
difference at 1e-12 relative.

Constants: one float64 array built once (`pack_constants`, `DynamicPlant.__init__`), indexed by
the names below; the states and the step's commands as scalars; the results fill a preallocated
float64 array indexed by the `OUT_*` names (`OUT_NAMES` order). numba compiles at the first call
(`DynamicPlant.__init__`, before any node's gate opens) and caches the machine code beside this
file; tools/setup.sh compiles it at setup (`warm_up`).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

# -- the constants array: index names ---------------------------------------------------------------
CONSTANT_NAMES = (
    "h",                     # s, the substep
    "pump_phi00", "pump_phi01", "pump_phi10", "pump_phi11",    # the pump servo's transition matrix
    "pump_rate_limit", "pump_position_min", "pump_position_max",
    "motor_phi00", "motor_phi01", "motor_phi10", "motor_phi11",
    "motor_rate_limit", "motor_position_min", "motor_position_max",
    "line_capacitance", "line_leakage_conductance", "relief_conductance", "cracking_pressure",
    "pump_displacement", "pump_viscous", "pump_friction", "pump_constant",    # AffineUnit of the pump
    "motor_displacement", "motor_viscous", "motor_friction", "motor_constant",
    "motor_leakage_conductance",
    "gear_ratio", "gear_efficiency", "differential_efficiency", "motor_ratio", "motor_mass",
    "effective_mass", "max_pressure", "motor_inertia_ratio", "charge_torque", "spin_force",
    "pump_leakage_share", "standstill_speed",
    "rotor_inertia", "speed_gain", "emotor_max_speed", "torque_decay", "torque_mean_weight",
    "copper_loss", "iron_loss", "windage_loss", "constant_loss",              # hhbus_plant.emotor
    "heat_transfer", "valve_coefficient", "precharge_pressure", "precharge_volume",
    "ambient_temperature", "polytropic_exponent", "accumulator_max_pressure", "full_volume",
)
(C_H, C_PUMP_PHI00, C_PUMP_PHI01, C_PUMP_PHI10, C_PUMP_PHI11, C_PUMP_RATE, C_PUMP_MIN, C_PUMP_MAX,
 C_MOTOR_PHI00, C_MOTOR_PHI01, C_MOTOR_PHI10, C_MOTOR_PHI11, C_MOTOR_RATE, C_MOTOR_MIN, C_MOTOR_MAX,
 C_LINE_C, C_LINE_G, C_RELIEF_K, C_CRACKING,
 C_D_P, C_CW_P, C_CP_P, C_TC_P, C_D_M, C_CW_M, C_CP_M, C_TC_M, C_G_M,
 C_GEAR, C_ETA_G, C_ETA_D, C_RATIO, C_MOTOR_MASS, C_M_EFF, C_P_MAX, C_J_M_RATIO, C_T_CHARGE, C_SPIN,
 C_SHARE, C_STANDSTILL,
 C_J_ROTOR, C_SPEED_GAIN, C_EM_MAX_SPEED, C_TORQUE_DECAY, C_TORQUE_MEAN,
 C_K_CU, C_K_FE, C_K_W, C_P_0,
 C_HEAT, C_K_VALVE, C_P_0_GAS, C_V_0, C_T_0, C_N_GAS, C_P_MAX_GAS, C_V_FULL) = range(len(CONSTANT_NAMES))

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


def pack_constants(values: dict) -> np.ndarray:
    """The constants array from {name: value} over exactly CONSTANT_NAMES (a missing or extra name
    is a programming error, raised)."""
    if set(values) != set(CONSTANT_NAMES):
        raise KeyError(f"step kernel constants: missing {sorted(set(CONSTANT_NAMES) - set(values))}, "
                       f"unknown {sorted(set(values) - set(CONSTANT_NAMES))}")
    return np.array([float(values[name]) for name in CONSTANT_NAMES], dtype=np.float64)


# -- Python's scalar built-ins, exactly ----------------------------------------------------------------

@njit(cache=True)
def _max(a, b):
    """Python's max(a, b): the first unless the second is larger."""
    return b if b > a else a


@njit(cache=True)
def _min(a, b):
    """Python's min(a, b): the first unless the second is smaller."""
    return b if b < a else a


@njit(cache=True)
def _fsum(values, count):
    """math.fsum(values[:count]) for finite values: Shewchuk's partials and CPython's half-even
    correction across them (mathmodule.c), so the correctly rounded sum, the same bits; a
    non-finite value gives the plain sum (inf or NaN, as fsum's value or its error would)."""
    partials = np.empty(count + 1)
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


# -- the components (each mirrors the Python method it names) ------------------------------------------

@njit(cache=True)
def _servo(c, base, position, velocity, command):
    """DisplacementServo.advance: (position, velocity); the servo's constants from `base`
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
    """HydraulicLine.advance: (end pressure, mean pressure, mean relief flow, leakage energy,
    relief energy)."""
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
    """AffineUnit.motor_pressure_for_torque of the motor (eq. 5.5 inverted), Pa; inf where x <= C_f."""
    effective = c[C_D_M] * displacement_fraction - c[C_CP_M]
    if effective <= 0.0:
        return math.inf
    return (hydraulic_torque + c[C_CW_M] * abs(speed) + c[C_TC_M]) / effective


@njit(cache=True)
def _gas_pressure(c, volume, temperature):
    """AccumulatorBranch.pressure: accumulator.gas_pressure or accumulator.pressure_at, Pa."""
    if c[C_HEAT] != 0.0:
        return c[C_P_0_GAS] * (temperature / c[C_T_0]) * (c[C_V_0] / volume)
    return c[C_P_0_GAS] * (c[C_V_0] / volume) ** c[C_N_GAS]


@njit(cache=True)
def _unit_flow(c, flow, conductance):
    """AccumulatorBranch.unit_flow: the root of Q = c - G k Q|Q|, m^3/s."""
    gk = conductance * c[C_K_VALVE]
    return 2.0 * flow / (1.0 + math.sqrt(1.0 + 4.0 * gk * abs(flow)))


@njit(cache=True)
def _exchange(c, volume, temperature, volume_in, pressure):
    """AccumulatorBranch.exchange: (accepted, relieved, new volume, new temperature)."""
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
    """EMotorRotor.torque_command: (command, held by the envelope)."""
    raw = feedforward + c[C_SPEED_GAIN] * (speed_reference - speed)
    if speed >= c[C_EM_MAX_SPEED]:
        raw = _min(raw, 0.0)
    limited = _min(_max(raw, -envelope), envelope)
    return limited, limited != raw


@njit(cache=True)
def _load_torque(c, pump_torque):
    """EMotorRotor.load_torque: the pump shaft torque at the e-motor, N*m."""
    if pump_torque >= 0.0:
        return pump_torque / (c[C_GEAR] * c[C_ETA_G])
    return pump_torque * c[C_ETA_G] / c[C_GEAR]


@njit(cache=True)
def _advance_speed(c, speed, mean_torque, load):
    """EMotorRotor.advance_speed, rad/s."""
    if speed <= 0.0 and mean_torque <= load:
        return 0.0
    new = speed + c[C_H] * (mean_torque - load) / c[C_J_ROTOR]
    return new if new > 0.0 else 0.0


@njit(cache=True)
def _freewheel_loss_torque(c, speed):
    """EMotorRotor.freewheel_loss_torque, N*m."""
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
    """hhbus_plant.emotor.scalar_efficiency."""
    if mechanical > 0.0:
        eta = mechanical / electric if electric > 0.0 else 0.0
    elif mechanical < 0.0:
        eta = electric / mechanical
    else:
        eta = 0.0
    return _min(_max(eta, 0.0), 1.0)


# -- the loop --------------------------------------------------------------------------------------

@njit(cache=True)
def substeps_kernel(c, n, x_m_cmd, x_p_cmd, open_valve, regenerating, enabled, hyd_demand,
                    motor_torque_limit, envelope, brake_command, rolling, drag, grade_force,
                    x_m, x_p, v_m, v_p, pressure, w_em, t_em, acceleration, speed, w_ref,
                    gas_volume, gas_temperature, out):
    """The n substeps of one plant step (DynamicPlant.step's loop; the names are its locals):
    the constants `c`, the step's commands and the states at its start in; `out` (N_OUT) filled
    with the states at its end, the flags (1.0/0.0), every energy of the step and its electric
    energy (OUT_NAMES)."""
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
    torques = np.empty(n)
    speeds = np.empty(n)
    losses = np.empty(n)
    coasting = np.zeros(n, dtype=np.bool_)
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
            g_node = g_m + fill
            if regenerating:
                q_valve = _unit_flow(c, q_ideal + fill * pressure - g_node * p_a, g_node)
                p_new = p_a + k_valve * q_valve * abs(q_valve)
                if p_new < 0.0:
                    p_new, q_valve = 0.0, -math.sqrt(p_a / k_valve)
                q = q_ideal - g_m * p_new
                node_work = p_new * q * h
                asked = q_valve * h
            else:
                q_valve = _unit_flow(c, q_ideal - fill * pressure + g_node * p_a, g_node)
                p_new = p_a - k_valve * q_valve * abs(q_valve)
                if p_new < 0.0:
                    p_new, q_valve = 0.0, math.sqrt(p_a / k_valve)
                q = q_ideal + g_m * p_new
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
            sub_leakage = g_m * p_mean * p_mean * h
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
        loss_pump_ref = cw_p * w_p + cp_p * p_ref + tc_p
        t_ff = (x_p * d_p * p_ref + loss_pump_ref + t_charge) / (gear * eta_g)
        w_ref_prev = w_ref
        w_ref = gear * (x_m * d_m * w_m + (0.0 if open_valve else leak_g * pressure)) / (x_p * d_p)
        t_ff += j_rotor * (w_ref - w_ref_prev) / h
        if enabled:
            t_cmd, limited = _torque_command(c, t_ff, w_ref, w_em, envelope)
            if limited and t_cmd > 0.0:
                emotor_limited = True
            t_mean = t_cmd + (t_em - t_cmd) * mean_weight      # EMotorRotor.advance_torque
            t_em = t_cmd + (t_em - t_cmd) * decay
        else:
            t_em = t_mean = 0.0
            t_spin = _freewheel_loss_torque(c, w_em)
        loss_pump = cw_p * w_p + cp_p * p_pump + tc_p
        pump_torque = x_p * d_p * p_pump + loss_pump + t_charge
        load = _load_torque(c, pump_torque)
        w_em_new = _advance_speed(c, w_em, t_mean, load + t_spin)
        loss_motor = cw_m * w_m + cp_m * p_mean + tc_m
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
            coasting[i] = True
            idle += substep_gear + substep_charge + substep_pump
        elif t_hm <= 0.0:
            coasting[i] = True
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
    # the electric energy (EMotorRotor.electric_energy; inverter off: nothing, the drag's losses)
    if enabled:
        for i in range(n):
            losses[i] = _power_loss(c, torques[i], speeds[i])
        end_loss = _power_loss(c, t_em, w_em)
        emotor_loss = _fsum(losses, n) * h
        for i in range(n):
            torques[i] = torques[i] * speeds[i]
        electric = _fsum(torques, n) * h + emotor_loss
        mechanical = t_em * w_em
        efficiency = _scalar_efficiency(mechanical, mechanical + end_loss)
    else:
        emotor_loss = _fsum(losses, n) * h
        electric = efficiency = 0.0
    count = 0
    for i in range(n):
        if coasting[i]:
            speeds[count] = losses[i]
            count += 1
    idle_coast = idle + _fsum(speeds, count) * h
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


def warm_up() -> None:
    """Compile the kernel into numba's on-disk cache (tools/setup.sh, once per change of this
    file): one DynamicPlant of the repository's parameters steps in DRIVE (its construction
    compiles or loads the kernel)."""
    from hhbus_common.signals import VALVE_MODE_DRIVE, DriverCommandSample, HstCommandSample
    from hhbus_plant.dynamic_plant import DynamicPlant
    from hhbus_plant.params import load_parameters

    plant = DynamicPlant(load_parameters(), 0.01)
    plant.step(DriverCommandSample(0, 0.5, 0.0, 0.5), HstCommandSample(0, 1.0, 1.0, float("nan"), VALVE_MODE_DRIVE))


__all__ = ["substeps_kernel", "pack_constants", "CONSTANT_NAMES", "OUT_NAMES", "N_OUT", "warm_up"]

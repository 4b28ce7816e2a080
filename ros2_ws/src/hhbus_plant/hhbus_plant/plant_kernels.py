"""The step frame the quasi-static plants share, compiled (numba; issue 26 part 1b, docs/plant_kernels.md).

`Plant.step` (section 7.3/7.4, forward Euler) is a frame around a powertrain: the commands'
checks (`commands`), the pedals' demand, the powertrain of the transmission (the quasi-static
HST, the electric bus, the power split: each kernel module's own), then the road load (eq. 5.9,
5.10), the axle's spin drag, the vehicle's speed (eq. 5.11 with the equivalent mass), every energy of
the step, the gas's heat exchange (`accumulator.relax`), the battery (`battery.Battery.step`, the
Rint circuit) and the step's PlantStateSample as one float64 row (`finish`, ROW_NAMES: the dynamic
plant's row, components.step_kernel). Each plant's step kernel has the dynamic plant's signature,

    kernel(c, n, sensor_table, battery_table, noise, state, row, scratch,
           accelerator, brake, x_m_cmd, x_p_cmd, valve_mode, enabled, road_grade)

(`n`, `sensor_table` and `noise` unused: the quasi-static plants have no substeps and ideal
sensors), so a compiled loop calls any of them by its PLANT_CODES entry. `c` is the plant's
constants array (the FRAME_CONSTANTS first, then its own), `state` the STATE_NAMES array, `scratch`
a float64 work array of at least SCRATCH_SIZE (the step's operating point, powers and flags),
`battery_table` the (3, k) table of the dynamic plant (state-of-charge points, V_oc, R).

The operations are the Python classes' in the same order and grouping (their rows recorded before
they were compiled: tests/test_plant_rows.py), Python's max/min as `_max`/`_min`.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from hhbus_plant import accumulator as ac
from hhbus_common.kernels import _max, _min
from hhbus_plant.components.step_kernel import (N_ROW, ROW_NAMES, _interpolate, _scalar_efficiency, checked_commands,
                                                pack_constants)

# the plant codes a compiled loop dispatches on (row's plant_model stays PLANT_MODEL_QUASI_STATIC = 0
# for the three quasi-static plants, as their samples say)
PLANT_DYNAMIC, PLANT_QUASI_STATIC, PLANT_ELECTRIC, PLANT_POWER_SPLIT = 0, 1, 2, 3
PLANT_CODES = {"dynamic": PLANT_DYNAMIC, "quasi_static": PLANT_QUASI_STATIC, "electric": PLANT_ELECTRIC,
               "power_split": PLANT_POWER_SPLIT}

STANDSTILL_SPEED = 1e-3  # m/s
ENERGY_TERMS = ("electric", "wheel", "brake", "road_load", "emotor_loss", "gear_loss", "pump_loss",
                "motor_loss", "differential_loss", "rotor_inertia", "accumulator_relief", "accumulator_in",
                "accumulator_out",
                # issue 13: each from its own model (charge pump, axle spin, valve A, gas heat, battery)
                "charge_pump", "differential_spin", "valve_loss", "accumulator_heat", "battery_loss",
                "battery_internal")
# the sinks of the balance besides road load, brakes and kinetic energy (Plant.energy_balance)
LOSS_TERMS = ("emotor_loss", "gear_loss", "pump_loss", "motor_loss", "differential_loss", "rotor_inertia",
              "accumulator_relief", "charge_pump", "differential_spin", "valve_loss", "accumulator_heat",
              "battery_loss")
LIMIT_NAMES = ("limit_pressure_relief", "limit_motor_speed", "limit_pump_speed", "limit_emotor_torque",
               "limit_emotor_power", "limit_emotor_speed", "limit_motor_torque")
# the operating point's fields the row takes (Plant._make_state: the point, then the overrides)
POINT_NAMES = ("pressure", "motor_speed", "motor_flow", "motor_volumetric_efficiency", "motor_mechanical_efficiency",
               "pump_speed", "pump_flow", "pump_volumetric_efficiency", "pump_mechanical_efficiency", "emotor_speed",
               "emotor_torque", "emotor_efficiency", "electric_power", "emotor_mechanical_power", "hst_efficiency",
               "total_efficiency", "pump_shaft_torque", "motor_torque")

# -- the plant's state -------------------------------------------------------------------------------
STATE_NAMES = (
    "step", "speed", "acceleration", "distance", "x_m", "x_p", "pump_speed", "pump_acceleration", "pressure",
    "mode", "last_accelerator", "last_brake", "last_x_m", "last_x_p", "gas_volume", "gas_temperature",
    "battery_state_of_charge", "battery_current", "battery_voltage", "idle_coast",
    "free_rotor_speed",   # rad/s of an e-motor off or spinning up; NaN: it follows the HST (Plant's None)
    "emotor_enabled", "violations", "rejected", "initial_kinetic",
    "ratio",              # the power split's e-motor speed / wheel speed of the last step
) + tuple(f"energy_{term}" for term in ENERGY_TERMS)
N_STATE = len(STATE_NAMES)

# -- the scratch array: the step's operating point, its powers (W) by ENERGY_TERMS, its flags, and
# WORK_SIZE slots a plant's kernel uses as it will (the quasi-static HST's operating point evaluations)
WORK_SIZE = 48
SCRATCH_NAMES = (tuple(f"point_{name}" for name in POINT_NAMES) + tuple(f"power_{t}" for t in ENERGY_TERMS)
                 + LIMIT_NAMES + ("idle_power",) + tuple(f"work_{k}" for k in range(WORK_SIZE)))
SCRATCH_SIZE = len(SCRATCH_NAMES)

# -- the frame's constants (every plant's constants array starts with these) ----------------------------
FRAME_CONSTANTS = (
    "dt", "x_min_m", "x_min_p", "max_braking_force", "wheel_radius", "wheel_inertia", "wheel_radius_squared",
    "equivalent_mass", "rolling_weight", "weight", "drag", "spin_force", "max_pressure",
    "heat_transfer", "precharge_pressure", "gas_volume_full", "polytropic_exponent", "ambient_temperature",
    "relax_decay", "gas_heat_capacity", "accumulator_capacity", "battery_capacity",
    "pedal_scale",   # the accelerator's full scale as a multiple of max_tractive_torque (1: section 7.3's)
)
for _prefix, _names in (("S_", STATE_NAMES), ("X_", SCRATCH_NAMES), ("R_", ROW_NAMES), ("F_", FRAME_CONSTANTS)):
    globals().update({_prefix + _name.upper(): _k for _k, _name in enumerate(_names)})
X_POINT, X_POWER = SCRATCH_NAMES.index("point_pressure"), SCRATCH_NAMES.index("power_electric")
X_LIMIT, S_ENERGY = SCRATCH_NAMES.index(LIMIT_NAMES[0]), STATE_NAMES.index("energy_electric")
X_WORK = SCRATCH_NAMES.index("work_0")
N_ENERGY, N_LIMITS = len(ENERGY_TERMS), len(LIMIT_NAMES)
R_LIMIT = tuple(ROW_NAMES.index(name) for name in LIMIT_NAMES)


def frame_constants(params, dt: float, x_min_p: float | None = None) -> dict:
    """The FRAME_CONSTANTS of `params` (BusParameters) at the step `dt`, as the Python plant computes
    them (the same expressions, so the same bits); `x_min_p` the pump command's lower bound (default
    the pump's minimum displacement fraction; the power split's 0)."""
    v, a = params.vehicle, params.accumulator
    weight = v.mass * v.gravity
    heat = ac.has_heat_transfer(a)
    return {
        "dt": dt, "x_min_m": params.motor.min_displacement_fraction,
        "x_min_p": params.pump.min_displacement_fraction if x_min_p is None else x_min_p,
        "max_braking_force": v.max_braking_force, "wheel_radius": v.wheel_radius, "wheel_inertia": v.wheel_inertia,
        "wheel_radius_squared": v.wheel_radius**2, "equivalent_mass": v.equivalent_mass,
        "rolling_weight": v.rolling_resistance_coefficient * weight, "weight": weight,
        "drag": 0.5 * v.air_density * v.drag_coefficient * v.frontal_area,
        "spin_force": params.differential_spin_torque / v.wheel_radius, "max_pressure": params.max_pressure,
        "heat_transfer": 1.0 if heat else 0.0, "precharge_pressure": a.precharge_pressure,
        "gas_volume_full": a.gas_volume, "polytropic_exponent": a.polytropic_exponent,
        "ambient_temperature": a.ambient_temperature,
        "relax_decay": math.exp(-dt / a.thermal_time_constant) if heat else 1.0,
        "gas_heat_capacity": ac.heat_capacity(a) if heat else 0.0, "accumulator_capacity": ac.capacity(a),
        "battery_capacity": params.battery.capacity, "pedal_scale": 1.0,
    }


def battery_table(params) -> np.ndarray:
    """The battery's (3, k) table: state-of-charge points, V_oc, R (the dynamic plant's)."""
    b = params.battery
    return np.array([b.state_of_charge_points, b.open_circuit_voltage, b.internal_resistance], dtype=np.float64)


# -- the frame ------------------------------------------------------------------------------------------

@njit(cache=True)
def commands(c, state, accelerator, brake, x_m_cmd, x_p_cmd, valve_mode, road_grade):
    """Plant._sanitize: the commands in range as they are; NaN/inf held at the last valid one,
    out of range clamped, a valve mode outside VALVE_MODES (0, 1, 2; -1 says so) DRIVE; each such
    step counted in state[S_REJECTED]. Returns (accelerator, brake, x_m_cmd, x_p_cmd, grade, mode)."""
    acc, brk, x_m_cmd, x_p_cmd, grade, requested, rejected = checked_commands(
        accelerator, brake, x_m_cmd, x_p_cmd, valve_mode, road_grade, c[F_X_MIN_M], c[F_X_MIN_P],
        state[S_LAST_ACCELERATOR], state[S_LAST_BRAKE], state[S_LAST_X_M], state[S_LAST_X_P])
    state[S_LAST_ACCELERATOR], state[S_LAST_BRAKE] = acc, brk
    state[S_LAST_X_M], state[S_LAST_X_P] = x_m_cmd, x_p_cmd
    if rejected:
        state[S_REJECTED] += 1.0
    return acc, brk, x_m_cmd, x_p_cmd, grade, requested


@njit(cache=True)
def clear(scratch):
    """The step's scratch zeroed: no point, no power, no flag, no idle power."""
    for k in range(X_WORK):
        scratch[k] = 0.0


@njit(cache=True)
def emotor_power_loss(k_cu, k_fe, k_w, p_0, torque, speed):
    """hhbus_plant.emotor.power_loss at one point: k_cu T^2 + k_fe |w|^1.5 + k_w |w|^3 + P_0 (W)."""
    speed = abs(speed)
    return k_cu * (torque * torque) + k_fe * speed ** 1.5 + k_w * speed ** 3.0 + p_0


@njit(cache=True)
def emotor_max_torque(max_power, max_torque, envelope_speed, speed):
    """hhbus_plant.emotor.scalar_max_torque (`envelope_speed` = max_speed (1 + 1e-9)), N*m."""
    speed = abs(speed)
    torque = max_power / (speed if speed > 1e-9 else 1e-9)
    if not torque < max_torque:
        torque = max_torque
    return torque if speed <= envelope_speed else 0.0


scalar_efficiency = _scalar_efficiency   # the dynamic plant's (emotor.scalar_efficiency at one point): one source


BRENT_RTOL, BRENT_ITERATIONS = 8.881784197001252e-16, 100   # scipy.optimize.brentq's defaults (4 eps, 100)


@njit(cache=True)
def brent_step(xpre, xcur, xblk, fpre, fcur, fblk, spre, scur, xtol):
    """One iteration of scipy.optimize.brentq (scipy's brentq.c loop body, step for step) up to its
    next evaluation: returns (converged, xpre, xcur, xblk, fpre, fcur, fblk, spre, scur). Converged:
    xcur is the root; else xcur is the next point, whose f the caller puts in fcur before the next
    call. Start with xpre, xcur = a, b, their f values (neither zero, of opposite signs), the rest 0."""
    if fpre != 0.0 and fcur != 0.0 and math.copysign(1.0, fpre) != math.copysign(1.0, fcur):
        xblk, fblk = xpre, fpre
        spre = scur = xcur - xpre
    if abs(fblk) < abs(fcur):
        xpre, xcur, xblk = xcur, xblk, xcur
        fpre, fcur, fblk = fcur, fblk, fcur
    delta = (xtol + BRENT_RTOL * abs(xcur)) / 2
    sbis = (xblk - xcur) / 2
    if fcur == 0.0 or abs(sbis) < delta:
        return True, xpre, xcur, xblk, fpre, fcur, fblk, spre, scur
    if abs(spre) > delta and abs(fcur) < abs(fpre):
        if xpre == xblk:   # interpolate
            stry = -fcur * (xcur - xpre) / (fcur - fpre)
        else:   # extrapolate
            dpre = (fpre - fcur) / (xpre - xcur)
            dblk = (fblk - fcur) / (xblk - xcur)
            stry = -fcur * (fblk * dblk - fpre * dpre) / (dblk * dpre * (fblk - fpre))
        bound = 3 * abs(sbis) - delta
        if 2 * abs(stry) < (abs(spre) if abs(spre) < bound else bound):   # good short step
            spre, scur = scur, stry
        else:
            spre = scur = sbis
    else:
        spre = scur = sbis
    xpre, fpre = xcur, fcur
    if abs(scur) > delta:
        xcur += scur
    else:
        xcur += delta if sbis > 0 else -delta
    return False, xpre, xcur, xblk, fpre, fcur, fblk, spre, scur


@njit(cache=True)
def accumulator_pressure(c, volume, temperature):
    """Plant.accumulator_pressure: accumulator.gas_pressure with heat transfer, else pressure_at (Pa)."""
    if c[F_HEAT_TRANSFER] != 0.0:
        return c[F_PRECHARGE_PRESSURE] * (temperature / c[F_AMBIENT_TEMPERATURE]) * (c[F_GAS_VOLUME_FULL] / volume)
    return c[F_PRECHARGE_PRESSURE] * (c[F_GAS_VOLUME_FULL] / volume) ** c[F_POLYTROPIC_EXPONENT]


@njit(cache=True)
def stored_energy(c, pressure):
    """accumulator.stored_energy at one pressure (J)."""
    n, p_0, v_0 = c[F_POLYTROPIC_EXPONENT], c[F_PRECHARGE_PRESSURE], c[F_GAS_VOLUME_FULL]
    if n == 1.0:
        return p_0 * v_0 * math.log(pressure / p_0)
    return (pressure * (v_0 * (p_0 / pressure) ** (1.0 / n)) - p_0 * v_0) / (n - 1.0)


@njit(cache=True)
def accumulator_energy(c, pressure, volume):
    """Plant.accumulator_energy: the gas's internal energy above precharge with heat transfer, else
    eq. 5.8's work (J)."""
    if c[F_HEAT_TRANSFER] != 0.0:
        return (pressure * volume - c[F_PRECHARGE_PRESSURE] * c[F_GAS_VOLUME_FULL]) / (c[F_POLYTROPIC_EXPONENT] - 1.0)
    return stored_energy(c, pressure)


@njit(cache=True)
def finish(c, battery_table, state, row, scratch, torque, brake_command, demand, grade, acc, brk, mode):
    """Plant.step after the powertrain: road load, the axle's spin drag (blended with the brakes),
    the speed (hill hold at rest, the brakes stopping the bus within the step), the step's energies,
    the gas's heat exchange, the battery at its terminals, the totals, the state advanced and the
    step's row (Plant._make_state). `scratch` holds the powertrain's point, powers and flags."""
    dt, r_w = c[F_DT], c[F_WHEEL_RADIUS]
    speed = state[S_SPEED]
    # hhbus_plant.vehicle.road_load's scalar path
    rolling = c[F_ROLLING_WEIGHT] * math.cos(grade) if speed > 1e-3 else 0.0
    resisting = rolling + c[F_DRAG] * speed * speed + c[F_WEIGHT] * math.sin(grade)
    spin = c[F_SPIN_FORCE] if speed > STANDSTILL_SPEED else 0.0
    if spin > 0.0:
        brake_command = _max(brake_command - spin, 0.0)
        resisting_total = resisting + spin
    else:
        resisting_total = resisting
    drive_force = torque / r_w - resisting_total
    m_eq = c[F_EQUIVALENT_MASS]
    if speed <= STANDSTILL_SPEED and drive_force <= brake_command:
        acceleration = 0.0
        brake_force = _max(drive_force, 0.0)
    else:
        acceleration = (drive_force - brake_command) / m_eq
        brake_force = brake_command
        if speed + acceleration * dt < 0.0:
            acceleration = -speed / dt
            brake_force = _max(drive_force - m_eq * acceleration, 0.0)
    new_speed = _max(speed + acceleration * dt, 0.0)
    mean_speed = 0.5 * (speed + new_speed)
    scratch[X_POWER_WHEEL] = _max(torque, 0.0) * mean_speed / r_w
    scratch[X_POWER_BRAKE] = brake_force * mean_speed
    scratch[X_POWER_ROAD_LOAD] = resisting * mean_speed
    scratch[X_POWER_DIFFERENTIAL_SPIN] = spin * mean_speed
    temperature = state[S_GAS_TEMPERATURE]
    if c[F_HEAT_TRANSFER] != 0.0:   # accumulator.relax
        t_0 = c[F_AMBIENT_TEMPERATURE]
        t_new = t_0 + (temperature - t_0) * c[F_RELAX_DECAY]
        scratch[X_POWER_ACCUMULATOR_HEAT] = c[F_GAS_HEAT_CAPACITY] * (temperature - t_new) / dt
        temperature = t_new
        state[S_GAS_TEMPERATURE] = temperature
    # the battery at its terminals (battery.Battery.step: the Rint circuit, then the state of charge)
    count = battery_table.shape[1]
    soc = state[S_BATTERY_STATE_OF_CHARGE]
    v_oc = _interpolate(soc, battery_table[0], battery_table[1], count)
    r = _interpolate(soc, battery_table[0], battery_table[2], count)
    power = scratch[X_POWER_ELECTRIC]
    if r == 0.0:
        current = power / v_oc
    else:
        p_max = v_oc * v_oc / (4.0 * r)
        if power > p_max:
            power = p_max
        current = 2.0 * power / (v_oc + math.sqrt(_max(v_oc * v_oc - 4.0 * r * power, 0.0)))
    scratch[X_POWER_BATTERY_LOSS] = r * current * current
    scratch[X_POWER_BATTERY_INTERNAL] = v_oc * current
    state[S_BATTERY_CURRENT], state[S_BATTERY_VOLTAGE] = current, v_oc - r * current
    state[S_BATTERY_STATE_OF_CHARGE] = _min(_max(soc - current * dt / c[F_BATTERY_CAPACITY], 0.0), 1.0)
    state[S_IDLE_COAST] += scratch[X_IDLE_POWER] * dt
    for k in range(N_ENERGY):
        state[S_ENERGY + k] += scratch[X_POWER + k] * dt
    state[S_ACCELERATION] = acceleration
    state[S_DISTANCE] += mean_speed * dt
    state[S_SPEED] = new_speed
    state[S_STEP] += 1.0
    flagged = False
    for k in range(N_LIMITS):
        if scratch[X_LIMIT + k] != 0.0:
            flagged = True
    if flagged:
        state[S_VIOLATIONS] += 1.0
    state[S_MODE] = mode
    # the step's PlantStateSample (Plant._make_state)
    pressure = scratch[X_POINT_PRESSURE]
    if not math.isfinite(pressure):
        pressure = c[F_MAX_PRESSURE]
    volume = state[S_GAS_VOLUME]
    acc_pressure = accumulator_pressure(c, volume, temperature)
    step = state[S_STEP]
    row[R_STEP], row[R_TIME] = step, step * dt
    row[R_VEHICLE_SPEED], row[R_VEHICLE_ACCELERATION] = new_speed, acceleration
    row[R_DISTANCE], row[R_ROAD_GRADE] = state[S_DISTANCE], grade
    row[R_ACCELERATOR_PEDAL], row[R_BRAKE_PEDAL] = acc, brk
    row[R_TRACTIVE_FORCE] = torque / r_w - c[F_WHEEL_INERTIA] * acceleration / c[F_WHEEL_RADIUS_SQUARED]
    row[R_TRACTIVE_TORQUE], row[R_TRACTIVE_TORQUE_DEMAND] = torque, demand
    row[R_FRICTION_BRAKE_FORCE], row[R_ROAD_LOAD_FORCE] = brake_force, resisting
    row[R_MOTOR_SPEED], row[R_MOTOR_TORQUE] = scratch[X_POINT_MOTOR_SPEED], scratch[X_POINT_MOTOR_TORQUE]
    row[R_MOTOR_DISPLACEMENT_FRACTION], row[R_MOTOR_FLOW] = state[S_X_M], scratch[X_POINT_MOTOR_FLOW]
    row[R_MOTOR_VOLUMETRIC_EFFICIENCY] = scratch[X_POINT_MOTOR_VOLUMETRIC_EFFICIENCY]
    row[R_MOTOR_MECHANICAL_EFFICIENCY] = scratch[X_POINT_MOTOR_MECHANICAL_EFFICIENCY]
    row[R_PUMP_SPEED], row[R_PUMP_TORQUE] = scratch[X_POINT_PUMP_SPEED], scratch[X_POINT_PUMP_SHAFT_TORQUE]
    row[R_PUMP_DISPLACEMENT_FRACTION], row[R_PUMP_FLOW] = state[S_X_P], scratch[X_POINT_PUMP_FLOW]
    row[R_PUMP_VOLUMETRIC_EFFICIENCY] = scratch[X_POINT_PUMP_VOLUMETRIC_EFFICIENCY]
    row[R_PUMP_MECHANICAL_EFFICIENCY] = scratch[X_POINT_PUMP_MECHANICAL_EFFICIENCY]
    row[R_PRESSURE], row[R_EMOTOR_SPEED] = pressure, scratch[X_POINT_EMOTOR_SPEED]
    row[R_EMOTOR_TORQUE], row[R_EMOTOR_EFFICIENCY] = scratch[X_POINT_EMOTOR_TORQUE], scratch[X_POINT_EMOTOR_EFFICIENCY]
    row[R_EMOTOR_ELECTRIC_POWER] = scratch[X_POINT_ELECTRIC_POWER]
    row[R_EMOTOR_MECHANICAL_POWER] = scratch[X_POINT_EMOTOR_MECHANICAL_POWER]
    row[R_HST_EFFICIENCY], row[R_TOTAL_EFFICIENCY] = scratch[X_POINT_HST_EFFICIENCY], scratch[X_POINT_TOTAL_EFFICIENCY]
    row[R_VALVE_MODE], row[R_ACCUMULATOR_PRESSURE] = mode, acc_pressure
    row[R_ACCUMULATOR_STATE_OF_CHARGE] = _min(_max(stored_energy(c, acc_pressure) / c[F_ACCUMULATOR_CAPACITY], 0.0),
                                              1.0)
    row[R_ENERGY_ELECTRIC], row[R_ENERGY_WHEEL_POSITIVE] = state[S_ENERGY_ELECTRIC], state[S_ENERGY_WHEEL]
    row[R_ENERGY_FRICTION_BRAKE] = state[S_ENERGY_BRAKE]
    row[R_ENERGY_ACCUMULATOR] = accumulator_energy(c, acc_pressure, volume)
    for k in range(N_LIMITS):
        row[R_LIMIT[k]] = 1.0 if scratch[X_LIMIT + k] != 0.0 else 0.0
    row[R_LIMIT_VIOLATIONS], row[R_REJECTED_COMMANDS] = state[S_VIOLATIONS], state[S_REJECTED]
    row[R_BATTERY_STATE_OF_CHARGE] = state[S_BATTERY_STATE_OF_CHARGE]
    row[R_BATTERY_VOLTAGE], row[R_BATTERY_CURRENT] = state[S_BATTERY_VOLTAGE], current
    row[R_ACCUMULATOR_GAS_TEMPERATURE] = temperature
    row[R_ENERGY_BATTERY_INTERNAL], row[R_ENERGY_IDLE_COAST_LOSS] = state[S_ENERGY_BATTERY_INTERNAL], state[S_IDLE_COAST]
    # the fields the quasi-static plants have no state for: PlantStateSample's defaults
    row[R_PLANT_MODEL] = 0.0   # PLANT_MODEL_QUASI_STATIC
    row[R_PRESSURE_REFERENCE], row[R_RELIEF_FLOW] = math.nan, 0.0
    row[R_LINE_STORED_ENERGY], row[R_ENERGY_RELIEF] = 0.0, 0.0
    row[R_MOTOR_DISPLACEMENT_RATE], row[R_PUMP_DISPLACEMENT_RATE] = 0.0, 0.0
    row[R_EMOTOR_SPEED_REFERENCE] = math.nan
    for k in range(R_SENSED_VEHICLE_SPEED, R_SENSED_VEHICLE_SPEED + 6):
        row[k] = math.nan


__all__ = ["ENERGY_TERMS", "FRAME_CONSTANTS", "LIMIT_NAMES", "LOSS_TERMS", "N_ROW", "N_STATE", "PLANT_CODES",
           "PLANT_DYNAMIC", "PLANT_ELECTRIC", "PLANT_POWER_SPLIT", "PLANT_QUASI_STATIC", "POINT_NAMES", "ROW_NAMES",
           "SCRATCH_NAMES", "SCRATCH_SIZE", "STANDSTILL_SPEED", "STATE_NAMES", "battery_table", "brent_step", "commands",
           "finish", "frame_constants", "pack_constants"]

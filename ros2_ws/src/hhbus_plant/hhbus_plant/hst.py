"""The coupled quasi-static HST evaluation: steps 3-13 of thesis section 5.3 (eq. 5.1-5.7, 5.12-5.20).

One evaluation, `hst_point.evaluate_point` (compiled, the plant's step), shared by the
backward solver, the optimisation maps and the forward plant: `evaluate_hst` runs it over broadcast
inputs (a whole cycle, or a (torque x speed x Dm x Dp) mesh, is one call), `evaluate_hst_point` at one.

Drive mode only (valve A closed, B up): a tractive torque <= 0 is not carried by the HST (the
friction brakes take it); this evaluation then gives zero pressure, torque and electric power at
the kinematic speeds, and the plant charges the idle and coast losses of the spinning units
itself (`hhbus_plant.idle`, issue 13). The charge pump of the closed circuit rides on the pump
shaft: its torque D_c p_c / eta_c (`ChargeParameters.pump_torque`) adds to the pump's shaft
torque whenever the HST drives. The motor's shaft torque above its rating (when the plant
enforces it, `BusParameters.motor_torque_limit`) is flagged `limit_motor_torque`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hhbus_plant import hydraulic_units as hu
from hhbus_plant import plant_kernels
from hhbus_plant import hst_point as qs   # the quasi-static plant step's own point
from hhbus_plant.components import wilson
from hhbus_plant.params import BusParameters
from hhbus_plant.vehicle import motor_speed_from_vehicle, wheel_speed

# relative tolerance on limits, so that a point exactly on an envelope is feasible
LIMIT_TOLERANCE = 1e-9


@dataclass(frozen=True)
class HstOperatingPoint:
    """Every variable of the HST at the given operating points (arrays; SI units)."""
    driving: np.ndarray              # tractive torque > 0, carried by the HST
    tractive_torque: np.ndarray      # N*m at the wheels
    wheel_speed: np.ndarray          # rad/s
    pressure: np.ndarray             # Pa
    motor_speed: np.ndarray          # rad/s
    motor_shaft_torque: np.ndarray   # N*m to the differential (T_m, eq. 5.17)
    motor_hydraulic_torque: np.ndarray  # N*m (M_m, eq. 5.3/5.5)
    motor_flow: np.ndarray           # m^3/s
    motor_volumetric_efficiency: np.ndarray
    motor_mechanical_efficiency: np.ndarray
    pump_speed: np.ndarray           # rad/s (eq. 5.12)
    pump_hydraulic_torque: np.ndarray  # N*m (M_p, eq. 5.4)
    pump_shaft_torque: np.ndarray    # N*m (T_p, eq. 5.2)
    pump_flow: np.ndarray            # m^3/s
    pump_volumetric_efficiency: np.ndarray
    pump_mechanical_efficiency: np.ndarray
    emotor_speed: np.ndarray         # rad/s (eq. 5.19)
    emotor_torque: np.ndarray        # N*m (eq. 5.1)
    emotor_efficiency: np.ndarray
    electric_power: np.ndarray       # W, battery side
    emotor_mechanical_power: np.ndarray  # W
    wheel_power: np.ndarray          # W
    hst_efficiency: np.ndarray       # motor shaft power / pump shaft power (NaN when not driving)
    total_efficiency: np.ndarray     # wheel power / electric power (NaN when not driving)
    limit_pressure_relief: np.ndarray
    limit_motor_speed: np.ndarray
    limit_pump_speed: np.ndarray
    limit_emotor_torque: np.ndarray
    limit_emotor_power: np.ndarray
    limit_emotor_speed: np.ndarray
    limit_motor_torque: np.ndarray   # motor shaft torque above its rating (issue 13)

    @property
    def any_limit(self) -> np.ndarray:
        return (self.limit_pressure_relief | self.limit_motor_speed | self.limit_pump_speed
                | self.limit_emotor_torque | self.limit_emotor_power | self.limit_emotor_speed
                | self.limit_motor_torque)

    @property
    def feasible(self) -> np.ndarray:
        return ~self.any_limit


LIMIT_NAMES = ("limit_pressure_relief", "limit_motor_speed", "limit_pump_speed",
               "limit_emotor_torque", "limit_emotor_power", "limit_emotor_speed", "limit_motor_torque")


def evaluate_hst(params: BusParameters, tractive_torque, vehicle_speed,
                 motor_displacement_fraction, pump_displacement_fraction,
                 motor_acceleration=0.0, pump_acceleration=0.0) -> HstOperatingPoint:
    """Solve the HST for tractive torque (N*m, wheels) at vehicle speed (m/s) and displacements.

    Steps of section 5.3: T_m = T_T / (N_dif eta_dif) (5.17); M_m = T_m + I_m dw_m/dt (5.3);
    dp from eq. 5.5 (`solve_motor_pressure`); Q_m (5.7) = Q_p (assumption 1) gives w_p (5.12);
    M_p (5.4); T_p = M_p + I_p dw_p/dt (5.2); w_EM = N w_p (5.19); T_EM = T_p / (N eta_g) +
    I_EM dw_EM/dt (5.1, 5.20). `motor_acceleration` and `pump_acceleration` (rad/s^2) carry the
    inertia terms; zero gives the quasi-static point of the optimisation (section 7.1). The inputs
    broadcast; every point is the plant's step's own compiled `hst_point.evaluate_point`
    (`evaluate_points`), so the maps, the backward solver and the plant evaluate the HST once.
    """
    inputs = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (
        tractive_torque, vehicle_speed, motor_displacement_fraction, pump_displacement_fraction,
        motor_acceleration, pump_acceleration)))
    shape = inputs[0].shape
    flat = [np.ascontiguousarray(a).ravel() for a in inputs]
    out = np.empty((qs.N_EVAL, flat[0].size))
    qs.evaluate_points(point_constants(params), *flat, out)
    column = dict(zip(qs.EVAL_NAMES, (row.reshape(shape) for row in out)))
    fields = {name: column[source] for name, source in _FIELD_SOURCES}
    for name in ("driving",) + LIMIT_NAMES:
        fields[name] = fields[name] != 0.0
    return HstOperatingPoint(tractive_torque=inputs[0].copy(), **fields)


def evaluate_hst_point(params: BusParameters, tractive_torque: float, vehicle_speed: float,
                       motor_displacement_fraction: float, pump_displacement_fraction: float,
                       motor_acceleration: float = 0.0, pump_acceleration: float = 0.0) -> HstOperatingPoint:
    """`evaluate_hst` at ONE operating point in plain floats (flags bools): the same compiled
    `hst_point.evaluate_point`."""
    ev = np.zeros(plant_kernels.X_WORK + qs.N_EVAL)
    t_t = float(tractive_torque)
    qs.evaluate_point(point_constants(params), ev, t_t, float(vehicle_speed), float(motor_displacement_fraction),
                      float(pump_displacement_fraction), float(motor_acceleration), float(pump_acceleration))
    column = dict(zip(qs.EVAL_NAMES, ev[plant_kernels.X_WORK:].tolist()))
    fields = {name: column[source] for name, source in _FIELD_SOURCES}
    for name in ("driving",) + LIMIT_NAMES:
        fields[name] = fields[name] != 0.0
    return HstOperatingPoint(tractive_torque=t_t, **fields)


def point_constants(params: BusParameters) -> np.ndarray:
    """`quasi_static_kernel`'s constants array of `params` (the point reads no step: dt nominal)."""
    return plant_kernels.pack_constants(qs.constants(params, _NOMINAL_DT), qs.CONSTANT_NAMES)


_NOMINAL_DT = 0.01
# HstOperatingPoint's fields (tractive_torque aside) from quasi_static_kernel.EVAL_NAMES
_FIELD_SOURCES = tuple((name, {"motor_volumetric_efficiency": "motor_volumetric",
                               "motor_mechanical_efficiency": "motor_mechanical",
                               "pump_volumetric_efficiency": "pump_volumetric",
                               "pump_mechanical_efficiency": "pump_mechanical", "pump_flow": "motor_flow"}.get(name, name))
                       for name in HstOperatingPoint.__dataclass_fields__ if name != "tractive_torque")


def max_tractive_torque(params: BusParameters, vehicle_speed):
    """The largest tractive torque at the wheels at a vehicle speed (N*m): the e-motor's maximum
    power through a 100 % efficient transmission (the thesis' Torque_traction.m), capped by the
    HST's torque capacity (full motor displacement at the pressure limit, eq. 5.5, 5.17, and the
    motor's rated shaft torque where the plant enforces it, `BusParameters.motor_torque_limit`)."""
    vehicle, motor = params.vehicle, params.motor
    if isinstance(vehicle_speed, float):  # the plant's scalar path
        w_w = vehicle_speed / vehicle.wheel_radius
        w_m = w_w * vehicle.differential_ratio
        m = hu.unit_model(motor)
        loss = wilson.torque_loss(m.viscous_per_speed, m.friction_per_pressure, m.constant, params.max_pressure, w_m)
        capacity = (min(motor.displacement * params.max_pressure - loss, params.motor_torque_limit)
                    * vehicle.differential_ratio * vehicle.differential_efficiency)
        return min(capacity, params.emotor.max_power / max(w_w, 1e-9))
    w_w = wheel_speed(vehicle, vehicle_speed)
    w_m = motor_speed_from_vehicle(vehicle, vehicle_speed)
    capacity = (np.minimum(hu.motor_torque(motor, params.max_pressure, 1.0, w_m), params.motor_torque_limit)
                * vehicle.differential_ratio * vehicle.differential_efficiency)
    with np.errstate(divide="ignore"):
        power_limited = params.emotor.max_power / np.maximum(w_w, 1e-9)
    return np.minimum(capacity, power_limited)


# --- quasi-static candidate search (section 7.1), the fast path of the optimisation maps -------------
#
# The optimisation tries every (Dm, Dp) at every (T_T, V). Evaluating `evaluate_hst` on the full
# 4-D candidate set costs ~30 array passes per candidate. In the quasi-static case (no inertia)
# the pump and e-motor side of the SAME equations is, per motor-side point, a fixed linear
# combination of functions of the pump fraction x alone (exact algebra, no approximation):
#   w_p = A / x with A = (Q_m + Q_s,p) / D_p                       (eq. 5.6 inverted, 5.12)
#   M_p = a x + b / x + k, a = D_p dp, b = C_v mu D_p |A|, k = C_f D_p dp + T_c + T_charge (eq. 5.4, Wilson;
#   T_charge = D_c p_c / eta_c, the charge pump on the pump shaft)
#   T_EM = g M_p, g = 1 / (N eta_g); w_EM = N w_p                    (eq. 5.1, 5.19, 5.20)
#   P_e = T_EM w_EM + k_cu T_EM^2 + k_fe |w_EM|^1.5 + k_w |w_EM|^3 + P_0  (emotor.electric_power)
# so P_e = C @ B(x) with B = [1, x, x^2, 1/x, 1/x^2, 1/x^1.5, 1/x^3]: one matrix product (BLAS)
# for all candidates. `candidate_search_terms` gives the coefficient rows; tests/test_maps.py
# proves P_e and every limit flag equal `evaluate_hst` (and the map build re-checks a random
# sample of candidates against `evaluate_hst` every time, so a change of the unit or e-motor
# loss model that this expansion does not follow fails loudly instead of silently).

PUMP_BASIS = ("1", "x", "x^2", "1/x", "1/x^2", "1/x^1.5", "1/x^3")


def pump_basis(pump_displacement_fraction) -> np.ndarray:
    """B(x), shape (7, n): the functions of the pump fraction x in `PUMP_BASIS` order."""
    x = np.asarray(pump_displacement_fraction, dtype=float).ravel()
    r = 1.0 / x
    return np.stack([np.ones_like(x), x, x * x, r, r * r, r * np.sqrt(r), r * r * r])


@dataclass(frozen=True)
class CandidateSearchTerms:
    """Per motor-side point (arrays of the motor-side shape): everything the pump side needs.

    electric_power_coefficients (..., 7): P_e = coefficients @ pump_basis(x);
    emotor_torque_coefficients (..., 7): T_EM likewise; mechanical_power_coefficients (..., 7):
    T_EM w_EM likewise; pump_speed_numerator A: w_p = A / x, w_EM = N A / x. motor_feasible:
    the motor-side limits (pressure, motor speed) hold and the point is driving.
    """
    electric_power_coefficients: np.ndarray
    emotor_torque_coefficients: np.ndarray
    mechanical_power_coefficients: np.ndarray
    pump_speed_numerator: np.ndarray
    motor_feasible: np.ndarray


def candidate_search_terms(params: BusParameters, tractive_torque, vehicle_speed,
                           motor_displacement_fraction) -> CandidateSearchTerms:
    """The quasi-static (no inertia) pump/e-motor side of `evaluate_hst` as basis coefficients.

    Motor side (eq. 5.17, 5.5, 5.7) through the same `hydraulic_units` functions as
    `evaluate_hst`; inputs broadcast to the motor-side shape. Drive mode only: points with a
    tractive torque <= 0 are marked not feasible (no optimum to search there).
    """
    vehicle, motor, pump, emotor = params.vehicle, params.motor, params.pump, params.emotor
    gear = params.transmission
    tractive_torque = np.asarray(tractive_torque, dtype=float)
    vehicle_speed = np.asarray(vehicle_speed, dtype=float)
    x_m = np.asarray(motor_displacement_fraction, dtype=float)
    driving = tractive_torque > 0.0
    w_m = motor_speed_from_vehicle(vehicle, vehicle_speed)
    shaft_m = np.where(driving, tractive_torque, 0.0) / (vehicle.differential_ratio * vehicle.differential_efficiency)
    pressure = np.maximum(np.where(driving, hu.solve_motor_pressure(motor, shaft_m, x_m, w_m), 0.0), 0.0)
    finite_p = np.where(np.isfinite(pressure), pressure, params.max_pressure)
    q_m = hu.motor_flow(motor, finite_p, x_m, w_m)
    tol = 1.0 + LIMIT_TOLERANCE
    motor_ok = (driving & (pressure <= params.max_pressure * tol) & (np.abs(w_m) <= motor.max_speed * tol)
                & (shaft_m <= params.motor_torque_limit * tol))

    a_num = (q_m + hu.leakage_flow(pump, finite_p)) / pump.displacement           # w_p = A / x
    abs_a = np.abs(a_num)
    a = pump.displacement * finite_p
    pm = hu.unit_model(pump)   # Wilson's coefficients (components.wilson): T_l = c_w |A| / x + c_p dp + T_c
    b = pm.viscous_per_speed * abs_a
    k = pm.friction_per_pressure * finite_p + pm.constant + params.charge.pump_torque
    g = 1.0 / (gear.gear_ratio * gear.gear_efficiency)
    n = gear.gear_ratio
    kcu = emotor.copper_loss_coefficient * g * g
    gna = g * n * a_num
    zero = np.zeros_like(a * a_num)
    a, b, k, gna, abs_a = np.broadcast_arrays(a, b, k, gna, abs_a)
    # T_EM w_EM = g N A (a + b/x^2 + k/x)
    mech = np.stack([gna * a, zero, zero, gna * k, gna * b, zero, zero], axis=-1)
    # k_cu g^2 (a x + b/x + k)^2 + k_fe |N A|^1.5 x^-1.5 + k_w |N A|^3 x^-3 + P_0
    w_em_num = n * abs_a
    loss = np.stack([kcu * (k * k + 2.0 * a * b) + emotor.constant_loss, kcu * 2.0 * a * k, kcu * a * a,
                     kcu * 2.0 * b * k, kcu * b * b, emotor.iron_loss_coefficient * w_em_num ** 1.5,
                     emotor.windage_loss_coefficient * w_em_num ** 3], axis=-1)
    torque = np.stack([g * k, g * a, zero, g * b, zero, zero, zero], axis=-1)
    return CandidateSearchTerms(electric_power_coefficients=mech + loss, emotor_torque_coefficients=torque,
                                mechanical_power_coefficients=mech, pump_speed_numerator=a_num,
                                motor_feasible=np.broadcast_to(motor_ok, a_num.shape))


def candidate_pump_limits(params: BusParameters, pump_speed_numerator, emotor_torque, mechanical_power,
                          pump_displacement_fraction):
    """Feasibility of the pump/e-motor side of candidates (all inputs broadcast, e.g. A of shape
    (M, 1) against x of shape (nDp,)): pump speed, e-motor speed, torque and power limits, with
    `evaluate_hst`'s tolerance."""
    tol = 1.0 + LIMIT_TOLERANCE
    r = 1.0 / np.asarray(pump_displacement_fraction, dtype=float)
    speed_cap = min(params.pump.max_speed, params.emotor.max_speed / params.transmission.gear_ratio)
    # |w_p| = |A| / x <= w_p,max and |w_EM| = N |A| / x <= w_EM,max, both as a bound on |A| / x
    ok = np.abs(pump_speed_numerator) * r <= speed_cap * tol
    ok &= np.abs(emotor_torque) <= params.emotor.max_torque * tol
    ok &= np.abs(mechanical_power) <= params.emotor.max_power * tol
    return ok

"""The hydro-mechanical power-split transmission (issue 17, the thesis' future work 7). Vectorised.

Input-coupled (Kress 1968; maps/power_split.yaml and docs/power_split.md argue it): the e-motor
drives the carrier C of a simple planetary set and, through the e-motor/pump gear (eq. 5.19's N),
unit A (the PVW 250); unit B (the HVM 165) drives the sun S through a gear; the ring R is the
output, through a reduction to the differential (eq. 5.13-5.17). The same unit loss models
(`hydraulic_units`, eq. 5.4-5.7, Wilson), e-motor (`emotor`, eq. 5.1) and vehicle (`vehicle`).

Kinematics (Willis, stationary ratio i0 = -k, k = z_R/z_S): w_S = -k w_R + (1 + k) w_C. The
mechanical point (w_S = 0, the variator at zero flow) is nu_m = w_R/w_C = (1 + k)/k; there a brake
holds the sun and a clutch frees unit A (`evaluate_lockup`): a purely mechanical train. Above it
(nu > nu_m) unit B turns the sun backwards and adds speed: the power splits, the hydraulic branch
carries P_h = P_R (1 - nu_m/nu) (Kress' input-coupled relation; `hydraulic_power_fraction`). Below it
P_h < 0: power circulates (unit B would pump, unit A motor); the units here do not reverse, so that
side is not reachable and is flagged `limit_circulating` (docs/power_split.md, the check).

Torques (Mueller's basic-efficiency method): T_R = k eta0^s T_S with s = +1 when the sun drives in
the carrier frame (T_S (w_S - w_C) > 0), -1 otherwise; T_C = -(T_S + T_R) (torques applied to the
set, sum zero in steady state). Unit B delivers |T_S| through its gear; unit A's flow feeds unit B
(Q_A = Q_B, assumption 1 of section 5.3), and the e-motor speed that satisfies it is exact: the
pressure (eq. 5.5 at unit B), both leakages and unit B's speed are affine in the e-motor speed.
"""
from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hhbus_common.data_directory import DataDirectory
from hhbus_common.errors import ParameterError
from hhbus_plant import emotor as em
from hhbus_plant import hydraulic_units as hu
from hhbus_plant.components import wilson
from hhbus_plant.hst import LIMIT_TOLERANCE, HstOperatingPoint
from hhbus_plant.params import BusParameters, _read_yaml, _section, _values

POWER_SPLIT_FILE = "power_split.yaml"
COUPLINGS = ("input",)
_SCHEMA = {  # key: (factor to SI, low, high)
    "ring_to_sun_teeth_ratio": (1.0, 1.2, 6.0), "basic_efficiency": (1.0, 0.9, 1.0),
    "output_ratio": (1.0, 0.5, 20.0), "output_efficiency": (1.0, 0.8, 1.0),
    "sun_gear_ratio": (1.0, 0.02, 5.0), "sun_gear_efficiency": (1.0, 0.8, 1.0),
    "lockup_below_fraction": (1.0, 0.0, 0.5), "min_regeneration_speed": (1.0, 0.0, 10.0),
}


@dataclass(frozen=True)
class PowerSplitParameters:
    """maps/power_split.yaml in SI (docs/power_split.md argues each ratio)."""
    coupling: str
    ring_to_sun_teeth_ratio: float  # k = -i0
    basic_efficiency: float  # eta0, sun-planet-ring meshes in the carrier frame
    output_ratio: float  # ring speed / differential input speed
    output_efficiency: float
    sun_gear_ratio: float  # unit B speed / sun speed
    sun_gear_efficiency: float
    lockup_below_fraction: float  # unit A fraction below which the train locks up
    min_regeneration_speed: float  # m/s
    source_path: str = ""
    source_hash: str = ""

    @property
    def mechanical_point(self) -> float:
        """nu_m = w_R / w_C with the sun held: (1 + k)/k."""
        return (1.0 + self.ring_to_sun_teeth_ratio) / self.ring_to_sun_teeth_ratio

    @property
    def planetary_efficiency_locked(self) -> float:
        """Carrier -> ring efficiency with the sun held, Mueller's (1 + k)/(k + 1/eta0)."""
        k = self.ring_to_sun_teeth_ratio
        return (1.0 + k) / (k + 1.0 / self.basic_efficiency)


def load_power_split(directory=None) -> PowerSplitParameters:
    """power_split.yaml of `directory` (a DataDirectory or path; default maps/); ParameterError names key."""
    path = Path(DataDirectory.resolve(directory, check=False).root) / POWER_SPLIT_FILE
    data = _read_yaml(path)
    section = dict(_section(data, path, "power_split"))
    coupling = section.pop("coupling", None)
    if coupling not in COUPLINGS:
        raise ParameterError(f"{path}: key 'power_split.coupling' = {coupling!r} must be one of {', '.join(COUPLINGS)}")
    values = _values(section, path, "power_split", _SCHEMA)
    return PowerSplitParameters(coupling=coupling, source_path=str(path),
                                source_hash=hashlib.sha256(path.read_bytes()).hexdigest(), **values)


@dataclass(frozen=True)
class PowerSplitPoint(HstOperatingPoint):
    """`HstOperatingPoint` of the power split: `motor_*` is unit B (on the sun), `pump_*` unit A (on
    the input shaft), `hst_efficiency` the variator's (unit B shaft power / unit A shaft power, NaN
    when locked up); plus the planetary set and the power split itself."""
    lockup: np.ndarray               # the mechanical mode (sun braked, unit A declutched)
    sun_speed: np.ndarray            # rad/s (negative: the power-splitting side)
    ring_torque: np.ndarray          # N*m the ring delivers to the output reduction
    hydraulic_power: np.ndarray      # W through the variator (P_S = T_S w_S; < 0 would circulate)
    hydraulic_power_fraction: np.ndarray  # P_h / ring power (Kress: 1 - nu_m/nu)
    planetary_loss: np.ndarray       # W, the meshes (Mueller)
    gear_loss: np.ndarray            # W, planetary + output reduction + unit A and unit B gears
    pump_loss: np.ndarray            # W, unit A (torque loss x speed + p x leakage)
    motor_loss: np.ndarray           # W, unit B
    charge_pump: np.ndarray          # W, on unit A's shaft
    differential_loss: np.ndarray    # W
    limit_circulating: np.ndarray    # the commanded displacements would need circulating power

    @property
    def any_limit(self) -> np.ndarray:
        return super().any_limit | self.limit_circulating


def mechanical_ratio(ps: PowerSplitParameters, params: BusParameters) -> float:
    """E-motor speed / wheel speed at the mechanical point: N_dif i_out / nu_m."""
    return params.vehicle.differential_ratio * ps.output_ratio / ps.mechanical_point


def gear_train_efficiency(ps: PowerSplitParameters, params: BusParameters) -> float:
    """Wheel power / e-motor shaft power of the locked-up train: planetary x reduction x differential."""
    return ps.planetary_efficiency_locked * ps.output_efficiency * params.vehicle.differential_efficiency


def hydraulic_power_fraction(ps: PowerSplitParameters, speed_ratio):
    """Kress' input-coupled relation P_h / P_out = 1 - nu_m / nu (nu = w_R / w_C): in (0, 1) on the
    splitting side nu > nu_m, 0 at the mechanical point, negative (circulating power) below it."""
    return 1.0 - ps.mechanical_point / np.asarray(speed_ratio, dtype=float)


def planetary_torques(ps: PowerSplitParameters, ring_torque, sun_speed, carrier_speed):
    """(T_S, T_R, T_C) applied to the set for the ring delivering `ring_torque` (N*m), Mueller's method."""
    k, eta0 = ps.ring_to_sun_teeth_ratio, ps.basic_efficiency
    t_r = -np.asarray(ring_torque, dtype=float)
    sun_drives = (t_r / k) * (np.asarray(sun_speed, dtype=float) - carrier_speed) >= 0.0
    t_s = t_r / (k * np.where(sun_drives, eta0, 1.0 / eta0))
    return t_s, t_r, -(t_s + t_r)


def _ring_torque(ps: PowerSplitParameters, params: BusParameters, tractive_torque):
    """Torque the ring delivers for `tractive_torque` at the wheels (eq. 5.17 through the reduction;
    braking: the wheels drive it back, the efficiencies inverted)."""
    v = params.vehicle
    t = np.asarray(tractive_torque, dtype=float)
    eta = v.differential_efficiency * ps.output_efficiency
    return np.where(t >= 0.0, t / eta, t * eta) / (v.differential_ratio * ps.output_ratio)


def _point(ps, params, *, driving, active=None, tractive_torque, wheel_speed, emotor_speed, emotor_torque,
           emotor_acceleration, t_s, t_r, t_c, w_s, w_r, pressure=0.0, motor_speed=0.0, motor_shaft_torque=0.0,
           motor_hydraulic_torque=0.0, motor_flow=0.0, motor_eff=None, pump_speed=0.0, pump_hydraulic_torque=0.0,
           pump_shaft_torque=0.0, pump_flow=0.0, pump_eff=None, pump_loss=0.0, motor_loss=0.0, charge_pump=0.0,
           unit_gear_loss=0.0, limits=None, lockup=True):
    """Assemble a `PowerSplitPoint`: e-motor power and losses, efficiencies, limit flags."""
    e, v = params.emotor, params.vehicle
    motor_shaft_torque, pump_shaft_torque = np.asarray(motor_shaft_torque, float), np.asarray(pump_shaft_torque, float)
    active = driving if active is None else active
    t_em = emotor_torque + e.inertia * emotor_acceleration
    p_elec = np.where(active, em.electric_power(e, t_em, emotor_speed), 0.0)
    p_mech = t_em * emotor_speed
    wheel_power = np.where(driving, tractive_torque * wheel_speed, 0.0)
    ring_power = -t_r * w_r
    planetary_loss = t_s * w_s + t_r * w_r + t_c * emotor_speed
    forward = np.asarray(tractive_torque) >= 0.0  # power to the wheels; braking: from them, the losses on the way back
    output_loss = np.abs(ring_power) * np.where(forward, 1.0 - ps.output_efficiency, 1.0 / ps.output_efficiency - 1.0)
    differential_loss = np.abs(tractive_torque * wheel_speed) * np.where(
        forward, 1.0 / v.differential_efficiency - 1.0, 1.0 - v.differential_efficiency)
    with np.errstate(divide="ignore", invalid="ignore"):
        fraction = np.where(ring_power != 0.0, t_s * w_s / ring_power, 0.0)
        variator = np.where(driving & ~np.asarray(lockup) & (pump_shaft_torque * pump_speed > 0),
                            motor_shaft_torque * motor_speed / (pump_shaft_torque * pump_speed), np.nan)
        total = np.where(driving & (p_elec > 0), wheel_power / p_elec, np.nan)
    tol = 1.0 + LIMIT_TOLERANCE
    flags = dict(limit_pressure_relief=False, limit_motor_speed=False, limit_pump_speed=False,
                 limit_motor_torque=False, limit_circulating=False)
    flags.update(limits or {})
    flags.update(limit_emotor_speed=driving & (np.abs(emotor_speed) > e.max_speed * tol),
                 limit_emotor_torque=driving & (np.abs(t_em) > e.max_torque * tol),
                 limit_emotor_power=driving & (np.abs(p_mech) > e.max_power * tol))
    zero = 0.0 * np.asarray(wheel_speed)
    motor_eff = motor_eff or hu.UnitEfficiency(zero, zero, zero)
    pump_eff = pump_eff or hu.UnitEfficiency(zero, zero, zero)
    shape = np.broadcast(tractive_torque, wheel_speed, emotor_speed, pressure).shape
    full = (lambda a: np.broadcast_to(a, shape)) if shape else (lambda a: np.asarray(a))
    return PowerSplitPoint(
        driving=full(driving), tractive_torque=full(tractive_torque), wheel_speed=full(wheel_speed),
        pressure=full(pressure), motor_speed=full(motor_speed), motor_shaft_torque=full(motor_shaft_torque),
        motor_hydraulic_torque=full(motor_hydraulic_torque), motor_flow=full(motor_flow),
        motor_volumetric_efficiency=full(motor_eff.volumetric), motor_mechanical_efficiency=full(motor_eff.mechanical),
        pump_speed=full(pump_speed), pump_hydraulic_torque=full(pump_hydraulic_torque),
        pump_shaft_torque=full(pump_shaft_torque), pump_flow=full(pump_flow),
        pump_volumetric_efficiency=full(pump_eff.volumetric), pump_mechanical_efficiency=full(pump_eff.mechanical),
        emotor_speed=full(emotor_speed), emotor_torque=full(t_em), emotor_efficiency=full(em.efficiency(e, t_em, emotor_speed)),
        electric_power=full(p_elec), emotor_mechanical_power=full(p_mech), wheel_power=full(wheel_power),
        hst_efficiency=full(variator), total_efficiency=full(total),
        **{name: full(value) for name, value in flags.items()},
        lockup=full(lockup), sun_speed=full(w_s), ring_torque=full(-t_r), hydraulic_power=full(t_s * w_s),
        hydraulic_power_fraction=full(fraction), planetary_loss=full(planetary_loss),
        gear_loss=full(planetary_loss + output_loss + unit_gear_loss), pump_loss=full(pump_loss),
        motor_loss=full(motor_loss), charge_pump=full(charge_pump), differential_loss=full(differential_loss))


def evaluate_lockup(params: BusParameters, ps: PowerSplitParameters, tractive_torque, vehicle_speed,
                    emotor_acceleration=0.0) -> PowerSplitPoint:
    """The mechanical mode: sun braked, unit A declutched; the e-motor drives (or, for a negative
    tractive torque, brakes) the wheels through planetary, reduction and differential alone."""
    v = params.vehicle
    t = np.asarray(tractive_torque, dtype=float)
    w_w = np.asarray(vehicle_speed, dtype=float) / v.wheel_radius
    w_r = w_w * v.differential_ratio * ps.output_ratio
    w_c = w_r / ps.mechanical_point
    t_s, t_r, t_c = planetary_torques(ps, _ring_torque(ps, params, t), 0.0, w_c)
    return _point(ps, params, driving=t > 0.0, active=t != 0.0, tractive_torque=t, wheel_speed=w_w, emotor_speed=w_c,
                  emotor_torque=t_c, emotor_acceleration=emotor_acceleration, t_s=t_s, t_r=t_r, t_c=t_c,
                  w_s=0.0 * w_c, w_r=w_r, lockup=True)


def evaluate_lockup_point(params: BusParameters, ps: PowerSplitParameters, tractive_torque: float,
                          vehicle_speed: float, emotor_acceleration: float = 0.0) -> PowerSplitPoint:
    """`evaluate_lockup` for ONE operating point in plain floats (the plant's step, several times
    faster than numpy on 0-d arrays). Same equations, same results: tests/test_power_split.py checks
    it against `evaluate_lockup`, limits included."""
    v, e = params.vehicle, params.emotor
    t, k, eta0 = float(tractive_torque), ps.ring_to_sun_teeth_ratio, ps.basic_efficiency
    w_w = float(vehicle_speed) / v.wheel_radius
    w_r = w_w * v.differential_ratio * ps.output_ratio
    w_c = w_r / ps.mechanical_point
    forward = t >= 0.0
    eta = v.differential_efficiency * ps.output_efficiency
    t_ring = (t / eta if forward else t * eta) / (v.differential_ratio * ps.output_ratio)
    t_r = -t_ring
    t_s = t_r / (k * (eta0 if (t_r / k) * (0.0 - w_c) >= 0.0 else 1.0 / eta0))
    t_c = -(t_s + t_r)
    driving, active = t > 0.0, t != 0.0
    t_em = t_c + e.inertia * emotor_acceleration
    a_w = abs(w_c)
    p_loss = e.copper_loss_coefficient * t_em * t_em + e.iron_loss_coefficient * a_w**1.5 \
        + e.windage_loss_coefficient * a_w**3 + e.constant_loss  # emotor.power_loss
    p_mech = t_em * w_c
    electric = p_mech + p_loss  # emotor.electric_power
    p_elec = electric if active else 0.0
    if p_mech > 0:  # emotor.efficiency
        eta_em = min(max(p_mech / electric, 0.0), 1.0) if electric > 0 else 0.0
    elif p_mech < 0:
        eta_em = min(max(electric / p_mech, 0.0), 1.0)
    else:
        eta_em = 0.0
    wheel_power = t * w_w if driving else 0.0
    ring_power = -t_r * w_r
    planetary_loss = t_r * w_r + t_c * w_c
    output_loss = abs(ring_power) * ((1.0 - ps.output_efficiency) if forward else (1.0 / ps.output_efficiency - 1.0))
    differential_loss = abs(t * w_w) * ((1.0 / v.differential_efficiency - 1.0) if forward
                                        else (1.0 - v.differential_efficiency))
    tol = 1.0 + LIMIT_TOLERANCE
    zero = 0.0
    return PowerSplitPoint(
        driving=driving, tractive_torque=t, wheel_speed=w_w, pressure=zero, motor_speed=zero,
        motor_shaft_torque=zero, motor_hydraulic_torque=zero, motor_flow=zero, motor_volumetric_efficiency=zero,
        motor_mechanical_efficiency=zero, pump_speed=zero, pump_hydraulic_torque=zero, pump_shaft_torque=zero,
        pump_flow=zero, pump_volumetric_efficiency=zero, pump_mechanical_efficiency=zero, emotor_speed=w_c,
        emotor_torque=t_em, emotor_efficiency=eta_em, electric_power=p_elec, emotor_mechanical_power=p_mech,
        wheel_power=wheel_power, hst_efficiency=math.nan,
        total_efficiency=wheel_power / p_elec if driving and p_elec > 0 else math.nan,
        limit_pressure_relief=False, limit_motor_speed=False, limit_pump_speed=False,
        limit_emotor_torque=driving and abs(t_em) > e.max_torque * tol,
        limit_emotor_power=driving and abs(p_mech) > e.max_power * tol,
        limit_emotor_speed=driving and a_w > e.max_speed * tol, limit_motor_torque=False, limit_circulating=False,
        lockup=True, sun_speed=zero, ring_torque=t_ring, hydraulic_power=zero,
        hydraulic_power_fraction=zero, planetary_loss=planetary_loss, gear_loss=planetary_loss + output_loss,
        pump_loss=zero, motor_loss=zero, charge_pump=zero, differential_loss=differential_loss)


def evaluate_split(params: BusParameters, ps: PowerSplitParameters, tractive_torque, vehicle_speed,
                   motor_displacement_fraction, pump_displacement_fraction, emotor_acceleration=0.0) -> PowerSplitPoint:
    """The power-splitting mode for a driving tractive torque (N*m at the wheels, > 0) at unit B's
    (`motor_`) and unit A's (`pump_`) displacement fractions. The e-motor speed follows from the
    flow balance Q_A = Q_B exactly (module docstring); eq. 5.4-5.7 at both units, eq. 5.1 at the e-motor."""
    v, a_unit, b_unit, gear = params.vehicle, params.pump, params.motor, params.transmission
    k = ps.ring_to_sun_teeth_ratio
    t = np.asarray(tractive_torque, dtype=float)
    x_b = np.asarray(motor_displacement_fraction, dtype=float)
    x_a = np.asarray(pump_displacement_fraction, dtype=float)
    driving = t > 0.0
    w_w = np.asarray(vehicle_speed, dtype=float) / v.wheel_radius
    w_r = w_w * v.differential_ratio * ps.output_ratio
    t_ring = _ring_torque(ps, params, np.where(driving, t, 0.0))
    t_s = -t_ring / (k * ps.basic_efficiency)  # the sun drives in the carrier frame on this side
    b_torque = np.abs(t_s) / (ps.sun_gear_ratio * ps.sun_gear_efficiency)  # unit B's shaft torque
    # exact e-motor speed: p = p0 + (kv/e) s, s = g (k w_R - (1 + k) w_C), x_B D_B s + lam p = x_A D_A w_C / N
    am, bm = hu.unit_model(a_unit), hu.unit_model(b_unit)   # Wilson's coefficients (components.wilson)
    kv = bm.viscous_per_speed
    eff_d = x_b * bm.displacement - bm.friction_per_pressure   # wilson.motor_pressure_for_torque's x D - c_p
    lam = wilson.linear_conductance(am.leakage_conductance) + wilson.linear_conductance(bm.leakage_conductance)
    with np.errstate(divide="ignore", invalid="ignore"):
        safe = np.where(eff_d > 0.0, eff_d, 1.0)
        p0 = (b_torque + bm.constant) / safe
        alpha = x_b * b_unit.displacement + lam * kv / safe
        g = ps.sun_gear_ratio
        w_c = (alpha * g * k * w_r + lam * p0) / (x_a * a_unit.displacement / gear.gear_ratio + alpha * g * (1.0 + k))
    w_b_signed = g * (k * w_r - (1.0 + k) * w_c)  # unit B speed, positive on the splitting side
    circulating = driving & ~(w_b_signed >= 0.0)
    w_b = np.maximum(w_b_signed, 0.0)
    pressure = np.where(driving, hu.solve_motor_pressure(b_unit, b_torque, x_b, w_b), 0.0)
    finite_p = np.where(np.isfinite(pressure), np.maximum(pressure, 0.0), params.max_pressure)
    q_b = hu.motor_flow(b_unit, finite_p, x_b, w_b)
    w_a = np.where(driving, hu.pump_speed_for_flow(a_unit, q_b, finite_p, x_a), 0.0)
    w_c = np.where(driving, w_a * gear.gear_ratio, w_c)
    w_s = -w_b / g
    a_hydraulic = np.where(driving, hu.pump_torque(a_unit, finite_p, x_a, w_a), 0.0)
    charge = np.where(driving, params.charge.pump_torque, 0.0)
    a_shaft = a_hydraulic + charge
    t_a_em = a_shaft / (gear.gear_ratio * gear.gear_efficiency)
    # the planetary with the solved speeds (same side: t_s as above), T_C from the torque balance
    t_s, t_r, t_c = planetary_torques(ps, t_ring, w_s, w_c)
    pump_loss = np.where(driving, hu.torque_loss(a_unit, finite_p, w_a) * w_a + finite_p * hu.leakage_flow(a_unit, finite_p), 0.0)
    motor_loss = np.where(driving, hu.torque_loss(b_unit, finite_p, w_b) * w_b + finite_p * hu.leakage_flow(b_unit, finite_p), 0.0)
    unit_gear_loss = a_shaft * w_a * (1.0 / gear.gear_efficiency - 1.0) + b_torque * w_b * (1.0 - ps.sun_gear_efficiency)
    tol = 1.0 + LIMIT_TOLERANCE
    limits = dict(limit_pressure_relief=driving & ~(pressure <= params.max_pressure * tol),
                  limit_motor_speed=driving & (w_b > b_unit.max_speed * tol),
                  limit_pump_speed=driving & (w_a > a_unit.max_speed * tol),
                  limit_motor_torque=driving & (b_torque > params.motor_torque_limit * tol),
                  limit_circulating=circulating)
    return _point(ps, params, driving=driving, tractive_torque=t, wheel_speed=w_w, emotor_speed=w_c,
                  emotor_torque=np.where(driving, t_c + t_a_em, 0.0), emotor_acceleration=emotor_acceleration,
                  t_s=t_s, t_r=t_r, t_c=t_c, w_s=w_s, w_r=w_r, pressure=pressure, motor_speed=w_b,
                  motor_shaft_torque=np.where(driving, b_torque, 0.0), motor_hydraulic_torque=np.where(driving, b_torque, 0.0),
                  motor_flow=np.where(driving, q_b, 0.0), motor_eff=hu.motor_efficiency(b_unit, finite_p, x_b, w_b),
                  pump_speed=w_a, pump_hydraulic_torque=a_hydraulic, pump_shaft_torque=a_shaft,
                  pump_flow=np.where(driving, q_b, 0.0), pump_eff=hu.pump_efficiency(a_unit, finite_p, x_a, w_a),
                  pump_loss=pump_loss, motor_loss=motor_loss, charge_pump=charge * w_a,
                  unit_gear_loss=unit_gear_loss, limits=limits, lockup=False)


def lockup_tractive_capacity(params: BusParameters, ps: PowerSplitParameters, vehicle_speed: float,
                             braking: bool = False) -> float:
    """The largest tractive (or, `braking`, braking) torque at the wheels the e-motor's envelope gives
    through the locked-up train (N*m, >= 0): T_EM = T_T x (the train's torque factor)."""
    v, k, eta0 = params.vehicle, ps.ring_to_sun_teeth_ratio, ps.basic_efficiency
    w_c = float(vehicle_speed) / v.wheel_radius * mechanical_ratio(ps, params)
    envelope = float(em.max_torque(params.emotor, w_c))
    eta = v.differential_efficiency * ps.output_efficiency
    base = v.differential_ratio * ps.output_ratio
    factor = (1.0 + eta0 / k) * eta / base if braking else (1.0 + 1.0 / (k * eta0)) / (eta * base)
    return envelope / factor if math.isfinite(envelope) else 0.0


__all__ = ["COUPLINGS", "POWER_SPLIT_FILE", "PowerSplitParameters", "PowerSplitPoint", "evaluate_lockup",
           "evaluate_lockup_point",
           "evaluate_split", "gear_train_efficiency", "hydraulic_power_fraction", "load_power_split",
           "lockup_tractive_capacity", "mechanical_ratio", "planetary_torques"]

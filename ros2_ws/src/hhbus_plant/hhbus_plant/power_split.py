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
from hhbus_plant import power_split_kernel as psk
from hhbus_plant.hst import HstOperatingPoint
from hhbus_plant.params import BusParameters, _read_yaml, _section, _values
from hhbus_plant.plant_kernels import pack_constants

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


def _evaluate(params, ps, locked, tractive_torque, vehicle_speed, x_b, x_a, emotor_acceleration) -> PowerSplitPoint:
    """`power_split_kernel.evaluate_points` (the plant step's own point functions) over the broadcast
    inputs, as a PowerSplitPoint of arrays."""
    inputs = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (
        tractive_torque, vehicle_speed, x_b, x_a, emotor_acceleration)))
    shape = inputs[0].shape
    flat = [np.ascontiguousarray(a).ravel() for a in inputs]
    out = np.empty((psk.N_EVAL, flat[0].size))
    psk.evaluate_points(_constants(params, ps), locked, *flat, out)
    column = dict(zip(psk.EVAL_NAMES, (row.reshape(shape) for row in out)))
    fields = {name: column[source] for name, source in _FIELD_SOURCES}
    for name in _FLAGS:
        fields[name] = fields[name] != 0.0
    return PowerSplitPoint(tractive_torque=inputs[0].copy(), **fields)


def _constants(params, ps):
    """power_split_kernel's constants array (the point reads no step: dt nominal)."""
    return pack_constants(psk.split_constants(params, ps, 0.01, mechanical_ratio(ps, params)), psk.CONSTANT_NAMES)


# PowerSplitPoint's fields (tractive_torque aside) from power_split_kernel.EVAL_NAMES; its flags
_FIELD_SOURCES = tuple((name, {"motor_volumetric_efficiency": "motor_volumetric",
                               "motor_mechanical_efficiency": "motor_mechanical",
                               "pump_volumetric_efficiency": "pump_volumetric",
                               "pump_mechanical_efficiency": "pump_mechanical"}.get(name, name))
                       for name in PowerSplitPoint.__dataclass_fields__ if name != "tractive_torque")
_FLAGS = ("driving", "lockup") + tuple(name for name in PowerSplitPoint.__dataclass_fields__ if name.startswith("limit_"))


def evaluate_lockup(params: BusParameters, ps: PowerSplitParameters, tractive_torque, vehicle_speed,
                    emotor_acceleration=0.0) -> PowerSplitPoint:
    """The mechanical mode: sun braked, unit A declutched; the e-motor drives (or, for a negative
    tractive torque, brakes) the wheels through planetary, reduction and differential alone
    (`power_split_kernel.lockup_point` at every point of the broadcast inputs)."""
    return _evaluate(params, ps, True, tractive_torque, vehicle_speed, 1.0, 1.0, emotor_acceleration)


def evaluate_lockup_point(params: BusParameters, ps: PowerSplitParameters, tractive_torque: float,
                          vehicle_speed: float, emotor_acceleration: float = 0.0) -> PowerSplitPoint:
    """`evaluate_lockup` at ONE operating point in plain floats (flags bools)."""
    point = evaluate_lockup(params, ps, float(tractive_torque), float(vehicle_speed), float(emotor_acceleration))
    return PowerSplitPoint(**{name: (bool(value) if name in _FLAGS else float(value))
                              for name, value in vars(point).items()})


def evaluate_split(params: BusParameters, ps: PowerSplitParameters, tractive_torque, vehicle_speed,
                   motor_displacement_fraction, pump_displacement_fraction, emotor_acceleration=0.0) -> PowerSplitPoint:
    """The power-splitting mode for a driving tractive torque (N*m at the wheels, > 0) at unit B's
    (`motor_`) and unit A's (`pump_`) displacement fractions. The e-motor speed follows from the
    flow balance Q_A = Q_B exactly (module docstring); eq. 5.4-5.7 at both units, eq. 5.1 at the
    e-motor (`power_split_kernel.split_point`, the plant step's, at every point of the broadcast inputs)."""
    return _evaluate(params, ps, False, tractive_torque, vehicle_speed, motor_displacement_fraction,
                     pump_displacement_fraction, emotor_acceleration)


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
           "lockup_tractive_capacity", "mechanical_ratio"]

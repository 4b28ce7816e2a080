"""Axial-piston pump and motor: eq. 5.4-5.7 with Wilson's loss-coefficient model. Vectorised.

D is the unit's maximum displacement (m^3/rad) and x its displacement fraction; the losses
are referred to D, not x*D, so efficiency collapses at low displacement (DESIGN section 3):
    leakage   Q_s = C_s D dp / mu
    torque    T_l = C_v mu D w + C_f D dp + T_c
These are the thesis' efficiency_HP.m / efficiency_HM.m (here also a function of speed).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hhbus_plant.params import HydraulicUnitParameters


@dataclass(frozen=True)
class UnitEfficiency:
    total: np.ndarray
    volumetric: np.ndarray
    mechanical: np.ndarray


def leakage_flow(unit: HydraulicUnitParameters, pressure):
    """Laminar slip flow C_s D dp / mu (m^3/s); a float for a float (the plant's scalar path: the
    same operations, ~5x faster than numpy on a scalar)."""
    if type(pressure) is float:  # 0.0 if p <= 0.0 else p: np.maximum(p, 0.0), signed zero and NaN included
        return unit.slip_coefficient * unit.displacement * (0.0 if pressure <= 0.0 else pressure) / unit.oil_viscosity
    return unit.slip_coefficient * unit.displacement * np.maximum(pressure, 0.0) / unit.oil_viscosity


def torque_loss(unit: HydraulicUnitParameters, pressure, speed):
    """Viscous + Coulomb (pressure) + constant torque loss (N*m), for a turning unit; a float for
    floats (the plant's scalar path, the same operations)."""
    if type(pressure) is float and type(speed) is float:
        return (unit.viscous_coefficient * unit.oil_viscosity * unit.displacement * abs(speed)
                + unit.friction_coefficient * unit.displacement * (0.0 if pressure <= 0.0 else pressure)
                + unit.constant_torque_loss)
    speed = np.abs(np.asarray(speed, dtype=float))
    return (unit.viscous_coefficient * unit.oil_viscosity * unit.displacement * speed
            + unit.friction_coefficient * unit.displacement * np.maximum(pressure, 0.0)
            + unit.constant_torque_loss)


def pump_torque(unit: HydraulicUnitParameters, pressure, displacement_fraction, speed):
    """Hydraulic torque M_p = dp x D / eta_mp (eq. 5.4): the ideal torque plus the losses, N*m."""
    return displacement_fraction * unit.displacement * pressure + torque_loss(unit, pressure, speed)


def pump_flow(unit: HydraulicUnitParameters, pressure, displacement_fraction, speed):
    """Q_p = w x D eta_vp (eq. 5.6): the ideal flow less the leakage, m^3/s."""
    return speed * displacement_fraction * unit.displacement - leakage_flow(unit, pressure)


def pump_speed_for_flow(unit: HydraulicUnitParameters, flow, pressure, displacement_fraction):
    """The pump speed that delivers `flow` at `pressure` (eq. 5.6 inverted), rad/s."""
    return (flow + leakage_flow(unit, pressure)) / (displacement_fraction * unit.displacement)


def motor_torque(unit: HydraulicUnitParameters, pressure, displacement_fraction, speed):
    """Hydraulic torque M_m = dp x D eta_mm (eq. 5.5): the ideal torque less the losses, N*m."""
    return displacement_fraction * unit.displacement * pressure - torque_loss(unit, pressure, speed)


def motor_flow(unit: HydraulicUnitParameters, pressure, displacement_fraction, speed):
    """Q_m = w x D / eta_vm (eq. 5.7): the ideal flow plus the leakage, m^3/s."""
    return speed * displacement_fraction * unit.displacement + leakage_flow(unit, pressure)


def solve_motor_pressure(unit: HydraulicUnitParameters, hydraulic_torque, displacement_fraction, speed):
    """The pressure dp solving M_m = dp x D eta_mm(dp, x, w) (eq. 5.5; the thesis' sol_P_HM.m).

    With Wilson's losses eq. 5.5 is affine in dp, M_m = D (x - C_f) dp - C_v mu D w - T_c, so the
    root is exact: dp = (M_m + C_v mu D w + T_c) / (D (x - C_f)). Where x <= C_f the motor cannot
    produce the torque at any pressure: +inf. Pa; for M_m <= -(losses) the result is <= 0.
    """
    x = np.asarray(displacement_fraction, dtype=float)
    speed = np.abs(np.asarray(speed, dtype=float))
    numerator = (np.asarray(hydraulic_torque, dtype=float)
                 + unit.viscous_coefficient * unit.oil_viscosity * unit.displacement * speed
                 + unit.constant_torque_loss)
    effective = unit.displacement * (x - unit.friction_coefficient)
    with np.errstate(divide="ignore", invalid="ignore"):
        pressure = np.where(effective > 0.0, numerator / np.where(effective > 0.0, effective, 1.0), np.inf)
    return pressure


def pump_efficiency(unit: HydraulicUnitParameters, pressure, displacement_fraction, speed) -> UnitEfficiency:
    """Total, volumetric and mechanical efficiency of a unit pumping (efficiency_HP.m)."""
    pressure = np.asarray(pressure, dtype=float)
    x = np.asarray(displacement_fraction, dtype=float)
    speed = np.asarray(speed, dtype=float)
    ideal_flow = speed * x * unit.displacement
    ideal_torque = x * unit.displacement * pressure
    with np.errstate(divide="ignore", invalid="ignore"):
        volumetric = np.where(ideal_flow > 0, pump_flow(unit, pressure, x, speed) / ideal_flow, 0.0)
        mechanical = np.where(ideal_torque > 0, ideal_torque / pump_torque(unit, pressure, x, speed), 0.0)
    volumetric = np.clip(volumetric, 0.0, 1.0)
    mechanical = np.clip(mechanical, 0.0, 1.0)
    return UnitEfficiency(total=volumetric * mechanical, volumetric=volumetric, mechanical=mechanical)


def motor_efficiency(unit: HydraulicUnitParameters, pressure, displacement_fraction, speed) -> UnitEfficiency:
    """Total, volumetric and mechanical efficiency of a unit motoring (efficiency_HM.m)."""
    pressure = np.asarray(pressure, dtype=float)
    x = np.asarray(displacement_fraction, dtype=float)
    speed = np.asarray(speed, dtype=float)
    ideal_flow = speed * x * unit.displacement
    ideal_torque = x * unit.displacement * pressure
    with np.errstate(divide="ignore", invalid="ignore"):
        volumetric = np.where(ideal_flow > 0, ideal_flow / motor_flow(unit, pressure, x, speed), 0.0)
        mechanical = np.where(ideal_torque > 0, motor_torque(unit, pressure, x, speed) / ideal_torque, 0.0)
    volumetric = np.clip(volumetric, 0.0, 1.0)
    mechanical = np.clip(mechanical, 0.0, 1.0)
    return UnitEfficiency(total=volumetric * mechanical, volumetric=volumetric, mechanical=mechanical)

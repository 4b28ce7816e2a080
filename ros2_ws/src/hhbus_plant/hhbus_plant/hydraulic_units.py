"""Axial-piston pump and motor: eq. 5.4-5.7 with Wilson's loss-coefficient model. Vectorised.

The model is `components.wilson` (once, njit): these are its numpy API over a unit's parameters
(`HydraulicUnitParameters`, read into its `WilsonUnit` coefficients once per unit, `unit_model`).
D is the unit's maximum displacement (m^3/rad) and x its displacement fraction; the losses
are referred to D, not x*D, so efficiency collapses at low displacement (DESIGN section 3):
    leakage   Q_s = C_s D dp / mu
    torque    T_l = C_v mu D w + C_f D dp + T_c
These are the thesis' efficiency_HP.m / efficiency_HM.m (here also a function of speed).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from hhbus_plant.components import wilson
from hhbus_plant.params import HydraulicUnitParameters


@dataclass(frozen=True)
class UnitEfficiency:
    total: np.ndarray
    volumetric: np.ndarray
    mechanical: np.ndarray


@functools.lru_cache(maxsize=64)
def unit_model(unit: HydraulicUnitParameters) -> wilson.WilsonUnit:
    """The unit's Wilson coefficients (`components.wilson.coefficients`), read once per unit."""
    return wilson.coefficients(unit)


def leakage_flow(unit: HydraulicUnitParameters, pressure):
    """Laminar slip flow C_s D dp / mu (m^3/s), none below zero (`wilson.leakage_flow`); a float for
    a float (the plant's scalar path, compiled), an array for an array."""
    g = unit_model(unit).leakage_conductance
    if type(pressure) is float:
        return wilson.leakage_flow(g, pressure)
    return wilson.leakage_flow_array(unit_model(unit), pressure)


def torque_loss(unit: HydraulicUnitParameters, pressure, speed):
    """Viscous + Coulomb (pressure) + constant torque loss (N*m) of a turning unit
    (`wilson.torque_loss`); a float for floats, arrays broadcast."""
    m = unit_model(unit)
    if type(pressure) is float and type(speed) is float:
        return wilson.torque_loss(m.viscous_per_speed, m.friction_per_pressure, m.constant, pressure, speed)
    return wilson.torque_loss_array(m, pressure, speed)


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
    """The pressure dp solving M_m = dp x D eta_mm(dp, x, w) (eq. 5.5; the thesis' sol_P_HM.m):
    `wilson.motor_pressure_for_torque` at every point (exact: the model is affine in dp); +inf.
    Pa where x D <= C_f D, <= 0 for M_m <= -(losses)."""
    return wilson.motor_pressure_for_torque_array(unit_model(unit), hydraulic_torque, displacement_fraction, speed)


def _efficiency(unit: HydraulicUnitParameters, pressure, displacement_fraction, speed, pumping: bool) -> UnitEfficiency:
    volumetric, mechanical = wilson.efficiencies_array(unit_model(unit), pressure, displacement_fraction, speed,
                                                       pumping)
    return UnitEfficiency(total=volumetric * mechanical, volumetric=volumetric, mechanical=mechanical)


def pump_efficiency(unit: HydraulicUnitParameters, pressure, displacement_fraction, speed) -> UnitEfficiency:
    """Total, volumetric and mechanical efficiency of a unit pumping (efficiency_HP.m; `wilson.efficiencies`)."""
    return _efficiency(unit, pressure, displacement_fraction, speed, True)


def motor_efficiency(unit: HydraulicUnitParameters, pressure, displacement_fraction, speed) -> UnitEfficiency:
    """Total, volumetric and mechanical efficiency of a unit motoring (efficiency_HM.m; `wilson.efficiencies`)."""
    return _efficiency(unit, pressure, displacement_fraction, speed, False)

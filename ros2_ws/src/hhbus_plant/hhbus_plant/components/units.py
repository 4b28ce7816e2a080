"""The pump and the motor as their Wilson loss coefficients (eq. 5.4-5.7; `components.wilson`).

`AffineUnit` is a unit's `wilson.WilsonUnit` with its name, and its methods call the model's
functions (`components.wilson`, the one source the step kernel compiles):
    leakage   Q_s = G dp                     (G = C_s D / mu)
    torque    T_l = c_w |w| + c_p dp + T_c   (c_w = C_v mu D, c_p = C_f D)
"""
from __future__ import annotations

from dataclasses import dataclass

from hhbus_plant.components import wilson
from hhbus_plant.params import HydraulicUnitParameters


@dataclass(frozen=True)
class AffineUnit:
    """One axial-piston unit: displacement D (m^3/rad) and its loss coefficients."""

    name: str
    displacement: float  # m^3/rad, maximum
    leakage_conductance: float  # m^3/(s*Pa)
    viscous_torque_per_speed: float  # N*m*s/rad
    friction_torque_per_pressure: float  # N*m/Pa (= m^3/rad)
    constant_torque: float  # N*m

    @classmethod
    def of(cls, unit: HydraulicUnitParameters) -> "AffineUnit":
        return cls(unit.name, *wilson.coefficients(unit))

    @property
    def model(self) -> wilson.WilsonUnit:
        return wilson.WilsonUnit(self.displacement, self.leakage_conductance, self.viscous_torque_per_speed,
                                 self.friction_torque_per_pressure, self.constant_torque)

    def leakage_flow(self, pressure: float) -> float:
        """Q_s = G dp (m^3/s), none below zero pressure difference (`wilson.leakage_flow`)."""
        return wilson.leakage_flow(self.leakage_conductance, pressure)

    def torque_loss(self, pressure: float, speed: float) -> float:
        """T_l (N*m) of a turning unit (`wilson.torque_loss`)."""
        return wilson.torque_loss(self.viscous_torque_per_speed, self.friction_torque_per_pressure,
                                  self.constant_torque, pressure, speed)

    def motor_pressure_for_torque(self, hydraulic_torque: float, displacement_fraction: float,
                                  speed: float) -> float:
        """dp giving a motor's hydraulic torque M_m (eq. 5.5 inverted; `wilson.motor_pressure_for_torque`),
        Pa; inf where x D <= c_p."""
        return wilson.motor_pressure_for_torque(self.displacement, self.viscous_torque_per_speed,
                                                self.friction_torque_per_pressure, self.constant_torque,
                                                hydraulic_torque, displacement_fraction, speed)

    def efficiencies(self, pressure: float, displacement_fraction: float, speed: float,
                     pumping: bool) -> tuple[float, float]:
        """(volumetric, mechanical) efficiency of the unit pumping or motoring (`wilson.efficiencies`)."""
        return wilson.efficiencies(*self.model, pressure, displacement_fraction, speed, bool(pumping))

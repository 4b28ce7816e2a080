"""The pump and the motor as the affine coefficients of their Wilson loss model (eq. 5.4-5.7).

`hhbus_plant.hydraulic_units` is the model; it is affine in pressure and speed,
    leakage   Q_s = G dp                     (G = C_s D / mu)
    torque    T_l = c_w |w| + c_p dp + T_c   (c_w = C_v mu D, c_p = C_f D)
so its coefficients, read off the model at construction, reproduce it exactly on scalars at a
fraction of the cost of a numpy call; the construction checks that (a loss model that stops being
affine is refused, not approximated). `motor_pressure_for_torque`, `torque_loss`, `efficiencies` and the
coefficients are mirrored by `components.step_kernel` (the compiled step; tests/test_plant_kernel.py).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from hhbus_plant import hydraulic_units as hu
from hhbus_plant.params import HydraulicUnitParameters

_CHECK_POINTS = ((1.0e7, 50.0), (3.0e7, 180.0), (2.0e6, 5.0))  # (Pa, rad/s)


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
        t_c = float(hu.torque_loss(unit, 0.0, 0.0))
        p_1, w_1 = 1.0e7, 1.0e3  # Pa, rad/s: large enough that the differences keep their digits
        affine = cls(name=unit.name, displacement=unit.displacement,
                     leakage_conductance=float(hu.leakage_flow(unit, p_1)) / p_1,
                     viscous_torque_per_speed=(float(hu.torque_loss(unit, 0.0, w_1)) - t_c) / w_1,
                     friction_torque_per_pressure=(float(hu.torque_loss(unit, p_1, 0.0)) - t_c) / p_1,
                     constant_torque=t_c)
        for pressure, speed in _CHECK_POINTS:
            for ours, model in ((affine.torque_loss(pressure, speed), hu.torque_loss(unit, pressure, speed)),
                                (affine.leakage_flow(pressure), hu.leakage_flow(unit, pressure))):
                if not math.isclose(ours, float(model), rel_tol=1e-9, abs_tol=1e-15):
                    raise ValueError(f"the {unit.name}'s loss model (hhbus_plant.hydraulic_units) is not "
                                     f"affine in pressure and speed: the dynamic plant cannot use it as is")
        return affine

    def leakage_flow(self, pressure: float) -> float:
        """Q_s = G dp (m^3/s), none below zero pressure difference."""
        return self.leakage_conductance * pressure if pressure > 0.0 else 0.0

    def torque_loss(self, pressure: float, speed: float) -> float:
        """T_l (N*m) of a turning unit."""
        return (self.viscous_torque_per_speed * abs(speed)
                + self.friction_torque_per_pressure * max(pressure, 0.0) + self.constant_torque)

    def motor_pressure_for_torque(self, hydraulic_torque: float, displacement_fraction: float,
                                  speed: float) -> float:
        """dp giving a motor's hydraulic torque M_m (eq. 5.5 inverted; hu.solve_motor_pressure), Pa;
        inf where x <= C_f."""
        effective = self.displacement * displacement_fraction - self.friction_torque_per_pressure
        if effective <= 0.0:
            return math.inf
        return (hydraulic_torque + self.viscous_torque_per_speed * abs(speed) + self.constant_torque) / effective

    def efficiencies(self, pressure: float, displacement_fraction: float, speed: float,
                     pumping: bool) -> tuple[float, float]:
        """(volumetric, mechanical) efficiency of the unit pumping or motoring, as
        hu.pump_efficiency / hu.motor_efficiency define them (0 where no ideal flow or torque)."""
        ideal_flow = speed * displacement_fraction * self.displacement
        ideal_torque = displacement_fraction * self.displacement * pressure
        leak, loss = self.leakage_flow(pressure), self.torque_loss(pressure, speed)
        if pumping:
            volumetric = (ideal_flow - leak) / ideal_flow if ideal_flow > 0.0 else 0.0
            mechanical = ideal_torque / (ideal_torque + loss) if ideal_torque > 0.0 else 0.0
        else:
            volumetric = ideal_flow / (ideal_flow + leak) if ideal_flow > 0.0 else 0.0
            mechanical = (ideal_torque - loss) / ideal_torque if ideal_torque > 0.0 else 0.0
        # min(max(eta, 0.0), 1.0) each, as the built-ins keep ties (the first argument)
        volumetric = 0.0 if 0.0 > volumetric else volumetric
        mechanical = 0.0 if 0.0 > mechanical else mechanical
        return (1.0 if 1.0 < volumetric else volumetric), (1.0 if 1.0 < mechanical else mechanical)

"""Tractive-torque estimation from what a bus measures (issue 14: controllers see sensors only).

A controller on a bus has no torque sensor at the wheels; it has a line-pressure transducer, the
motor's swash-plate angle sensor and a wheel-speed encoder (`hhbus_common.signals.measured`). Two
estimates, both without the plant's own loss model:

- from the line pressure (eq. 5.5 with a nominal efficiency, eq. 5.17):
  T_T = dp D_m x_m eta_mm,nom N_dif eta_dif, with eta_mm,nom = NOMINAL_MECHANICAL_EFFICIENCY, a
  datasheet figure (axial-piston motors at mid speed and pressure: 0.93-0.97, e.g. Rexroth A6VM
  RE 91604, Danfoss H1B), not the plant's true, operating-point-dependent efficiency; the
  differential's efficiency is its rating (vehicle.yaml). The estimate errs by the ratio of the
  true to the nominal efficiency (a few % at mid load, more at low displacement, where the
  Wilson torque losses dominate) and by the sensors' noise and lag.
- from the acceleration, as the thesis does ("calculated again with equations 5.9 and 5.11",
  section 7.4): the measured speed differentiated over one step and smoothed by a first-order
  filter (ACCELERATION_FILTER_TIME), then eq. 5.9 (road load with the bus's nominal mass, flat road:
  the controller knows neither the load nor the grade) and eq. 5.11 (wheel inertia).
"""
from __future__ import annotations

import math

from hhbus_common.signals import PlantStateSample, measured
from hhbus_hst_ctrl.kernels import estimator_update, strategy_constants
from hhbus_plant.params import BusParameters

NOMINAL_MECHANICAL_EFFICIENCY = 0.95  # 1, the motor's datasheet hydromechanical efficiency
ACCELERATION_FILTER_TIME = 0.2  # s, first-order smoothing of the differentiated speed


def tractive_torque_from_pressure(params: BusParameters, state: PlantStateSample,
                                  mechanical_efficiency: float = NOMINAL_MECHANICAL_EFFICIENCY) -> float:
    """T_T (N*m at the wheels) from the sensed line pressure and motor displacement (eq. 5.5, 5.17);
    0 for a non-finite or negative reading."""
    vehicle = params.vehicle
    pressure = measured(state, "pressure")
    fraction = measured(state, "motor_displacement_fraction")
    if not (math.isfinite(pressure) and math.isfinite(fraction)) or pressure <= 0.0 or fraction <= 0.0:
        return 0.0
    shaft = pressure * params.motor.displacement * fraction * mechanical_efficiency
    return shaft * vehicle.differential_ratio * vehicle.differential_efficiency


class AccelerationTorqueEstimator:
    """T_T from the measured speed (eq. 5.9, 5.11): one call per controller step
    (hhbus_hst_ctrl.kernels.estimator_update, the compiled loop's too)."""

    def __init__(self, params: BusParameters, dt: float, filter_time: float = ACCELERATION_FILTER_TIME):
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"estimator step dt = {dt!r} s must be positive")
        self.params, self.dt = params, float(dt)
        self.alpha = 1.0 if filter_time <= 0.0 else 1.0 - math.exp(-self.dt / filter_time)
        self._constants = strategy_constants(self)
        self.reset()

    def reset(self) -> None:
        self._speed = math.nan   # the last finite reading (NaN: none yet)
        self.acceleration = 0.0

    def update(self, state: PlantStateSample) -> float:
        torque, self._speed, self.acceleration = estimator_update(self._constants, measured(state, "vehicle_speed"),
                                                                  self._speed, self.acceleration)
        return torque


__all__ = ["NOMINAL_MECHANICAL_EFFICIENCY", "ACCELERATION_FILTER_TIME", "tractive_torque_from_pressure",
           "AccelerationTorqueEstimator"]

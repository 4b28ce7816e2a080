"""The coupled backward (quasi-static, cycle-driven) solution of thesis section 5.3, 13 steps.

Given a driving cycle and a displacement schedule (scalars or arrays over time), every
variable over time, the energies and, per sample, which limit is violated. Vectorised: one
cycle is two calls of `evaluate_hst` (the second with the pump acceleration of step 10).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hhbus_plant.hst import LIMIT_NAMES, HstOperatingPoint, evaluate_hst
from hhbus_plant.params import BusParameters
from hhbus_plant.vehicle import RoadLoad, road_load, tractive_torque, wheel_acceleration

J_PER_KWH = 3.6e6


@dataclass(frozen=True)
class BackwardSolution:
    time: np.ndarray
    speed: np.ndarray
    acceleration: np.ndarray
    road_grade: np.ndarray
    road_load: RoadLoad
    tractive_force: np.ndarray       # N (eq. 5.9)
    tractive_torque: np.ndarray      # N*m (eq. 5.11)
    friction_brake_force: np.ndarray  # N, the braking the HST does not carry (drive mode)
    hst: HstOperatingPoint
    dt: float

    @property
    def energy_electric(self) -> float:
        """Battery energy over the cycle (J), rectangle rule on the fixed step."""
        return float(np.sum(self.hst.electric_power) * self.dt)

    @property
    def energy_wheel_positive(self) -> float:
        return float(np.sum(np.maximum(self.tractive_force * self.speed, 0.0)) * self.dt)

    @property
    def energy_wheel_negative(self) -> float:
        return float(np.sum(np.minimum(self.tractive_force * self.speed, 0.0)) * self.dt)

    @property
    def limit_violation(self) -> np.ndarray:
        """Per sample: True where any limit is violated."""
        return self.hst.any_limit

    def limit_counts(self) -> dict[str, int]:
        """Samples violating each limit."""
        return {name: int(np.count_nonzero(getattr(self.hst, name))) for name in LIMIT_NAMES}


def solve_backward(cycle, params: BusParameters, motor_displacement_fraction=1.0,
                   pump_displacement_fraction=1.0, include_inertia: bool = True) -> BackwardSolution:
    """Steps 1-13 of section 5.3 over a cycle (object with time, speed, acceleration, grade, dt)."""
    vehicle = params.vehicle
    time = np.asarray(cycle.time, dtype=float)
    speed = np.asarray(cycle.speed, dtype=float)
    acceleration = np.asarray(cycle.acceleration, dtype=float)
    grade = np.broadcast_to(np.asarray(getattr(cycle, "grade", 0.0), dtype=float), speed.shape)
    dt = float(cycle.dt)
    loads = road_load(vehicle, speed, grade)                              # step 2
    force = vehicle.mass * acceleration + loads.total                     # eq. 5.9
    torque = tractive_torque(vehicle, speed, acceleration, grade)          # steps 3-4, eq. 5.11
    brake = np.maximum(-force, 0.0)
    x_m = np.broadcast_to(np.asarray(motor_displacement_fraction, dtype=float), speed.shape)
    x_p = np.broadcast_to(np.asarray(pump_displacement_fraction, dtype=float), speed.shape)
    motor_acc = (wheel_acceleration(vehicle, acceleration) * vehicle.differential_ratio
                 if include_inertia else 0.0)                              # eq. 5.16
    first = evaluate_hst(params, torque, speed, x_m, x_p, motor_acceleration=motor_acc)  # steps 5-9
    if include_inertia:
        pump_acc = np.zeros_like(speed)
        pump_acc[1:] = np.diff(first.pump_speed) / dt                     # step 10, eq. 5.18
        hst = evaluate_hst(params, torque, speed, x_m, x_p, motor_acceleration=motor_acc,
                           pump_acceleration=pump_acc)                    # steps 11-13
    else:
        hst = first
    return BackwardSolution(time=time, speed=speed, acceleration=acceleration, road_grade=grade,
                            road_load=loads, tractive_force=force, tractive_torque=torque,
                            friction_brake_force=brake, hst=hst, dt=dt)


__all__ = ["BackwardSolution", "solve_backward", "J_PER_KWH"]

"""The plants of the model-mismatch study (issue 14, hhbus_analysis.mismatch): N perturbations of the
bus's parameters from one seeded generator (numpy PCG64(seed)), and the plant's parameters of one
(`perturbed`; the controllers keep the nominal ones). The ranges: hhbus_analysis.mismatch's docstring.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from hhbus_common.errors import ArgumentError

FACTOR_RANGE = (0.7, 1.3)
SENSOR_RANGE = (0.5, 2.0)
LOAD_CAPACITY = 3672.0  # kg, table 6.1


@dataclass(frozen=True)
class PlantDraw:
    index: int
    viscosity_factor: float
    leakage_factor: float
    iron_loss_factor: float
    passenger_load_kg: float
    sensor_factor: float
    sensor_seed: int

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def draw_plants(n: int, seed: int) -> list[PlantDraw]:
    """N plant perturbations from numpy PCG64(seed) (module docstring)."""
    if not (isinstance(n, int) and 1 <= n <= 1000):
        raise ArgumentError(f"argument --mismatch {n!r}: give a number of plants in 1..1000")
    rng = np.random.Generator(np.random.PCG64(int(seed)))
    draws = []
    for i in range(n):
        f = rng.uniform(*FACTOR_RANGE, size=3)
        draws.append(PlantDraw(i, float(f[0]), float(f[1]), float(f[2]), float(rng.uniform(0.0, LOAD_CAPACITY)),
                               float(rng.uniform(*SENSOR_RANGE)), int(rng.integers(0, 2**31 - 1))))
    return draws


def perturbed(params, draw: PlantDraw):
    """The plant's parameters for one draw (the controllers keep `params`)."""
    units = {}
    for name in ("pump", "motor"):
        unit = getattr(params, name)
        units[name] = replace(unit, oil_viscosity=unit.oil_viscosity * draw.viscosity_factor,
                              slip_coefficient=unit.slip_coefficient * draw.leakage_factor)
    emotor = replace(params.emotor, iron_loss_coefficient=params.emotor.iron_loss_coefficient * draw.iron_loss_factor)
    vehicle = replace(params.vehicle, mass=params.vehicle.mass - LOAD_CAPACITY + draw.passenger_load_kg)
    out = replace(params, vehicle=vehicle, emotor=emotor, **units)
    if params.sensors is not None:
        s, k = params.sensors, draw.sensor_factor
        out = replace(out, sensors=replace(s, seed=draw.sensor_seed, speed_lag=s.speed_lag * k,
                                           pressure_noise_fraction=s.pressure_noise_fraction * k,
                                           pressure_lag=s.pressure_lag * k,
                                           displacement_noise_fraction=s.displacement_noise_fraction * k,
                                           displacement_lag=s.displacement_lag * k))
    return out


__all__ = ["PlantDraw", "draw_plants", "perturbed", "FACTOR_RANGE", "SENSOR_RANGE", "LOAD_CAPACITY"]

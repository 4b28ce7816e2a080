"""Nitrogen accumulator (thesis section 5.1.2, eq. 5.8): polytropic gas, p V^n = const. Vectorised."""
from __future__ import annotations

import numpy as np

from hhbus_plant.params import AccumulatorParameters


def pressure_at(acc: AccumulatorParameters, gas_volume):
    """Gas pressure at a gas volume (eq. 5.8 from the precharge state), Pa."""
    volume = gas_volume if isinstance(gas_volume, float) else np.asarray(gas_volume, dtype=float)
    return acc.precharge_pressure * (acc.gas_volume / volume) ** acc.polytropic_exponent


def gas_volume_at(acc: AccumulatorParameters, pressure):
    """Gas volume at a pressure (eq. 5.8 inverted), m^3."""
    pressure = pressure if isinstance(pressure, float) else np.asarray(pressure, dtype=float)
    return acc.gas_volume * (acc.precharge_pressure / pressure) ** (1.0 / acc.polytropic_exponent)


def stored_energy(acc: AccumulatorParameters, pressure):
    """Work done on the gas from precharge to `pressure`, (p V - p0 V0) / (n - 1), J."""
    n = acc.polytropic_exponent
    pressure = pressure if isinstance(pressure, float) else np.asarray(pressure, dtype=float)
    if n == 1.0:
        return acc.precharge_pressure * acc.gas_volume * np.log(pressure / acc.precharge_pressure)
    return (pressure * gas_volume_at(acc, pressure) - acc.precharge_pressure * acc.gas_volume) / (n - 1.0)


def capacity(acc: AccumulatorParameters) -> float:
    """Energy stored between precharge and the maximum pressure, J."""
    return float(stored_energy(acc, acc.max_pressure))


def state_of_charge(acc: AccumulatorParameters, pressure):
    """Stored energy as a fraction of the capacity: 0 at precharge, 1 at the maximum pressure."""
    fraction = stored_energy(acc, pressure) / capacity(acc)
    if isinstance(fraction, float):
        return min(max(fraction, 0.0), 1.0)
    return np.clip(fraction, 0.0, 1.0)

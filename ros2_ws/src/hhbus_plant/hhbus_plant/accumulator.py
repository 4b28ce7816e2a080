"""Nitrogen accumulator (thesis section 5.1.2, eq. 5.8): polytropic gas, p V^n = const. Vectorised."""
from __future__ import annotations

import math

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


def state_of_charge(acc: AccumulatorParameters, pressure, capacity_j: float | None = None):
    """Stored energy as a fraction of the capacity: 0 at precharge, 1 at the maximum pressure
    (`capacity_j`: `capacity(acc)` when the caller keeps it)."""
    fraction = stored_energy(acc, pressure) / (capacity(acc) if capacity_j is None else capacity_j)
    if isinstance(fraction, float):
        return min(max(fraction, 0.0), 1.0)
    return np.clip(fraction, 0.0, 1.0)


# --- heat transfer (issue 13): the thermal time-constant model ---------------------------------------
# A. Pourmovahed and D. R. Otis, "An experimental thermal time-constant correlation for hydraulic
# accumulators", ASME J. Dyn. Sys. Meas. Control 112(1), 1990: the gas exchanges heat with the shell,
#     m c_v dT/dt = -p dV/dt + m c_v (T_w - T) / tau,
# here with an ideal gas (p V = m R T, R / c_v = n - 1, so tau = inf is eq. 5.8 with n = c_p / c_v).
# A step is split exactly into its two parts: the adiabatic volume change (T V^(n-1) constant), then
# the heat exchange at constant volume (T relaxes towards T_w with exp(-dt / tau)). The gas's
# internal energy above the precharge state, m c_v (T - T_0) = (p V - p_0 V_0) / (n - 1), is what it
# stores; the heat it gives the shell is lost.

def has_heat_transfer(acc: AccumulatorParameters) -> bool:
    """False for the adiabatic model of eq. 5.8 (tau = inf, or n = 1: isothermal already)."""
    return math.isfinite(acc.thermal_time_constant) and acc.polytropic_exponent > 1.0


def gas_pressure(acc: AccumulatorParameters, gas_volume: float, gas_temperature: float) -> float:
    """p = p_0 (T / T_0) (V_0 / V) (ideal gas from the precharge state at the wall temperature), Pa."""
    return acc.precharge_pressure * (gas_temperature / acc.ambient_temperature) * (acc.gas_volume / gas_volume)


def internal_energy(acc: AccumulatorParameters, pressure: float, gas_volume: float) -> float:
    """(p V - p_0 V_0) / (n - 1): the gas's internal energy above the precharge state, J."""
    return (pressure * gas_volume - acc.precharge_pressure * acc.gas_volume) / (acc.polytropic_exponent - 1.0)


def heat_capacity(acc: AccumulatorParameters) -> float:
    """m c_v = p_0 V_0 / (T_0 (n - 1)), J/K."""
    return acc.precharge_pressure * acc.gas_volume / (acc.ambient_temperature * (acc.polytropic_exponent - 1.0))


def adiabatic_temperature(acc: AccumulatorParameters, temperature: float, volume: float, new_volume: float) -> float:
    """T after an adiabatic change V -> V' (T V^(n-1) constant), K."""
    return temperature * (volume / new_volume) ** (acc.polytropic_exponent - 1.0)


def relax(acc: AccumulatorParameters, temperature: float, dt: float) -> tuple[float, float]:
    """(T after dt of heat exchange at constant volume, heat given to the shell in J)."""
    t_new = acc.ambient_temperature + (temperature - acc.ambient_temperature) * math.exp(-dt / acc.thermal_time_constant)
    return t_new, heat_capacity(acc) * (temperature - t_new)

"""Valve A and the nitrogen accumulator behind it, for the dynamic plant (section 5.1; issue 13).

The gas is the one accumulator model, `hhbus_plant.accumulator`, with the state the quasi-static
plant keeps (gas volume V and temperature T): eq. 5.8 (adiabatic, p V^n const) or, with a finite
thermal time constant, the Pourmovahed-Otis model split exactly into the adiabatic volume change
(`accumulator.adiabatic_temperature`) and the heat exchange at constant volume
(`accumulator.relax`, once per plant step as in the quasi-static plant). Valve A (and its lines)
drops dp = k Q |Q| (the orifice law, `AccumulatorParameters.valve_loss_coefficient`), the same
valve model as the quasi-static plant. Above the maximum pressure the accumulator's relief
valve spills (as `Plant._accumulator_exchange`).

Stiffness and the update (the dynamic plant's valve-open modes): the gas's compliance V / (n p)
(2.5e-9 m^3/Pa at precharge) is ~800 times the line's (3e-12 m^3/Pa), and valve A's conductance
near dp = 0 is unbounded, so the line behind an open valve A has a time constant of microseconds.
With valve A open the line and the accumulator are solved together, implicitly: the line's
pressure at the end of the substep p_u satisfies at once the unit's flow (with its leakage), the
line's own C (p_u - p) / h (backward Euler) and valve A's k Q|Q| against the gas pressure; that is
one monotone quadratic in the valve's flow (`unit_flow`, closed form, no iteration); the gas then
takes the valve's flow exactly (`exchange`, adiabatic). Unconditionally stable at the 1 ms substep,
and the oil volume is conserved exactly. Energy: the valve's k |Q|^3 and backward Euler's C dp^2/2
(the line's equalisation through the valve when a mode switch meets it at another pressure) are
both throttling, booked as `valve_loss`; both are >= 0.

The update is `components.step_kernel`'s (`_gas_pressure`, `_unit_flow`, `_exchange`, and the
heat exchange once per step in `_plant_step`: the one source, compiled); this module gives the
branch's parameters as the record the kernel's constants are packed from, and the gas's pressure
and stored energy at a state for the plant's energy balance (`hhbus_plant.accumulator`).
"""
from __future__ import annotations

from typing import NamedTuple

from hhbus_plant import accumulator as ac
from hhbus_plant.params import AccumulatorParameters


class BranchRecord(NamedTuple):
    """Valve A and the accumulator's derived parameters (the kernel's constants)."""

    heat_transfer: bool       # a finite thermal time constant (Pourmovahed-Otis), else adiabatic
    valve_coefficient: float  # k of dp = k Q|Q|, Pa/(m^3/s)^2
    full_volume: float        # m^3, the gas at the maximum pressure (the adiabatic model's)
    capacity: float           # J, stored between precharge and the maximum pressure


def branch_record(acc: AccumulatorParameters) -> BranchRecord:
    return BranchRecord(heat_transfer=ac.has_heat_transfer(acc), valve_coefficient=float(acc.valve_loss_coefficient),
                        full_volume=float(ac.gas_volume_at(acc, acc.max_pressure)), capacity=ac.capacity(acc))


def gas_pressure(acc: AccumulatorParameters, volume: float, temperature: float) -> float:
    """Gas pressure at the state (volume m^3, temperature K), Pa (as `Plant.accumulator_pressure`)."""
    if ac.has_heat_transfer(acc):
        return ac.gas_pressure(acc, volume, temperature)
    return float(ac.pressure_at(acc, volume))


def stored_energy(acc: AccumulatorParameters, pressure: float, volume: float) -> float:
    """Energy the gas stores above precharge at `pressure` and `volume`, J (as `Plant.accumulator_energy`)."""
    if ac.has_heat_transfer(acc):
        return ac.internal_energy(acc, pressure, volume)
    return float(ac.stored_energy(acc, pressure))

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

`pressure`, `unit_flow` and `exchange` are mirrored by `components.step_kernel` (the compiled
substep loop), `relax` and `stored_energy`/`state_of_charge` by its whole step (`plant_step_kernel`);
tests/test_plant_kernel.py holds them together.
"""
from __future__ import annotations

import math

from hhbus_plant import accumulator as ac
from hhbus_plant.params import AccumulatorParameters


class AccumulatorBranch:
    """States: gas volume (m^3) and gas temperature (K); starts empty (precharge, ambient)."""

    def __init__(self, acc: AccumulatorParameters):
        self.params = acc
        self.heat_transfer = ac.has_heat_transfer(acc)
        self.valve_coefficient = float(acc.valve_loss_coefficient)  # Pa/(m^3/s)^2
        self._full_volume = float(ac.gas_volume_at(acc, acc.max_pressure))  # adiabatic model's
        self.capacity = ac.capacity(acc)  # J, stored between precharge and the maximum pressure
        self.reset()

    def reset(self) -> None:
        self.volume = self.params.gas_volume
        self.temperature = self.params.ambient_temperature

    def pressure(self) -> float:
        """Gas pressure, Pa (as `Plant.accumulator_pressure`)."""
        if self.heat_transfer:
            return ac.gas_pressure(self.params, self.volume, self.temperature)
        return float(ac.pressure_at(self.params, self.volume))

    def stored_energy(self, pressure: float) -> float:
        """Energy the gas stores above precharge at `pressure` and the present volume, J (as
        `Plant.accumulator_energy`)."""
        if self.heat_transfer:
            return ac.internal_energy(self.params, pressure, self.volume)
        return float(ac.stored_energy(self.params, pressure))

    def state_of_charge(self, pressure: float) -> float:
        """`accumulator.state_of_charge` at `pressure` (0..1)."""
        return float(ac.state_of_charge(self.params, pressure, self.capacity))

    def unit_flow(self, c: float, conductance: float) -> float:
        """The flow Q (m^3/s) through valve A that solves Q = c - G k Q |Q|: the flow the node gives
        the valve when it falls by G per Pa of node pressure p_u = p_a +- k Q|Q| (G: the unit's
        leakage plus the line's C / h; c: what it gives at p_u = p_a, dynamic_plant). The root of
        the monotone quadratic, in its cancellation-free form."""
        gk = conductance * self.valve_coefficient
        return 2.0 * c / (1.0 + math.sqrt(1.0 + 4.0 * gk * abs(c)))

    def exchange(self, volume_in: float, pressure: float) -> tuple[float, float]:
        """Move `volume_in` (m^3, negative = out) into the gas at its present `pressure` (Pa,
        `pressure()`), adiabatically; the relief valve spills what would exceed the maximum
        pressure, and an empty accumulator (gas at its precharge volume) gives no more. Returns
        (accepted, relieved) volumes, m^3."""
        a = self.params
        volume = self.volume
        if self.heat_transfer:  # adiabatic from the present state to the maximum pressure
            v_full = min(volume * (pressure / a.max_pressure) ** (1.0 / a.polytropic_exponent), volume)
        else:
            v_full = self._full_volume
        new = volume - volume_in
        relieved = 0.0
        if new < v_full:
            relieved = v_full - new
            new = v_full
        if new > a.gas_volume:
            new = a.gas_volume
        if self.heat_transfer:
            self.temperature = ac.adiabatic_temperature(a, self.temperature, volume, new)
        self.volume = new
        return volume - new, relieved

    def relax(self, dt: float) -> float:
        """The gas's heat exchange with the shell over dt at constant volume: heat lost, J."""
        if not self.heat_transfer:
            return 0.0
        self.temperature, heat = ac.relax(self.params, self.temperature, dt)
        return heat

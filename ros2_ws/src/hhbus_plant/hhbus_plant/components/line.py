"""The high-pressure line: compressibility, leakage, relief valve, makeup check valve (issue 13).

State: the pressure difference p across the units (high side less the charge pressure), Pa.

    C dp/dt = Q_pump - Q_motor - Q_leak - Q_relief,   C = V / beta_eff
    Q_leak   = G p                          (both units' laminar slip, eq. 5.6-5.7 / Wilson)
    Q_relief = K_r (p - p_crack) for p > p_crack   (the relief valve's pressure-flow
               characteristic: a linear override from the cracking pressure, K_r = rated flow /
               override; Manring ch. 4-5)
    p >= 0    the makeup check valves: the charge circuit fills the line rather than let it fall
              below the charge pressure (the flow it gives carries no energy at p = 0)

With the ideal flows q = Q_pump + leak_p - (Q_motor - leak_m) held over a substep (the speeds
and displacements at its start) the ODE is linear in p on each regime, so each substep is
solved exactly (exponential update, regime switches at the crossing times): stable for any
stiffness and substep, deterministic. The energies of the substep follow exactly from the same
solution: int p q dt = d(C p^2 / 2) + G int p^2 dt + int p Q_relief dt.

The exact update is `components.step_kernel._line_advance` (the one source, compiled); this
module gives the line's parameters as the record the kernel's constants are packed from.
"""
from __future__ import annotations

from typing import NamedTuple

from hhbus_plant.params import LineParameters


class LineRecord(NamedTuple):
    """The line's parameters as the step kernel reads them (SI)."""

    capacitance: float           # C = V / beta_eff, m^3/Pa
    leakage_conductance: float   # G, both units' (components.wilson), m^3/(s*Pa)
    relief_conductance: float    # K_r = rated flow / override, m^3/(s*Pa)
    cracking_pressure: float     # Pa

    def stored_energy(self, pressure: float) -> float:
        """Energy of the compressed oil and hose, C p^2 / 2 (J)."""
        return 0.5 * self.capacitance * pressure * pressure

    def time_constant(self, relief_open: bool = False) -> float:
        """C / (G [+ K_r]) (s): how fast a pressure error decays through leakage [and relief]."""
        return self.capacitance / (self.leakage_conductance + (self.relief_conductance if relief_open else 0.0))


def line_record(line: LineParameters, cracking_pressure: float, leakage_conductance: float) -> LineRecord:
    """The record of a line of `line` parameters between units of total leakage conductance G."""
    return LineRecord(capacitance=line.volume / line.effective_bulk_modulus,
                      leakage_conductance=float(leakage_conductance),
                      relief_conductance=line.relief_rated_flow / line.relief_override,
                      cracking_pressure=float(cracking_pressure))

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

`HydraulicLine.advance` is mirrored, operation for operation, by `components.step_kernel`
(`_line_advance`, the compiled substep loop); tests/test_plant_kernel.py holds them together.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from hhbus_plant.params import LineParameters


@dataclass
class LineSubstep:
    """What one substep of the line gives its neighbours (means over the substep)."""
    pressure: float  # Pa, at the end
    mean_pressure: float  # Pa, time average
    relief_flow: float  # m^3/s, mean
    makeup_flow: float  # m^3/s, mean flow from the charge circuit through the check valves
    ideal_work: float  # J, int p q dt: the units' ideal hydraulic work into the line
    leakage_energy: float  # J, G int p^2 dt
    relief_energy: float  # J, int p Q_relief dt


class HydraulicLine:
    """The line between pump and motor (see the module docstring)."""

    def __init__(self, line: LineParameters, cracking_pressure: float, leakage_conductance: float):
        self.volume = line.volume
        self.bulk_modulus = line.effective_bulk_modulus
        self.capacitance = self.volume / self.bulk_modulus  # m^3/Pa
        self.cracking_pressure = float(cracking_pressure)
        self.relief_conductance = line.relief_rated_flow / line.relief_override  # m^3/(s*Pa)
        self.leakage_conductance = float(leakage_conductance)

    def stored_energy(self, pressure: float) -> float:
        """Energy of the compressed oil and hose, C p^2 / 2 (J)."""
        return 0.5 * self.capacitance * pressure * pressure

    def time_constant(self, relief_open: bool = False) -> float:
        """C / (G [+ K_r]) (s): how fast a pressure error decays through leakage [and relief]."""
        return self.capacitance / (self.leakage_conductance + (self.relief_conductance if relief_open else 0.0))

    def advance(self, pressure: float, ideal_flow: float, h: float) -> tuple[float, float, float, float, float]:
        """Advance the pressure by h (s) with the ideal net flow q (m^3/s) into the line: (end
        pressure Pa, mean pressure Pa, mean relief flow m^3/s, leakage energy J, relief energy J)."""
        c, g, k_r, p_c = self.capacitance, self.leakage_conductance, self.relief_conductance, self.cracking_pressure
        p, left = pressure, h
        int_p = int_p2 = int_relief_p = int_relief_p2 = relief_time = 0.0
        for _ in range(4):  # at most three regime changes in one substep (relief <-> normal -> floor)
            if left <= 0.0:
                break
            relief = p > p_c or (p == p_c and ideal_flow - g * p_c > 0.0)
            if p <= 0.0 and ideal_flow <= 0.0:  # held at the charge pressure by the makeup valves
                p = 0.0
                break
            b = g + (k_r if relief else 0.0)
            a = ideal_flow + (k_r * p_c if relief else 0.0)
            if b > 0.0:
                p_inf = a / b
                k = b / c
                boundary = p_c if (relief and p_inf < p_c) or (not relief and p_inf > p_c and p < p_c) else (
                    0.0 if (not relief and p_inf < 0.0) else None)
                tau = left
                if boundary is not None and (p - p_inf) != 0.0:
                    ratio = (boundary - p_inf) / (p - p_inf)
                    if 0.0 < ratio < 1.0:
                        tau = min(left, -math.log(ratio) / k)
                decay = math.exp(-k * tau)
                amp = p - p_inf
                seg_int = p_inf * tau + amp * (1.0 - decay) / k
                seg_int2 = (p_inf * p_inf * tau + 2.0 * p_inf * amp * (1.0 - decay) / k
                            + amp * amp * (1.0 - decay * decay) / (2.0 * k))
                p_end = boundary if tau < left else p_inf + amp * decay
            else:  # no leakage and closed relief: p linear in t
                slope = a / c
                tau = left
                if slope < 0.0 and p + slope * left < 0.0:
                    tau = -p / slope
                elif slope > 0.0 and p < p_c < p + slope * left:
                    tau = (p_c - p) / slope
                seg_int = p * tau + 0.5 * slope * tau * tau
                seg_int2 = p * p * tau + p * slope * tau * tau + slope * slope * tau**3 / 3.0
                p_end = p + slope * tau
            int_p += seg_int
            int_p2 += seg_int2
            if relief:
                int_relief_p += seg_int
                int_relief_p2 += seg_int2
                relief_time += tau
            p = max(p_end, 0.0)
            left -= tau
        relief_energy = k_r * (int_relief_p2 - p_c * int_relief_p)
        # (end pressure, mean pressure, mean relief flow, leakage energy G int p^2, relief energy)
        return p, int_p / h, k_r * (int_relief_p - p_c * relief_time) / h, g * int_p2, relief_energy

    def substep(self, pressure: float, ideal_flow: float, h: float) -> LineSubstep:
        """`advance` with every quantity named (and the makeup flow and the units' ideal work)."""
        p, mean, relief_flow, leakage_energy, relief_energy = self.advance(pressure, ideal_flow, h)
        c = self.capacitance
        makeup = relief_flow + self.leakage_conductance * mean + (p - pressure) * c / h - ideal_flow
        return LineSubstep(pressure=p, mean_pressure=mean, relief_flow=relief_flow, makeup_flow=max(makeup, 0.0),
                           ideal_work=ideal_flow * mean * h, leakage_energy=leakage_energy, relief_energy=relief_energy)

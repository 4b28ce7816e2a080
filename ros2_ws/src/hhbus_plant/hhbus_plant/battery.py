"""Traction battery: the Rint equivalent circuit (issue 13; docs/physics.md "Battery").

An open-circuit voltage V_oc(SoC) behind an internal resistance R(SoC), both tabulated against the
state of charge (maps/vehicle.yaml `battery:`, linear interpolation; G. L. Plett, Battery
Management Systems vol. 1, 2015, ch. 2). For a terminal power P (W, positive discharging) the
current solves P = V_oc I - R I^2:

    I = (V_oc - sqrt(V_oc^2 - 4 R P)) / (2 R)        (the root that tends to P / V_oc as R -> 0)

so the cells give V_oc I = P + R I^2: the internal loss R I^2 is paid on discharge AND on charge
(P < 0). A power beyond the circuit's maximum V_oc^2 / (4 R) cannot be delivered: it is held at
that maximum and flagged. The state of charge integrates the current, dSoC/dt = -I / Q.
"""
from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass

import numpy as np

from hhbus_common.signals import fast_init
from hhbus_plant.params import BatteryParameters


@fast_init
@dataclass(frozen=True)
class BatteryStep:
    current: float  # A, positive discharging
    terminal_voltage: float  # V
    terminal_power: float  # W, what was delivered (the request unless limited)
    internal_power: float  # W, V_oc I: drawn from the cells
    loss_power: float  # W, R I^2
    limited: bool  # the request exceeded V_oc^2 / (4 R)


def interpolate(x: float, xp: tuple[float, ...], fp: tuple[float, ...]) -> float:
    """`np.interp(x, xp, fp)` at one point for increasing `xp`, in plain floats: the same
    operations as numpy's (compiled_base.c arr_interp: clamped to the ends, the node's value at a
    node, else slope * (x - xp[j]) + fp[j]), so the same bits at a fraction of the call's cost.
    `Battery.step` with it is mirrored by `components.step_kernel.plant_step_kernel`."""
    if x != x:  # NaN
        return x
    last = len(xp) - 1
    if x < xp[0]:
        return float(fp[0])
    if x > xp[last]:
        return float(fp[last])
    j = bisect_right(xp, x) - 1
    if j == last or xp[j] == x:
        return float(fp[j])
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    value = slope * (x - xp[j]) + fp[j]
    if value != value:  # numpy's fallback: from the other end of the segment
        value = slope * (x - xp[j + 1]) + fp[j + 1]
        if value != value and fp[j] == fp[j + 1]:
            value = fp[j]
    return float(value)


def open_circuit_voltage(battery: BatteryParameters, state_of_charge: float) -> float:
    """V_oc at the state of charge (V), the table interpolated, clamped to its ends."""
    if isinstance(state_of_charge, float):
        return interpolate(state_of_charge, battery.state_of_charge_points, battery.open_circuit_voltage)
    return float(np.interp(state_of_charge, battery.state_of_charge_points, battery.open_circuit_voltage))


def internal_resistance(battery: BatteryParameters, state_of_charge: float) -> float:
    """R at the state of charge (ohm)."""
    if isinstance(state_of_charge, float):
        return interpolate(state_of_charge, battery.state_of_charge_points, battery.internal_resistance)
    return float(np.interp(state_of_charge, battery.state_of_charge_points, battery.internal_resistance))


def solve(battery: BatteryParameters, state_of_charge: float, terminal_power: float) -> BatteryStep:
    """The circuit at one instant for a terminal power request (W)."""
    v_oc = open_circuit_voltage(battery, state_of_charge)
    r = internal_resistance(battery, state_of_charge)
    power, limited = float(terminal_power), False
    if r == 0.0:  # lossless
        current = power / v_oc
    else:
        p_max = v_oc * v_oc / (4.0 * r)
        if power > p_max:
            power, limited = p_max, True
        # the root above without cancellation; at the maximum the discriminant rounds to <= 0
        current = 2.0 * power / (v_oc + math.sqrt(max(v_oc * v_oc - 4.0 * r * power, 0.0)))
    loss = r * current * current
    return BatteryStep(current=current, terminal_voltage=v_oc - r * current, terminal_power=power,
                       internal_power=v_oc * current, loss_power=loss, limited=limited)


class Battery:
    """The battery's state (state of charge) advanced by `step(terminal_power, dt)`."""

    def __init__(self, battery: BatteryParameters):
        self.params = battery
        self.state_of_charge = battery.initial_state_of_charge
        self.last = solve(battery, self.state_of_charge, 0.0)

    def step(self, terminal_power: float, dt: float) -> BatteryStep:
        """The circuit at the start-of-step state of charge for the step's power, then SoC advanced."""
        self.last = solve(self.params, self.state_of_charge, terminal_power)
        self.state_of_charge = min(max(self.state_of_charge - self.last.current * dt / self.params.capacity, 0.0), 1.0)
        return self.last


__all__ = ["Battery", "BatteryStep", "internal_resistance", "interpolate", "open_circuit_voltage", "solve"]

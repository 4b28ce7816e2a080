"""The e-motor rotor, gear and pump shaft as one inertia, driven by the inverter (issue 13).

Inverter control mode: torque control with an outer proportional speed loop. The torque
command is
    T_cmd = T_ff + K (w_ref - w),   K = J_eq 2 pi f_speed
where T_ff is the e-motor torque that holds the pump at the line pressure the pedal's torque
demand asks for (the quasi-static balance, eq. 5.4 and 5.19-5.20 at that pressure), and w_ref the
flow-matched e-motor speed, the speed the displacements ask for (eq. 5.12 and 5.19 with the
leakage at the present pressure). In equilibrium the loop term vanishes and the operating point
is the quasi-static one; in transients it damps the rotor-line oscillation. The command is held
to the envelope (eq. 5.1 limits: torque, power, and zero drive torque at the speed limit) and the
current loop's response is first order (time constant tau, exact over a substep).

Rotor: J_eq dw/dt = T_em - (T_pump + T_charge) / (N eta_g),  J_eq = J_em + J_pump / N^2,
with T_pump = x_p D_p p + T_loss(p, w_p) (eq. 5.4) and w_p = w / N (eq. 5.19).
Electric power: T_em w + P_loss(T_em, w) (hhbus_plant.emotor).

Inverter off (HstCommand.emotor_enabled false, coast policy `freewheel`): no current, T_em = 0,
no electric power (the loss model has no standby term, so the inverter's standby is 0; its
constant part P_0 stops with the switching); the PM machine's iron and windage losses continue
while it turns and brake the rotor, `freewheel_loss_torque`. On re-enable the torque loop starts
from 0 and the speed loop spins the rotor up to the flow-matched speed (at the envelope, flagged).

The equations are `components.step_kernel`'s (`_torque_command`, `_advance_speed`, `_load_torque`,
`_freewheel_loss_torque`, `_power_loss`: the one source, compiled); this module gives the rotor's
parameters as the record the kernel's constants are packed from.
"""
from __future__ import annotations

import math
from typing import NamedTuple

from hhbus_plant.params import BusParameters


class RotorRecord(NamedTuple):
    """The rotor's and the inverter's parameters over the substep h (the kernel's constants)."""

    rotor_inertia: float        # J_eq = J_em + J_pump / N^2, kg*m^2 at the e-motor
    speed_gain: float           # K = J_eq 2 pi f_speed, N*m/(rad/s)
    torque_decay: float         # exp(-h / tau): the current loop's first-order response over h
    torque_mean_weight: float   # its mean over h: T_cmd + (T0 - T_cmd) * weight


def rotor_record(params: BusParameters, h: float) -> RotorRecord:
    """The record of the bus's e-motor, gear and pump inertia and its inverter at the substep h."""
    inertia = params.emotor.inertia + params.pump.inertia / params.transmission.gear_ratio**2
    tau = params.dynamics.torque_time_constant
    decay = math.exp(-h / tau) if tau > 0.0 else 0.0
    return RotorRecord(rotor_inertia=inertia, speed_gain=inertia * params.dynamics.speed_loop_bandwidth,
                       torque_decay=decay, torque_mean_weight=tau / h * (1.0 - decay) if tau > 0.0 else 0.0)

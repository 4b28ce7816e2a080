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

`torque_command`, `advance_torque`, `advance_speed`, `load_torque`, `freewheel_loss_torque` and
`electric_energy` are mirrored by `components.step_kernel` (the compiled substep loop), which
tests/test_plant_kernel.py holds to them.
"""
from __future__ import annotations

import math

import numpy as np

from hhbus_plant import emotor as em
from hhbus_plant.params import BusParameters


class EMotorRotor:
    """E-motor + inverter + gear + pump inertia (see the module docstring)."""

    def __init__(self, params: BusParameters, h: float):
        p = params
        self.emotor = p.emotor
        self.gear_ratio = p.transmission.gear_ratio
        self.gear_efficiency = p.transmission.gear_efficiency
        self.inertia = p.emotor.inertia + p.pump.inertia / self.gear_ratio**2  # kg*m^2 at the e-motor
        self.speed_gain = self.inertia * p.dynamics.speed_loop_bandwidth  # N*m/(rad/s)
        tau = p.dynamics.torque_time_constant
        self.h = float(h)
        self._torque_decay = math.exp(-h / tau) if tau > 0.0 else 0.0
        # mean of the first-order response over a substep: T_cmd + (T0 - T_cmd) * _torque_mean_weight
        self._torque_mean_weight = tau / h * (1.0 - self._torque_decay) if tau > 0.0 else 0.0

    def envelope(self, speed: float) -> float:
        """The largest torque magnitude at `speed` (N*m, eq. 5.1 limits; hhbus_plant.emotor)."""
        return float(em.max_torque(self.emotor, speed))

    def freewheel_loss_torque(self, speed: float) -> float:
        """Drag (N*m) of the de-energised machine turning at `speed`: its iron and windage loss
        k_fe w^1.5 + k_w w^3 over w (hhbus_plant.emotor.power_loss without copper and P_0)."""
        if not speed > 0.0:
            return 0.0
        return self.emotor.iron_loss_coefficient * math.sqrt(speed) + self.emotor.windage_loss_coefficient * speed * speed

    def load_torque(self, pump_torque: float) -> float:
        """The pump shaft torque referred to the e-motor through the gear (N*m)."""
        if pump_torque >= 0.0:
            return pump_torque / (self.gear_ratio * self.gear_efficiency)
        return pump_torque * self.gear_efficiency / self.gear_ratio

    def torque_command(self, feedforward: float, speed_reference: float, speed: float,
                       envelope: float) -> tuple[float, bool]:
        """The inverter's torque command and whether the envelope held it (N*m, flag)."""
        raw = feedforward + self.speed_gain * (speed_reference - speed)
        if speed >= self.emotor.max_speed:
            raw = min(raw, 0.0)  # the speed limiter: no drive torque at the limit
        limited = min(max(raw, -envelope), envelope)
        return limited, limited != raw

    def advance_torque(self, torque: float, command: float) -> tuple[float, float]:
        """The current loop over a substep: (torque at the end, mean torque), N*m."""
        end = command + (torque - command) * self._torque_decay
        mean = command + (torque - command) * self._torque_mean_weight
        return end, mean

    def advance_speed(self, speed: float, mean_torque: float, load: float) -> float:
        """w after one substep (rad/s): the net torque on J_eq. `load` (referred pump torque)
        includes the pump's friction, so at rest the rotor stays put until the drive overcomes it;
        the rotor does not turn backwards (the pump's friction stops it)."""
        if speed <= 0.0 and mean_torque <= load:
            return 0.0
        new = speed + self.h * (mean_torque - load) / self.inertia
        return new if new > 0.0 else 0.0

    def electric_energy(self, torques, speeds, h: float, end_torque: float, end_speed: float):
        """(electric energy J, the substeps' e-motor loss powers W, efficiency at the end point) of
        substeps with mean torques and mid speeds: one vectorised call of the e-motor loss model per
        plant step (hhbus_plant.emotor.power_loss; the efficiency as emotor.efficiency defines it)."""
        losses = em.power_loss(self.emotor, np.array(torques + [end_torque]), np.array(speeds + [end_speed])).tolist()
        end_loss = losses.pop()
        loss = math.fsum(losses) * h
        shaft = math.fsum(t * w for t, w in zip(torques, speeds)) * h
        mechanical = end_torque * end_speed
        electric_end = mechanical + end_loss
        return shaft + loss, losses, em.scalar_efficiency(mechanical, electric_end)

"""Idle and coast losses of the spinning units (issue 13; docs/physics.md "Whole-cycle losses").

While the HST carries no drive torque (coasting, braking, standing, and the pump side in the
accumulator modes) the e-motor, the pump and the motor keep turning at their kinematic speeds
(eq. 5.12, 5.15, 5.19) and keep losing:

- pump side (`pump_side`): the e-motor stays energised and turns the pump. The pump's Wilson torque
  loss at the circuit's low (charge) pressure, T_l = C_v mu D w + C_f D p_c + T_c (eq. 5.4 with
  x dp = 0), and the charge pump's D_c p_c / eta_c ride on the pump shaft; the gear (eta_g) and the
  e-motor's loss model at that small torque (copper, iron, windage, the inverter's constant part:
  `emotor.power_loss`) come on top. All of it is drawn from the battery.
- motor side (`motor_side`): the wheels turn the motor; its Wilson torque loss at the charge
  pressure, through the differential (eta_dif), is a drag at the wheels (N*m), taken from the
  vehicle's kinetic energy (or instead of friction braking when the driver brakes).

The units' leakage at the charge pressure is made up by the charge pump, whose whole flow is already
counted as lost. A unit that does not turn loses nothing (at standstill the inverter idles without
switching losses that matter here). With `losses.whole_cycle` false both give zero (the model before
issue 13). The coast policy of the strategy (hhbus_hst_ctrl.strategies) decides the speeds: `hold`
keeps the displacements, `destroke` takes the motor to its minimum displacement, so the pump and
e-motor turn slowly (w_p ~ Dm, eq. 5.12); `freewheel` also switches the inverter off, and
`spin_up` is what turning it on again costs the quasi-static plant (docs/physics.md).
"""
from __future__ import annotations

from dataclasses import dataclass

from hhbus_plant import emotor as em
from hhbus_plant import hydraulic_units as hu
from hhbus_plant.params import BusParameters


@dataclass(frozen=True)
class PumpSideIdle:
    emotor_torque: float  # N*m the e-motor gives to keep the pump turning
    pump_shaft_torque: float  # N*m
    electric: float  # W
    emotor_loss: float  # W
    gear_loss: float  # W
    pump_loss: float  # W
    charge_pump: float  # W

    @property
    def total(self) -> float:
        return self.emotor_loss + self.gear_loss + self.pump_loss + self.charge_pump


@dataclass(frozen=True)
class MotorSideIdle:
    motor_torque_loss: float  # N*m at the motor shaft
    wheel_drag_torque: float  # N*m at the wheels, opposing the motion
    motor_loss: float  # W
    differential_loss: float  # W

    @property
    def total(self) -> float:
        return self.motor_loss + self.differential_loss


PUMP_SIDE_OFF = PumpSideIdle(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
MOTOR_SIDE_OFF = MotorSideIdle(0.0, 0.0, 0.0, 0.0)


def pump_side(params: BusParameters, pump_speed: float) -> PumpSideIdle:
    """The energised e-motor turning the idle pump (and its charge pump) at `pump_speed` (rad/s)."""
    w_p = abs(float(pump_speed))
    if not params.losses.whole_cycle or not w_p > 0.0:
        return PUMP_SIDE_OFF
    gear = params.transmission
    pump_loss_torque = float(hu.torque_loss(params.pump, params.charge.pressure, w_p))
    shaft = pump_loss_torque + params.charge.pump_torque
    t_em = shaft / (gear.gear_ratio * gear.gear_efficiency)
    w_em = gear.gear_ratio * w_p
    p_e = float(em.electric_power(params.emotor, t_em, w_em))
    return PumpSideIdle(emotor_torque=t_em, pump_shaft_torque=shaft, electric=p_e, emotor_loss=p_e - t_em * w_em,
                        gear_loss=shaft * w_p * (1.0 / gear.gear_efficiency - 1.0),
                        pump_loss=pump_loss_torque * w_p, charge_pump=params.charge.pump_torque * w_p)


def motor_side(params: BusParameters, motor_speed: float) -> MotorSideIdle:
    """The wheels turning the idle motor at `motor_speed` (rad/s) through the differential."""
    w_m = abs(float(motor_speed))
    if not params.losses.whole_cycle or not w_m > 0.0:
        return MOTOR_SIDE_OFF
    vehicle = params.vehicle
    loss_torque = float(hu.torque_loss(params.motor, params.charge.pressure, w_m))
    drag = loss_torque * vehicle.differential_ratio / vehicle.differential_efficiency
    return MotorSideIdle(motor_torque_loss=loss_torque, wheel_drag_torque=drag, motor_loss=loss_torque * w_m,
                         differential_loss=loss_torque * w_m * (1.0 / vehicle.differential_efficiency - 1.0))


def emotor_spinning(params: BusParameters, emotor_speed: float) -> float:
    """Electric power (W) of an energised e-motor turning at `emotor_speed` with no load (the
    electric comparison bus while coasting): its loss model at zero torque."""
    w = abs(float(emotor_speed))
    if not params.losses.whole_cycle or not w > 0.0:
        return 0.0
    return float(em.power_loss(params.emotor, 0.0, w))


@dataclass(frozen=True)
class SpinUp:
    """What re-energising a stopped or slowed e-motor takes within one step (`spin_up`)."""
    speed: float  # rad/s at the end
    duration: float  # s of the step the spin-up took (<= the step)
    done: bool  # the target speed is reached
    electric: float  # J from the battery: kinetic + loss
    kinetic: float  # J, 0.5 J_eq (w_end^2 - w_start^2)
    loss: float  # J, the e-motor's loss model at the envelope torque


SPIN_UP_INTERVALS = 32  # speed intervals of the midpoint rule in `spin_up`


def rotor_inertia(params: BusParameters) -> float:
    """E-motor + gear + pump inertia at the e-motor, J_em + J_p / N^2 (kg*m^2)."""
    return params.emotor.inertia + params.pump.inertia / params.transmission.gear_ratio**2


def spin_up(params: BusParameters, speed: float, target: float, duration: float) -> SpinUp:
    """The inverter spins the rotor (J_eq = `rotor_inertia`) from `speed` toward `target` at its
    envelope torque (eq. 5.1 limits: T_max below base speed, P_max / w above) for at most
    `duration` s: dt = J_eq dw / T(w), per speed interval by the midpoint rule, so the shaft work is
    exactly the kinetic energy 0.5 J_eq (w1^2 - w0^2); the e-motor's loss model at that torque comes
    on top (hhbus_plant.emotor.power_loss). The pump's idle drag is left out (a spin-up lasts well
    under 0.1 s)."""
    j = rotor_inertia(params)
    w0, w_target = max(float(speed), 0.0), min(float(target), params.emotor.max_speed)
    if not w_target > w0:
        return SpinUp(w0, 0.0, True, 0.0, 0.0, 0.0)
    dw = (w_target - w0) / SPIN_UP_INTERVALS
    used = loss = 0.0
    w, done = w0, True
    for i in range(SPIN_UP_INTERVALS):
        w_mid = w + 0.5 * dw
        torque = float(em.max_torque(params.emotor, w_mid))
        if not torque > 0.0:
            done = False
            break
        t = j * dw / torque
        if used + t > duration:  # the step ends in this interval: its part of it, at the same torque
            part = (duration - used) * torque / j
            loss += float(em.power_loss(params.emotor, torque, w + 0.5 * part)) * (duration - used)
            used, w, done = duration, w + part, False
            break
        loss += float(em.power_loss(params.emotor, torque, w_mid)) * t
        used += t
        w = w_target if i == SPIN_UP_INTERVALS - 1 else w0 + (i + 1) * dw
    kinetic = 0.5 * j * (w * w - w0 * w0)
    return SpinUp(w, used, done, kinetic + loss, kinetic, loss)


__all__ = ["MOTOR_SIDE_OFF", "PUMP_SIDE_OFF", "SPIN_UP_INTERVALS", "MotorSideIdle", "PumpSideIdle", "SpinUp",
           "emotor_spinning", "motor_side", "pump_side", "rotor_inertia", "spin_up"]

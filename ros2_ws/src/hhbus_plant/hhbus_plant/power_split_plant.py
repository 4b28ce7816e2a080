"""The forward plant of the power-split bus (issue 17): the same bus, e-motor and units as the HST
plant, the transmission of `hhbus_plant.power_split`. A `Plant` with the same interface
(`initial_state`, `step`, `energy_balance`, `state`, `dt`), the way `ElectricDrivePlant` is, so the
same driver, loop and graph run it; only the powertrain of the step differs.

Commands (HstCommand): `motor_displacement_fraction` is unit B's, `pump_displacement_fraction` unit
A's, each through the actuators' rate limit (hydrostatic_transmission.yaml). Unit A below
`lockup_below_fraction` (a command of 0) locks the mechanical mode: sun brake on, unit A's clutch
open, the variator at zero flow. Above it the power splits at the commanded fractions; where that
point would need circulating power or overspeed a unit or the e-motor, the train locks up for the
step instead (speed limits flagged, as the HST plant's overspeed control). Pressure, unit B's rated
torque and the e-motor's envelope cap the torque (flagged), as in the HST plant.

Not driving (coasting, braking, standing) the train is locked up: the e-motor turns with the wheels,
energised (its no-load losses, `idle.emotor_spinning`, as the electric bus), the units stand still.
With `valve_mode` REGENERATION requested (the `power_split+regen` variant) the e-motor brakes the
bus through the locked train first, the friction brakes the rest (as the electric bus).
The e-motor's rotor inertia is carried with the vehicle's acceleration at the present ratio.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

from hhbus_plant import accumulator as ac
from hhbus_plant import emotor as em
from hhbus_plant import idle
from hhbus_plant.components.step_kernel import ROW_NAMES
from hhbus_plant.params import BusParameters
from hhbus_plant.plant import ENERGY_TERMS, STANDSTILL_SPEED, Plant
from hhbus_plant.power_split import (PowerSplitParameters, evaluate_lockup_point, evaluate_split,
                                     load_power_split, lockup_tractive_capacity, mechanical_ratio)
from hhbus_common.signals import (VALVE_MODE_DRIVE, VALVE_MODE_REGENERATION, DriverCommandSample, HstCommandSample,
                                 PlantStateSample)
from hhbus_plant.vehicle import motor_speed_from_vehicle, road_load

SPEED_LIMITS = ("limit_motor_speed", "limit_pump_speed", "limit_emotor_speed")
TORQUE_LIMITS = ("limit_pressure_relief", "limit_motor_torque", "limit_emotor_torque", "limit_emotor_power")
POINT_ENERGIES = ("gear_loss", "pump_loss", "motor_loss", "charge_pump", "differential_loss")


class PowerSplitPlant(Plant):
    """Vehicle and the input-coupled power-split transmission; `step` advances one fixed step `dt` (s).
    Not compiled yet (issue 26 part 1b): its step is the quasi-static plant's Python frame (`step`,
    the frame `plant_kernels.finish` compiles for the other plants) around `_powertrain`; the state's
    attributes are KernelPlant's views of the state array, as the compiled plants'."""

    def __init__(self, params: BusParameters, dt: float, split: PowerSplitParameters | None = None,
                 initial_speed: float = 0.0):
        self.split = split or load_power_split(params.source_directory)
        self._mechanical_ratio = mechanical_ratio(self.split, params)
        super().__init__(params, dt, initial_speed)
        self._x_min_p = 0.0  # unit A's command reaches 0: the lock-up

    def reset(self, initial_speed: float = 0.0) -> None:
        super().reset(initial_speed)
        self._x_p = 0.0
        self._last_hst = (1.0, 0.0)
        self._ratio = self._mechanical_ratio  # e-motor speed / wheel speed of the last step
        self._state = self._make_state(evaluate_lockup_point(self.params, self.split, 0.0, self._speed), 0.0, 0.0, {},
                                       road_grade=0.0)

    def _rate_limited(self, current, target):
        step = self.params.transmission.displacement_rate_limit * self.dt
        return current + min(max(target - current, -step), step)

    def _overspeed(self, speed: float) -> bool:
        return motor_speed_from_vehicle(self.params.vehicle, speed) > self.params.motor.max_speed

    def step(self, driver: DriverCommandSample, hst: HstCommandSample, road_grade: float = 0.0) -> PlantStateSample:
        """Advance one step: state k -> k+1 (see the module docstring)."""
        vehicle, dt = self.params.vehicle, self.dt
        accelerator, brk, x_m_cmd, x_p_cmd, grade, requested_mode, rejected = self._sanitize(driver, hst, road_grade)
        self._idle_power = 0.0
        if rejected:
            self._rejected += 1
        flags: dict[str, bool] = {}
        speed = self._speed
        demand = accelerator * self.max_tractive_torque(speed)
        if self._overspeed(speed):
            demand = 0.0  # governor: no tractive torque above the drive's speed limit
        brake_command = brk * vehicle.max_braking_force
        self._emotor_enabled = bool(hst.emotor_enabled)
        if not self._emotor_enabled and self._free_rotor_speed is None:
            self._free_rotor_speed = 0.0  # inverter off: the e-motor taken as stopped (module docstring)
        torque, brake_command, point, overrides, energy = self._powertrain(
            accelerator, brk, demand, brake_command, x_m_cmd, x_p_cmd, requested_mode, speed, flags)
        loads = road_load(vehicle, speed, grade)
        resisting = float(loads.total)
        # the axle's spin loss: a drag while the wheels turn, blended with the friction brakes
        spin = self.params.differential_spin_torque / vehicle.wheel_radius if speed > STANDSTILL_SPEED else 0.0
        if spin > 0.0:
            brake_command = max(brake_command - spin, 0.0)
            resisting_total = resisting + spin
        else:
            resisting_total = resisting
        drive_force = torque / vehicle.wheel_radius - resisting_total
        m_eq = vehicle.equivalent_mass
        if speed <= STANDSTILL_SPEED and drive_force <= brake_command:
            # at rest and the drive does not overcome the brakes (or the grade: hill hold)
            acceleration = 0.0
            brake_force = max(drive_force, 0.0)
        else:
            acceleration = (drive_force - brake_command) / m_eq
            brake_force = brake_command
            if speed + acceleration * dt < 0.0:  # the brakes stop the bus within the step
                acceleration = -speed / dt
                brake_force = max(drive_force - m_eq * acceleration, 0.0)
        new_speed = max(speed + acceleration * dt, 0.0)
        mean_speed = 0.5 * (speed + new_speed)

        # energies of the step (J): the powertrain at the operating point; the road side with the
        # step's mean speed, so that road load + brakes + kinetic energy close exactly
        energy["wheel"] = max(torque, 0.0) * mean_speed / vehicle.wheel_radius
        energy["brake"] = brake_force * mean_speed
        energy["road_load"] = resisting * mean_speed
        energy["differential_spin"] = spin * mean_speed
        if self._heat_transfer:  # the gas's heat exchange with the shell over the step
            self._gas_temperature, heat = ac.relax(self.params.accumulator, self._gas_temperature, dt)
            energy["accumulator_heat"] = heat / dt
        cells = self._battery.step(energy["electric"], dt)  # the battery at its terminals
        energy["battery_loss"] = cells.loss_power
        energy["battery_internal"] = cells.internal_power
        self._idle_coast += self._idle_power * dt
        # the wheel power at the start-of-step speed feeds the powertrain side; the difference to
        # the mean-speed work is the explicit step's own (first-order) error, kept in the balance
        totals = self._energy  # a copy of the state array's totals: written back
        for name, power in energy.items():
            totals[name] += power * dt
        self._energy = totals
        self._acceleration = acceleration
        self._distance += mean_speed * dt
        self._speed = new_speed
        self._step += 1
        if any(flags.values()):
            self._violations += 1
        self._state = self._make_state(point, torque, brake_force, flags, road_grade=grade,
                                       resisting=resisting, demand=demand, overrides=overrides,
                                       pedals=(accelerator, brk))
        return self._state

    def step_row(self, accelerator, brake, x_m_cmd, x_p_cmd, valve_mode, enabled, grade=0.0) -> np.ndarray:
        """`step` of the commands as numbers, the sample as its float64 row (ROW_NAMES)."""
        state = self.step(DriverCommandSample(self._step, accelerator, brake, 0.0),
                          HstCommandSample(self._step, x_m_cmd, x_p_cmd, math.nan, valve_mode, enabled), grade)
        self._row[:] = [float(getattr(state, name)) for name in ROW_NAMES]
        return self._row

    def replay(self, commands) -> np.ndarray:
        """`step_row` for each row of `commands` (step_kernel.COMMAND_NAMES), the rows of the steps."""
        commands = np.asarray(commands, dtype=np.float64)
        rows = np.empty((len(commands), len(ROW_NAMES)))
        for k, (acc, brk, x_m, x_p, mode, enabled, grade) in enumerate(commands.tolist()):
            rows[k] = self.step_row(acc, brk, x_m, x_p, int(mode), enabled != 0.0, grade)
        return rows

    def max_tractive_torque(self, speed: float) -> float:
        """Pedal scale: the e-motor's envelope through the locked-up train (N*m at the wheels)."""
        return lockup_tractive_capacity(self.params, self.split, speed)

    def _largest(self, evaluate, demand, flags):
        """The largest tractive torque <= demand within pressure, unit B's rating and the e-motor's
        envelope, and its point; the limit that bound it flagged."""
        point = evaluate(demand)
        bound = [name for name in TORQUE_LIMITS if bool(getattr(point, name))]
        if not bound:
            return demand, point
        e, p = self.params.emotor, self.params

        def excess(t):
            q = evaluate(t)
            w = float(q.emotor_speed)
            margins = [abs(float(q.emotor_torque)) / max(float(em.max_torque(e, w)), 1e-9) - 1.0]
            if not bool(q.lockup):
                margins += [float(q.pressure) / p.max_pressure - 1.0,
                            float(q.motor_shaft_torque) / p.motor_torque_limit - 1.0]
            return max(margins)

        for name in bound:
            flags[name] = True
        if excess(1e-9) >= 0.0:
            return 0.0, evaluate(0.0)
        torque = brentq(excess, 1e-9, demand, xtol=1e-6)
        return torque, evaluate(torque)

    def _powertrain(self, acc, brk, demand, brake_command, x_m_cmd, x_p_cmd, requested_mode, speed, flags):
        p, ps, vehicle = self.params, self.split, self.params.vehicle
        energy = dict.fromkeys(ENERGY_TERMS, 0.0)
        w_w = speed / vehicle.wheel_radius
        x_b = self._rate_limited(self._x_m, x_m_cmd)
        x_a = self._rate_limited(self._x_p, x_p_cmd)
        em_acc = self._acceleration / vehicle.wheel_radius * self._ratio
        mode = VALVE_MODE_DRIVE
        torque = 0.0
        if demand > 0.0:
            point = None
            if x_a >= ps.lockup_below_fraction:
                def split(t):
                    return evaluate_split(p, ps, t, speed, x_b, x_a, emotor_acceleration=em_acc)

                trial = split(demand)
                speed_bound = [name for name in SPEED_LIMITS if bool(getattr(trial, name))]
                if speed_bound or bool(trial.limit_circulating):
                    for name in speed_bound:  # the overspeed control locks the train up for the step
                        flags[name] = True
                else:
                    torque, point = self._largest(split, demand, flags)
            if point is None:
                def locked(t):
                    return evaluate_lockup_point(p, ps, t, speed, emotor_acceleration=em_acc)

                torque, point = self._largest(locked, demand, flags)
            w_em, t_em = float(point.emotor_speed), float(point.emotor_torque)
            energy["electric"] = float(point.electric_power)
            energy["emotor_loss"] = energy["electric"] - t_em * w_em
            energy["rotor_inertia"] = p.emotor.inertia * em_acc * w_em
            for name in POINT_ENERGIES:
                energy[name] = float(getattr(point, name))
        else:
            regenerate = (requested_mode == VALVE_MODE_REGENERATION and brake_command > 0.0
                          and speed >= ps.min_regeneration_speed)
            if regenerate:
                capacity = lockup_tractive_capacity(p, ps, speed, braking=True)
                braking = min(brake_command * vehicle.wheel_radius, capacity)
                point = evaluate_lockup_point(p, ps, -braking, speed)
                torque = -braking
                brake_command = max(brake_command - braking / vehicle.wheel_radius, 0.0)
                energy["electric"] = float(point.electric_power)
                energy["emotor_loss"] = energy["electric"] - float(point.emotor_torque) * float(point.emotor_speed)
                for name in POINT_ENERGIES:
                    energy[name] = float(getattr(point, name))
                mode = VALVE_MODE_REGENERATION
            else:  # coasting or standing: locked up, the energised e-motor turns with the wheels
                point = evaluate_lockup_point(p, ps, 0.0, speed)
                spinning = idle.emotor_spinning(p, float(point.emotor_speed))
                energy["electric"] = energy["emotor_loss"] = spinning
                self._idle_power += spinning
        if w_w > 0.0:
            self._ratio = float(point.emotor_speed) / w_w
        self._x_m, self._x_p = x_b, x_a
        self._mode = mode
        self._pressure = float(point.pressure)
        overrides = {"electric_power": energy["electric"]} if not demand > 0.0 else {}
        return torque, brake_command, point, overrides, energy


__all__ = ["PowerSplitPlant"]

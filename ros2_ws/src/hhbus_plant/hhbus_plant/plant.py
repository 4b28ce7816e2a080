"""The forward plant: vehicle + HST + e-motor, one fixed step per call (thesis section 7.3/7.4).

The driver's pedals set the tractive torque by the thesis' linear accelerator model (pedal x
maximum tractive torque at that speed) and the friction brakes (pedal x mu m g); the HST is
solved at the commanded displacements with `evaluate_hst` (the same function as the backward
solver and the maps), and every physical limit is enforced and flagged:

- displacement actuators: rate limit, range [x_min, 1];
- pump / e-motor overspeed: the motor displacement is reduced until the pump (and so the
  e-motor, eq. 5.19) is within its speed limit (a speed-limiting control, as on real units);
- hydraulic motor overspeed (bus above top speed): no tractive torque (governor);
- pressure above the relief setting: the relief valve caps the pressure, so the torque is
  what the motor gives at that pressure;
- e-motor torque/power envelope: the inverter limits the torque, so less tractive torque.

Explicit (forward Euler) step: the HST is evaluated at the state at the start of the step; the
returned state k+1 carries the speed at the end of the step and the powertrain variables (and
energies) of the step. Commands that are NaN/inf are rejected (the last valid one is held),
out-of-range ones clamped; both are counted in `rejected_commands`.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

from hhbus_plant import emotor as em
from hhbus_plant import hydraulic_units as hu
from hhbus_plant.hst import LIMIT_NAMES, evaluate_hst, max_tractive_torque
from hhbus_plant.params import BusParameters
from hhbus_plant.signals import (VALVE_MODE_DRIVE, DriverCommandSample, HstCommandSample,
                                 PlantStateSample)
from hhbus_plant.vehicle import road_load

STANDSTILL_SPEED = 1e-3  # m/s


def _finite_or(value, fallback):
    try:
        value = float(value)
    except (TypeError, ValueError):
        return fallback, True
    return (value, False) if math.isfinite(value) else (fallback, True)


def _clamped(value, low, high):
    clamped = min(max(value, low), high)
    return clamped, clamped != value


class Plant:
    """Vehicle and hydrostatic transmission; `step` advances one fixed step `dt` (s)."""

    def __init__(self, params: BusParameters, dt: float, initial_speed: float = 0.0):
        if not (math.isfinite(dt) and 0.0 < dt <= 0.1):
            raise ValueError(f"plant step dt = {dt!r} s must be in (0, 0.1]")
        self.params = params
        self.dt = float(dt)
        self._x_min_m = params.motor.min_displacement_fraction
        self._x_min_p = params.pump.min_displacement_fraction
        self.reset(initial_speed)

    def reset(self, initial_speed: float = 0.0) -> None:
        self._step = 0
        self._speed = float(initial_speed)
        self._acceleration = 0.0
        self._distance = 0.0
        self._x_m = 1.0
        self._x_p = 1.0
        self._pump_speed = 0.0
        self._pump_acceleration = 0.0
        self._pressure = 0.0
        self._last_driver = (0.0, 1.0)  # (accelerator, brake): held while commands are invalid
        self._last_hst = (1.0, 1.0)
        self._energy = {"electric": 0.0, "wheel": 0.0, "brake": 0.0}
        self._violations = 0
        self._rejected = 0
        self._state = self._make_state(self._evaluate(0.0, self._speed, 1.0, 1.0), 0.0, 0.0, {},
                                       road_grade=0.0)

    @property
    def state(self) -> PlantStateSample:
        return self._state

    def initial_state(self) -> PlantStateSample:
        return self._state

    # -- commands ---------------------------------------------------------------------------
    def _sanitize(self, driver: DriverCommandSample, hst: HstCommandSample, road_grade):
        rejected = False
        acc, bad_a = _finite_or(driver.accelerator_pedal, self._last_driver[0])
        brk, bad_b = _finite_or(driver.brake_pedal, self._last_driver[1])
        acc, clip_a = _clamped(acc, 0.0, 1.0)
        brk, clip_b = _clamped(brk, 0.0, 1.0)
        x_m, bad_m = _finite_or(hst.motor_displacement_fraction, self._last_hst[0])
        x_p, bad_p = _finite_or(hst.pump_displacement_fraction, self._last_hst[1])
        x_m, clip_m = _clamped(x_m, self._x_min_m, 1.0)
        x_p, clip_p = _clamped(x_p, self._x_min_p, 1.0)
        grade, bad_g = _finite_or(road_grade, 0.0)
        grade, clip_g = _clamped(grade, -0.3, 0.3)
        rejected = any((bad_a, bad_b, clip_a, clip_b, bad_m, bad_p, clip_m, clip_p, bad_g, clip_g))
        self._last_driver = (acc, brk)
        self._last_hst = (x_m, x_p)
        return acc, brk, x_m, x_p, grade, rejected

    def _rate_limited(self, current, target):
        step = self.params.transmission.displacement_rate_limit * self.dt
        return current + min(max(target - current, -step), step)

    def _speed_limited_motor_displacement(self, x_m, x_p, motor_speed):
        """Largest motor displacement keeping the pump and the e-motor within their speed limits."""
        p = self.params
        if motor_speed <= 0.0:
            return x_m, False, False
        pump_limit = min(p.pump.max_speed, p.emotor.max_speed / p.transmission.gear_ratio)
        # leakage at the pressure limit: the cap then holds at any pressure and does not depend
        # on the state (a cap that moved with the pressure would chatter)
        leak = float(hu.leakage_flow(p.motor, p.max_pressure) + hu.leakage_flow(p.pump, p.max_pressure))
        x_max = (pump_limit * x_p * p.pump.displacement - leak) / (p.motor.displacement * motor_speed)
        if x_m <= x_max:
            return x_m, False, False
        pump_bound = p.pump.max_speed <= p.emotor.max_speed / p.transmission.gear_ratio
        return max(self._x_min_m, x_max), pump_bound, not pump_bound

    # -- physics ----------------------------------------------------------------------------
    def _evaluate(self, torque, speed, x_m, x_p):
        vehicle = self.params.vehicle
        motor_acc = self._acceleration / vehicle.wheel_radius * vehicle.differential_ratio
        return evaluate_hst(self.params, torque, speed, x_m, x_p, motor_acceleration=motor_acc,
                            pump_acceleration=self._pump_acceleration)

    def _torque_at_pressure_limit(self, speed, x_m):
        p, vehicle = self.params, self.params.vehicle
        w_m = speed / vehicle.wheel_radius * vehicle.differential_ratio
        motor_acc = self._acceleration / vehicle.wheel_radius * vehicle.differential_ratio
        hydraulic = float(hu.motor_torque(p.motor, p.max_pressure, x_m, w_m))
        shaft = hydraulic - p.motor.inertia * motor_acc
        return max(shaft * vehicle.differential_ratio * vehicle.differential_efficiency, 0.0)

    def _emotor_excess(self, point) -> float:
        """How far the e-motor torque is beyond its envelope (N*m, > 0 means beyond)."""
        w = float(point.emotor_speed)
        return float(point.emotor_torque) - float(em.max_torque(self.params.emotor, w))

    def _deliverable(self, demand, speed, x_m, x_p, flags):
        """Tractive torque the HST can deliver (<= demand) and its operating point."""
        point = self._evaluate(demand, speed, x_m, x_p)
        if demand <= 0.0:
            return 0.0, point
        if point.limit_pressure_relief:
            flags["limit_pressure_relief"] = True
            demand = self._torque_at_pressure_limit(speed, x_m)
            point = self._evaluate(demand, speed, x_m, x_p)
        if demand > 0.0 and self._emotor_excess(point) > 1e-9:
            low_point = self._evaluate(1e-9, speed, x_m, x_p)
            if self._emotor_excess(low_point) >= 0.0:
                demand = 0.0
            else:
                demand = brentq(lambda t: self._emotor_excess(self._evaluate(t, speed, x_m, x_p)),
                                1e-9, demand, xtol=1e-6)
            power_bound = float(point.emotor_speed) > self.params.emotor.base_speed
            flags["limit_emotor_power" if power_bound else "limit_emotor_torque"] = True
            point = self._evaluate(demand, speed, x_m, x_p)
        return demand, point

    def step(self, driver: DriverCommandSample, hst: HstCommandSample, road_grade: float = 0.0) -> PlantStateSample:
        """Advance one step: state k -> k+1 (see the module docstring)."""
        p, vehicle, dt = self.params, self.params.vehicle, self.dt
        acc, brk, x_m_cmd, x_p_cmd, grade, rejected = self._sanitize(driver, hst, road_grade)
        if rejected:
            self._rejected += 1
        flags: dict[str, bool] = {}
        speed = self._speed
        motor_speed = speed / vehicle.wheel_radius * vehicle.differential_ratio
        x_p = self._rate_limited(self._x_p, x_p_cmd)
        # overspeed protection: the motor displacement target is capped so that the pump and the
        # e-motor stay within their speed limits; the actuator slews to the target at its rate
        # limit and, should the slew lag, is held at the cap.
        target, pump_limited, emotor_limited = self._speed_limited_motor_displacement(x_m_cmd, x_p, motor_speed)
        x_m = self._rate_limited(self._x_m, target)
        x_m, slew_pump, slew_emotor = self._speed_limited_motor_displacement(x_m, x_p, motor_speed)
        pump_limited, emotor_limited = pump_limited or slew_pump, emotor_limited or slew_emotor
        if pump_limited:
            flags["limit_pump_speed"] = True
        if emotor_limited:
            flags["limit_emotor_speed"] = True

        demand = acc * float(max_tractive_torque(p, speed))
        if motor_speed > p.motor.max_speed:
            flags["limit_motor_speed"] = True
            demand = 0.0
        torque, point = self._deliverable(demand, speed, x_m, x_p, flags)

        loads = road_load(vehicle, speed, grade)
        resisting = float(loads.total)
        drive_force = torque / vehicle.wheel_radius - resisting
        brake_command = brk * vehicle.max_braking_force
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

        electric_power = float(point.electric_power)
        wheel_power = float(point.wheel_power)
        self._energy["electric"] += electric_power * dt
        self._energy["wheel"] += max(wheel_power, 0.0) * dt
        self._energy["brake"] += brake_force * mean_speed * dt
        # eq. 5.18 on the kinematic pump speed (eq. 5.12 without leakage): the leakage part jumps
        # with the pressure in a model without oil compressibility, and its derivative would
        # make the explicit inertia term ring.
        kinematic_pump_speed = motor_speed * x_m * p.motor.displacement / (x_p * p.pump.displacement)
        self._pump_acceleration = (kinematic_pump_speed - self._pump_speed) / dt if self._step > 0 else 0.0
        self._pump_speed = kinematic_pump_speed
        self._pressure = float(point.pressure) if math.isfinite(float(point.pressure)) else p.max_pressure
        self._x_m, self._x_p = x_m, x_p
        self._acceleration = acceleration
        self._distance += mean_speed * dt
        self._speed = new_speed
        self._step += 1
        if any(flags.values()):
            self._violations += 1
        self._state = self._make_state(point, torque, brake_force, flags, road_grade=grade,
                                       resisting=resisting, demand=demand)
        return self._state

    def _make_state(self, point, torque, brake_force, flags, road_grade, resisting=0.0, demand=0.0) -> PlantStateSample:
        vehicle = self.params.vehicle
        f = {name: float(getattr(point, name)) for name in (
            "pressure", "motor_speed", "motor_flow", "motor_volumetric_efficiency",
            "motor_mechanical_efficiency", "pump_speed", "pump_flow", "pump_volumetric_efficiency",
            "pump_mechanical_efficiency", "emotor_speed", "emotor_torque", "emotor_efficiency",
            "electric_power", "emotor_mechanical_power", "hst_efficiency", "total_efficiency")}
        pressure = f["pressure"] if math.isfinite(f["pressure"]) else self.params.max_pressure
        tractive_force = torque / vehicle.wheel_radius - vehicle.wheel_inertia * self._acceleration / vehicle.wheel_radius**2
        return PlantStateSample(
            step=self._step, time=self._step * self.dt,
            vehicle_speed=self._speed, vehicle_acceleration=self._acceleration,
            distance=self._distance, road_grade=float(road_grade),
            tractive_force=tractive_force, tractive_torque=float(torque), tractive_torque_demand=float(demand),
            friction_brake_force=float(brake_force), road_load_force=float(resisting),
            motor_speed=f["motor_speed"], motor_torque=float(point.motor_shaft_torque),
            motor_displacement_fraction=self._x_m, motor_flow=f["motor_flow"],
            motor_volumetric_efficiency=f["motor_volumetric_efficiency"],
            motor_mechanical_efficiency=f["motor_mechanical_efficiency"],
            pump_speed=f["pump_speed"], pump_torque=float(point.pump_shaft_torque),
            pump_displacement_fraction=self._x_p, pump_flow=f["pump_flow"],
            pump_volumetric_efficiency=f["pump_volumetric_efficiency"],
            pump_mechanical_efficiency=f["pump_mechanical_efficiency"],
            pressure=pressure, emotor_speed=f["emotor_speed"], emotor_torque=f["emotor_torque"],
            emotor_efficiency=f["emotor_efficiency"], emotor_electric_power=f["electric_power"],
            emotor_mechanical_power=f["emotor_mechanical_power"],
            hst_efficiency=f["hst_efficiency"], total_efficiency=f["total_efficiency"],
            valve_mode=VALVE_MODE_DRIVE, accumulator_pressure=0.0, accumulator_state_of_charge=0.0,
            energy_electric=self._energy["electric"], energy_wheel_positive=self._energy["wheel"],
            energy_friction_brake=self._energy["brake"], energy_accumulator=0.0,
            **{name: bool(flags.get(name, False)) for name in LIMIT_NAMES},
            limit_violations=self._violations, rejected_commands=self._rejected)


__all__ = ["Plant", "STANDSTILL_SPEED"]

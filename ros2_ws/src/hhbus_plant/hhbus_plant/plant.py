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

Valve modes (section 5.1, HstCommand.valve_mode): DRIVE (A closed, B up: the HST above);
REGENERATION (A open, B down: the wheel-side unit pumps into the accumulator; the brake pedal's
demand is blended: the unit's torque at the accumulator pressure first, the friction brakes for
the rest); DISCHARGE (A open, B up: the accumulator drives the motor; its displacement is set
for the pedal's torque demand). A requested mode that the state does not admit (accumulator
full or empty, bus too slow to regenerate, a demand the accumulator cannot carry) falls back to
DRIVE for that step; the pump and e-motor idle outside DRIVE.

Issue 13 (each switched off exactly by `BusParameters.without_issue13_effects`, which reproduces
the model before it, tests/test_plant_oracle.py): idle and coast losses of every spinning unit
(`hhbus_plant.idle`), the charge pump (in `evaluate_hst` while driving, in `idle` otherwise), the
axle's spin loss (a drag at the wheels while they turn), the motor's rated shaft torque (held and
flagged `limit_motor_torque`), valve A's pressure drop on the accumulator path (dp = k Q^2), the
accumulator gas's heat exchange with its shell (`accumulator.relax`, Pourmovahed-Otis), and the
battery (`hhbus_plant.battery`: the electric power is at its terminals; the cells also give its
R I^2 loss, on charge and discharge). Braking drag (idle motor, axle spin) is blended with the
friction brakes like regeneration: the brakes give what the driver's request leaves.

Inverter off (HstCommand.emotor_enabled false, the coast policy `freewheel`): the e-motor is
taken as stopped at once (algebraic e-motor speed: its spin-down on its own iron/windage and the
pump's losses is not resolved; like the rotor's deceleration in any coast it is not booked), so no
e-motor or pump-side idle loss and no electric power; the wheels still turn the motor (its coast
loss as above); the HST carries no torque, whatever the demand. When the inverter is on again the
rotor is first spun up to the flow-matched speed (eq. 5.12, 5.19) at the e-motor's envelope torque
(`idle.spin_up`: the kinetic energy 0.5 J_eq w^2 plus the e-motor's losses, from the battery,
booked as `rotor_inertia` and `emotor_loss` and in the idle/coast subtotal; a transition within the
envelope, not flagged);
drive torque comes from the step after the spin-up ends (its time quantised to dt).

Explicit (forward Euler) step: the HST is evaluated at the state at the start of the step; the
returned state k+1 carries the speed at the end of the step and the powertrain variables (and
energies) of the step. Commands that are NaN/inf are rejected (the last valid one is held),
out-of-range ones clamped; both are counted in `rejected_commands`.
"""
from __future__ import annotations

import math
from operator import attrgetter
from struct import Struct

from scipy.optimize import brentq

from hhbus_plant import accumulator as ac
from hhbus_plant import emotor as em
from hhbus_plant import hydraulic_units as hu
from hhbus_plant import idle
from hhbus_plant.battery import Battery
from hhbus_plant.hst import LIMIT_NAMES, evaluate_hst_point, max_tractive_torque
from hhbus_plant.params import BusParameters
from hhbus_common.signals import (VALVE_MODE_DISCHARGE, VALVE_MODE_DRIVE, VALVE_MODE_REGENERATION,
                                 VALVE_MODES, DriverCommandSample, HstCommandSample, PlantStateSample,
                                 check_fields, from_fields)
from hhbus_plant.vehicle import motor_acceleration_from_vehicle, motor_speed_from_vehicle, road_load, wheel_speed

STANDSTILL_SPEED = 1e-3  # m/s
ENERGY_TERMS = ("electric", "wheel", "brake", "road_load", "emotor_loss", "gear_loss", "pump_loss",
                "motor_loss", "differential_loss", "rotor_inertia", "accumulator_relief", "accumulator_in",
                "accumulator_out",
                # issue 13: each from its own model (charge pump, axle spin, valve A, gas heat, battery)
                "charge_pump", "differential_spin", "valve_loss", "accumulator_heat", "battery_loss",
                "battery_internal")
# the sinks of the balance besides road load, brakes and kinetic energy (energy_balance)
LOSS_TERMS = ("emotor_loss", "gear_loss", "pump_loss", "motor_loss", "differential_loss", "rotor_inertia",
              "accumulator_relief", "charge_pump", "differential_spin", "valve_loss", "accumulator_heat",
              "battery_loss")


# the state's fields read from the operating point: (state field or override key, point attribute)
_POINT_FIELDS = tuple((name, name) for name in (
    "pressure", "motor_speed", "motor_flow", "motor_volumetric_efficiency", "motor_mechanical_efficiency",
    "pump_speed", "pump_flow", "pump_volumetric_efficiency", "pump_mechanical_efficiency", "emotor_speed",
    "emotor_torque", "emotor_efficiency", "electric_power", "emotor_mechanical_power", "hst_efficiency",
    "total_efficiency", "pump_shaft_torque")) + (("motor_torque", "motor_shaft_torque"),)
_POINT_NAMES = tuple(name for name, _ in _POINT_FIELDS)
_point_values = attrgetter(*(attribute for _, attribute in _POINT_FIELDS))  # one call: the tuple of them
_NO_LIMITS = dict.fromkeys(LIMIT_NAMES, False)  # the state's limit flags of a step that reached none
_EVALUATION_KEY = Struct("6d")  # _evaluate's inputs as their IEEE bytes (signed zeros apart, NaN its bits)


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
        self._heat_transfer = ac.has_heat_transfer(params.accumulator)
        self._max_pressure = params.max_pressure  # a property of the parameters: read once
        # the speed-limiting cap's constants (_speed_limited_motor_displacement): the pump's speed
        # limit and the leakage at the pressure limit do not depend on the state
        self._pump_speed_limit = min(params.pump.max_speed, params.emotor.max_speed / params.transmission.gear_ratio)
        self._pump_speed_bound = params.pump.max_speed <= params.emotor.max_speed / params.transmission.gear_ratio
        self._cap_leakage = float(hu.leakage_flow(params.motor, self._max_pressure)
                                  + hu.leakage_flow(params.pump, self._max_pressure))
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
        self._energy = dict.fromkeys(ENERGY_TERMS, 0.0)
        self._mode = VALVE_MODE_DRIVE
        self._accumulator_volume = self.params.accumulator.gas_volume  # m^3 of gas: empty (precharge)
        self._gas_temperature = self.params.accumulator.ambient_temperature  # K
        self._battery = Battery(self.params.battery)
        self._idle_coast = 0.0  # J
        self._idle_power = 0.0  # W, of the step being made
        self._free_rotor_speed = None  # rad/s of an e-motor off or spinning up; None: it follows the HST
        self._emotor_enabled = True  # the step's HstCommand.emotor_enabled
        self._initial_kinetic = self._kinetic_energy(self._speed)
        self._violations = 0
        self._rejected = 0
        self._soc_pressure = math.nan  # the state of charge's cache (_make_state): nothing yet
        self._last_evaluation = (None, None)  # _evaluate's last (inputs, point)
        self._state = self._make_state(self._evaluate(0.0, self._speed, 1.0, 1.0), 0.0, 0.0, {},
                                       road_grade=0.0)
        check_fields(PlantStateSample, self._state)  # _make_state's keys, once (from_fields counts them)

    def _kinetic_energy(self, speed: float) -> float:
        return 0.5 * self.params.vehicle.equivalent_mass * speed**2

    @property
    def accumulator_pressure(self) -> float:
        if self._heat_transfer:
            return ac.gas_pressure(self.params.accumulator, self._accumulator_volume, self._gas_temperature)
        return float(ac.pressure_at(self.params.accumulator, self._accumulator_volume))

    def accumulator_energy(self, pressure: float) -> float:
        """Energy the gas stores at `pressure` and the current gas volume (J, eq. 5.8's work, or the
        internal energy above precharge with heat transfer)."""
        if self._heat_transfer:
            return ac.internal_energy(self.params.accumulator, pressure, self._accumulator_volume)
        return float(ac.stored_energy(self.params.accumulator, pressure))

    def energy_balance(self) -> dict[str, float]:
        """Every energy since the start (J) and the balance residual: sources (the battery's cells,
        accumulator release) less sinks (road load, friction, kinetic energy, every loss in
        LOSS_TERMS). `electric` is at the battery terminals; `battery_internal` (V_oc I) equals
        electric + battery_loss; `idle_coast` is the part of the losses booked while the HST carried
        no drive torque (a subtotal, not a term of its own)."""
        e = dict(self._energy)
        e["accumulator_stored"] = self.accumulator_energy(self.accumulator_pressure)
        e["kinetic_change"] = self._kinetic_energy(self._speed) - self._initial_kinetic
        e["idle_coast"] = self._idle_coast
        sources = e["electric"] + e["battery_loss"] - e["accumulator_stored"]
        sinks = e["road_load"] + e["brake"] + e["kinetic_change"]
        for name in LOSS_TERMS:
            sinks += e[name]
        e["residual"] = sources - sinks
        return e

    @property
    def state(self) -> PlantStateSample:
        return self._state

    def initial_state(self) -> PlantStateSample:
        return self._state

    # -- commands ---------------------------------------------------------------------------
    def _sanitize(self, driver: DriverCommandSample, hst: HstCommandSample, road_grade):
        accelerator, brk = driver.accelerator_pedal, driver.brake_pedal
        x_m, x_p = hst.motor_displacement_fraction, hst.pump_displacement_fraction
        if (type(accelerator) is float and type(brk) is float and type(x_m) is float and type(x_p) is float
                and type(road_grade) is float and 0.0 <= accelerator <= 1.0 and 0.0 <= brk <= 1.0
                and self._x_min_m <= x_m <= 1.0 and self._x_min_p <= x_p <= 1.0 and -0.3 <= road_grade <= 0.3
                and hst.valve_mode in VALVE_MODES):
            # every command finite and in range: what the checks below return for it, unchanged
            self._last_driver = (accelerator, brk)
            self._last_hst = (x_m, x_p)
            return accelerator, brk, x_m, x_p, road_grade, hst.valve_mode, False
        accelerator, bad_a = _finite_or(driver.accelerator_pedal, self._last_driver[0])
        brk, bad_b = _finite_or(driver.brake_pedal, self._last_driver[1])
        accelerator, clip_a = _clamped(accelerator, 0.0, 1.0)
        brk, clip_b = _clamped(brk, 0.0, 1.0)
        x_m, bad_m = _finite_or(hst.motor_displacement_fraction, self._last_hst[0])
        x_p, bad_p = _finite_or(hst.pump_displacement_fraction, self._last_hst[1])
        x_m, clip_m = _clamped(x_m, self._x_min_m, 1.0)
        x_p, clip_p = _clamped(x_p, self._x_min_p, 1.0)
        mode = hst.valve_mode if hst.valve_mode in VALVE_MODES else VALVE_MODE_DRIVE
        bad_v = hst.valve_mode not in VALVE_MODES
        grade, bad_g = _finite_or(road_grade, 0.0)
        grade, clip_g = _clamped(grade, -0.3, 0.3)
        rejected = any((bad_a, bad_b, clip_a, clip_b, bad_m, bad_p, clip_m, clip_p, bad_g, clip_g, bad_v))
        self._last_driver = (accelerator, brk)
        self._last_hst = (x_m, x_p)
        return accelerator, brk, x_m, x_p, grade, mode, rejected

    def _rate_limited(self, current, target):
        step = self.params.transmission.displacement_rate_limit * self.dt
        return current + min(max(target - current, -step), step)

    def _speed_limited_motor_displacement(self, x_m, x_p, motor_speed):
        """Largest motor displacement keeping the pump and the e-motor within their speed limits."""
        p = self.params
        motor_flow_at_full = p.motor.displacement * motor_speed
        if not motor_flow_at_full > 0.0:  # at rest (or a speed so small its product underflows)
            return x_m, False, False
        # leakage at the pressure limit (self._cap_leakage): the cap then holds at any pressure and
        # does not depend on the state (a cap that moved with the pressure would chatter)
        x_max = (self._pump_speed_limit * x_p * p.pump.displacement - self._cap_leakage) / motor_flow_at_full
        if x_m <= x_max:
            return x_m, False, False
        pump_bound = self._pump_speed_bound
        return max(self._x_min_m, x_max), pump_bound, not pump_bound

    # -- physics ----------------------------------------------------------------------------
    def _evaluate(self, torque, speed, x_m, x_p):
        """`evaluate_hst_point` at the state's accelerations; the last point again when its inputs are
        the same bits (a bus at rest asks the same point step after step: a third of the calls of an
        urban cycle)."""
        motor_acc = motor_acceleration_from_vehicle(self.params.vehicle, self._acceleration)
        key = _EVALUATION_KEY.pack(torque, speed, x_m, x_p, motor_acc, self._pump_acceleration)
        if key == self._last_evaluation[0]:
            return self._last_evaluation[1]
        point = evaluate_hst_point(self.params, torque, speed, x_m, x_p, motor_acceleration=motor_acc,
                                   pump_acceleration=self._pump_acceleration)
        self._last_evaluation = (key, point)
        return point

    def _torque_at_pressure_limit(self, speed, x_m):
        p, vehicle = self.params, self.params.vehicle
        w_m = motor_speed_from_vehicle(vehicle, speed)
        motor_acc = motor_acceleration_from_vehicle(vehicle, self._acceleration)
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
        if point.limit_motor_torque:  # the motor's rated shaft torque (eq. 5.17 at the rating)
            flags["limit_motor_torque"] = True
            vehicle = self.params.vehicle
            demand = self.params.motor_torque_limit * vehicle.differential_ratio * vehicle.differential_efficiency
            point = self._evaluate(demand, speed, x_m, x_p)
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

    def _admissible_mode(self, requested, accelerator, brk, speed, demand):
        """The requested valve mode if the state admits it, else DRIVE (mode transitions that
        respect the accumulator's pressure limits and the speed)."""
        a, p = self.params.accumulator, self.accumulator_pressure
        motor, vehicle = self.params.motor, self.params.vehicle
        if requested == VALVE_MODE_REGENERATION:
            if brk > 0.0 and speed >= a.min_regeneration_speed and p < a.max_pressure * (1 - 1e-6):
                return VALVE_MODE_REGENERATION
        elif requested == VALVE_MODE_DISCHARGE:
            if accelerator > 0.0 and p > a.precharge_pressure * 1.02 and speed > STANDSTILL_SPEED:
                w_m = motor_speed_from_vehicle(vehicle, speed)
                capacity = float(hu.motor_torque(motor, p, 1.0, w_m)) * vehicle.differential_ratio * vehicle.differential_efficiency
                if 0.0 < demand <= capacity:
                    return VALVE_MODE_DISCHARGE
        return VALVE_MODE_DRIVE

    def _accumulator_exchange(self, flow_in: float, pressure: float, dt: float) -> tuple[float, float]:
        """Move `flow_in` (m^3/s, negative = out) into the accumulator for dt; the relief valve
        spills what would exceed the maximum pressure. Returns (accepted flow, relieved flow)."""
        a = self.params.accumulator
        if self._heat_transfer:  # adiabatic from the present state to the maximum pressure
            v_full = min(self._accumulator_volume * (self.accumulator_pressure / a.max_pressure)
                         ** (1.0 / a.polytropic_exponent), self._accumulator_volume)
        else:
            v_full = float(ac.gas_volume_at(a, a.max_pressure))
        volume = self._accumulator_volume - flow_in * dt
        relieved = 0.0
        if volume < v_full:
            relieved = (v_full - volume) / dt
            volume = v_full
        volume = min(volume, a.gas_volume)
        accepted = (self._accumulator_volume - volume) / dt
        if self._heat_transfer:  # the adiabatic part of the step; the heat exchange is in `step`
            self._gas_temperature = ac.adiabatic_temperature(a, self._gas_temperature, self._accumulator_volume, volume)
        self._accumulator_volume = volume
        return accepted, relieved

    def max_tractive_torque(self, speed: float) -> float:
        """Pedal scale of the linear accelerator model (section 7.3), N*m at the wheels."""
        return float(max_tractive_torque(self.params, speed))

    def _overspeed(self, speed: float) -> bool:
        return motor_speed_from_vehicle(self.params.vehicle, speed) > self.params.motor.max_speed

    def _free_rotor(self, enabled, target_speed, energy, overrides) -> None:
        """An e-motor off (taken as stopped) or, inverter on again, spun up toward `target_speed`
        (rad/s, flow-matched) at its envelope (idle.spin_up): energies booked, the state's e-motor
        and pump fields overridden. The rotor follows the HST again once the target is reached."""
        p = self.params
        gear = p.transmission.gear_ratio
        if not enabled:
            self._free_rotor_speed = 0.0
            overrides.update(emotor_speed=0.0, emotor_torque=0.0, electric_power=0.0, emotor_mechanical_power=0.0,
                             emotor_efficiency=0.0, pump_speed=0.0, pump_flow=0.0, pump_shaft_torque=0.0)
            return
        spin = idle.spin_up(p, self._free_rotor_speed, target_speed, self.dt)
        if spin.duration > 0.0:
            mean_speed = 0.5 * (self._free_rotor_speed + spin.speed)
            torque = spin.kinetic / (mean_speed * spin.duration) if mean_speed > 0.0 else 0.0
            energy["electric"] += spin.electric / self.dt
            energy["rotor_inertia"] += spin.kinetic / self.dt
            energy["emotor_loss"] += spin.loss / self.dt
            self._idle_power += spin.electric / self.dt
            overrides.update(emotor_speed=spin.speed, emotor_torque=torque, electric_power=spin.electric / self.dt,
                             emotor_mechanical_power=spin.kinetic / self.dt,
                             emotor_efficiency=spin.kinetic / spin.electric, pump_speed=spin.speed / gear,
                             pump_shaft_torque=0.0)
        self._free_rotor_speed = None if spin.done else spin.speed

    def _pump_side_idle(self, point, energy, overrides, free=None) -> None:
        """The idle pump turned by the energised e-motor (hhbus_plant.idle): its losses booked; or,
        with `free` = (enabled, target speed), the e-motor off or spinning up (`_free_rotor`)."""
        if free is not None and self._free_rotor_speed is not None:
            self._free_rotor(*free, energy, overrides)
            return
        pump = idle.pump_side(self.params, float(point.pump_speed))
        if pump is idle.PUMP_SIDE_OFF:
            return
        energy["electric"] += pump.electric
        energy["emotor_loss"] += pump.emotor_loss
        energy["gear_loss"] += pump.gear_loss
        energy["pump_loss"] += pump.pump_loss
        energy["charge_pump"] += pump.charge_pump
        self._idle_power += pump.total
        t_em = pump.emotor_torque
        overrides.update(emotor_torque=t_em, electric_power=pump.electric,
                         emotor_mechanical_power=t_em * float(point.emotor_speed),
                         pump_shaft_torque=pump.pump_shaft_torque)

    def _free(self, speed, x_m, x_p):
        """`_pump_side_idle`'s `free` argument: the inverter state, the flow-matched e-motor speed at
        the step's displacements (eq. 5.12, 5.19, kinematic)."""
        p = self.params
        w_m = motor_speed_from_vehicle(p.vehicle, speed)
        target = p.transmission.gear_ratio * w_m * x_m * p.motor.displacement / (x_p * p.pump.displacement)
        return self._emotor_enabled, target

    def _powertrain(self, accelerator, brk, demand, brake_command, x_m_cmd, x_p_cmd, requested_mode, speed, flags):
        """The HST in the admissible valve mode: (tractive torque at the wheels, friction brake
        force still to apply, operating point, state overrides, step powers by ENERGY_TERMS)."""
        p, vehicle, dt = self.params, self.params.vehicle, self.dt
        w_w = wheel_speed(vehicle, speed)
        motor_speed = motor_speed_from_vehicle(vehicle, speed)
        motor_acc = motor_acceleration_from_vehicle(vehicle, self._acceleration)
        if self._overspeed(speed):
            flags["limit_motor_speed"] = True
        mode = self._admissible_mode(requested_mode, accelerator, brk, speed, demand)
        x_p = self._rate_limited(self._x_p, x_p_cmd)
        overrides: dict[str, float] = {}
        energy = dict.fromkeys(ENERGY_TERMS, 0.0)

        if mode == VALVE_MODE_DRIVE:
            # overspeed protection: the motor displacement target is capped so that the pump and
            # the e-motor stay within their speed limits; the actuator slews to the target at its
            # rate limit and, should the slew lag, is held at the cap.
            target, pump_limited, emotor_limited = self._speed_limited_motor_displacement(x_m_cmd, x_p, motor_speed)
            x_m = self._rate_limited(self._x_m, target)
            x_m, slew_pump, slew_emotor = self._speed_limited_motor_displacement(x_m, x_p, motor_speed)
            if pump_limited or slew_pump:
                flags["limit_pump_speed"] = True
            if emotor_limited or slew_emotor:
                flags["limit_emotor_speed"] = True
            free = self._free_rotor_speed is not None  # no HST torque before the e-motor is spun up
            torque, point = self._deliverable(0.0 if free else demand, speed, x_m, x_p, flags)
            if torque > 0.0:
                pressure = float(point.pressure)
                w_p, w_em = float(point.pump_speed), float(point.emotor_speed)
                pump_acc = self._pump_acceleration
                t_em, p_e = float(point.emotor_torque), float(point.electric_power)
                energy["electric"] = p_e
                energy["emotor_loss"] = p_e - t_em * w_em
                energy["rotor_inertia"] = (p.emotor.inertia * p.transmission.gear_ratio * pump_acc * w_em
                                           + p.pump.inertia * pump_acc * w_p + p.motor.inertia * motor_acc * motor_speed)
                pump_shaft_hydraulic = float(point.pump_hydraulic_torque) * w_p
                charge_pump = p.charge.pump_torque * w_p  # on the pump shaft (evaluate_hst)
                energy["gear_loss"] = pump_shaft_hydraulic * (1.0 / p.transmission.gear_efficiency - 1.0) \
                    + p.pump.inertia * pump_acc * w_p * (1.0 / p.transmission.gear_efficiency - 1.0) \
                    + charge_pump * (1.0 / p.transmission.gear_efficiency - 1.0)
                energy["charge_pump"] = charge_pump
                energy["pump_loss"] = float(hu.torque_loss(p.pump, pressure, w_p)) * w_p + pressure * float(hu.leakage_flow(p.pump, pressure))
                energy["motor_loss"] = float(hu.torque_loss(p.motor, pressure, motor_speed)) * motor_speed + pressure * float(hu.leakage_flow(p.motor, pressure))
                energy["differential_loss"] = torque * w_w * (1.0 / vehicle.differential_efficiency - 1.0)
            else:  # coasting, braking or standing: the units idle at the charge pressure (idle.py)
                self._pump_side_idle(point, energy, overrides, self._free(speed, x_m, x_p))
                motor = idle.motor_side(p, motor_speed)
                if motor is not idle.MOTOR_SIDE_OFF and speed > STANDSTILL_SPEED:
                    torque = -motor.wheel_drag_torque
                    brake_command = max(brake_command + torque / vehicle.wheel_radius, 0.0)  # blended
                    energy["motor_loss"] = motor.motor_loss
                    energy["differential_loss"] = motor.differential_loss
                    self._idle_power += motor.total
                    overrides.update(motor_torque=-motor.motor_torque_loss)
        else:
            a_pressure = self.accumulator_pressure
            k_valve = p.accumulator.valve_loss_coefficient
            point = self._evaluate(0.0, speed, self._x_m, x_p)  # pump and e-motor idle
            unit = p.motor
            losses = float(hu.torque_loss(unit, a_pressure, motor_speed))
            if mode == VALVE_MODE_REGENERATION:
                # brake blending: the unit (as a pump) takes what it can at the accumulator pressure
                wanted = brake_command * vehicle.wheel_radius * vehicle.differential_efficiency / vehicle.differential_ratio
                target = (wanted - losses) / (unit.displacement * a_pressure)
                x_m = self._rate_limited(self._x_m, min(max(target, unit.min_displacement_fraction), 1.0))
                # valve A's drop at the flow: the unit pumps against the accumulator pressure + k Q |Q|
                estimate = float(hu.pump_flow(unit, a_pressure, x_m, motor_speed))
                unit_pressure = a_pressure + k_valve * estimate * abs(estimate)
                unit_torque = float(hu.pump_torque(unit, unit_pressure, x_m, motor_speed))  # absorbed at the unit shaft
                flow = float(hu.pump_flow(unit, unit_pressure, x_m, motor_speed))
                losses = float(hu.torque_loss(unit, unit_pressure, motor_speed))
                accepted, relieved = self._accumulator_exchange(flow, a_pressure, dt)
                if relieved > 0.0:
                    flags["limit_pressure_relief"] = True
                torque = -unit_torque * vehicle.differential_ratio / vehicle.differential_efficiency
                brake_command = max(brake_command + torque / vehicle.wheel_radius, 0.0)
                energy["motor_loss"] = losses * motor_speed + unit_pressure * float(hu.leakage_flow(unit, unit_pressure))
                energy["differential_loss"] = -torque * w_w * (1.0 - vehicle.differential_efficiency)
                energy["valve_loss"] = (unit_pressure - a_pressure) * flow
                energy["accumulator_in"] = a_pressure * accepted
                energy["accumulator_relief"] = a_pressure * relieved
                overrides.update(motor_torque=-unit_torque, motor_flow=flow)
            else:  # DISCHARGE: the motor's displacement sets the torque at the accumulator pressure
                hydraulic = demand / (vehicle.differential_ratio * vehicle.differential_efficiency) + unit.inertia * motor_acc
                target = (hydraulic + losses) / (unit.displacement * a_pressure)
                x_m = self._rate_limited(self._x_m, min(max(target, unit.min_displacement_fraction), 1.0))
                # valve A's drop at the flow: the motor sees the accumulator pressure - k Q |Q|
                estimate = float(hu.motor_flow(unit, a_pressure, x_m, motor_speed))
                unit_pressure = max(a_pressure - k_valve * estimate * abs(estimate), 0.0)
                shaft = float(hu.motor_torque(unit, unit_pressure, x_m, motor_speed)) - unit.inertia * motor_acc
                torque = max(shaft, 0.0) * vehicle.differential_ratio * vehicle.differential_efficiency
                flow = float(hu.motor_flow(unit, unit_pressure, x_m, motor_speed))
                losses = float(hu.torque_loss(unit, unit_pressure, motor_speed))
                accepted, _ = self._accumulator_exchange(-flow, a_pressure, dt)
                energy["valve_loss"] = (a_pressure - unit_pressure) * flow
                energy["motor_loss"] = losses * motor_speed + unit_pressure * float(hu.leakage_flow(unit, unit_pressure))
                energy["rotor_inertia"] = unit.inertia * motor_acc * motor_speed
                energy["differential_loss"] = torque * w_w * (1.0 / vehicle.differential_efficiency - 1.0)
                energy["accumulator_out"] = -a_pressure * accepted
                overrides.update(motor_torque=max(shaft, 0.0), motor_flow=flow)
            # the pump side idles behind valve B (or is off / spinning up)
            self._pump_side_idle(point, energy, overrides, self._free(speed, x_m, x_p))
            eff = (hu.pump_efficiency if mode == VALVE_MODE_REGENERATION else hu.motor_efficiency)(unit, unit_pressure, x_m, motor_speed)
            overrides.update(pressure=a_pressure, motor_volumetric_efficiency=float(eff.volumetric),
                             motor_mechanical_efficiency=float(eff.mechanical))

        # eq. 5.18 on the kinematic pump speed (eq. 5.12 without leakage): the leakage part jumps
        # with the pressure in a model without oil compressibility, and its derivative would
        # make the explicit inertia term ring.
        kinematic_pump_speed = motor_speed * x_m * p.motor.displacement / (x_p * p.pump.displacement)
        if "emotor_speed" in overrides and "pump_speed" in overrides:  # off or spinning up: its own speed
            self._pump_acceleration, self._pump_speed = 0.0, overrides["pump_speed"]
            if self._free_rotor_speed is None:  # spun up: at the flow-matched speed from here on
                self._pump_speed = kinematic_pump_speed
        else:
            self._pump_acceleration = (kinematic_pump_speed - self._pump_speed) / dt if self._step > 0 else 0.0
            self._pump_speed = kinematic_pump_speed
        if mode == VALVE_MODE_DRIVE:
            self._pressure = float(point.pressure) if math.isfinite(float(point.pressure)) else p.max_pressure
        self._mode = mode
        self._x_m, self._x_p = x_m, x_p
        return torque, brake_command, point, overrides, energy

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
        totals = self._energy
        for name, power in energy.items():
            totals[name] += power * dt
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

    def _make_state(self, point, torque, brake_force, flags, road_grade, resisting=0.0, demand=0.0,
                    overrides=None, pedals=(0.0, 0.0)) -> PlantStateSample:
        vehicle = self.params.vehicle
        f = dict(zip(_POINT_NAMES, map(float, _point_values(point))))
        if overrides:
            f.update(overrides)
        pressure = f["pressure"] if math.isfinite(f["pressure"]) else self._max_pressure
        acc_pressure = self.accumulator_pressure  # once per step
        if acc_pressure != self._soc_pressure:  # the state of charge of the last pressure seen, kept
            self._soc_pressure = acc_pressure
            self._soc = float(ac.state_of_charge(self.params.accumulator, acc_pressure))
        battery = self._battery.last
        tractive_force = torque / vehicle.wheel_radius - vehicle.wheel_inertia * self._acceleration / vehicle.wheel_radius**2
        return from_fields(PlantStateSample, {
            "step": self._step, "time": self._step * self.dt,
            "vehicle_speed": self._speed, "vehicle_acceleration": self._acceleration,
            "distance": self._distance, "road_grade": float(road_grade),
            "accelerator_pedal": float(pedals[0]), "brake_pedal": float(pedals[1]),
            "tractive_force": tractive_force, "tractive_torque": float(torque), "tractive_torque_demand": float(demand),
            "friction_brake_force": float(brake_force), "road_load_force": float(resisting),
            "motor_speed": f["motor_speed"], "motor_torque": f["motor_torque"],
            "motor_displacement_fraction": self._x_m, "motor_flow": f["motor_flow"],
            "motor_volumetric_efficiency": f["motor_volumetric_efficiency"],
            "motor_mechanical_efficiency": f["motor_mechanical_efficiency"],
            "pump_speed": f["pump_speed"], "pump_torque": f["pump_shaft_torque"],
            "pump_displacement_fraction": self._x_p, "pump_flow": f["pump_flow"],
            "pump_volumetric_efficiency": f["pump_volumetric_efficiency"],
            "pump_mechanical_efficiency": f["pump_mechanical_efficiency"],
            "pressure": pressure, "emotor_speed": f["emotor_speed"], "emotor_torque": f["emotor_torque"],
            "emotor_efficiency": f["emotor_efficiency"], "emotor_electric_power": f["electric_power"],
            "emotor_mechanical_power": f["emotor_mechanical_power"],
            "hst_efficiency": f["hst_efficiency"], "total_efficiency": f["total_efficiency"],
            "valve_mode": self._mode, "accumulator_pressure": acc_pressure,
            "accumulator_state_of_charge": self._soc,
            "energy_electric": self._energy["electric"], "energy_wheel_positive": self._energy["wheel"],
            "energy_friction_brake": self._energy["brake"],
            "energy_accumulator": self.accumulator_energy(acc_pressure),
            **({name: bool(flags.get(name, False)) for name in LIMIT_NAMES} if flags else _NO_LIMITS),
            "limit_violations": self._violations, "rejected_commands": self._rejected,
            "battery_state_of_charge": self._battery.state_of_charge, "battery_voltage": battery.terminal_voltage,
            "battery_current": battery.current, "accumulator_gas_temperature": self._gas_temperature,
            "energy_battery_internal": self._energy["battery_internal"], "energy_idle_coast_loss": self._idle_coast})


__all__ = ["Plant", "STANDSTILL_SPEED"]

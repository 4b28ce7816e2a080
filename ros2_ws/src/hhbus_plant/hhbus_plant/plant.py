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

The step is compiled: `quasi_static_kernel.qs_step_kernel` on `plant_kernels`' frame, through
`kernel_plant.KernelPlant` (docs/plant_kernels.md). This class keeps the parameters' constants, the
initial state (the operating point at rest), the energy balance and the accumulator's readings.
"""
from __future__ import annotations

import math
from operator import attrgetter
from struct import Struct

from hhbus_plant import accumulator as ac
from hhbus_plant import quasi_static_kernel as qs
from hhbus_plant.battery import Battery
from hhbus_plant.hst import LIMIT_NAMES, evaluate_hst_point
from hhbus_plant.kernel_plant import KernelPlant
from hhbus_plant.params import BusParameters
from hhbus_plant.plant_kernels import ENERGY_TERMS, LOSS_TERMS, PLANT_QUASI_STATIC, STANDSTILL_SPEED, pack_constants
from hhbus_common.signals import VALVE_MODE_DRIVE, PlantStateSample, check_fields, from_fields
from hhbus_plant.vehicle import motor_acceleration_from_vehicle

# ENERGY_TERMS (the energies booked, J) and LOSS_TERMS (the balance's sinks besides road load, brakes
# and kinetic energy): plant_kernels', imported here for the plant's users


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


class Plant(KernelPlant):
    """Vehicle and hydrostatic transmission; `step` advances one fixed step `dt` (s): the compiled
    `quasi_static_kernel.qs_step_kernel` (`compiled=False`: its Python source), through KernelPlant
    (`step`, `step_row`, `replay`; the state one float64 array)."""

    _step_kernel = staticmethod(qs.qs_step_kernel)
    _replay_kernel = staticmethod(qs.qs_replay_kernel)
    _source_key, SOURCE_KEY = staticmethod(qs.source_key), qs.SOURCE_KEY
    plant_code = PLANT_QUASI_STATIC

    def __init__(self, params: BusParameters, dt: float, initial_speed: float = 0.0, compiled: bool = True):
        if not (math.isfinite(dt) and 0.0 < dt <= 0.1):
            raise ValueError(f"plant step dt = {dt!r} s must be in (0, 0.1]")
        self.params = params
        self.dt = float(dt)
        self._x_min_m = params.motor.min_displacement_fraction
        self._x_min_p = params.pump.min_displacement_fraction
        self._heat_transfer = ac.has_heat_transfer(params.accumulator)
        self._max_pressure = params.max_pressure  # a property of the parameters: read once
        self._kernel_arrays(compiled)
        self._constants = self._kernel_constants()
        self.reset(initial_speed)
        self._fresh()

    def _kernel_constants(self):
        """The step kernel's constants array (a subclass with another kernel: its own)."""
        return pack_constants(qs.constants(self.params, self.dt), qs.CONSTANT_NAMES)

    def _reset_state(self, initial_speed: float) -> None:
        """The state at rest (KernelPlant.reset: into the state array)."""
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

    def initial_state(self) -> PlantStateSample:
        return self._state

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

    def max_tractive_torque(self, speed: float) -> float:
        """Pedal scale of the linear accelerator model (section 7.3), N*m at the wheels
        (hst.max_tractive_torque, as the step kernel computes it)."""
        return float(qs.max_tractive_torque(self._constants, float(speed)))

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


__all__ = ["ENERGY_TERMS", "LOSS_TERMS", "Plant", "STANDSTILL_SPEED"]

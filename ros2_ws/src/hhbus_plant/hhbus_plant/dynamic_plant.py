"""The dynamic HST plant (issue 13; docs/dynamic_plant.md): components composed and integrated.

Same interface as the quasi-static `hhbus_plant.plant.Plant` (`initial_state()`, `step(driver,
hst, road_grade)`, `energy_balance()`, `state`, `dt`); `make_plant(params, dt)` picks one by
`params.plant.model` (maps/dynamics.yaml, `--plant-model`).

States: line pressure p (components.line), both displacement servos (components.servo), the
e-motor speed and torque (components.rotor: inverter torque control with an outer speed loop),
the vehicle speed (eq. 5.9-5.11 integrated from the forces; the hydraulic motor's inertia rides
with the vehicle), the sensor filters (components.sensors).

Each plant step dt is `n` fixed substeps h = dt / n (maps/dynamics.yaml integration.substep_ms).
In a substep the servos advance (exact linear update, then limits), the line pressure is solved
exactly for the flows at the substep's start (exponential update: stable for the stiffest state,
the relief-open line at ~1 ms), then the rotor and the vehicle take the substep's mean pressure
(semi-implicit Euler). No adaptive step, no randomness but the sensors' seeded generator: the
same inputs give the same bits in the graph and the in-process loop.

Pedal -> torque: the accelerator asks for a tractive torque (pedal x maximum tractive torque,
section 7.3, as in the quasi-static plant); the inverter's feed-forward is the e-motor torque
holding the line at the pressure that torque needs (eq. 5.5 inverted, capped at the pressure
limit).

Valve modes (section 5.1, HstCommand.valve_mode), admitted by the quasi-static plant's rules
(`Plant._admissible_mode`: accumulator full or empty, bus too slow, a demand the accumulator cannot
carry -> DRIVE for the step) and reported in PlantState.valve_mode: DRIVE (valve A closed: the
line between pump and motor as above); REGENERATION (A open, B down: the wheels drive the motor,
which pumps into the accumulator; its displacement is set for the driver's brake torque at the gas
pressure, the friction brakes give the rest); DISCHARGE (A open, B up: the accumulator drives the
motor, its displacement set for the pedal's torque, launch assist). Outside DRIVE the pump idles
at the charge pressure behind valve B and the e-motor keeps it at its flow-matched speed. With
valve A open the line and the accumulator are solved together, implicitly, per substep
(components.accumulator_branch: the line pressure at the substep's end from the unit's flow, the
line's C dp/h (backward Euler) and valve A's dp = k Q|Q| against the gas pressure, one closed-form
root; the gas advanced exactly, adiabatically, by the valve's flow; its heat exchange once per step,
`accumulator.relax`): stable at the 1 ms substep for the gas's compliance ~800 x the line's and
valve A's unbounded conductance near dp = 0. The gas is `hhbus_plant.accumulator`'s.

Inverter off (HstCommand.emotor_enabled false, coast policy `freewheel`; components.rotor): the
torque is 0 and nothing is drawn from the battery; the rotor slows under its own iron/windage drag
and the pump's load (the line falls to the charge pressure, the makeup valves feed the motor's
flow) while the wheels keep turning the motor; the drive demand asks the inverter for nothing. On
re-enable the speed loop spins the rotor up to the flow-matched speed (at its envelope, flagged as
the envelope always is) and the line takes pressure once the pump's flow meets the motor's: the
spin-up's time and the rotor's kinetic energy come out of the integration.

Energy: every term is what its component reports over each substep (the line's exactly from
its solution, the rest at the substep's mean torque and mid speed); `energy_balance()` sums
them and gives the residual. With valve A open: `valve_loss` is what the line node does not pass
on (the unit's hydraulic work less the line's stored change and the work pushed into the gas:
valve A's k |Q|^3 and the line's equalisation C dp^2/2 through it when a mode switch meets the
line at another pressure), `accumulator_stored` the gas's energy above precharge, `accumulator_heat` its heat to
the shell, `accumulator_relief` what the full accumulator's relief spills.

Compiled (issue 15, the default): the whole step is one numba kernel,
`components.step_kernel.plant_step_kernel`, on the plant's state as one float64 array
(`state_vector()`, STATE_NAMES); it writes the step's PlantStateSample as one float64 row
(ROW_NAMES), which `step` turns into the sample (`sample_from_row`) and `step_row` returns as is;
`replay` runs many steps in one compiled loop. `compiled=False` runs the same step in Python on
the components' own methods (`_python_step`), the kernel's oracle (tests/test_plant_kernel.py).
The Python attributes follow the array only when read (`energy_balance`, `accumulator_pressure`,
`_sync`).
"""
from __future__ import annotations

import math
from dataclasses import fields

import numpy as np

from hhbus_plant.battery import Battery, BatteryStep
from hhbus_plant.components.accumulator_branch import AccumulatorBranch
from hhbus_plant.components.line import HydraulicLine
from hhbus_plant.components.rotor import EMotorRotor
from hhbus_plant.components.sensors import CHANNELS, NOISE_BLOCK, SensorSet
from hhbus_plant.components import step_kernel as kernels
from hhbus_plant.components.servo import DisplacementServo
from hhbus_plant.components.step_kernel import (COMMAND_NAMES, ENERGY_TERMS, N_OUT, N_ROW, ROW_LAYOUT_KEY, ROW_NAMES,
                                                S_NOISE_INDEX, STATE_NAMES, pack_constants, plant_step_kernel,
                                                replay_kernel, row_layout_key, substeps_kernel)
from hhbus_plant.components.units import AffineUnit
from hhbus_plant import accumulator as ac
from hhbus_plant.hst import LIMIT_NAMES, max_tractive_torque
from hhbus_plant.params import BusParameters, PLANT_MODELS
from hhbus_plant.plant import STANDSTILL_SPEED, Plant, _clamped, _finite_or
from hhbus_common.errors import ParameterError
from hhbus_common.signals import (PLANT_MODEL_DYNAMIC, VALVE_MODE_DRIVE, VALVE_MODE_REGENERATION, VALVE_MODES,
                                  DriverCommandSample, HstCommandSample, PlantStateSample, check_fields,
                                  from_fields)
from hhbus_plant.vehicle import road_load


def _field_columns(kind: str) -> tuple[int, ...]:
    """The row columns of PlantStateSample's fields of type `kind` (int, bool)."""
    return tuple(k for k, f in enumerate(fields(PlantStateSample))
                 if (f.type if isinstance(f.type, str) else f.type.__name__) == kind)


_INT_COLUMNS, _BOOL_COLUMNS = _field_columns("int"), _field_columns("bool")
_HST_EFFICIENCY, _TOTAL_EFFICIENCY = ROW_NAMES.index("hst_efficiency"), ROW_NAMES.index("total_efficiency")


def sample_from_row(row: np.ndarray) -> PlantStateSample:
    """The PlantStateSample of a `plant_step_kernel` row (ROW_NAMES order; its ints and bools made so
    again) through `signals.from_fields`. The efficiencies' "none" is `math.nan` itself, as the
    Python step gives it (so samples compare equal, by identity)."""
    values = row.tolist()
    for k in _INT_COLUMNS:
        values[k] = int(values[k])
    for k in _BOOL_COLUMNS:
        values[k] = values[k] != 0.0
    if values[_HST_EFFICIENCY] != values[_HST_EFFICIENCY]:
        values[_HST_EFFICIENCY] = math.nan
    if values[_TOTAL_EFFICIENCY] != values[_TOTAL_EFFICIENCY]:
        values[_TOTAL_EFFICIENCY] = math.nan
    return from_fields(PlantStateSample, dict(zip(ROW_NAMES, values)))


_INT_STATES = frozenset(("step", "mode", "violations", "rejected"))


def _as_float(value) -> float:
    """A command as the kernel takes it: float(value), NaN where it is none (held and counted, as
    `plant._finite_or` does with it)."""
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def make_plant(params: BusParameters, dt: float, model: str | None = None, **kwargs):
    """The plant `model` names (default `params.plant.model`): `dynamic` or `quasi_static`."""
    model = model or params.plant.model
    if model not in PLANT_MODELS:
        raise ParameterError(f"plant model {model!r} is not one of {', '.join(PLANT_MODELS)}")
    return DynamicPlant(params, dt, **kwargs) if model == "dynamic" else Plant(params, dt, **kwargs)


class DynamicPlant:
    """Vehicle + dynamic HST + e-motor (see the module docstring); `step` advances dt (s)."""

    model = "dynamic"

    def __init__(self, params: BusParameters, dt: float, initial_speed: float = 0.0, seed: int | None = None,
                 compiled: bool = True):
        if not (math.isfinite(dt) and 0.0 < dt <= 0.1):
            raise ValueError(f"plant step dt = {dt!r} s must be in (0, 0.1]")
        if params.dynamics is None or params.sensors is None:
            raise ParameterError(f"{params.source_directory}: the dynamic plant needs dynamics.yaml")
        self.params = params
        self.dt = float(dt)
        dyn = params.dynamics
        self.substeps = max(1, int(math.ceil(dt / dyn.substep - 1e-9)))
        self.h = self.dt / self.substeps
        self.pump_unit, self.motor_unit = AffineUnit.of(params.pump), AffineUnit.of(params.motor)
        self.line = HydraulicLine(dyn.line, params.transmission.relief_pressure,
                                  self.pump_unit.leakage_conductance + self.motor_unit.leakage_conductance)
        rate = params.transmission.displacement_rate_limit
        self.pump_servo = DisplacementServo(dyn.pump_servo, rate, params.pump.min_displacement_fraction, 1.0, self.h)
        self.motor_servo = DisplacementServo(dyn.motor_servo, rate, params.motor.min_displacement_fraction, 1.0, self.h)
        self.rotor = EMotorRotor(params, self.h)
        self.accumulator = AccumulatorBranch(params.accumulator)
        self.sensors = SensorSet(params, self.dt, seed)
        v = params.vehicle
        self._motor_ratio = v.differential_ratio / v.wheel_radius  # w_m per m/s
        self._motor_mass = params.motor.inertia * self._motor_ratio**2  # kg, motor inertia at the road
        self._charge_torque = getattr(getattr(params, "charge", None), "pump_torque", 0.0)  # N*m, charge pump
        self._spin_force = getattr(params, "differential_spin_torque", 0.0) / v.wheel_radius  # N, axle spin
        self._pump_limit = min(params.pump.max_speed, params.emotor.max_speed / params.transmission.gear_ratio)
        self._pump_share = self.pump_unit.leakage_conductance / self.line.leakage_conductance
        self._m_eff = v.equivalent_mass + self._motor_mass  # kg, the vehicle and the motor's inertia
        self._x_min_m, self._x_min_p = params.motor.min_displacement_fraction, params.pump.min_displacement_fraction
        self._no_flags = dict.fromkeys(LIMIT_NAMES, False)
        # per-step constants (the parameters' properties, read once)
        self._leak_at_max_pressure = self.line.leakage_conductance * params.max_pressure  # m^3/s
        self._max_braking_force = v.max_braking_force  # N
        self._hydraulic_ratio = v.differential_ratio * v.differential_efficiency  # wheel torque per motor torque
        self._motor_torque_limit = params.motor_torque_limit  # N*m, the motor's rating when enforced, else inf
        self._grade_forces = (math.nan, (0.0, 0.0, 0.0))  # (grade, its road forces): the last grade's
        # the step: compiled (components.step_kernel.plant_step_kernel, with its substep loop) unless
        # `compiled` is False (the plain-Python step, its oracle); numba compiles or loads it here,
        # before any realtime period. Its state is one float64 array (STATE_NAMES), the step's
        # sample one float64 row (ROW_NAMES)
        self.compiled = bool(compiled)
        self._constants = self._kernel_constants()
        self._out = np.empty(N_OUT)
        self._row = np.zeros(N_ROW)
        self._sensor_table = self.sensors.kernel_table()
        b = params.battery
        self._battery_table = np.array([b.state_of_charge_points, b.open_circuit_voltage, b.internal_resistance],
                                       dtype=np.float64)
        self._noisy = not self.sensors.ideal
        self._noise = np.zeros((NOISE_BLOCK, len(CHANNELS)))  # the sensors' noise block (the generator's)
        self.reset(initial_speed)
        if self.compiled:
            substeps_kernel(self._constants, self.substeps, 1.0, 1.0, False, False, True, 0.0, math.inf, 0.0,
                            0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                            self.accumulator.volume, self.accumulator.temperature, np.empty(N_OUT))
            self._warm_up_step()

    def _warm_up_step(self) -> None:
        """Compile or load the whole-step kernel (one DRIVE step on copies of the state); recompile it
        when its cached machine code has another PlantStateSample layout than signals.py's now."""
        vector = self._vector.copy()
        vector[S_NOISE_INDEX] = 0.0
        plant_step_kernel(self._constants, self.substeps, self._sensor_table, self._battery_table, self._noise,
                          vector.copy(), self._row.copy(), np.empty(N_OUT), 0.1, 0.0, 1.0, 1.0, 0, True, 0.0)
        if hasattr(row_layout_key, "recompile") and row_layout_key() != ROW_LAYOUT_KEY:
            replay_kernel(self._constants, self.substeps, self._sensor_table, self._battery_table, self._noise,
                          vector, np.array([[0.1, 0.0, 1.0, 1.0, 0.0, 1.0, 0.0]]), np.empty((1, N_ROW)),
                          np.empty(N_OUT))  # loaded, so that recompile replaces it
            for kernel in (row_layout_key, kernels._plant_step, plant_step_kernel, replay_kernel):  # callee first
                kernel.recompile()

    def _kernel_constants(self) -> np.ndarray:
        """The constants of `components.step_kernel.substeps_kernel` (CONSTANT_NAMES), each read off
        the component that owns it (so the kernel and the Python loop use the same numbers)."""
        p, pu, mu, rotor, acc = self.params, self.pump_unit, self.motor_unit, self.rotor, self.params.accumulator
        values = {"h": self.h, "line_capacitance": self.line.capacitance,
                  "line_leakage_conductance": self.line.leakage_conductance,
                  "relief_conductance": self.line.relief_conductance, "cracking_pressure": self.line.cracking_pressure,
                  "motor_leakage_conductance": mu.leakage_conductance,
                  "gear_ratio": p.transmission.gear_ratio, "gear_efficiency": p.transmission.gear_efficiency,
                  "differential_efficiency": p.vehicle.differential_efficiency, "motor_ratio": self._motor_ratio,
                  "motor_mass": self._motor_mass, "effective_mass": self._m_eff, "max_pressure": p.max_pressure,
                  "motor_inertia_ratio": p.motor.inertia * self._motor_ratio, "charge_torque": self._charge_torque,
                  "spin_force": self._spin_force, "pump_leakage_share": self._pump_share,
                  "standstill_speed": STANDSTILL_SPEED, "rotor_inertia": rotor.inertia,
                  "speed_gain": rotor.speed_gain, "emotor_max_speed": rotor.emotor.max_speed,
                  "torque_decay": rotor._torque_decay, "torque_mean_weight": rotor._torque_mean_weight,
                  "copper_loss": p.emotor.copper_loss_coefficient, "iron_loss": p.emotor.iron_loss_coefficient,
                  "windage_loss": p.emotor.windage_loss_coefficient, "constant_loss": p.emotor.constant_loss,
                  "heat_transfer": float(self.accumulator.heat_transfer),
                  "valve_coefficient": self.accumulator.valve_coefficient,
                  "precharge_pressure": acc.precharge_pressure, "precharge_volume": acc.gas_volume,
                  "ambient_temperature": acc.ambient_temperature, "polytropic_exponent": acc.polytropic_exponent,
                  "accumulator_max_pressure": acc.max_pressure, "full_volume": self.accumulator._full_volume}
        # the whole step's (step_kernel.plant_step_kernel), each as the Python step computes it
        v, motor, emotor, s = p.vehicle, p.motor, p.emotor, p.sensors
        values.update({
            "dt": self.dt, "motor_min_fraction": motor.min_displacement_fraction,
            "pump_min_fraction": p.pump.min_displacement_fraction, "motor_max_speed": motor.max_speed,
            "pump_max_speed": p.pump.max_speed,
            "pump_speed_bound": float(p.pump.max_speed <= emotor.max_speed / p.transmission.gear_ratio),
            "pump_speed_limit": self._pump_limit, "leakage_at_max_pressure": self._leak_at_max_pressure,
            "max_braking_force": self._max_braking_force, "hydraulic_ratio": self._hydraulic_ratio,
            "wheel_radius": v.wheel_radius, "differential_ratio": v.differential_ratio, "motor_inertia": motor.inertia,
            "pump_leakage_conductance": pu.leakage_conductance, "motor_torque_limit": self._motor_torque_limit,
            "emotor_base_speed": emotor.base_speed, "emotor_max_torque": emotor.max_torque,
            "emotor_max_power": emotor.max_power, "emotor_envelope_speed": emotor.max_speed * (1 + 1e-9),
            "motor_torque_at_max_pressure": motor.displacement * p.max_pressure,
            "min_regeneration_speed": acc.min_regeneration_speed,
            "regeneration_pressure_limit": acc.max_pressure * (1 - 1e-6),
            "discharge_pressure_threshold": acc.precharge_pressure * 1.02,
            "rolling_weight": v.rolling_resistance_coefficient * (v.mass * v.gravity), "weight": v.mass * v.gravity,
            "drag_at_unit_speed": float(road_load(v, 1.0, 0.0).aerodynamic), "wheel_inertia": v.wheel_inertia,
            "wheel_radius_squared": v.wheel_radius**2,
            "relax_decay": math.exp(-self.dt / acc.thermal_time_constant) if self.accumulator.heat_transfer else 1.0,
            "gas_heat_capacity": ac.heat_capacity(acc) if self.accumulator.heat_transfer else 0.0,
            "accumulator_capacity": self.accumulator.capacity, "battery_capacity": p.battery.capacity,
            "sensors_ideal": float(s.ideal)})
        for name, unit in (("pump", pu), ("motor", mu)):
            values.update({f"{name}_displacement": unit.displacement, f"{name}_viscous": unit.viscous_torque_per_speed,
                           f"{name}_friction": unit.friction_torque_per_pressure,
                           f"{name}_constant": unit.constant_torque})
        for name, servo in (("pump", self.pump_servo), ("motor", self.motor_servo)):
            values.update(zip((f"{name}_phi00", f"{name}_phi01", f"{name}_phi10", f"{name}_phi11"), servo._phi))
            values.update({f"{name}_rate_limit": servo.rate_limit, f"{name}_position_min": servo.position_min,
                           f"{name}_position_max": servo.position_max})
        return pack_constants(values)

    def _road_forces(self, grade: float) -> tuple[float, float, float]:
        """(rolling, drag coefficient x 1 m/s^2, grade force) of `hhbus_plant.vehicle.road_load` at the
        grade (N): constant over a step, kept for the next step at the same grade."""
        last, forces = self._grade_forces
        if grade != last or math.copysign(1.0, grade) != math.copysign(1.0, last):
            loads = road_load(self.params.vehicle, 1.0, grade)
            forces = (float(loads.rolling), float(loads.aerodynamic), float(loads.grade))
            self._grade_forces = (grade, forces)
        return forces

    # -- state ------------------------------------------------------------------------------
    def reset(self, initial_speed: float = 0.0) -> None:
        self._step = 0
        self._speed = float(initial_speed)
        self._acceleration = 0.0
        self._distance = 0.0
        self._pressure = 0.0
        self._x_m = self._x_p = 1.0
        self._v_m = self._v_p = 0.0
        self._mode = VALVE_MODE_DRIVE
        self._pump_pressure = 0.0  # Pa: the line's in DRIVE, the charge pressure (0) behind valve B else
        self.accumulator.reset()
        self._emotor_speed = self._kinematic_emotor_speed(self._speed, 1.0, 1.0, 0.0)
        self._emotor_torque = 0.0
        self._emotor_efficiency = 0.0
        self._last_driver = (0.0, 1.0)
        self._last_hst = (1.0, 1.0)
        self._energy = dict.fromkeys(ENERGY_TERMS, 0.0)
        self._battery = Battery(self.params.battery)  # hhbus_plant.battery: the electric power at its terminals
        self._initial_kinetic = self._vehicle_kinetic()
        self._initial_rotor = self._rotor_kinetic()
        self._violations = 0
        self._rejected = 0
        self._relief_flow = 0.0
        self._pressure_reference = 0.0
        self._speed_reference = self._emotor_speed
        self._powers = (0.0, 0.0, 0.0)  # (electric, wheel, pump shaft) mean powers of the last step, W
        self.sensors_output = self.sensors.reset(self._true_channels())
        self._state = self._make_state(0.0, 0.0, 0.0, 0.0, self._no_flags, 0.0, (0.0, 0.0))
        check_fields(PlantStateSample, self._state)  # _make_state's keys, once (from_fields counts them)
        self._vector = self._pack_vector()  # the compiled step's state (STATE_NAMES)
        self._row[:] = [float(getattr(self._state, name)) for name in ROW_NAMES]
        self._stale = False  # the attributes behind the vector (the compiled step updates the vector only)

    # -- the state as one float64 array (components.step_kernel.STATE_NAMES) ----------------------
    def _pack_vector(self) -> np.ndarray:
        """The state array from the Python step's attributes (their order: STATE_NAMES)."""
        battery, last, sensors = self._battery, self._battery.last, self.sensors
        rows = len(sensors._noise_rows)
        values = [self._step, self._speed, self._acceleration, self._distance, self._pressure, self._x_m, self._x_p,
                  self._v_m, self._v_p, self._mode, self._pump_pressure, self.accumulator.volume,
                  self.accumulator.temperature, self._emotor_speed, self._emotor_torque, self._emotor_efficiency,
                  *self._last_driver, *self._last_hst, self._violations, self._rejected, self._relief_flow,
                  self._pressure_reference, self._speed_reference, *self._powers, battery.state_of_charge,
                  last.current, last.terminal_voltage, last.terminal_power, last.internal_power, last.loss_power,
                  last.limited, *sensors._filtered, NOISE_BLOCK - rows, *(self._energy[t] for t in ENERGY_TERMS)]
        assert len(values) == len(STATE_NAMES)
        return np.array(values, dtype=np.float64)

    def _sync(self) -> None:
        """The Python attributes from the compiled step's state array (after compiled steps: what
        `energy_balance`, `accumulator_pressure` and `state_vector` read)."""
        if not self._stale:
            return
        self._stale = False
        v = dict(zip(STATE_NAMES, self._vector.tolist()))
        for name in _INT_STATES:
            v[name] = int(v[name])
        (self._step, self._speed, self._acceleration, self._distance, self._pressure, self._x_m, self._x_p,
         self._v_m, self._v_p, self._mode, self._pump_pressure, self._emotor_speed, self._emotor_torque,
         self._emotor_efficiency, self._violations, self._rejected, self._relief_flow, self._pressure_reference,
         self._speed_reference) = (v[k] for k in (
            "step", "speed", "acceleration", "distance", "pressure", "x_m", "x_p", "v_m", "v_p", "mode",
            "pump_pressure", "emotor_speed", "emotor_torque", "emotor_efficiency", "violations", "rejected",
            "relief_flow", "pressure_reference", "speed_reference"))
        self.accumulator.volume, self.accumulator.temperature = v["gas_volume"], v["gas_temperature"]
        self._last_driver = (v["last_accelerator"], v["last_brake"])
        self._last_hst = (v["last_x_m"], v["last_x_p"])
        self._powers = (v["electric_power"], v["wheel_power"], v["pump_shaft_power"])
        self._battery.state_of_charge = v["battery_state_of_charge"]
        self._battery.last = BatteryStep(current=v["battery_current"], terminal_voltage=v["battery_voltage"],
                                         terminal_power=v["battery_terminal_power"],
                                         internal_power=v["battery_internal_power"],
                                         loss_power=v["battery_loss_power"], limited=v["battery_limited"] != 0.0)
        self._energy = {t: v[f"energy_{t}"] for t in ENERGY_TERMS}
        sensors = self.sensors
        sensors._filtered = [v[f"filtered_{k}"] for k in range(len(CHANNELS))]
        index = int(v["noise_index"])
        sensors._noise_rows = self._noise[index:].tolist()[::-1] if index < NOISE_BLOCK else []
        self.sensors_output = {name: getattr(self._state, name) for name in CHANNELS}

    def state_vector(self) -> np.ndarray:
        """The plant's whole state (STATE_NAMES) as a float64 array, a copy: the compiled step's own,
        or the Python step's attributes packed the same way."""
        return self._vector.copy() if self.compiled else self._pack_vector()

    @property
    def state(self) -> PlantStateSample:
        return self._state

    def initial_state(self) -> PlantStateSample:
        return self._state

    def _kinematic_emotor_speed(self, speed, x_m, x_p, pressure) -> float:
        """The flow-matched e-motor speed (eq. 5.12, 5.19 with the leakage at `pressure`), rad/s."""
        motor_flow = x_m * self.motor_unit.displacement * speed * self._motor_ratio
        leak = self.line.leakage_conductance * pressure
        return self.params.transmission.gear_ratio * (motor_flow + leak) / (x_p * self.pump_unit.displacement) \
            if motor_flow > 0.0 else 0.0

    def _vehicle_kinetic(self) -> float:
        return 0.5 * self.params.vehicle.equivalent_mass * self._speed**2

    def _rotor_kinetic(self) -> float:
        """The rotating parts' kinetic energy: e-motor + gear + pump, and the hydraulic motor (J)."""
        w_m = self._speed * self._motor_ratio
        return 0.5 * self.rotor.inertia * self._emotor_speed**2 + 0.5 * self.params.motor.inertia * w_m * w_m

    @property
    def accumulator_pressure(self) -> float:
        """The gas pressure (Pa): what `Plant._admissible_mode` reads."""
        self._sync()
        return self.accumulator.pressure()

    def energy_balance(self) -> dict[str, float]:
        """Every energy since the start (J), each from its component, and the balance residual:
        the cells' energy less road load, brakes, kinetic and stored energies and every loss.
        `idle_coast` is the part of the losses booked while the HST carried no drive torque (not a
        sink of its own: those losses are in their components' terms)."""
        self._sync()
        e = dict(self._energy)
        e["kinetic_change"] = self._vehicle_kinetic() - self._initial_kinetic
        e["rotor_inertia"] = self._rotor_kinetic() - self._initial_rotor
        e["line_stored"] = self.line.stored_energy(self._pressure)
        e["accumulator_stored"] = self.accumulator.stored_energy(self.accumulator.pressure())
        sinks = (e["road_load"] + e["brake"] + e["kinetic_change"] + e["rotor_inertia"] + e["line_stored"]
                 + e["emotor_loss"] + e["gear_loss"] + e["pump_loss"] + e["motor_loss"]
                 + e["differential_loss"] + e["differential_spin"] + e["charge_pump"] + e["relief"]
                 + e["battery_loss"] + e["accumulator_stored"] + e["valve_loss"] + e["accumulator_heat"]
                 + e["accumulator_relief"])
        # sources: the cells (V_oc I = electric at the terminals + the battery's own loss)
        e["residual"] = e["electric"] + e["battery_loss"] - sinks
        return e

    # -- commands: the quasi-static plant's checks (NaN/inf held, out of range clamped, counted) ----
    _sanitize = Plant._sanitize

    def _motor_displacement_cap(self, x_p: float, motor_speed: float) -> float:
        """Largest motor displacement keeping pump and e-motor within their speed limits at the
        pressure limit's leakage (the quasi-static plant's speed-limiting control)."""
        motor_flow_at_full = self.motor_unit.displacement * motor_speed
        if not motor_flow_at_full > 0.0:  # at rest (or a speed so small its product underflows)
            return 1.0
        return (self._pump_limit * x_p * self.pump_unit.displacement - self._leak_at_max_pressure) / motor_flow_at_full

    # -- the step ---------------------------------------------------------------------------
    def step(self, driver: DriverCommandSample, hst: HstCommandSample, road_grade: float = 0.0) -> PlantStateSample:
        """Advance one plant step dt (state k -> k+1) in `substeps` fixed substeps: compiled, the whole
        step (`step_row`, then the sample of its row), or the Python step (`compiled=False`)."""
        if not self.compiled:
            return self._python_step(driver, hst, road_grade)
        self.step_row(driver.accelerator_pedal, driver.brake_pedal, hst.motor_displacement_fraction,
                      hst.pump_displacement_fraction, hst.valve_mode, hst.emotor_enabled, road_grade)
        self._state = state = sample_from_row(self._row)
        return state

    def step_row(self, accelerator, brake, x_m_cmd, x_p_cmd, valve_mode, enabled, grade=0.0) -> np.ndarray:
        """`step` without the sample: the commands as numbers (the DriverCommand's pedals, the
        HstCommand's displacements, valve mode and e-motor enable, the road grade), the step's
        PlantStateSample as its float64 row (ROW_NAMES; ints and bools as floats). The plant's own
        row, overwritten by the next step: copy it to keep it. Compiled: `plant_step_kernel` alone
        (`state` is then built only when asked for, by `step`)."""
        if not self.compiled:
            self._python_step(DriverCommandSample(self._step, accelerator, brake, 0.0),
                              HstCommandSample(self._step, x_m_cmd, x_p_cmd, math.nan, valve_mode, enabled), grade)
            self._row[:] = [float(getattr(self._state, name)) for name in ROW_NAMES]
            return self._row
        vector = self._vector
        if self._noisy and vector[S_NOISE_INDEX] >= NOISE_BLOCK:  # the next NOISE_BLOCK steps' noise
            self._noise = self.sensors._rng.standard_normal((NOISE_BLOCK, len(CHANNELS)))
            vector[S_NOISE_INDEX] = 0.0
        plant_step_kernel(self._constants, self.substeps, self._sensor_table, self._battery_table, self._noise,
                          vector, self._row, self._out,
                          accelerator if type(accelerator) is float else _as_float(accelerator),
                          brake if type(brake) is float else _as_float(brake),
                          x_m_cmd if type(x_m_cmd) is float else _as_float(x_m_cmd),
                          x_p_cmd if type(x_p_cmd) is float else _as_float(x_p_cmd),
                          valve_mode if type(valve_mode) is int and valve_mode in VALVE_MODES
                          else (int(valve_mode) if valve_mode in VALVE_MODES else -1),
                          enabled is True or bool(enabled), grade if type(grade) is float else _as_float(grade))
        self._stale = True
        return self._row

    def replay(self, commands) -> np.ndarray:
        """`step_row` for each row of `commands` (an (N, 7) float array, step_kernel.COMMAND_NAMES;
        the valve mode -1 outside VALVE_MODES, enabled 1.0/0.0): the (N, N_ROW) rows of the N steps.
        Compiled: one `replay_kernel` call, the sensors' noise drawn ahead for the N steps in the
        blocks `step_row` draws (so stepping on after it is as after N `step_row`s)."""
        commands = np.ascontiguousarray(commands, dtype=np.float64)
        if commands.ndim != 2 or commands.shape[1] != len(COMMAND_NAMES):
            raise ValueError(f"replay: commands of shape {commands.shape}, not (N, {len(COMMAND_NAMES)})")
        rows = np.empty((len(commands), N_ROW))
        if not self.compiled:
            for k, (acc, brk, x_m, x_p, mode, enabled, grade) in enumerate(commands.tolist()):
                rows[k] = self.step_row(acc, brk, x_m, x_p, int(mode), enabled != 0.0, grade)
            return rows
        if not len(commands):
            return rows
        vector, noise = self._vector, self._noise
        if self._noisy:
            index = int(vector[S_NOISE_INDEX])
            blocks = [noise[index:]]
            left = NOISE_BLOCK - index
            while left < len(commands):
                blocks.append(self.sensors._rng.standard_normal((NOISE_BLOCK, len(CHANNELS))))
                left += NOISE_BLOCK
            noise = np.concatenate(blocks)
            vector[S_NOISE_INDEX] = 0.0
        replay_kernel(self._constants, self.substeps, self._sensor_table, self._battery_table, noise, vector,
                      commands, rows, self._out)
        if self._noisy:  # the last block drawn, and the row reached in it
            self._noise = blocks[-1] if len(blocks) > 1 else self._noise
            vector[S_NOISE_INDEX] = NOISE_BLOCK - (len(noise) - len(commands))
        self._row[:] = rows[-1]
        self._state = sample_from_row(rows[-1])
        self._stale = True
        return rows

    def _python_step(self, driver: DriverCommandSample, hst: HstCommandSample, road_grade: float = 0.0):
        """The whole step in Python, the components' own methods: the oracle of `plant_step_kernel`."""
        p, vehicle = self.params, self.params.vehicle
        acc, brk, x_m_cmd, x_p_cmd, grade, requested_mode, rejected = self._sanitize(driver, hst, road_grade)
        if rejected:
            self._rejected += 1
        flags = self._no_flags.copy()
        speed = self._speed
        motor_speed = speed * self._motor_ratio
        demand = acc * float(max_tractive_torque(p, speed))
        if motor_speed > p.motor.max_speed:
            flags["limit_motor_speed"] = True
            demand = 0.0  # governor
        # the valve mode: the quasi-static plant's admission rules (accumulator full or empty, bus
        # too slow, a demand the accumulator cannot carry -> DRIVE for this step)
        mode = Plant._admissible_mode(self, requested_mode, acc, brk, speed, demand)
        open_valve = mode != VALVE_MODE_DRIVE  # valve A open: the motor works on the accumulator
        regenerating = mode == VALVE_MODE_REGENERATION
        brake_command = brk * self._max_braking_force
        envelope = self.rotor.envelope(self._emotor_speed)
        hyd_demand = demand / self._hydraulic_ratio
        motor_torque_limit = self._motor_torque_limit  # N*m, the motor's rating when enforced, else inf
        motor_torque_limited = False
        if not open_valve:
            cap = self._motor_displacement_cap(x_p_cmd, motor_speed)
            if x_m_cmd > cap:
                x_m_cmd = max(cap, p.motor.min_displacement_fraction)
                flags["limit_pump_speed" if p.pump.max_speed <= p.emotor.max_speed / p.transmission.gear_ratio
                      else "limit_emotor_speed"] = True
        else:
            # the motor's displacement as the quasi-static plant sets it (Plant._powertrain): for the
            # brake torque the driver asks (REGENERATION: the unit takes what it can at the gas
            # pressure, the friction brakes the rest) or for the pedal's torque (DISCHARGE), at the
            # gas pressure; the unit's shaft torque held to its rating. The pump side idles behind
            # valve B: the inverter holds no pressure (hyd_demand 0), the e-motor keeps its speed.
            p_gas = self.accumulator.pressure()
            unit_loss = self.motor_unit.torque_loss(p_gas, motor_speed)
            if regenerating:
                wanted = brake_command * vehicle.wheel_radius * vehicle.differential_efficiency / vehicle.differential_ratio
            else:
                wanted = hyd_demand + p.motor.inertia * self._motor_ratio * self._acceleration
            if wanted > motor_torque_limit:
                wanted, motor_torque_limited = motor_torque_limit, True
            target = (wanted - unit_loss if regenerating else wanted + unit_loss) / (self.motor_unit.displacement * p_gas)
            x_m_cmd = min(max(target, p.motor.min_displacement_fraction), 1.0)
            hyd_demand = 0.0
        enabled = bool(hst.emotor_enabled)
        if not enabled:
            hyd_demand = 0.0  # the inverter off: no torque for any demand

        # road load of this step's grade (hhbus_plant.vehicle, eq. 5.9): rolling and grade forces
        # are constant over the step, the drag is c_d v^2 (its coefficient read off at 1 m/s)
        rolling, drag, grade_force = self._road_forces(grade)
        branch = self.accumulator
        args = (x_m_cmd, x_p_cmd, open_valve, regenerating, enabled, hyd_demand, motor_torque_limit, envelope,
                brake_command, rolling, drag, grade_force, self._x_m, self._x_p, self._v_m, self._v_p,
                self._pressure, self._emotor_speed, self._emotor_torque, self._acceleration, speed,
                self._speed_reference, branch.volume, branch.temperature)
        if self.compiled:  # components.step_kernel: the loop below compiled
            substeps_kernel(self._constants, self.substeps, *args, self._out)
            values = self._out.tolist()
        else:
            values = self._substeps(*args)
        (x_m, x_p, v_m, v_p, pressure, w_em, t_em, acceleration, speed, w_ref, p_ref, brake_force, resisting,
         tractive_force, t_hm, relief_reached, emotor_limited, torque_limited, peak_emotor_speed, wheel, brake, road,
         diff, spin_loss, gear_loss, charge, pump_loss, motor_loss, leakage, relief, valve, acc_relief, acc_in,
         acc_out, idle_coast, pump_shaft_energy, relief_volume, distance, branch.volume, branch.temperature,
         electric, emotor_loss, self._emotor_efficiency) = values
        motor_torque_limited = motor_torque_limited or torque_limited
        gear = p.transmission.gear_ratio
        if relief_reached:
            flags["limit_pressure_relief"] = True
        if motor_torque_limited:
            flags["limit_motor_torque"] = True
        # a speed beyond a limit (the speed limiter acts, inertia may carry it over): flagged
        if peak_emotor_speed > p.emotor.max_speed:
            flags["limit_emotor_speed"] = True
        if peak_emotor_speed / gear > p.pump.max_speed:
            flags["limit_pump_speed"] = True
        if emotor_limited:
            flags["limit_emotor_power" if w_em > p.emotor.base_speed else "limit_emotor_torque"] = True
        e = self._energy
        e["wheel"] += wheel
        e["brake"] += brake
        e["road_load"] += road
        e["differential_loss"] += diff
        e["differential_spin"] += spin_loss
        e["gear_loss"] += gear_loss
        e["charge_pump"] += charge
        e["pump_loss"] += pump_loss
        e["motor_loss"] += motor_loss
        e["leakage"] += leakage
        e["relief"] += relief
        e["valve_loss"] += valve
        e["accumulator_relief"] += acc_relief
        e["accumulator_in"] += acc_in
        e["accumulator_out"] += acc_out
        e["accumulator_heat"] += branch.relax(self.dt)  # the gas's heat to the shell over the step
        wheel_energy = wheel
        e["electric"] += electric
        e["emotor_loss"] += emotor_loss
        e["idle_coast"] += idle_coast
        cells = self._battery.step(electric / self.dt, self.dt)  # the battery at its terminals
        e["battery_loss"] += cells.loss_power * self.dt
        e["battery_internal"] += cells.internal_power * self.dt
        self._x_m, self._x_p, self._v_m, self._v_p = x_m, x_p, v_m, v_p
        self._pressure, self._emotor_speed, self._emotor_torque = pressure, w_em, t_em
        self._mode, self._pump_pressure = mode, (0.0 if open_valve else pressure)
        self._speed, self._acceleration = speed, acceleration
        self._distance += distance
        self._relief_flow = relief_volume / self.dt
        self._pressure_reference, self._speed_reference = p_ref, w_ref
        self._powers = (electric / self.dt, wheel_energy / self.dt, pump_shaft_energy / self.dt)
        self._step += 1
        if any(flags.values()):
            self._violations += 1
        self.sensors_output = self.sensors.sample(self._true_channels())
        self._state = self._make_state(t_hm, tractive_force, brake_force, resisting, flags, grade, (acc, brk),
                                       demand=demand)
        return self._state

    def _substeps(self, x_m_cmd, x_p_cmd, open_valve, regenerating, enabled, hyd_demand, motor_torque_limit,
                  envelope, brake_command, rolling, drag, grade_force, x_m, x_p, v_m, v_p, pressure, w_em, t_em,
                  acceleration, speed, w_ref, gas_volume, gas_temperature) -> tuple:
        """The substep loop in plain Python, the components' own methods: the oracle of
        `components.step_kernel.substeps_kernel` (same arguments but the gas's state, which
        `self.accumulator` holds and its methods advance; the same results, OUT_NAMES order)."""
        p, vehicle = self.params, self.params.vehicle
        pu, mu, line, rotor = self.pump_unit, self.motor_unit, self.line, self.rotor
        h, n = self.h, self.substeps
        d_p, d_m = pu.displacement, mu.displacement
        # the units' affine loss coefficients (components.units: the Wilson model, exactly)
        cw_p, cp_p, tc_p = pu.viscous_torque_per_speed, pu.friction_torque_per_pressure, pu.constant_torque
        cw_m, cp_m, tc_m = mu.viscous_torque_per_speed, mu.friction_torque_per_pressure, mu.constant_torque
        leak_g = line.leakage_conductance
        gear, eta_g = p.transmission.gear_ratio, p.transmission.gear_efficiency
        eta_d = vehicle.differential_efficiency
        ratio = self._motor_ratio
        motor_mass = self._motor_mass
        m_eff = vehicle.equivalent_mass + motor_mass
        p_max = p.max_pressure
        j_m_ratio = p.motor.inertia * ratio
        t_charge = self._charge_torque
        j_rotor = rotor.inertia
        spin = self._spin_force
        torques, speeds = [0.0] * n, [0.0] * n
        wheel = brake = road = diff = spin_loss = gear_loss = charge = pump_loss = motor_loss = leakage = relief = 0.0
        idle = 0.0
        coasting = [False] * n
        pump_shaft_energy = relief_volume = distance = 0.0
        p_ref = brake_force = resisting = tractive_force = t_hm = 0.0
        relief_reached = emotor_limited = motor_torque_limited = False
        # valve A and the accumulator (components.accumulator_branch)
        branch = self.accumulator
        gas_pressure, unit_flow, exchange = branch.pressure, branch.unit_flow, branch.exchange
        k_valve, g_m, c_line = branch.valve_coefficient, mu.leakage_conductance, line.capacitance
        fill = c_line / h  # m^3/(s*Pa): the line's compliance over a substep
        v_empty = p.accumulator.gas_volume  # m^3, the gas at its precharge volume
        valve = acc_relief = acc_in = acc_out = 0.0
        p_pump = 0.0
        spin_losses = None if enabled else [0.0] * n  # W, the de-energised machine's drag per substep
        t_spin = 0.0
        peak_emotor_speed = w_em
        pump_servo, motor_servo = self.pump_servo.advance, self.motor_servo.advance
        share = self._pump_share  # the leakage loss split by the units' conductances
        for i in range(n):
            x_p, v_p, _, _ = pump_servo(x_p, v_p, x_p_cmd)
            x_m, v_m, _, _ = motor_servo(x_m, v_m, x_m_cmd)
            w_p = w_em / gear
            w_m = speed * ratio
            if open_valve:
                # the line and the accumulator together, implicitly (components.accumulator_branch):
                # the node pressure p_u at the end of the substep satisfies the unit's flow, the
                # line's C (p_u - p) / h and valve A's k Q|Q| against the gas pressure at once
                # (backward Euler on the line, closed form); the gas takes the valve's flow exactly
                p_a = gas_pressure()
                q_ideal = x_m * d_m * w_m
                g_node = g_m + fill
                if regenerating:  # Q_v = q_ideal - G p_u - C (p_u - p) / h, p_u = p_a + k Q_v|Q_v|
                    q_valve = unit_flow(q_ideal + fill * pressure - g_node * p_a, g_node)
                    p_new = p_a + k_valve * q_valve * abs(q_valve)
                    if p_new < 0.0:  # valve A passes at most sqrt(p_a / k) back; the makeup valves the rest
                        p_new, q_valve = 0.0, -math.sqrt(p_a / k_valve)
                    q = q_ideal - g_m * p_new  # the unit's flow
                    node_work = p_new * q * h  # the unit's hydraulic work into the node, J
                    asked = q_valve * h
                else:  # DISCHARGE: Q_v = q_ideal + G p_u + C (p_u - p) / h, p_u = p_a - k Q_v|Q_v|
                    q_valve = unit_flow(q_ideal - fill * pressure + g_node * p_a, g_node)
                    p_new = p_a - k_valve * q_valve * abs(q_valve)
                    if p_new < 0.0:  # valve A passes at most sqrt(p_a / k); the makeup valves the rest at 0
                        p_new, q_valve = 0.0, math.sqrt(p_a / k_valve)
                    q = q_ideal + g_m * p_new
                    node_work = -p_new * q * h
                    asked = -q_valve * h
                accepted, relieved = exchange(asked, p_a)
                p_mean = p_new
                if accepted > asked and branch.volume == v_empty:
                    # an empty accumulator (gas at its precharge volume) cannot give the oil the
                    # line's compliance asks: the line moves by what the unit and the gas give
                    p_new = pressure + ((q if regenerating else -q) * h - accepted) / c_line
                    if p_new < 0.0:
                        p_new = 0.0  # the makeup valves (no energy at the charge pressure)
                    p_mean = 0.5 * (pressure + p_new)
                    node_work = (p_mean if regenerating else -p_mean) * q * h
                if relieved > 0.0:
                    relief_reached = True
                gas_work = p_a * (accepted + relieved)  # J, pushed into the gas's port (relief included)
                valve += node_work - 0.5 * c_line * (p_new * p_new - pressure * pressure) - gas_work
                acc_relief += p_a * relieved
                if accepted > 0.0:
                    acc_in += p_a * accepted
                else:
                    acc_out -= p_a * accepted
                q_relief = sub_relief = 0.0
                sub_leakage = g_m * p_mean * p_mean * h
                pump_leak_share = 0.0  # the pump idles at the charge pressure behind valve B
                p_pump = 0.0
            else:
                p_new, p_mean, q_relief, sub_leakage, sub_relief = line.advance(
                    pressure, x_p * d_p * w_p - x_m * d_m * w_m, h)
                if q_relief > 0.0:
                    relief_reached = True
                pump_leak_share = share
                p_pump = p_mean
            # the inverter: feed-forward for the demanded pressure + speed loop on the flow-matched speed
            if hyd_demand > 0.0:
                p_ref = mu.motor_pressure_for_torque(hyd_demand + j_m_ratio * acceleration, x_m, w_m)
                if p_ref > p_max:
                    p_ref = p_max
                    relief_reached = True
                elif p_ref < 0.0:
                    p_ref = 0.0
                if motor_torque_limit < math.inf:  # the inverter holds the motor at its rated torque
                    p_rated = mu.motor_pressure_for_torque(motor_torque_limit, x_m, w_m)
                    if p_ref > p_rated:
                        p_ref, motor_torque_limited = p_rated, True
            else:
                p_ref = 0.0
            loss_pump_ref = cw_p * w_p + cp_p * p_ref + tc_p
            t_ff = (x_p * d_p * p_ref + loss_pump_ref + t_charge) / (gear * eta_g)
            w_ref_prev = w_ref
            w_ref = gear * (x_m * d_m * w_m + (0.0 if open_valve else leak_g * pressure)) / (x_p * d_p)
            # inertia feed-forward: the torque that accelerates the rotor along its reference
            # (backward difference), so the line pressure, not the rotor, carries the demand
            t_ff += j_rotor * (w_ref - w_ref_prev) / h
            if enabled:
                t_cmd, limited = rotor.torque_command(t_ff, w_ref, w_em, envelope)
                if limited and t_cmd > 0.0:
                    emotor_limited = True
                t_em, t_mean = rotor.advance_torque(t_em, t_cmd)
            else:  # the inverter off: no current; the machine's iron and windage brake the rotor
                t_em = t_mean = 0.0
                t_spin = rotor.freewheel_loss_torque(w_em)
            loss_pump = cw_p * w_p + cp_p * p_pump + tc_p
            pump_torque = x_p * d_p * p_pump + loss_pump + t_charge
            load = rotor.load_torque(pump_torque)
            w_em_new = rotor.advance_speed(w_em, t_mean, load + t_spin)
            # the vehicle: motor torque through the differential against road load and brakes
            loss_motor = cw_m * w_m + cp_m * p_mean + tc_m
            if regenerating:  # the unit pumping: it absorbs x D p + T_l (eq. 5.4)
                t_hm = -(x_m * d_m * p_mean + loss_motor)
            else:
                t_hm = x_m * d_m * p_mean - loss_motor
            if abs(t_hm) > motor_torque_limit * (1.0 + 1e-9):
                motor_torque_limited = True
            wheel_force = t_hm * ratio * (eta_d if t_hm >= 0.0 else 1.0 / eta_d)
            # brake blending: the regenerating unit's torque first, the friction brakes the rest
            friction_command = brake_command + wheel_force if regenerating else brake_command
            if friction_command < 0.0:
                friction_command = 0.0
            moving = speed > STANDSTILL_SPEED
            road_force = (rolling if moving else 0.0) + drag * speed * speed + grade_force
            resisting = road_force + (spin if moving else 0.0)
            drive_force = wheel_force - resisting
            if not moving and drive_force <= friction_command:
                acceleration, brake_force = 0.0, (drive_force if drive_force > 0.0 else 0.0)
            else:
                acceleration = (drive_force - friction_command) / m_eff
                brake_force = friction_command
                if speed + acceleration * h < 0.0:
                    acceleration = -speed / h
                    brake_force = max(drive_force - m_eff * acceleration, 0.0)
            new_speed = speed + acceleration * h
            if new_speed < 0.0:
                new_speed = 0.0
            # energies of the substep (J), each component's own, at mid speeds and mean torques
            v_mid = 0.5 * (speed + new_speed)
            w_m_mid = v_mid * ratio
            w_em_mid = 0.5 * (w_em + w_em_new)
            w_p_mid = w_em_mid / gear
            torques[i], speeds[i] = t_mean, w_em_mid
            if spin_losses is not None:
                spin_losses[i] = t_spin * w_em_mid
            tractive_force = wheel_force - motor_mass * acceleration  # after the motor's inertia
            if tractive_force > 0.0:
                wheel += tractive_force * v_mid * h
            brake += brake_force * v_mid * h
            road += road_force * v_mid * h
            substep_diff = (t_hm * w_m_mid - wheel_force * v_mid) * h
            substep_spin = (resisting - road_force) * v_mid * h
            substep_gear = (load * w_em_mid - pump_torque * w_p_mid) * h
            substep_charge = t_charge * w_p_mid * h
            substep_pump = loss_pump * w_p_mid * h + pump_leak_share * sub_leakage
            substep_motor = loss_motor * w_m_mid * h + (1.0 - pump_leak_share) * sub_leakage
            if open_valve:  # the pump side idles behind valve B: its losses are idle loss
                coasting[i] = True
                idle += substep_gear + substep_charge + substep_pump
            elif t_hm <= 0.0:  # the HST carries no drive torque: what is lost now is idle/coast loss
                coasting[i] = True
                idle += (substep_diff + substep_spin + substep_gear + substep_charge + substep_pump
                         + substep_motor + sub_relief)
            diff += substep_diff
            spin_loss += substep_spin
            gear_loss += substep_gear
            charge += substep_charge
            pump_loss += substep_pump
            motor_loss += substep_motor
            leakage += sub_leakage
            relief += sub_relief
            pump_shaft_energy += pump_torque * w_p_mid * h
            relief_volume += q_relief * h
            distance += v_mid * h
            pressure, w_em, speed = p_new, w_em_new, new_speed
            if w_em > peak_emotor_speed:
                peak_emotor_speed = w_em
        if spin_losses is None:
            electric, emotor_losses, efficiency = rotor.electric_energy(torques, speeds, h, t_em, w_em)
        else:  # the inverter off: nothing from the battery, the machine's drag taken from the rotor
            electric, emotor_losses, efficiency = 0.0, spin_losses, 0.0
        emotor_loss = math.fsum(emotor_losses) * h
        idle_coast = idle + math.fsum(loss for loss, idle_substep in zip(emotor_losses, coasting) if idle_substep) * h
        return (x_m, x_p, v_m, v_p, pressure, w_em, t_em, acceleration, speed, w_ref,
                p_ref, brake_force, resisting, tractive_force, t_hm,
                relief_reached, emotor_limited, motor_torque_limited, peak_emotor_speed,
                wheel, brake, road, diff, spin_loss, gear_loss, charge, pump_loss, motor_loss,
                leakage, relief, valve, acc_relief, acc_in, acc_out, idle_coast,
                pump_shaft_energy, relief_volume, distance, branch.volume, branch.temperature,
                electric, emotor_loss, efficiency)

    def _true_channels(self):
        return (self._speed, self._speed * self._motor_ratio, self._emotor_speed, self._pressure, self._x_m, self._x_p)

    def _make_state(self, motor_hydraulic_torque, tractive_force, brake_force, resisting, flags, road_grade,
                    pedals, demand=0.0) -> PlantStateSample:
        p, vehicle = self.params, self.params.vehicle
        pressure, x_m, x_p = self._pressure, self._x_m, self._x_p
        pump_pressure, mode = self._pump_pressure, self._mode
        regenerating = mode == VALVE_MODE_REGENERATION
        speed, acceleration = self._speed, self._acceleration
        w_m = speed * self._motor_ratio
        w_em = self._emotor_speed
        w_p = w_em / p.transmission.gear_ratio
        pump, motor = self.pump_unit, self.motor_unit
        pump_volumetric, pump_mechanical = pump.efficiencies(pump_pressure, x_p, w_p, pumping=True)
        motor_volumetric, motor_mechanical = motor.efficiencies(pressure, x_m, w_m, pumping=regenerating)
        electric, wheel, pump_shaft = self._powers
        driving = wheel > 0.0 and mode == VALVE_MODE_DRIVE  # the HST's efficiencies: pump to wheels
        tractive_torque = tractive_force * vehicle.wheel_radius
        branch = self.accumulator
        acc_pressure = branch.pressure()
        motor_leak = motor.leakage_flow(pressure)
        energy, battery = self._energy, self._battery
        line_stored = self.line.stored_energy(pressure)
        return from_fields(PlantStateSample, {
            "step": self._step, "time": self._step * self.dt,
            "vehicle_speed": speed, "vehicle_acceleration": acceleration,
            "distance": self._distance, "road_grade": float(road_grade),
            "accelerator_pedal": float(pedals[0]), "brake_pedal": float(pedals[1]),
            "tractive_force": tractive_force - vehicle.wheel_inertia * acceleration / vehicle.wheel_radius**2,
            "tractive_torque": tractive_torque, "tractive_torque_demand": float(demand),
            "friction_brake_force": float(brake_force), "road_load_force": float(resisting),
            "motor_speed": w_m, "motor_torque": motor_hydraulic_torque - p.motor.inertia * acceleration * self._motor_ratio,
            "motor_displacement_fraction": x_m,
            "motor_flow": x_m * motor.displacement * w_m + (-motor_leak if regenerating else motor_leak),
            "motor_volumetric_efficiency": motor_volumetric, "motor_mechanical_efficiency": motor_mechanical,
            "pump_speed": w_p,
            "pump_torque": x_p * pump.displacement * pump_pressure + pump.torque_loss(pump_pressure, w_p) + self._charge_torque,
            "pump_displacement_fraction": x_p,
            "pump_flow": x_p * pump.displacement * w_p - pump.leakage_flow(pump_pressure),
            "pump_volumetric_efficiency": pump_volumetric, "pump_mechanical_efficiency": pump_mechanical,
            "pressure": pressure, "emotor_speed": w_em, "emotor_torque": self._emotor_torque,
            "emotor_efficiency": self._emotor_efficiency,
            "emotor_electric_power": electric, "emotor_mechanical_power": self._emotor_torque * w_em,
            "hst_efficiency": wheel / pump_shaft if driving and pump_shaft > 0.0 else math.nan,
            "total_efficiency": wheel / electric if driving and electric > 0.0 else math.nan,
            "valve_mode": mode, "accumulator_pressure": acc_pressure,
            "accumulator_state_of_charge": branch.state_of_charge(acc_pressure),
            "energy_electric": energy["electric"], "energy_wheel_positive": energy["wheel"],
            "energy_friction_brake": energy["brake"],
            "energy_accumulator": branch.stored_energy(acc_pressure),
            "limit_pressure_relief": flags["limit_pressure_relief"], "limit_motor_speed": flags["limit_motor_speed"],
            "limit_pump_speed": flags["limit_pump_speed"], "limit_emotor_torque": flags["limit_emotor_torque"],
            "limit_emotor_power": flags["limit_emotor_power"], "limit_emotor_speed": flags["limit_emotor_speed"],
            "limit_violations": self._violations, "rejected_commands": self._rejected,
            "limit_motor_torque": flags["limit_motor_torque"],
            "battery_state_of_charge": battery.state_of_charge, "battery_voltage": battery.last.terminal_voltage,
            "battery_current": battery.last.current,
            "accumulator_gas_temperature": branch.temperature,
            "energy_battery_internal": energy["battery_internal"], "energy_idle_coast_loss": energy["idle_coast"],
            "plant_model": PLANT_MODEL_DYNAMIC, "pressure_reference": self._pressure_reference,
            "relief_flow": self._relief_flow, "line_stored_energy": line_stored,
            "energy_relief": energy["relief"], "motor_displacement_rate": self._v_m,
            "pump_displacement_rate": self._v_p, "emotor_speed_reference": self._speed_reference,
            **self.sensors_output})


__all__ = ["DynamicPlant", "make_plant", "ENERGY_TERMS"]

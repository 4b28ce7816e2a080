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

One source (issues 15, 25): the whole step is one numba kernel,
`components.step_kernel.plant_step_kernel`, on the plant's state as one float64 array
(`state_vector()`, STATE_NAMES); it writes the step's PlantStateSample as one float64 row
(ROW_NAMES), which `step` turns into the sample (`sample_from_row`) and `step_row` returns as is;
`replay` runs many steps in one compiled loop. The components (`components.*`) are the parameter
records the kernel's constants are packed from (`_kernel_constants`, by their field names).
`compiled=False` runs the same kernel source as Python, every function it calls uncompiled too
(`hhbus_common.kernels.uncompiled`, NUMBA_DISABLE_JIT for this plant alone): for debugging, and
the oracle of the compiled machine code (tests/test_plant_kernel.py).
"""
from __future__ import annotations

import math

import numpy as np

from hhbus_common.errors import ParameterError
from hhbus_common.kernels import uncompiled
from hhbus_common.signals import VALVE_MODE_DRIVE, DriverCommandSample, HstCommandSample, PlantStateSample
from hhbus_plant import accumulator as ac
from hhbus_plant import hydraulic_units as hu
from hhbus_plant.battery import Battery
from hhbus_plant.components import step_kernel as kernels
from hhbus_plant.components.accumulator_branch import branch_record, gas_pressure, stored_energy
from hhbus_plant.components.line import line_record
from hhbus_plant.components.rotor import rotor_record
from hhbus_plant.components.sensors import CHANNELS, NOISE_BLOCK, SensorSet
from hhbus_plant.components.servo import servo_record
from hhbus_plant.components.wilson import linear_conductance
from hhbus_plant.components.step_kernel import (COMMAND_NAMES, ENERGY_TERMS, N_OUT, N_ROW, N_STATE, STATE_NAMES,
                                                initial_row_kernel, pack_constants, plant_step_kernel, replay_kernel)
from hhbus_plant.kernel_plant import as_float, as_mode, sample_from_row
from hhbus_plant.params import PLANT_MODELS, BusParameters, load_parameters
from hhbus_plant.plant import STANDSTILL_SPEED, Plant
from hhbus_plant.vehicle import road_load

_S = {name: k for k, name in enumerate(STATE_NAMES)}
_S_ENERGY = _S[f"energy_{ENERGY_TERMS[0]}"]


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
        # the components' parameter records (components.*), what the kernel's constants are packed from
        self.pump_unit, self.motor_unit = hu.unit_model(params.pump), hu.unit_model(params.motor)
        # the line's leakage, linear in its pressure (step_kernel._line_advance: exact for a linear one)
        self.line = line_record(dyn.line, params.transmission.relief_pressure,
                                linear_conductance(self.pump_unit.leakage_conductance)
                                + linear_conductance(self.motor_unit.leakage_conductance))
        rate = params.transmission.displacement_rate_limit
        self.pump_servo = servo_record(dyn.pump_servo, rate, params.pump.min_displacement_fraction, 1.0, self.h)
        self.motor_servo = servo_record(dyn.motor_servo, rate, params.motor.min_displacement_fraction, 1.0, self.h)
        self.rotor = rotor_record(params, self.h)
        self.accumulator = branch_record(params.accumulator)
        self.sensors = SensorSet(params, self.dt, seed)
        v = params.vehicle
        self._motor_ratio = v.differential_ratio / v.wheel_radius  # w_m per m/s
        # the step (components.step_kernel): compiled, or its source as Python (`compiled=False`)
        self.compiled = bool(compiled)
        self._step_kernel = plant_step_kernel if self.compiled else uncompiled(plant_step_kernel)
        self._replay_kernel = replay_kernel if self.compiled else uncompiled(replay_kernel)
        self._initial_row = initial_row_kernel if self.compiled else uncompiled(initial_row_kernel)
        self._constants = self._kernel_constants()
        self._out = np.empty(N_OUT)
        self._row = np.zeros(N_ROW)
        self._sensor_table = self.sensors.kernel_table()
        b = params.battery
        self._battery_table = np.array([b.state_of_charge_points, b.open_circuit_voltage, b.internal_resistance],
                                       dtype=np.float64)
        self._noisy = not self.sensors.ideal
        self._noise = np.zeros((NOISE_BLOCK, len(CHANNELS)))  # the sensors' noise block (the generator's)
        if self.compiled:
            kernels.fresh()   # recompiled once per process if the sources it calls into changed
        self.reset(initial_speed)
        if self.compiled:  # compile or load the step's machine code now, before any realtime period
            vector = self._vector.copy()
            vector[_S_NOISE] = 0.0
            self._step_kernel(self._constants, self.substeps, self._sensor_table, self._battery_table, self._noise,
                              vector, self._row.copy(), np.empty(N_OUT), 0.1, 0.0, 1.0, 1.0, 0, True, 0.0)

    def _kernel_constants(self) -> np.ndarray:
        """The kernel's constants (step_kernel.CONSTANT_NAMES): the components' records by their field
        names, and what the whole step reads off the parameters."""
        p, acc, branch = self.params, self.params.accumulator, self.accumulator
        v, motor, emotor, gear = p.vehicle, p.motor, p.emotor, p.transmission
        motor_mass = motor.inertia * self._motor_ratio**2  # kg, the motor's inertia at the road
        values = {"h": self.h, "dt": self.dt, "line_capacitance": self.line.capacitance,
                  "line_leakage_conductance": self.line.leakage_conductance,
                  "relief_conductance": self.line.relief_conductance, "cracking_pressure": self.line.cracking_pressure,
                  **self.rotor._asdict(), "heat_transfer": float(branch.heat_transfer),
                  "valve_coefficient": branch.valve_coefficient, "full_volume": branch.full_volume,
                  "accumulator_capacity": branch.capacity}
        for name, unit in (("pump", self.pump_unit), ("motor", self.motor_unit)):
            values.update({f"{name}_{field}": value for field, value in unit._asdict().items()})
        for name, servo in (("pump", self.pump_servo), ("motor", self.motor_servo)):
            values.update({f"{name}_{field}": value for field, value in servo._asdict().items()})
        pump_limit = min(p.pump.max_speed, emotor.max_speed / gear.gear_ratio)
        values.update({
            "gear_ratio": gear.gear_ratio, "gear_efficiency": gear.gear_efficiency,
            "differential_efficiency": v.differential_efficiency, "motor_ratio": self._motor_ratio,
            "motor_mass": motor_mass, "effective_mass": v.equivalent_mass + motor_mass, "max_pressure": p.max_pressure,
            "motor_inertia_ratio": motor.inertia * self._motor_ratio,
            "charge_torque": getattr(getattr(p, "charge", None), "pump_torque", 0.0),   # N*m, the charge pump
            "spin_force": getattr(p, "differential_spin_torque", 0.0) / v.wheel_radius,   # N, the axle's spin
            "pump_leakage_share": linear_conductance(self.pump_unit.leakage_conductance) / self.line.leakage_conductance,
            "standstill_speed": STANDSTILL_SPEED, "emotor_max_speed": emotor.max_speed,
            "copper_loss": emotor.copper_loss_coefficient, "iron_loss": emotor.iron_loss_coefficient,
            "windage_loss": emotor.windage_loss_coefficient, "constant_loss": emotor.constant_loss,
            "precharge_pressure": acc.precharge_pressure, "precharge_volume": acc.gas_volume,
            "ambient_temperature": acc.ambient_temperature, "polytropic_exponent": acc.polytropic_exponent,
            "accumulator_max_pressure": acc.max_pressure,
            "motor_min_fraction": motor.min_displacement_fraction,
            "pump_min_fraction": p.pump.min_displacement_fraction, "motor_max_speed": motor.max_speed,
            "pump_max_speed": p.pump.max_speed, "pump_speed_bound": float(p.pump.max_speed <= emotor.max_speed / gear.gear_ratio),
            "pump_speed_limit": pump_limit, "leakage_at_max_pressure": self.line.leakage_conductance * p.max_pressure,
            "max_braking_force": v.max_braking_force, "hydraulic_ratio": v.differential_ratio * v.differential_efficiency,
            "wheel_radius": v.wheel_radius, "differential_ratio": v.differential_ratio, "motor_inertia": motor.inertia,
            "motor_torque_limit": p.motor_torque_limit,   # N*m, the motor's rating when enforced, else inf
            "emotor_base_speed": emotor.base_speed, "emotor_max_torque": emotor.max_torque,
            "emotor_max_power": emotor.max_power, "emotor_envelope_speed": emotor.max_speed * (1 + 1e-9),
            "motor_torque_at_max_pressure": motor.displacement * p.max_pressure,
            "min_regeneration_speed": acc.min_regeneration_speed,
            "regeneration_pressure_limit": acc.max_pressure * (1 - 1e-6),
            "discharge_pressure_threshold": acc.precharge_pressure * 1.02,
            "rolling_weight": v.rolling_resistance_coefficient * (v.mass * v.gravity), "weight": v.mass * v.gravity,
            "drag_at_unit_speed": float(road_load(v, 1.0, 0.0).aerodynamic), "wheel_inertia": v.wheel_inertia,
            "wheel_radius_squared": v.wheel_radius**2,
            "relax_decay": math.exp(-self.dt / acc.thermal_time_constant) if branch.heat_transfer else 1.0,
            "gas_heat_capacity": ac.heat_capacity(acc) if branch.heat_transfer else 0.0,
            "battery_capacity": p.battery.capacity, "sensors_ideal": float(p.sensors.ideal)})
        return pack_constants(values)

    # -- state ------------------------------------------------------------------------------
    def reset(self, initial_speed: float = 0.0) -> None:
        """The bus at `initial_speed` (m/s), displacements full, the line at the charge pressure, the
        accumulator empty, the e-motor at its flow-matched speed, the sensors settled."""
        p = self.params
        self.sensors.restart()
        vector = np.zeros(N_STATE)
        speed = float(initial_speed)
        motor_flow = self.motor_unit.displacement * speed * self._motor_ratio   # x_m = x_p = 1, p = 0 (eq. 5.12, 5.19)
        w_em = p.transmission.gear_ratio * motor_flow / self.pump_unit.displacement if motor_flow > 0.0 else 0.0
        last = Battery(p.battery)   # hhbus_plant.battery: its state at rest
        for name, value in (("speed", speed), ("x_m", 1.0), ("x_p", 1.0), ("mode", VALVE_MODE_DRIVE),
                            ("gas_volume", p.accumulator.gas_volume), ("gas_temperature", p.accumulator.ambient_temperature),
                            ("emotor_speed", w_em), ("speed_reference", w_em), ("last_brake", 1.0), ("last_x_m", 1.0),
                            ("last_x_p", 1.0), ("battery_state_of_charge", last.state_of_charge),
                            ("battery_current", last.last.current), ("battery_voltage", last.last.terminal_voltage),
                            ("battery_terminal_power", last.last.terminal_power),
                            ("battery_internal_power", last.last.internal_power),
                            ("battery_loss_power", last.last.loss_power), ("battery_limited", float(last.last.limited)),
                            ("noise_index", NOISE_BLOCK)):
            vector[_S[name]] = value
        self._vector = vector
        self._initial_kinetic, self._initial_rotor = self._kinetic_energies()
        self._initial_row(self._constants, self._sensor_table, vector, self._row)
        self._state = sample_from_row(self._row)
        self._stale = False

    def state_vector(self) -> np.ndarray:
        """The plant's whole state (STATE_NAMES) as a float64 array, a copy."""
        return self._vector.copy()

    @property
    def state(self) -> PlantStateSample:
        if self._stale:   # after `step_row` or `replay`: the sample of the last row
            self._state, self._stale = sample_from_row(self._row), False
        return self._state

    def initial_state(self) -> PlantStateSample:
        return self.state

    def _kinetic_energies(self) -> tuple[float, float]:
        """(the vehicle's, the rotating parts': e-motor + gear + pump and the hydraulic motor), J."""
        v = self._vector
        speed, w_em = float(v[_S["speed"]]), float(v[_S["emotor_speed"]])
        w_m = speed * self._motor_ratio
        return (0.5 * self.params.vehicle.equivalent_mass * speed**2,
                0.5 * self.rotor.rotor_inertia * w_em**2 + 0.5 * self.params.motor.inertia * w_m * w_m)

    @property
    def accumulator_pressure(self) -> float:
        """The gas pressure (Pa): what `Plant._admissible_mode` reads."""
        v = self._vector
        return gas_pressure(self.params.accumulator, float(v[_S["gas_volume"]]), float(v[_S["gas_temperature"]]))

    def energy_balance(self) -> dict[str, float]:
        """Every energy since the start (J), each from its component, and the balance residual:
        the cells' energy less road load, brakes, kinetic and stored energies and every loss.
        `idle_coast` is the part of the losses booked while the HST carried no drive torque (not a
        sink of its own: those losses are in their components' terms)."""
        v = self._vector
        e = dict(zip(ENERGY_TERMS, v[_S_ENERGY:_S_ENERGY + len(ENERGY_TERMS)].tolist()))
        kinetic, rotor = self._kinetic_energies()
        e["kinetic_change"] = kinetic - self._initial_kinetic
        e["rotor_inertia"] = rotor - self._initial_rotor
        e["line_stored"] = self.line.stored_energy(float(v[_S["pressure"]]))
        e["accumulator_stored"] = stored_energy(self.params.accumulator, self.accumulator_pressure,
                                                float(v[_S["gas_volume"]]))
        sinks = (e["road_load"] + e["brake"] + e["kinetic_change"] + e["rotor_inertia"] + e["line_stored"]
                 + e["emotor_loss"] + e["gear_loss"] + e["pump_loss"] + e["motor_loss"]
                 + e["differential_loss"] + e["differential_spin"] + e["charge_pump"] + e["relief"]
                 + e["battery_loss"] + e["accumulator_stored"] + e["valve_loss"] + e["accumulator_heat"]
                 + e["accumulator_relief"])
        # sources: the cells (V_oc I = electric at the terminals + the battery's own loss)
        e["residual"] = e["electric"] + e["battery_loss"] - sinks
        return e

    # -- the step ---------------------------------------------------------------------------
    def step(self, driver: DriverCommandSample, hst: HstCommandSample, road_grade: float = 0.0) -> PlantStateSample:
        """Advance one plant step dt (state k -> k+1) in `substeps` fixed substeps: the step kernel
        (`step_row`), then the sample of its row."""
        self.step_row(driver.accelerator_pedal, driver.brake_pedal, hst.motor_displacement_fraction,
                      hst.pump_displacement_fraction, hst.valve_mode, hst.emotor_enabled, road_grade)
        self._state = state = sample_from_row(self._row)
        self._stale = False
        return state

    def step_row(self, accelerator, brake, x_m_cmd, x_p_cmd, valve_mode, enabled, grade=0.0) -> np.ndarray:
        """`step` without the sample: the commands as numbers (the DriverCommand's pedals, the
        HstCommand's displacements, valve mode and e-motor enable, the road grade), the step's
        PlantStateSample as its float64 row (ROW_NAMES; ints and bools as floats). The plant's own
        row, overwritten by the next step: copy it to keep it (`state` builds the sample when asked)."""
        vector = self._vector
        if self._noisy and vector[_S_NOISE] >= NOISE_BLOCK:  # the next NOISE_BLOCK steps' noise
            self._noise = self.sensors._rng.standard_normal((NOISE_BLOCK, len(CHANNELS)))
            vector[_S_NOISE] = 0.0
        self._step_kernel(self._constants, self.substeps, self._sensor_table, self._battery_table, self._noise,
                          vector, self._row, self._out, as_float(accelerator), as_float(brake), as_float(x_m_cmd),
                          as_float(x_p_cmd), as_mode(valve_mode), enabled is True or bool(enabled), as_float(grade))
        self._stale = True
        return self._row

    def replay(self, commands) -> np.ndarray:
        """`step_row` for each row of `commands` (an (N, 7) float array, step_kernel.COMMAND_NAMES;
        the valve mode -1 outside VALVE_MODES, enabled 1.0/0.0): the (N, N_ROW) rows of the N steps,
        in one `replay_kernel` call, the sensors' noise drawn ahead for the N steps in the blocks
        `step_row` draws (so stepping on after it is as after N `step_row`s)."""
        commands = np.ascontiguousarray(commands, dtype=np.float64)
        if commands.ndim != 2 or commands.shape[1] != len(COMMAND_NAMES):
            raise ValueError(f"replay: commands of shape {commands.shape}, not (N, {len(COMMAND_NAMES)})")
        rows = np.empty((len(commands), N_ROW))
        if not len(commands):
            return rows
        vector, noise = self._vector, self._noise
        if self._noisy:
            index = int(vector[_S_NOISE])
            blocks = [noise[index:]]
            left = NOISE_BLOCK - index
            while left < len(commands):
                blocks.append(self.sensors._rng.standard_normal((NOISE_BLOCK, len(CHANNELS))))
                left += NOISE_BLOCK
            noise = np.concatenate(blocks)
            vector[_S_NOISE] = 0.0
        self._replay_kernel(self._constants, self.substeps, self._sensor_table, self._battery_table, noise, vector,
                            commands, rows, self._out)
        if self._noisy:  # the last block drawn, and the row reached in it
            self._noise = blocks[-1] if len(blocks) > 1 else self._noise
            vector[_S_NOISE] = NOISE_BLOCK - (len(noise) - len(commands))
        self._row[:] = rows[-1]
        self._stale = True
        return rows


_S_NOISE = _S["noise_index"]


def warm_up() -> None:
    """Compile the step's kernels into numba's on-disk cache (tools/setup.sh, once per change of
    their files): one DynamicPlant of the repository's parameters (its construction compiles or
    loads them) steps once and replays one step."""
    plant = DynamicPlant(load_parameters(), 0.01)
    plant.step(DriverCommandSample(0, 0.5, 0.0, 0.5), HstCommandSample(0, 1.0, 1.0, float("nan"), VALVE_MODE_DRIVE))
    plant.replay(np.array([[0.5, 0.0, 1.0, 1.0, VALVE_MODE_DRIVE, 1.0, 0.0]]))


__all__ = ["DynamicPlant", "make_plant", "sample_from_row", "ENERGY_TERMS", "warm_up"]

"""The Python face of a compiled quasi-static plant step (issue 26 part 1b; docs/plant_kernels.md).

`KernelPlant` is mixed in before `Plant`: the plant's state lives in one float64 array (`_vector`,
plant_kernels.STATE_NAMES) that the step kernel advances, and the Plant attributes its other methods
read (`_speed`, `_energy`, `_accumulator_volume`, ...) are views of that array, so
`energy_balance`, `accumulator_pressure` and a test that sets `_accumulator_volume` work as on the
Python plant. `Plant.reset` still builds the initial state (the operating point at rest) in Python;
every step is the kernel's: `step` (a PlantStateSample), `step_row` (the row, no sample) and
`replay` (many steps in one compiled call). `compiled=False` runs the kernel's Python source with
every function it calls (`hhbus_common.kernels.uncompiled`: the oracle).
"""
from __future__ import annotations

import math
from dataclasses import fields
from typing import NamedTuple

import numpy as np

from hhbus_common.kernels import recompile_call_tree, uncompiled
from hhbus_common.signals import VALVE_MODES, PlantStateSample, from_fields
from hhbus_plant.plant_kernels import (ENERGY_TERMS, FRAME_CONSTANTS, N_ROW, N_STATE, ROW_NAMES, S_ENERGY,
                                       SCRATCH_SIZE, STATE_NAMES, battery_table)
from hhbus_plant.components.step_kernel import COMMAND_NAMES


def _field_columns(kind: str) -> tuple[int, ...]:
    return tuple(k for k, f in enumerate(fields(PlantStateSample))
                 if (f.type if isinstance(f.type, str) else f.type.__name__) == kind)


_INT_COLUMNS, _BOOL_COLUMNS = _field_columns("int"), _field_columns("bool")
_HST_EFFICIENCY, _TOTAL_EFFICIENCY = ROW_NAMES.index("hst_efficiency"), ROW_NAMES.index("total_efficiency")


def sample_from_row(row: np.ndarray) -> PlantStateSample:
    """The PlantStateSample of a row (ROW_NAMES order; its ints and bools made so again; the
    efficiencies' "none" `math.nan` itself, as the Python step gives it)."""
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


def as_float(value) -> float:
    """A command as the kernel takes it: float(value), NaN where it is none (held and counted)."""
    if type(value) is float:
        return value
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def as_mode(value) -> int:
    """A valve mode as the kernel takes it: the mode, -1 outside VALVE_MODES (DRIVE, counted)."""
    if type(value) is int and value in VALVE_MODES:
        return value
    try:
        return int(value) if value in VALVE_MODES else -1
    except TypeError:
        return -1


class KernelInputs(NamedTuple):
    """What a compiled loop needs to step a plant itself (docs/plant_kernels.md): the plant code
    (plant_kernels.PLANT_CODES), its step and replay kernels, and the plant's own arrays (live: the
    loop advances `state` in place, as `step_row` does)."""

    plant_code: int
    step_kernel: object
    replay_kernel: object
    constants: np.ndarray
    battery_table: np.ndarray
    state: np.ndarray
    scratch: np.ndarray


class _Slot:
    """A Plant attribute kept in the state array (`kind` int or float)."""

    def __init__(self, name: str, kind=float):
        self.index, self.kind = STATE_NAMES.index(name), kind

    def __get__(self, plant, owner=None):
        if plant is None:
            return self
        return self.kind(plant._vector[self.index])

    def __set__(self, plant, value):
        plant._vector[self.index] = value


class KernelPlant:
    """Mixed in before Plant (module docstring). A subclass sets `_step_kernel` and `_replay_kernel`
    (the njit functions, as staticmethods), calls `_kernel_arrays` and sets `_constants` (its
    constants array) before `Plant.__init__`."""

    _step_kernel = None
    _replay_kernel = None
    _source_key = None   # the kernel module's njit source_key and its SOURCE_KEY (plant_kernels.sources_key)
    SOURCE_KEY = 0
    _fresh_classes: set = set()   # the classes whose kernels this process has checked
    compiled = True
    _row_only = False   # the last step's sample not built yet (`step_row`, `replay`)

    _step = _Slot("step", int)
    _speed = _Slot("speed")
    _acceleration = _Slot("acceleration")
    _distance = _Slot("distance")
    _x_m = _Slot("x_m")
    _x_p = _Slot("x_p")
    _pump_speed = _Slot("pump_speed")
    _pump_acceleration = _Slot("pump_acceleration")
    _pressure = _Slot("pressure")
    _mode = _Slot("mode", int)
    _accumulator_volume = _Slot("gas_volume")
    _gas_temperature = _Slot("gas_temperature")
    _idle_coast = _Slot("idle_coast")
    _violations = _Slot("violations", int)
    _rejected = _Slot("rejected", int)
    _initial_kinetic = _Slot("initial_kinetic")
    _ratio = _Slot("ratio")

    @property
    def _energy(self) -> dict[str, float]:
        return dict(zip(ENERGY_TERMS, self._vector[S_ENERGY:S_ENERGY + len(ENERGY_TERMS)].tolist()))

    @_energy.setter
    def _energy(self, values: dict) -> None:
        self._vector[S_ENERGY:S_ENERGY + len(ENERGY_TERMS)] = [values[t] for t in ENERGY_TERMS]

    @property
    def _last_driver(self) -> tuple[float, float]:
        return float(self._vector[_S_LAST_ACCELERATOR]), float(self._vector[_S_LAST_BRAKE])

    @_last_driver.setter
    def _last_driver(self, value) -> None:
        self._vector[_S_LAST_ACCELERATOR], self._vector[_S_LAST_BRAKE] = value

    @property
    def _last_hst(self) -> tuple[float, float]:
        return float(self._vector[_S_LAST_X_M]), float(self._vector[_S_LAST_X_P])

    @_last_hst.setter
    def _last_hst(self, value) -> None:
        self._vector[_S_LAST_X_M], self._vector[_S_LAST_X_P] = value

    @property
    def _free_rotor_speed(self):
        value = float(self._vector[_S_FREE_ROTOR_SPEED])
        return None if value != value else value

    @_free_rotor_speed.setter
    def _free_rotor_speed(self, value) -> None:
        self._vector[_S_FREE_ROTOR_SPEED] = math.nan if value is None else value

    @property
    def _emotor_enabled(self) -> bool:
        return self._vector[_S_EMOTOR_ENABLED] != 0.0

    @_emotor_enabled.setter
    def _emotor_enabled(self, value) -> None:
        self._vector[_S_EMOTOR_ENABLED] = 1.0 if value else 0.0

    def _kernel_arrays(self, compiled: bool) -> None:
        """The kernel's arrays (called by the subclass before Plant.__init__)."""
        self.compiled = bool(compiled)
        self._vector = np.zeros(N_STATE)
        self._row = np.empty(N_ROW)
        self._scratch = np.zeros(SCRATCH_SIZE)
        self._unused = np.zeros((1, 1))   # the dynamic plant's sensor table and noise: none here
        self._battery_table = battery_table(self.params)
        if not self.compiled:   # the kernel's own source in Python, every callee too (the oracle)
            self._step_kernel = uncompiled(self._step_kernel)

    def _fresh(self) -> None:
        """Load (or compile) the step and replay kernels once per process and class; recompile them
        when their machine code was compiled from other sources than the files they call into hold
        now (numba's cache follows a function's own file only)."""
        cls = type(self)
        if not self.compiled or cls in KernelPlant._fresh_classes:
            return
        commands = np.array([[0.1, 0.0, 1.0, 1.0, 0.0, 1.0, 0.0]])
        vector = self._vector.copy()
        self._replay_kernel(self._constants, 0, self._unused, self._battery_table, self._unused, vector, commands,
                            np.empty((1, N_ROW)), np.zeros(SCRATCH_SIZE))
        self._step_kernel(self._constants, 0, self._unused, self._battery_table, self._unused, vector,
                          np.empty(N_ROW), np.zeros(SCRATCH_SIZE), 0.1, 0.0, 1.0, 1.0, 0, True, 0.0)
        if hasattr(self._source_key, "recompile") and self._source_key() != self.SOURCE_KEY:
            recompile_call_tree(self._source_key, self._step_kernel, self._replay_kernel)
        KernelPlant._fresh_classes.add(cls)

    def reset(self, initial_speed: float = 0.0) -> None:
        """The plant at rest at `initial_speed` (m/s): the subclass's `_reset_state` (Plant's) into the
        state array, the battery's state of charge and its last step too."""
        self._vector[:] = 0.0
        self._reset_state(initial_speed)
        battery = self._battery
        v = self._vector
        v[_S_BATTERY_STATE_OF_CHARGE] = battery.state_of_charge
        v[_S_BATTERY_CURRENT], v[_S_BATTERY_VOLTAGE] = battery.last.current, battery.last.terminal_voltage
        self._row_only = False

    @property
    def state(self) -> PlantStateSample:
        """The last step's PlantStateSample (built from its row after `step_row`)."""
        if self._row_only:
            self._state, self._row_only = sample_from_row(self._row), False
        return self._state

    def step(self, driver, hst, road_grade: float = 0.0) -> PlantStateSample:
        """Advance one step (state k -> k+1): the step kernel, then the sample of its row."""
        self.step_row(driver.accelerator_pedal, driver.brake_pedal, hst.motor_displacement_fraction,
                      hst.pump_displacement_fraction, hst.valve_mode, hst.emotor_enabled, road_grade)
        self._state = state = sample_from_row(self._row)
        self._row_only = False
        return state

    def step_row(self, accelerator, brake, x_m_cmd, x_p_cmd, valve_mode, enabled, grade=0.0) -> np.ndarray:
        """`step` without the sample: the commands as numbers, the step's PlantStateSample as its
        float64 row (ROW_NAMES; ints and bools as floats). The plant's own row, overwritten by the
        next step: copy it to keep it."""
        self._step_kernel(self._constants, 0, self._unused, self._battery_table, self._unused, self._vector,
                          self._row, self._scratch, as_float(accelerator), as_float(brake), as_float(x_m_cmd),
                          as_float(x_p_cmd), as_mode(valve_mode), enabled is True or bool(enabled), as_float(grade))
        self._row_only = True
        return self._row

    def replay(self, commands) -> np.ndarray:
        """`step_row` for each row of `commands` (an (N, 7) float array, step_kernel.COMMAND_NAMES:
        the valve mode -1 outside VALVE_MODES, enabled 1.0/0.0): the (N, N_ROW) rows of the N steps.
        Compiled: one `_replay_kernel` call."""
        commands = np.ascontiguousarray(commands, dtype=np.float64)
        if commands.ndim != 2 or commands.shape[1] != len(COMMAND_NAMES):
            raise ValueError(f"replay: commands of shape {commands.shape}, not (N, {len(COMMAND_NAMES)})")
        rows = np.empty((len(commands), N_ROW))
        if not len(commands):
            return rows
        if self.compiled:
            self._replay_kernel(self._constants, 0, self._unused, self._battery_table, self._unused,
                                      self._vector, commands, rows, self._scratch)
        else:
            for k, (acc, brk, x_m, x_p, mode, enabled, grade) in enumerate(commands.tolist()):
                rows[k] = self.step_row(acc, brk, x_m, x_p, int(mode), enabled != 0.0, grade)
        self._row[:] = rows[-1]
        self._row_only = True
        return rows

    @property
    def pedal_scale(self) -> float:
        """The accelerator's full scale as a multiple of `max_tractive_torque` (1: the linear
        accelerator model of section 7.3; a bench's pedal scale otherwise): demand = pedal x scale x
        max_tractive_torque, every limit beyond it enforced and flagged as usual."""
        return float(self._constants[_F_PEDAL_SCALE])

    @pedal_scale.setter
    def pedal_scale(self, value: float) -> None:
        value = float(value)
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"pedal_scale = {value!r} must be a positive finite number")
        self._constants[_F_PEDAL_SCALE] = value

    def kernel_inputs(self) -> KernelInputs:
        """The kernels and the plant's live arrays, for a compiled loop (KernelInputs). After the loop
        has advanced `state`, `state` (the sample) is stale until the next step: set the row with
        `step_row`/`replay` or build the sample from the loop's last row (`sample_from_row`)."""
        return KernelInputs(self.plant_code, type(self)._step_kernel, type(self)._replay_kernel, self._constants,
                            self._battery_table, self._vector, self._scratch)

    def state_vector(self) -> np.ndarray:
        """The plant's whole state (plant_kernels.STATE_NAMES) as a float64 array, a copy."""
        return self._vector.copy()


(_S_LAST_ACCELERATOR, _S_LAST_BRAKE, _S_LAST_X_M, _S_LAST_X_P, _S_FREE_ROTOR_SPEED, _S_EMOTOR_ENABLED,
 _S_BATTERY_STATE_OF_CHARGE, _S_BATTERY_CURRENT, _S_BATTERY_VOLTAGE) = (STATE_NAMES.index(n) for n in (
    "last_accelerator", "last_brake", "last_x_m", "last_x_p", "free_rotor_speed", "emotor_enabled",
    "battery_state_of_charge", "battery_current", "battery_voltage"))

_F_PEDAL_SCALE = FRAME_CONSTANTS.index("pedal_scale")

__all__ = ["KernelInputs", "KernelPlant", "as_float", "as_mode", "sample_from_row"]

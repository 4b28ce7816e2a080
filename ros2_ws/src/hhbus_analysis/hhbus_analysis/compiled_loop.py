"""The compiled closed loop (issues 15, 26): cycle -> driver -> strategy -> plant in one numba
kernel, arrays in and out (docs/compiled_loop.md).

`run_compiled(cycle, params, dt, variant=...)` runs what `hhbus_analysis.simulation.run_closed_loop`
runs for the objects `compare.run_variant` builds, in its step order (docs/ARCHITECTURE.md), for
every variant `compiled_support` admits: the drivers `ours` and `thesis` (hhbus_driver.kernels
around the driver system's compiled fuzzy kernel), the strategies fixed, ideal, fuzzy, pi and
fuzzy_thesis by a code (hhbus_hst_ctrl.kernels, the kernels the classes call; the map's
`lookup_kernel`, the controller's fuzzy kernel), regeneration (the valve-mode selector), the coast
policies hold, destroke and freewheel; on the dynamic plant (`closed_loop_kernel`: its whole step,
`step_kernel._plant_step`), the quasi-static HST plant or the electric bus (`kernel_plant_loop`:
their step kernels, hhbus_plant.kernel_plant). Per step: the cycle's reference from arrays, the
driver's step, the strategy's step (`_controllers_step`), the plant's step, the row stored. The
Python objects give the kernels their tables and initial state, so the two loops agree to the last
bit (tests/test_compiled_loop.py); the sensors' noise is drawn ahead as `DynamicPlant.replay` draws it
(the same numbers). Not compiled: the power split (its strategy), plugin strategies.
"""
from __future__ import annotations

import math
import sys
import time as _time
from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np
from numba import njit

from hhbus_analysis.simulation import ClosedLoopResult
from hhbus_analysis.variants import Variant, variant as find_variant
from hhbus_common.errors import ArgumentError
from hhbus_common.kernels import call_tree, recompile_call_tree, sources_key
from hhbus_common.signals import (VALVE_MODE_DISCHARGE, VALVE_MODE_DRIVE, VALVE_MODE_REGENERATION, CycleReferenceSample, DriverCommandSample, HstCommandSample,
                                  PlantStateSample)
from hhbus_driver.kernels import driver_inputs, driver_pedals
from hhbus_fuzzy.kernels import NEEDS_GRID_SUMS, NON_FINITE, evaluate_kernel
from hhbus_hst_ctrl.kernels import (FIXED, FUZZY, IDEAL, N_STATE, PI, POWER_SPLIT, S_BLOCKED_DISCHARGE, S_BLOCKED_REGENERATION,
                                    S_LOCK_SINCE, S_LOCKED, power_split_displacements, power_split_valve_mode,
                                    S_COAST_FOR, S_ESTIMATOR_ACCELERATION, S_ESTIMATOR_SPEED, S_MOTOR_FRACTION,
                                    S_PREVIOUS_ERROR, S_PUMP_FRACTION, S_REQUESTED_MODE, S_SINCE_CHANGE,
                                    STRATEGY_CODES, estimator_update, fuzzy_motor_fraction, fuzzy_strategy_inputs,
                                    ideal_displacements, pi_motor_fraction, relative_error, strategy_command,
                                    strategy_constants, strategy_reference, thesis_inputs, valve_mode_select)
from hhbus_plant.components.sensors import CHANNELS, NOISE_BLOCK
from hhbus_driver.driver import make_driver
from hhbus_hst_ctrl.strategies import make_strategy
from hhbus_plant.components.step_kernel import N_OUT, N_ROW, ROW_NAMES, STATE_NAMES, WORK_ROWS, _plant_step
from hhbus_plant.electric_drive import ElectricDrivePlant
from hhbus_plant.electric_kernel import electric_step_kernel
from hhbus_plant.kernel_plant import KernelPlant
from hhbus_plant.dynamic_plant import DynamicPlant, make_plant, sample_from_row
from hhbus_plant.plant_kernels import PLANT_DYNAMIC, PLANT_ELECTRIC, PLANT_POWER_SPLIT, PLANT_QUASI_STATIC
from hhbus_plant.power_split_kernel import ps_step_kernel
from hhbus_plant.transmissions import make_transmission_plant
from hhbus_plant.quasi_static_kernel import qs_step_kernel

# the row columns the driver and the strategy read (passed to the kernel: not compiled in)
SENSED_COLUMNS = ("vehicle_speed", "sensed_vehicle_speed", "emotor_speed", "sensed_emotor_speed",
                  "tractive_torque_demand", "brake_pedal", "accelerator_pedal", "accumulator_state_of_charge",
                  "accumulator_pressure", "valve_mode", "motor_displacement_fraction",
                  "sensed_motor_displacement_fraction", "pressure", "sensed_pressure", "limit_emotor_torque",
                  "limit_emotor_power")
DRIVER_COMMAND_NAMES = ("accelerator_pedal", "brake_pedal", "pedal_compression")
HST_COMMAND_NAMES = ("motor_displacement_fraction", "pump_displacement_fraction", "reference_emotor_speed",
                     "emotor_enabled", "valve_mode")
REFERENCE_NAMES = ("reference_speed", "reference_acceleration", "road_grade")


# numba's on-disk cache of a kernel tracks its own file only, not the kernels it calls in other files:
# the machine code of this loop (and of the driver's and the strategy's kernels, which call the
# plant's and the map's) would keep an old plant step, fuzzy or map kernel after those files change.
# DEPENDENCIES_KEY (set below the loop kernels) hashes the files of every njit function the loops call
# (hhbus_common.kernels.call_tree, read from the code) and of the modules whose constants they compile
# in: a cached loop compiled from other sources is recompiled with its call tree (`_recompile_if_stale`).
_CONSTANT_MODULES = ("hhbus_common.signals", "hhbus_fuzzy.defuzzify", "hhbus_plant.components.sensors",
                     "hhbus_plant.accumulator", "hhbus_plant.idle", "hhbus_hst_ctrl.constants")
_fresh: set = set()   # the loop kernels checked in this process (_recompile_if_stale)


@dataclass
class CompiledLoopResult:
    """Arrays of one compiled run: `states` (N+1, N_ROW) in `state_names` order (PlantStateSample's
    fields; ints and bools as floats), `driver_commands` (N, 3) DRIVER_COMMAND_NAMES,
    `hst_commands` (N, 4) HST_COMMAND_NAMES; `wall_time` the kernel's own wall time, s."""
    cycle_name: str
    dt: float
    states: np.ndarray
    driver_commands: np.ndarray
    hst_commands: np.ndarray
    wall_time: float
    state_names: tuple = ROW_NAMES
    plant: object = None        # the plant, for its energy balance
    variant: Variant | None = None
    references: np.ndarray | None = None   # (N, 3) REFERENCE_NAMES: the cycle's samples of steps 0..N-1
    coast_policy: str | None = None        # the strategy's coast policy in force

    def series(self, name: str) -> np.ndarray:
        return self.states[:, self.state_names.index(name)]

    def closed_loop(self) -> "CompiledClosedLoopResult":
        """This run as `hhbus_analysis.simulation.ClosedLoopResult` gives it (summary(), series(name,
        source), references, driver_commands, hst_commands, states, plant, wall_time), held as the
        arrays: a sample is built only when one is indexed."""
        return CompiledClosedLoopResult(self)


def _columns_of(sample_type, names) -> dict:
    """{field: (column, type)} of `sample_type`'s fields in `names` (`step` the row number)."""
    kinds = {"int": int, "bool": bool, "float": float}
    return {f.name: (names.index(f.name) if f.name in names else None, kinds.get(str(f.type), float))
            for f in fields(sample_type)}


class _Samples(Sequence):
    """One source of a compiled run (states, references, driver or HST commands) as a sequence of its
    samples, each built from its array row when indexed (row k is step k + `step0`)."""

    def __init__(self, array, sample_type, names, step0=0, extra=None):
        self.array, self.sample_type, self.step0 = array, sample_type, step0
        self.columns = _columns_of(sample_type, names)
        self.extra = extra or {}   # field -> a function of the step (e.g. `finished`)

    def __len__(self) -> int:
        return len(self.array)

    def column(self, name: str) -> np.ndarray:
        """The field `name` over the run, as ClosedLoopResult.series gives it (ints and bools typed)."""
        index, kind = self.columns[name]
        if name in self.extra:
            return np.array([self.extra[name](k) for k in range(len(self))])
        if index is None:   # `step`
            return np.arange(self.step0, self.step0 + len(self))
        values = self.array[:, index]
        return values != 0.0 if kind is bool else values.astype(np.int64) if kind is int else values

    def __getitem__(self, k):
        if isinstance(k, slice):
            return [self[i] for i in range(*k.indices(len(self)))]
        k = range(len(self))[k]
        if self.sample_type is PlantStateSample:
            return sample_from_row(self.array[k])
        row = self.array[k]
        values = {}
        for name, (index, kind) in self.columns.items():
            if name in self.extra:
                values[name] = self.extra[name](k)
            elif index is None:
                values[name] = k + self.step0
            else:
                values[name] = (row[index] != 0.0) if kind is bool else int(row[index]) if kind is int else float(row[index])
        return self.sample_type(**values)


class CompiledClosedLoopResult(ClosedLoopResult):
    """A compiled run (CompiledLoopResult) as the in-process loop's ClosedLoopResult: the same
    summary(), series() and energy balance (its plant), its samples built only when indexed."""

    def __init__(self, run: CompiledLoopResult):
        n = len(run.driver_commands)
        super().__init__(cycle_name=run.cycle_name, strategy=run.variant.name if run.variant else "fuzzy", dt=run.dt,
                         wall_time=run.wall_time, plant=run.plant)
        self.run = run
        self.states = _Samples(run.states, PlantStateSample, run.state_names)
        self.references = _Samples(run.references, CycleReferenceSample, REFERENCE_NAMES,
                                   extra={"finished": lambda k: k == n - 1})
        self.driver_commands = _Samples(run.driver_commands, DriverCommandSample, DRIVER_COMMAND_NAMES)
        self.hst_commands = _Samples(run.hst_commands, HstCommandSample, HST_COMMAND_NAMES)

    def series(self, name: str, source: str = "states") -> np.ndarray:
        return getattr(self, source).column(name)


@njit(cache=True)
def _fuzzy_output(x, ints, floats, weights, no_sums):
    """CompiledSystem.evaluate's first output: the kernel, again with the grid sums where it asks."""
    status, crisp = evaluate_kernel(x, ints, floats, no_sums)
    if status == NEEDS_GRID_SUMS:
        sums = no_sums.copy()
        while status == NEEDS_GRID_SUMS:
            o, first_point, end_point = int(crisp[0]), int(crisp[1]), int(crisp[2])
            part = np.ascontiguousarray(weights[:, first_point:end_point])
            dot = np.dot(part, crisp[3:].copy())
            sums[2 * o], sums[2 * o + 1] = dot[0], dot[1]
            status, crisp = evaluate_kernel(x, ints, floats, sums)
    if status == NON_FINITE:
        raise ValueError("compiled closed loop: a fuzzy system's input is not finite")
    return crisp[0]


@njit(cache=True)
def _controllers_step(row, columns, speed, acceleration, grade, x, driver_ints, driver_floats, driver_weights,
                      driver_sums, driver_constants, ds, strategy_code, strategy_ints, strategy_floats,
                      strategy_weights, strategy_sums, strategy_k, st, regeneration, map_ints, map_floats):
    """One step of the driver and the strategy on the plant's row of step k (`row`): (accelerator,
    brake, pedal compression, Dm, Dp, the map's optimal e-motor speed, e-motor enabled, valve mode);
    the driver's state `ds` (the pedal lag, the pedal side, the time both pedals are released) and
    the strategy's `st` (hst_ctrl.kernels S_*) advanced in place."""
    v_col, sv_col, w_col, sw_col, demand_col = columns[0], columns[1], columns[2], columns[3], columns[4]
    brake_col, accelerator_col, soc_col, accumulator_col, mode_col = (columns[5], columns[6], columns[7], columns[8],
                                                                      columns[9])
    v_measured = row[sv_col] if math.isfinite(row[sv_col]) else row[v_col]     # signals.measured
    w_measured = row[sw_col] if math.isfinite(row[sw_col]) else row[w_col]
    # the driver (FuzzyDriver.command)
    x[0], x[1], x[2] = driver_inputs(speed, acceleration, v_measured, driver_constants[0], driver_constants[1],
                                     driver_constants[2] != 0.0, driver_constants[6], driver_constants[11], grade)
    accelerator, brake, compression, ds[0], ds[1], ds[2] = driver_pedals(
        _fuzzy_output(x, driver_ints, driver_floats, driver_weights, driver_sums), ds[0], driver_constants[3],
        driver_constants[4], driver_constants[7], ds[1], ds[2], driver_constants[8])
    # the strategy (Strategy.command: the map's optimum, the strategy's displacements, the coast policy)
    motor_fraction, pump_fraction = st[S_MOTOR_FRACTION], st[S_PUMP_FRACTION]
    demand = row[demand_col]
    driving, optimal_speed, optimal_motor, optimal_pump = strategy_reference(demand, v_measured, map_ints, map_floats)
    if strategy_code == FIXED:
        x_m, x_p = 1.0, 1.0
    elif strategy_code == IDEAL:
        x_m, x_p = ideal_displacements(driving, optimal_motor, optimal_pump, motor_fraction, pump_fraction)
    elif strategy_code == FUZZY:
        if driving:
            x[0], x[1], x[2] = fuzzy_strategy_inputs(strategy_k, demand, v_measured, w_measured, optimal_speed)
            error = x[2]
            rate = _fuzzy_output(x, strategy_ints, strategy_floats, strategy_weights, strategy_sums)
            x_m = fuzzy_motor_fraction(strategy_k, rate, motor_fraction, demand, v_measured, optimal_motor, error,
                                       st[S_PREVIOUS_ERROR])
            st[S_PREVIOUS_ERROR] = error
            x_p = optimal_pump
        else:
            x_m, x_p = motor_fraction, pump_fraction
            st[S_PREVIOUS_ERROR] = math.nan
    elif strategy_code == POWER_SPLIT:   # PowerSplitStrategy.command: no coast policy, its own valve mode
        x_m, x_p, locked, st[S_LOCK_SINCE] = power_split_displacements(
            strategy_k, driving, optimal_motor, optimal_pump, demand, motor_fraction, pump_fraction,
            st[S_LOCKED] != 0.0, st[S_LOCK_SINCE])
        st[S_LOCKED] = 1.0 if locked else 0.0
        st[S_MOTOR_FRACTION], st[S_PUMP_FRACTION] = x_m, x_p
        return (accelerator, brake, compression, x_m, x_p, optimal_speed, True,
                power_split_valve_mode(strategy_k, row[brake_col]))
    elif strategy_code == PI:
        if driving:
            error = relative_error(strategy_k, w_measured, optimal_speed)
            x_m = pi_motor_fraction(strategy_k, error, st[S_PREVIOUS_ERROR], motor_fraction, demand, v_measured)
            st[S_PREVIOUS_ERROR] = error
            x_p = optimal_pump
        else:
            x_m, x_p = motor_fraction, pump_fraction
            st[S_PREVIOUS_ERROR] = 0.0
    else:   # FUZZY_THESIS
        torque, st[S_ESTIMATOR_SPEED], st[S_ESTIMATOR_ACCELERATION] = estimator_update(
            strategy_k, v_measured, st[S_ESTIMATOR_SPEED], st[S_ESTIMATOR_ACCELERATION])
        if driving:
            x[0], x[1], x[2] = thesis_inputs(strategy_k, torque, v_measured, w_measured, map_ints, map_floats)
            x_m = _fuzzy_output(x, strategy_ints, strategy_floats, strategy_weights, strategy_sums)
        else:
            x_m = motor_fraction
        x_p = 1.0
    x_m, x_p, enabled, st[S_COAST_FOR] = strategy_command(strategy_k, x_m, x_p, demand, v_measured, row[brake_col],
                                                          st[S_COAST_FOR])
    valve_mode = VALVE_MODE_DRIVE
    if regeneration:    # ValveModeSelector.select on the state the strategy saw
        xm_col, sxm_col = columns[10], columns[11]
        x_m_measured = row[sxm_col] if math.isfinite(row[sxm_col]) else row[xm_col]
        p_col, sp_col = columns[12], columns[13]
        p_measured = row[sp_col] if math.isfinite(row[sp_col]) else row[p_col]
        emotor_limited = row[columns[14]] != 0.0 or row[columns[15]] != 0.0
        requested, st[S_SINCE_CHANGE], st[S_BLOCKED_REGENERATION], st[S_BLOCKED_DISCHARGE], prestroke = \
            valve_mode_select(strategy_k, int(st[S_REQUESTED_MODE]), st[S_SINCE_CHANGE], st[S_BLOCKED_REGENERATION],
                              st[S_BLOCKED_DISCHARGE], row[mode_col], row[brake_col], row[accelerator_col],
                              row[soc_col], v_measured, demand, row[accumulator_col], x_m_measured, p_measured,
                              emotor_limited)
        st[S_REQUESTED_MODE] = requested
        valve_mode = requested
        if prestroke == prestroke:   # a pre-stroke before valve A opens commands Dm (Strategy.command)
            x_m = prestroke
    st[S_MOTOR_FRACTION], st[S_PUMP_FRACTION] = x_m, x_p
    return accelerator, brake, compression, x_m, x_p, optimal_speed, enabled, valve_mode


@njit(cache=True)
def _store(driver_out, hst_out, k, accelerator, brake, compression, x_m, x_p, optimal_speed, enabled, valve_mode):
    """Step k's commands into the output arrays (DRIVER_COMMAND_NAMES, HST_COMMAND_NAMES)."""
    driver_out[k, 0], driver_out[k, 1], driver_out[k, 2] = accelerator, brake, compression
    hst_out[k, 0], hst_out[k, 1], hst_out[k, 2] = x_m, x_p, optimal_speed
    hst_out[k, 3] = 1.0 if enabled else 0.0
    hst_out[k, 4] = valve_mode


@njit(cache=True)
def closed_loop_kernel(speed, acceleration, grade, columns, driver_ints, driver_floats, driver_weights, driver_sums,
                       driver_constants, strategy_code, strategy_ints, strategy_floats, strategy_weights, strategy_sums,
                       strategy_k, strategy_state, regeneration, map_ints, map_floats, c, n, sensor_table,
                       battery_table, noise, state, rows, driver_out, hst_out, scratch):
    """Steps k = 0..N-1 of the loop on the dynamic plant: rows[0] the initial state, step k's
    commands into driver_out[k] and hst_out[k], its state into rows[k + 1]; `state`
    (step_kernel.STATE_NAMES) and `strategy_state` (hst_ctrl.kernels S_*) advanced in place.
    driver_constants: lookahead, v_floor, error_actual (1/0), alpha, brake_gain, the pedal lag's
    state, the error acceleration, pedal dwell, dt, the pedal side, the time both pedals are released,
    gravity; `strategy_code` one of hst_ctrl.kernels.STRATEGY_CODES, `strategy_k` its
    strategy_constants; `regeneration`: the valve-mode selector runs (else the valve mode is DRIVE).
    Returns DEPENDENCIES_KEY as compiled (a cache compiled from other sources differs)."""
    work = np.empty((WORK_ROWS, n + 1))
    x = np.empty(3)
    ds = np.array([driver_constants[5], driver_constants[9], driver_constants[10]])
    for k in range(speed.shape[0]):
        accelerator, brake, compression, x_m, x_p, optimal_speed, enabled, valve_mode = _controllers_step(
            rows[k], columns, speed[k], acceleration[k], grade[k], x, driver_ints, driver_floats, driver_weights,
            driver_sums, driver_constants, ds, strategy_code, strategy_ints, strategy_floats, strategy_weights,
            strategy_sums, strategy_k, strategy_state, regeneration, map_ints, map_floats)
        # the plant (DynamicPlant.step_row)
        _plant_step(c, n, sensor_table, battery_table, noise, state, rows[k + 1], scratch, work,
                    accelerator, brake, x_m, x_p, valve_mode, enabled, grade[k])
        _store(driver_out, hst_out, k, accelerator, brake, compression, x_m, x_p, optimal_speed, enabled, valve_mode)
    return DEPENDENCIES_KEY


@njit(cache=True)
def kernel_plant_loop(speed, acceleration, grade, columns, driver_ints, driver_floats, driver_weights, driver_sums,
                      driver_constants, strategy_code, strategy_ints, strategy_floats, strategy_weights, strategy_sums,
                      strategy_k, strategy_state, regeneration, map_ints, map_floats, c, n, sensor_table,
                      battery_table, noise, state, rows, driver_out, hst_out, scratch, plant_code):
    """closed_loop_kernel on a KernelPlant (hhbus_plant.kernel_plant: the quasi-static HST,
    `plant_code` PLANT_QUASI_STATIC, the power split, PLANT_POWER_SPLIT, or the electric bus,
    PLANT_ELECTRIC), its step kernel with the
    dynamic plant's signature (plant_kernels; `state` its STATE_NAMES array, `scratch` its work array).
    Returns DEPENDENCIES_KEY as compiled."""
    x = np.empty(3)
    ds = np.array([driver_constants[5], driver_constants[9], driver_constants[10]])
    for k in range(speed.shape[0]):
        accelerator, brake, compression, x_m, x_p, optimal_speed, enabled, valve_mode = _controllers_step(
            rows[k], columns, speed[k], acceleration[k], grade[k], x, driver_ints, driver_floats, driver_weights,
            driver_sums, driver_constants, ds, strategy_code, strategy_ints, strategy_floats, strategy_weights,
            strategy_sums, strategy_k, strategy_state, regeneration, map_ints, map_floats)
        if plant_code == PLANT_QUASI_STATIC:   # Plant.step_row
            qs_step_kernel(c, n, sensor_table, battery_table, noise, state, rows[k + 1], scratch,
                           accelerator, brake, x_m, x_p, valve_mode, enabled, grade[k])
        elif plant_code == PLANT_POWER_SPLIT:  # PowerSplitPlant.step_row
            ps_step_kernel(c, n, sensor_table, battery_table, noise, state, rows[k + 1], scratch,
                           accelerator, brake, x_m, x_p, valve_mode, enabled, grade[k])
        else:                                   # ElectricDrivePlant.step_row
            electric_step_kernel(c, n, sensor_table, battery_table, noise, state, rows[k + 1], scratch,
                                 accelerator, brake, x_m, x_p, valve_mode, enabled, grade[k])
        _store(driver_out, hst_out, k, accelerator, brake, compression, x_m, x_p, optimal_speed, enabled, valve_mode)
    return DEPENDENCIES_KEY


def _system_tables(system, what: str):
    """The compiled fuzzy kernel's tables of `system` (one output)."""
    compiled = system.compiled
    if compiled is None or len(system.outputs) != 1:
        raise ArgumentError(f"compiled loop: the {what} system {system.source} has no compiled kernel "
                            "(or more than one output)")
    weights = compiled.point_weights[0]
    weights = np.zeros((2, 1)) if weights is None else np.ascontiguousarray(weights, dtype=np.float64)
    return compiled.ints, compiled.floats, weights, compiled.no_sums


def _noise_ahead(plant, steps: int):
    """The sensors' noise for `steps` steps from the plant's current row, drawn in the blocks
    `DynamicPlant.step_row` draws (as `DynamicPlant.replay`): (noise, blocks drawn)."""
    vector, noise = plant._vector, plant._noise
    if not plant._noisy:
        return noise, []
    index = STATE_NAMES.index("noise_index")
    at = int(vector[index])
    blocks = [noise[at:]]
    left = NOISE_BLOCK - at
    while left < steps:
        blocks.append(plant.sensors._rng.standard_normal((NOISE_BLOCK, len(CHANNELS))))
        left += NOISE_BLOCK
    vector[index] = 0.0
    return np.concatenate(blocks), blocks


def _strategy_state(strategy) -> np.ndarray:
    """The strategy object's state as the loop's strategy_state (hst_ctrl.kernels S_* slots)."""
    state = np.zeros(N_STATE)
    state[S_MOTOR_FRACTION], state[S_PUMP_FRACTION] = strategy.motor_fraction, strategy.pump_fraction
    state[S_PREVIOUS_ERROR] = getattr(strategy, "previous_error", math.nan)
    state[S_COAST_FOR] = getattr(strategy, "coast_for", 0.0)   # (the power split has no coast policy of its own)
    estimator = getattr(strategy, "estimator", None)
    state[S_ESTIMATOR_SPEED] = estimator._speed if estimator is not None else math.nan
    state[S_ESTIMATOR_ACCELERATION] = estimator.acceleration if estimator is not None else 0.0
    modes = strategy.modes
    state[S_REQUESTED_MODE] = modes.requested if modes is not None else VALVE_MODE_DRIVE
    state[S_SINCE_CHANGE] = modes.since_change if modes is not None else math.inf
    blocked = modes.blocked if modes is not None else {}
    state[S_BLOCKED_REGENERATION] = blocked.get(VALVE_MODE_REGENERATION, 0.0)
    state[S_BLOCKED_DISCHARGE] = blocked.get(VALVE_MODE_DISCHARGE, 0.0)
    state[S_LOCKED] = 1.0 if getattr(strategy, "locked", True) else 0.0   # the power split's
    state[S_LOCK_SINCE] = getattr(strategy, "since_change", math.inf)
    return state


def _as_variant(variant) -> Variant:
    return variant if isinstance(variant, Variant) else find_variant(str(variant))


#: the strategies, drivers and coast policies the kernel covers
COMPILED_STRATEGIES = tuple(STRATEGY_CODES)
COMPILED_DRIVERS = ("ours", "thesis")
COMPILED_COAST_POLICIES = ("hold", "destroke", "freewheel")
COMPILED_TRANSMISSIONS = ("hst", "electric", "power_split")
COMPILED_PLANT_MODELS = ("dynamic", "quasi_static")


def compiled_support(variant, params) -> str | None:
    """None when `variant` (a Variant or its name) on `params`' plant runs in the compiled loop, else
    the reason it does not (it then runs as Python objects: hhbus_analysis.simulation.run_closed_loop)."""
    v = _as_variant(variant)
    if not v.builtin:
        return f"strategy {v.strategy!r} is a plugin (Python objects only)"
    if v.transmission not in COMPILED_TRANSMISSIONS:
        return f"the {v.transmission} plant's strategy ({v.strategy}) has no compiled step in the loop"
    if v.transmission == "hst" and params.plant.model not in COMPILED_PLANT_MODELS:
        return f"plant model {params.plant.model!r} has no compiled step in the loop"
    if v.strategy not in COMPILED_STRATEGIES:
        return f"strategy {v.strategy!r} has no compiled step"
    if v.driver not in COMPILED_DRIVERS:
        return f"driver {v.driver!r} has no compiled step"
    if v.coast_policy is not None and v.coast_policy not in COMPILED_COAST_POLICIES:
        return f"coast policy {v.coast_policy!r} has no compiled step"
    return None


def _plant_code(plant) -> int | None:
    """plant_kernels.PLANT_CODES entry of the plant the loop steps (None: not one it steps)."""
    if isinstance(plant, DynamicPlant):
        return PLANT_DYNAMIC
    code = getattr(plant, "plant_code", None) if isinstance(plant, KernelPlant) else None
    return code if code in (PLANT_QUASI_STATIC, PLANT_ELECTRIC, PLANT_POWER_SPLIT) else None


def build_loop(cycle, params, dt: float, data=None, variant="fuzzy"):
    """The driver, strategy and plant run_closed_loop runs for `variant` (a Variant or its name; as
    compare.run_variant builds them), checked to be what the kernel covers (ArgumentError naming
    what is not: `compiled_support`); `cycle` resampled to dt."""
    v = _as_variant(variant)
    reason = compiled_support(v, params)
    if reason is not None:
        raise ArgumentError(f"compiled loop: variant {v.name!r}: {reason}")
    dt = float(dt)
    if abs(cycle.dt - dt) > 1e-12:
        cycle = cycle.resample(dt)
    driver = make_driver(params, dt, data=data, variant=v.driver)
    strategy = make_strategy(v.strategy, params, dt, data=data, regeneration=v.regeneration,
                             coast_policy=v.coast_policy)
    if v.transmission == "electric":
        plant = ElectricDrivePlant(params, dt)
    elif v.transmission == "hst":
        plant = make_plant(params, dt)
    else:
        plant = make_transmission_plant(params, dt, v.transmission)
    if not plant.compiled or _plant_code(plant) is None:
        raise ArgumentError(f"compiled loop: variant {v.name!r}: the plant {type(plant).__name__} has no compiled step "
                            "in the loop")
    if strategy.coast_policy not in COMPILED_COAST_POLICIES:
        raise ArgumentError(f"compiled loop: variant {v.name!r}: coast policy {strategy.coast_policy!r} has no "
                            "compiled step")
    if strategy.reference.map is None or not strategy.reference.map.packed().any_feasible:
        raise ArgumentError(f"compiled loop: variant {v.name!r}: the strategy needs an optimal map with a feasible node")
    return cycle, driver, strategy, plant


def run_compiled(cycle, params, dt: float, data=None, variant="fuzzy", loop=None) -> CompiledLoopResult:
    """run_closed_loop of `variant` (a Variant or its name, default `fuzzy`) on `cycle` at `dt`, as one
    compiled kernel (see the module docstring); `compiled_support(variant, params)` says whether it
    can (else ArgumentError with its reason). `loop`: a (cycle, driver, strategy, plant) of
    `build_loop` for the same variant, fresh, to reuse. `.closed_loop()` of the result is the
    ClosedLoopResult run_closed_loop returns."""
    v = _as_variant(variant)
    cycle, driver, strategy, plant = loop if loop is not None else build_loop(cycle, params, dt, data, v)
    steps = len(cycle)
    reference = cycle.reference(0)  # fills the cycle's sample lists (the values run_closed_loop reads)
    del reference
    speed, acceleration, grade = (np.array(values, dtype=np.float64) for values in cycle._samples)
    columns = np.array([ROW_NAMES.index(name) for name in SENSED_COLUMNS], dtype=np.int64)
    d_ints, d_floats, d_weights, d_sums = _system_tables(driver.system, "driver")
    system = getattr(strategy, "system", None)     # fuzzy, fuzzy_thesis (the others: the driver's, unread)
    s_ints, s_floats, s_weights, s_sums = (_system_tables(system, "HST controller") if system is not None
                                           else (d_ints, d_floats, d_weights, d_sums))
    driver_constants = np.array([driver.lookahead, driver.v_floor, driver.error_form == "actual",
                                 driver._alpha, driver.brake_gain, driver._u, driver.error_acceleration,
                                 driver.pedal_dwell, driver.dt, driver._side, driver._released_for,
                                 driver.gravity],
                                dtype=np.float64)
    strategy_k, strategy_state = strategy_constants(strategy), _strategy_state(strategy)
    packed = strategy.reference.map.packed()
    rows = np.empty((steps + 1, N_ROW))
    initial = plant.initial_state()
    rows[0] = [float(getattr(initial, name)) for name in ROW_NAMES]
    driver_out, hst_out = np.empty((steps, len(DRIVER_COMMAND_NAMES))), np.empty((steps, len(HST_COMMAND_NAMES)))
    controllers = [speed, acceleration, grade, columns, d_ints, d_floats, d_weights, d_sums, driver_constants,
                   STRATEGY_CODES[strategy.name], s_ints, s_floats, s_weights, s_sums, strategy_k, strategy_state,
                   strategy.modes is not None, packed.ints, packed.floats]
    code = _plant_code(plant)
    if code == PLANT_DYNAMIC:
        noise, blocks = _noise_ahead(plant, steps)
        kernel, arguments = closed_loop_kernel, controllers + [
            plant._constants, plant.substeps, plant._sensor_table, plant._battery_table, noise, plant._vector, rows,
            driver_out, hst_out, np.empty(N_OUT)]
    else:   # a KernelPlant (its kernel_inputs: live arrays): no substeps, sensors or noise
        inputs, unused = plant.kernel_inputs(), np.zeros((1, 1))
        kernel, arguments = kernel_plant_loop, controllers + [
            inputs.constants, 0, unused, inputs.battery_table, unused, inputs.state, rows, driver_out, hst_out,
            inputs.scratch, inputs.plant_code]
    if kernel not in _fresh:
        _recompile_if_stale(kernel, arguments)
    start = _time.perf_counter()
    kernel(*arguments)
    wall_time = _time.perf_counter() - start
    # the plant as after `steps` step_rows (as its replay leaves it): its energy balance and state can
    # be read; the driver's and the strategy's objects are not advanced
    if code == PLANT_DYNAMIC:
        if blocks:  # the last noise block, and the row reached in it
            plant._noise = blocks[-1] if len(blocks) > 1 else plant._noise
            plant._vector[STATE_NAMES.index("noise_index")] = NOISE_BLOCK - (len(noise) - steps)
        plant._row[:] = rows[-1]
        plant._state = sample_from_row(rows[-1])
        plant._stale = True
    else:
        plant._row[:] = rows[-1]
        plant._row_only = True
    return CompiledLoopResult(cycle_name=cycle.name, dt=float(dt), states=rows, driver_commands=driver_out,
                              hst_commands=hst_out, wall_time=wall_time, plant=plant, variant=v,
                              references=np.column_stack((speed, acceleration, grade)),
                              coast_policy=strategy.coast_policy)


def _recompile_if_stale(kernel, arguments) -> None:
    """Once per process and loop kernel: load it (a run of no steps on copies), and recompile it with
    every njit function it calls (hhbus_common.kernels.recompile_call_tree) when the DEPENDENCIES_KEY it
    was compiled with (its return value) is not the sources' now."""
    empty = [a[:0] if i < 3 else (a.copy() if isinstance(a, np.ndarray) else a) for i, a in enumerate(arguments)]
    if kernel(*empty) != DEPENDENCIES_KEY:
        recompile_call_tree(kernel)
    _fresh.add(kernel)


#: the modules the loops' machine code comes from: every njit function they call, and _CONSTANT_MODULES
DEPENDENCY_MODULES = tuple(sorted({getattr(d, "py_func", d).__module__ for loop in (closed_loop_kernel, kernel_plant_loop)
                                   for d in call_tree(loop)} | set(_CONSTANT_MODULES)))
DEPENDENCIES_KEY = sources_key(*(sys.modules[name] for name in DEPENDENCY_MODULES))


__all__ = ["run_compiled", "compiled_support", "build_loop", "closed_loop_kernel", "kernel_plant_loop", "CompiledLoopResult",
           "CompiledClosedLoopResult", "DRIVER_COMMAND_NAMES", "HST_COMMAND_NAMES", "REFERENCE_NAMES"]

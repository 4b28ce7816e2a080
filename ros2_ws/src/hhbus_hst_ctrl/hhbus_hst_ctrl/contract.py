"""The strategy contract (docs/strategy_contract.md): what a displacement strategy is given, what it
must answer, and the guard that holds a plugin to it.

- Inputs: the sensor channels only. A plugin's `command(state)` gets `sensor_view(state)`: the
  state with every quantity a real controller cannot measure set to NaN (tractive torque,
  efficiencies, losses, energies, ...) and the six sensed quantities (`hhbus_common.signals.SENSED`)
  replaced by their sensor channels (`hhbus_common.signals.measured`); the driver's commands
  (pedals, `tractive_torque_demand`), the valve mode, the accumulator's pressure and state of
  charge, step and time stay.
- Output: one `HstCommandSample` per state, its `step` the state's, both displacement fractions
  finite and within [the unit's minimum, 1], `valve_mode` one of `VALVE_MODES`,
  `reference_emotor_speed` finite or NaN (never inf), `emotor_enabled` a bool.
- Rate: one call per period dt (the run's rate, 10-1000 Hz); the mean CPU time of a call over
  every window of WINDOW calls stays under `budget_s` (default BUDGET_SHARE x dt), else the
  plugin is too slow for realtime. The first window is the warm-up (a numba kernel compiled on a
  cold cache, first-call imports, caches filled: 0.85 s for the first call of `fixed` on a fresh
  clone): its mean is reported as `warmup_cpu_per_call_s`, not judged; a realtime run warms up
  before its clock starts.
- `reset()` brings it back to its state at construction (a run calls it before step 0).

`GuardedStrategy` wraps a plugin (every strategy that is not built in): it checks each command and
raises `StrategyContractError` naming the plugin, the step and what broke; `safe_command(state)` is
the command the run ends with then (displacements held where they were, valves in DRIVE, the
inverter de-energised: no torque). The conformance test any plugin can run is
`hhbus_analysis.conformance` (`python -m hhbus_analysis.conformance NAME`; it needs a driver and a
plant, which this package does not import).
"""
from __future__ import annotations

import math
import time
from dataclasses import fields

from hhbus_common.plugins import PluginError
from hhbus_common.signals import SENSED, VALVE_MODE_DRIVE, VALVE_MODES, HstCommandSample, PlantStateSample, from_fields

#: the state fields a strategy sees as they are (commands echoed by the plant, the accumulator's gauge)
VISIBLE = ("step", "time", "road_grade", "accelerator_pedal", "brake_pedal", "tractive_torque_demand",
           "valve_mode", "accumulator_pressure", "accumulator_state_of_charge", "plant_model")
WINDOW = 100          # calls over which the mean CPU time is checked
BUDGET_SHARE = 0.5    # of the period: the driver, the plant and the messages need the rest


class StrategyContractError(PluginError):
    """A strategy plugin broke the contract (raised, NaN, out of range, too slow)."""


_FIELDS = tuple(f for f in fields(PlantStateSample))
_HIDDEN_FLOATS = tuple(f.name for f in _FIELDS if f.name not in VISIBLE and f.name not in SENSED.values()
                       and f.name not in SENSED and f.type in ("float", float))


_HIDDEN = dict.fromkeys(_HIDDEN_FLOATS, math.nan)
_SENSED = tuple(SENSED.items())


def sensor_view(state: PlantStateSample) -> PlantStateSample:
    """What a controller may read of `state`: sensed quantities from their sensors, the unmeasurable
    ones NaN, the commands and the accumulator gauge as they are (ints and bools unchanged)."""
    values = state.__dict__
    view = {**values, **_HIDDEN}
    for name, sensor in _SENSED:  # hhbus_common.signals.measured, inlined
        sensed = values[sensor]
        view[name] = sensed if sensed == sensed and abs(sensed) != math.inf else values[name]
    return from_fields(PlantStateSample, view)


class GuardedStrategy:
    """A plugin strategy held to the contract; every other attribute is the plugin's own."""

    def __init__(self, inner, label: str, params, dt: float, budget_s: float | None = None):
        self.inner, self.label, self.dt = inner, label, float(dt)
        self.budget_s = BUDGET_SHARE * self.dt if budget_s is None else float(budget_s)
        self._x_m_min = params.motor.min_displacement_fraction
        self._x_p_min = params.pump.min_displacement_fraction
        self.last_valid: HstCommandSample | None = None
        self._spent, self._calls, self._window_start = 0.0, 0, 0
        self.cpu_per_call_s = math.nan  # the last full window's mean
        self.warmup_cpu_per_call_s = math.nan  # the first window's: not judged

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def _fail(self, state, what: str):
        raise StrategyContractError(f"strategy plugin {self.label!r} broke its contract at step {state.step}: {what} "
                                    "(docs/strategy_contract.md); the run ends in the safe state")

    def reset(self) -> None:
        self.inner.reset()
        self.last_valid = None

    def command(self, state: PlantStateSample) -> HstCommandSample:
        view = sensor_view(state)
        start = time.process_time()
        try:
            cmd = self.inner.command(view)
        except Exception as exc:  # noqa: BLE001 - whatever the plugin raises is its fault
            self._fail(state, f"command() raised {type(exc).__name__}: {exc}")
        self._spent += time.process_time() - start
        self._calls += 1
        if not isinstance(cmd, HstCommandSample):
            self._fail(state, f"command() returned {type(cmd).__name__}, not HstCommandSample")
        if cmd.step != state.step:
            self._fail(state, f"the command's step is {cmd.step}, not the state's {state.step}")
        for name, low in (("motor_displacement_fraction", self._x_m_min), ("pump_displacement_fraction", self._x_p_min)):
            x = getattr(cmd, name)
            if not (isinstance(x, (int, float)) and math.isfinite(x)):
                self._fail(state, f"{name} = {x!r} is not a finite number")
            if not low - 1e-12 <= x <= 1.0 + 1e-12:
                self._fail(state, f"{name} = {x:g} is outside [{low:g}, 1]")
        if cmd.valve_mode not in VALVE_MODES:
            self._fail(state, f"valve_mode = {cmd.valve_mode!r} is not one of {VALVE_MODES}")
        reference = cmd.reference_emotor_speed
        if not isinstance(reference, (int, float)) or math.isinf(reference):
            self._fail(state, f"reference_emotor_speed = {cmd.reference_emotor_speed!r} is not finite or NaN")
        if not isinstance(cmd.emotor_enabled, bool):
            self._fail(state, f"emotor_enabled = {cmd.emotor_enabled!r} is not a bool")
        if self._calls - self._window_start >= WINDOW:
            mean = self._spent / (self._calls - self._window_start)
            warmup = self._window_start == 0
            self._spent, self._window_start = 0.0, self._calls
            if warmup:
                self.warmup_cpu_per_call_s = mean
            else:
                self.cpu_per_call_s = mean
            if not warmup and mean > self.budget_s:
                self._fail(state, f"too slow for realtime: {1e6 * self.cpu_per_call_s:.0f} us CPU per call over "
                                  f"the last {WINDOW} calls, budget {1e6 * self.budget_s:.0f} us "
                                  f"({100 * BUDGET_SHARE:.0f} % of the {1e3 * self.dt:g} ms period)")
        self.last_valid = cmd
        return cmd

    def safe_command(self, state: PlantStateSample) -> HstCommandSample:
        """The safe state: displacements held (the last valid command's, else full stroke), the
        accumulator's valves closed (DRIVE), the inverter de-energised (no e-motor torque)."""
        last = self.last_valid
        return HstCommandSample(step=state.step,
                                motor_displacement_fraction=last.motor_displacement_fraction if last else 1.0,
                                pump_displacement_fraction=last.pump_displacement_fraction if last else 1.0,
                                reference_emotor_speed=math.nan, valve_mode=VALVE_MODE_DRIVE, emotor_enabled=False)

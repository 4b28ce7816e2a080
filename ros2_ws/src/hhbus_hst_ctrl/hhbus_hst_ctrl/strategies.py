"""Displacement strategies behind one interface, chosen by name (thesis section 7.4, future work 4).

- `fixed`: Dm = Dp = 1, the HST "without optimisation" (the thesis' baseline).
- `ideal`: the optimisation map's optimum at the demanded tractive torque and speed (the oracle).
- `fuzzy`: the fuzzy displacement controller of section 7.4 (maps/hst_controller.fis): inputs
  tractive torque, vehicle velocity and the e-motor speed error against the map's optimal
  e-motor speed; output the motor displacement RATE (incremental).
- `pi`: a PI tracker of the optimal e-motor speed acting on the motor displacement.
- `fuzzy_thesis` (`hhbus_hst_ctrl.fuzzy_thesis`): section 7.4 as published, absolute Dm, Dp = 1.

Sensors only (issue 14): the strategies see the plant through `hhbus_common.signals.measured`
(wheel-speed encoder, resolver, pressure and swash-plate sensors of the dynamic plant; the state's
own values on the quasi-static plant, which has no sensor models) and the driver's command
`tractive_torque_demand` (the accelerator pedal x the drive's envelope: a command, not a plant
measurement); never the plant's tractive torque or efficiencies. `torque_floor` uses the units'
loss model with the parameters the controller was built with (a datasheet model, not the plant's).

Why incremental: at a given vehicle speed the e-motor speed rises monotonically with Dm
(eq. 5.12, 5.19: w_EM ~ N w_m Dm D_m / (Dp D_p)), so the sign of the speed error says which way
to move Dm and an integrating output removes the steady-state error without the rule base having
to invert the map; torque and velocity schedule the gain. The actuators' rate limit is the
plant's (hydrostatic_transmission.yaml, `displacement_rate_limit`).

Coast and brake policy (issue 13): while the HST carries no drive torque (no accelerator demand:
coasting, braking, standing) the units keep turning and losing (hhbus_plant.idle). Each strategy
states what it does then, `coast_policy`, shown by `compare`:
- `hold`: the displacements stay where they are; the e-motor stays energised and turns the pump
  (and its charge pump) at the kinematic speed, the motor turns with the wheels: the idle losses
  at the charge pressure. The plant admits it in every state.
- `destroke`: the motor is taken to its minimum displacement (at the actuator's rate limit, the
  only transition the plant admits), so the pump and the e-motor turn ~Dm times slower (eq. 5.12,
  5.19) and lose less; at the next demand the strategy strokes it back (the feedback strategies
  from their torque floor, `fixed` to 1), again at the rate limit. Below DESTROKE_MIN_SPEED the
  motor is stroked back to 1 while the bus slows to a stop (at rest nothing turns, so that costs
  nothing), so a launch never starts destroked against the relief valve. Re-engagement (issue 26,
  `destroke` only): below REENGAGE_SPEED the motor is stroked back as soon as the brake pedal is released, so
  the accelerator pressed after a braking (the driver's pedal dwell later) meets a stroked motor
  rather than Dm ~ 0.1 rate-limited against the demand (a pressure spike to ~330 bar before); as far
  as the Dm that carries REENGAGE_POWER at the pressure margin (kernels.ready_motor_fraction; the
  class attribute `reengage_power`), not to 1, whose kinematic e-motor speed (w ~ Dm / Dp) spun the
  e-motor up ten-fold with no demand in cruise.
- `freewheel`: the displacements of `destroke`, and the e-motor's inverter de-energised
  (HstCommand.emotor_enabled false: zero torque, no switching losses) while there is no drive
  demand; the e-motor spins down on its own iron/windage and the pump's losses and the bus rolls.
  At the next demand the inverter is energised again and the plant first spins the e-motor up to
  the flow-matched speed (the transition it admits: no HST torque until then, the rotor's kinetic
  energy from the battery; docs/dynamic_plant.md, docs/physics.md). The pump is not destroked:
  its idle loss at the charge pressure does not depend on its displacement in the plant's models,
  and a smaller x_p would raise the speed the e-motor must be spun back up to (w ~ x_m / x_p).
`fixed` (the thesis' baseline) holds; `ideal`, `fuzzy` and `pi` destroke; any strategy takes
another policy by `coast_policy=` (`./hhbus compare --coast-policy`). Every policy but
`freewheel` keeps the inverter energised (emotor_enabled true).

Every strategy reports the map's optimal e-motor speed at the current demand as
`reference_emotor_speed` (NaN when not driving or when no map is loaded), so the e-motor
speed error of any run can be measured.
"""
from __future__ import annotations

import math

import numpy as np

from hhbus_common.data_directory import DataDirectory
from hhbus_common.errors import ArgumentError, HhbusError
from hhbus_plant.params import BusParameters
from hhbus_common.signals import (VALVE_MODE_DISCHARGE, VALVE_MODE_DRIVE, VALVE_MODE_REGENERATION,
                                  HstCommandSample, PlantStateSample, measured)
from hhbus_hst_ctrl import kernels as _kernels
from hhbus_hst_ctrl.constants import (ASSIST_ACCELERATOR, ASSIST_MIN_STATE_OF_CHARGE,  # noqa: F401 (re-exported)
                                      ASSIST_START_STATE_OF_CHARGE, ASSIST_TORQUE_MARGIN, COAST_DELAY,
                                      COAST_POLICIES, DESTROKE_MIN_SPEED, EMOTOR_SPEED_FLOOR, REENGAGE_SPEED,
                                      REENGAGE_POWER, FUZZY_PROPORTIONAL_GAIN, FUZZY_SCHEDULE_FRACTION, LAUNCH_ASSIST_SPEED,
                                      MODE_DWELL, PI_FLOOR_PRESSURE_MARGIN, PI_INTEGRAL_GAIN, PI_PROPORTIONAL_GAIN,
                                      PRESSURE_MARGIN,
                                      REFUSED_HOLD, THESIS_CONTROLLER_FIS)
from hhbus_hst_ctrl.contract import GuardedStrategy
from hhbus_hst_ctrl.registry import builtin_strategy_names, find_strategy, register_strategy

# STRATEGIES (the built-in names, from their @register_strategy decorators): module __getattr__ below;
# every name a user can give, plugins included: hhbus_hst_ctrl.registry.strategy_names()
# the constants (COAST_POLICIES, DESTROKE_MIN_SPEED, ...): hhbus_hst_ctrl.constants, re-exported here


class ValveModeSelector:
    """Rule-based mode selection (section 5.1; future work 6), documented in docs/regeneration.md:
    braking above the minimum regeneration speed with room in the accumulator -> REGENERATION
    (the plant blends the friction brakes); accelerating below the launch-assist speed with energy
    in the accumulator -> DISCHARGE (the plant falls back to DRIVE when the accumulator cannot
    carry the demand); otherwise DRIVE. A mode is held MODE_DWELL s, and one the plant refused is
    not requested again for REFUSED_HOLD s, so the valves do not chatter. The rules are
    hhbus_hst_ctrl.kernels' `valve_mode_select` (the compiled loop's too)."""

    def __init__(self, params: BusParameters, dt: float):
        self.params, self.dt = params, float(dt)
        self._constants = _kernels.strategy_constants(self)
        self.requested = VALVE_MODE_DRIVE
        self.since_change = math.inf
        self.blocked: dict[int, float] = {}   # a refused mode -> the time it stays blocked, s

    def wanted(self, state: PlantStateSample) -> int:
        return int(_kernels.wanted_mode(self._constants, self.requested, state.brake_pedal, state.accelerator_pedal,
                                        state.accumulator_state_of_charge, measured(state, "vehicle_speed"),
                                        state.tractive_torque_demand, state.accumulator_pressure))

    def assist_capacity(self, state: PlantStateSample) -> float:
        """Tractive torque the accumulator can give at its pressure, full motor displacement (eq. 5.5)."""
        return _kernels.assist_capacity(self._constants, state.accumulator_pressure, measured(state, "vehicle_speed"))

    def select(self, state: PlantStateSample) -> tuple[int, float]:
        """(the valve mode requested, the Dm of a pre-stroke or NaN: kernels.valve_mode_select)."""
        blocked = self.blocked
        requested, self.since_change, regeneration, discharge, prestroke = _kernels.valve_mode_select(
            self._constants, self.requested, self.since_change, blocked.get(VALVE_MODE_REGENERATION, 0.0),
            blocked.get(VALVE_MODE_DISCHARGE, 0.0), state.valve_mode, state.brake_pedal, state.accelerator_pedal,
            state.accumulator_state_of_charge, measured(state, "vehicle_speed"), state.tractive_torque_demand,
            state.accumulator_pressure, measured(state, "motor_displacement_fraction"), measured(state, "pressure"),
            bool(state.limit_emotor_torque or state.limit_emotor_power))
        self.blocked = {m: t for m, t in ((VALVE_MODE_REGENERATION, regeneration), (VALVE_MODE_DISCHARGE, discharge))
                        if t > 0.0}
        self.requested = int(requested)
        return self.requested, float(prestroke)


class _Reference:
    """The map's optimum at the state's demanded tractive torque and speed."""

    def __init__(self, optimal_map):
        self.map = optimal_map
        if optimal_map is not None:
            # warm-up: the first lookup packs the map and compiles (or loads from numba's on-disk
            # cache) the lookup kernel: at construction, not in a realtime period
            optimal_map.lookup_values(1.0, 1.0)
            optimal_map.lookup_values(-1.0, -1.0)

    def at(self, state: PlantStateSample):
        """(optimal e-motor speed, Dm, Dp) or None when not driving / no map."""
        torque = state.tractive_torque_demand
        if self.map is None or not (torque > 0.0) or not math.isfinite(torque):
            return None  # not driving, or a state a bench sent with non-finite values: hold
        speed = measured(state, "vehicle_speed")
        if not math.isfinite(speed):
            return None
        emotor_speed, motor_fraction, pump_fraction, _, _ = self.map.lookup_values(torque, speed)
        return float(emotor_speed), float(motor_fraction), float(pump_fraction)


class Strategy:
    """Base: `command(state) -> HstCommandSample`; subclasses set Dm and Dp."""

    name = "base"
    default_coast_policy = "hold"
    coast_delay = COAST_DELAY  # s without drive demand before the coast policy acts
    reengage_power = REENGAGE_POWER  # W: how far a released brake strokes the motor back (kernels.ready_motor_fraction)

    def __init__(self, params: BusParameters, dt: float, optimal_map=None, regeneration: bool = False,
                 coast_policy: str | None = None):
        coast_policy = self.default_coast_policy if coast_policy is None else coast_policy
        if coast_policy not in COAST_POLICIES:
            raise ArgumentError(f"unknown coast policy {coast_policy!r} (choose from {', '.join(COAST_POLICIES)})")
        self.coast_policy = coast_policy
        self.params = params
        self.dt = float(dt)
        self._x_m_min = params.motor.min_displacement_fraction
        self._x_p_min = params.pump.min_displacement_fraction
        self.reference = _Reference(optimal_map)
        self.regeneration = bool(regeneration)
        self.modes = ValveModeSelector(params, dt) if regeneration else None
        self._command_constants = _kernels.strategy_constants(self)
        self.reset()

    def warm_up(self) -> None:
        """A fuzzy system's kernels (`self.system`, where the strategy has one) loaded now, not at the
        first command (FuzzySystem.warm_up; the controller node at configure). State unchanged."""
        system = getattr(self, "system", None)
        if system is not None:
            system.warm_up()

    def reset(self) -> None:
        self.motor_fraction = 1.0
        self.pump_fraction = 1.0
        self.coast_for = 0.0  # s without drive demand (COAST_DELAY)

    def _displacements(self, state: PlantStateSample, optimum):
        raise NotImplementedError

    def command(self, state: PlantStateSample) -> HstCommandSample:
        optimum = self.reference.at(state)
        x_m, x_p = self._displacements(state, optimum)
        # the coast policy (after COAST_DELAY without demand) and the units' ranges (an interpolated
        # optimum can be 1 + 1 ulp): hhbus_hst_ctrl.kernels.strategy_command, its one implementation
        x_m, x_p, enabled, self.coast_for = _kernels.strategy_command(
            self._command_constants, x_m, x_p, state.tractive_torque_demand, measured(state, "vehicle_speed"),
            state.brake_pedal, self.coast_for)
        valve_mode, prestroke = self.modes.select(state) if self.modes else (VALVE_MODE_DRIVE, math.nan)
        if prestroke == prestroke:   # a pre-stroke before valve A opens (kernels.valve_mode_select) commands Dm
            x_m = prestroke
        self.motor_fraction, self.pump_fraction = x_m, x_p
        return HstCommandSample(step=state.step, motor_displacement_fraction=float(x_m),
                                pump_displacement_fraction=float(x_p),
                                reference_emotor_speed=optimum[0] if optimum else math.nan,
                                valve_mode=valve_mode, emotor_enabled=bool(enabled))


@register_strategy("fixed")
class FixedStrategy(Strategy):
    name = "fixed"

    def _displacements(self, state, optimum):
        return 1.0, 1.0


@register_strategy("ideal")
class IdealStrategy(Strategy):
    """The map's optimal (Dm, Dp); held (or destroked, the coast policy) while not driving."""
    name = "ideal"
    default_coast_policy = "destroke"

    def _displacements(self, state, optimum):
        if optimum is None:
            return _kernels.ideal_displacements(False, math.nan, math.nan, self.motor_fraction, self.pump_fraction)
        return _kernels.ideal_displacements(True, optimum[1], optimum[2], self.motor_fraction, self.pump_fraction)


class _SpeedTracker(Strategy):
    """Common part of the feedback strategies: relative e-motor speed error, Dp from the map."""
    default_coast_policy = "destroke"

    def reset(self) -> None:
        super().reset()
        self.previous_error = 0.0

    def relative_error(self, state, optimum) -> float:
        """(w_EM - w_EM_opt) / max(w_EM_opt, floor): positive when the e-motor turns too fast
        (hhbus_hst_ctrl.kernels.relative_error; 0 without a reference or a valid resolver reading)."""
        if optimum is None:
            return 0.0
        return _kernels.relative_error(self._command_constants, measured(state, "emotor_speed"), optimum[0])

    def torque_floor(self, state) -> float:
        """Smallest Dm that carries the demanded torque at PRESSURE_MARGIN x the pressure limit
        (eq. 5.5 solved for x at that pressure; hhbus_hst_ctrl.kernels.torque_floor, the controller's
        datasheet loss model)."""
        return _kernels.torque_floor(self._command_constants, state.tractive_torque_demand,
                                     measured(state, "vehicle_speed"))

    def _pump(self, optimum):
        return optimum[2] if optimum is not None else self.pump_fraction


@register_strategy("pi")
class PiStrategy(_SpeedTracker):
    """Velocity-form PI on the relative e-motor speed error: dDm = -(Kp de + Ki e dt), its torque floor
    at `floor_pressure_margin` x the pressure limit (kernels.pi_motor_fraction)."""
    name = "pi"
    proportional_gain = PI_PROPORTIONAL_GAIN  # 1 per unit relative error
    integral_gain = PI_INTEGRAL_GAIN          # 1/s per unit relative error
    floor_pressure_margin = PI_FLOOR_PRESSURE_MARGIN  # the floor's pressure, x the limit (PRESSURE_MARGIN: 340.6 bar)

    def _displacements(self, state, optimum):
        if optimum is None:
            self.previous_error = 0.0
            return self.motor_fraction, self.pump_fraction
        error = self.relative_error(state, optimum)
        x_m = _kernels.pi_motor_fraction(self._command_constants, error, self.previous_error, self.motor_fraction,
                                         state.tractive_torque_demand, measured(state, "vehicle_speed"))
        self.previous_error = error
        return x_m, self._pump(optimum)


@register_strategy("fuzzy")
class FuzzyStrategy(_SpeedTracker):
    """Section 7.4: fuzzy system (torque N*m, velocity km/h, relative e-motor speed error) -> Dm rate
    as a fraction of the actuator's rate limit, integrated; gain-scheduled by the map's Dm_opt and
    with a proportional path on the error's change (issue 24; docs/controller.md "Loop analysis"):
        dDm = (Dm_opt / schedule_fraction) rate R dt - proportional_gain Dm_opt (e - e_prev).
    The arithmetic is hhbus_hst_ctrl.kernels' (inputs, Dm with the torque floor): one implementation
    that this class, the node and the compiled loop share."""
    name = "fuzzy"
    schedule_fraction = FUZZY_SCHEDULE_FRACTION  # 1: the surface's gain is the design's at Dm_opt = 1
    proportional_gain = FUZZY_PROPORTIONAL_GAIN  # 1 per unit relative error, times Dm_opt: Kp of the loop (its phase lead)

    def __init__(self, params, dt, optimal_map=None, fis_path=None, regeneration=False, coast_policy=None):
        """`fis_path`: the controller's .fis (default: hst_controller.fis of the parameters' data directory)."""
        from hhbus_fuzzy.fis import read_fis_cached  # deferred: the fuzzy engine (15-20 ms) only for a fuzzy strategy

        # read once per process while the file is unchanged (its kernels load at the first command or warm_up)
        self.system = read_fis_cached(fis_path or DataDirectory.resolve(params.source_directory, check=False).controller_fis)
        names = tuple(self.system.input_names)
        if len(names) != 3 or len(self.system.output_names) != 1:
            raise ArgumentError(f"{self.system.source}: the HST controller needs 3 inputs (tractive torque, "
                                f"velocity, e-motor speed error) and 1 output, got {names}")
        super().__init__(params, dt, optimal_map, regeneration=regeneration, coast_policy=coast_policy)
        self._inputs = np.empty(3)

    def reset(self) -> None:
        super().reset()
        self.previous_error = math.nan  # no proportional step on the first driving step

    def _displacements(self, state, optimum):
        if optimum is None:
            self.previous_error = math.nan
            return self.motor_fraction, self.pump_fraction
        k, kernels, inputs = self._command_constants, _kernels, self._inputs
        demand, speed = state.tractive_torque_demand, measured(state, "vehicle_speed")
        inputs[0], inputs[1], inputs[2] = kernels.fuzzy_strategy_inputs(
            k, demand, speed, measured(state, "emotor_speed"), optimum[0])
        error = inputs[2]
        rate = float(self.system.evaluate(inputs)[0])
        x_m = kernels.fuzzy_motor_fraction(k, rate, self.motor_fraction, demand, speed, optimum[1], error,
                                           self.previous_error)
        self.previous_error = error
        return x_m, self._pump(optimum)


def __getattr__(name: str):
    if name == "STRATEGIES":  # the built-in strategies (a module attribute for the importers of the old tuple)
        return builtin_strategy_names()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def strategy_class(name: str) -> type[Strategy]:
    """The class of the strategy called `name`: a built-in, an ``hhbus.strategies`` entry point or
    ``path/to/file.py:ClassName`` (hhbus_hst_ctrl.registry); PluginError (an ArgumentError's sibling,
    exit 2) naming it else."""
    return find_strategy(name).obj


def coast_policy_of(name: str, coast_policy: str | None = None) -> str:
    """What the strategy `name` does while coasting: `coast_policy` if given, else its own."""
    return coast_policy or strategy_class(name).default_coast_policy


def make_strategy(name: str, params: BusParameters, dt: float, optimal_map=None, data=None, **options) -> Strategy:
    """The strategy called `name` (one of STRATEGIES). `ideal`, `fuzzy` and `pi` need the map;
    when `optimal_map` is None it is loaded from `data` (a DataDirectory or path; default: the
    directory `params` came from), refusing a stale one; `fuzzy` reads `data`'s hst_controller.fis."""
    plugin = find_strategy(name)
    cls = plugin.obj
    data = DataDirectory.resolve(data if data is not None else params.source_directory, check=False)
    if optimal_map is None and name != "power_split":  # power_split reads its own map
        from hhbus_plant.maps import load_map
        try:
            optimal_map = load_map(data.optimal_map, params)
        except HhbusError:
            if name != "fixed":
                raise
            optimal_map = None  # the baseline runs without a map; its e-motor speed error is then NaN
    if name == "fuzzy":
        options.setdefault("fis_path", data.controller_fis)
    if name == "fuzzy_thesis":
        options.setdefault("fis_path", data.root / THESIS_CONTROLLER_FIS)
    if plugin.builtin:
        return cls(params, dt, optimal_map=optimal_map, **options)
    try:  # a plugin is held to docs/strategy_contract.md from its construction on
        strategy = cls(params, dt, optimal_map=optimal_map, **options)
    except HhbusError:
        raise
    except Exception as exc:  # noqa: BLE001 - whatever foreign code raises names the plugin
        raise ArgumentError(f"strategy plugin {plugin.name!r} ({plugin.origin}) failed to construct: "
                            f"{type(exc).__name__}: {exc}") from exc
    return GuardedStrategy(strategy, plugin.name, params, dt)

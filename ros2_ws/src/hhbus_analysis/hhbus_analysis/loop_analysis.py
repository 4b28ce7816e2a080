"""Loop analysis (issue 24): the two loops of the bench linearised about operating points, with
python-control's margins (docs/controller.md, "Loop analysis").

The loops, in the lockstep order of `hhbus_analysis.simulation.run_closed_loop` (state k ->
driver and strategy commands k -> plant step k -> state k+1):
- the e-motor speed loop: the strategy reads the measured e-motor speed (the resolver, with the
  vehicle speed and the pedal's torque demand) and commands the motor displacement;
- the driver's speed loop: the driver reads the measured vehicle speed (the wheel encoder) and
  presses the accelerator.

Everything is linearised the same way, by central finite differences of the objects' own step, so
that whatever strategy and driver are in force are analysed (no formula of today's design):
- the plant: `DynamicPlant`'s compiled one-step map x[k+1] = f(x[k], u[k]) at the loop's step
  (10 ms, its substeps inside), on its whole state array (`components.step_kernel.STATE_NAMES`),
  with the step's PlantStateSample row as output. Kept are the states the measured channels depend
  on, closed under "influences" (line pressure, servo positions and rates, the e-motor speed and
  torque, the speed loop's reference, the vehicle speed, the sensors' lags); energy totals and
  counters drop out. The sensors keep their lags; noise, quantisation and the encoders' period
  timing are left out (they have no slope; a describing-function effect of < 0.2 % of the speeds).
- a strategy or a driver: its state is found in its attributes (floats, small float arrays, in its
  own hhbus objects: the held motor fraction, a previous error, a filter) and kept where it changes
  in a step and acts on the commands; its input is the PlantStateSample's float fields.

The operating point (torque demand T, vehicle speed v): the accelerator that asks for T (T /
T_max(v), the plant's pedal model), the map's optimal displacements (`OptimalMap.lookup_values`),
the fast states settled for SETTLE_S with the vehicle speed held at v (the bus's inertia, ~6,000 kg
at the wheel, is orders of magnitude slower than the line's 0.25 s, the servos' ~0.1 s and the
e-motor's 5 Hz loop: over the 10 ms of one step it is a constant). A point away from cruise is not
an equilibrium of the vehicle (T is not the road load): the linear model holds for the fast loop
and for the speed loop over the time the bus stays near v. The strategy is warmed up on the
settled state with its held displacement kept at the map's (`Strategy.motor_fraction`,
`pump_fraction`: the base class's held command), the driver on the cycle reference that makes it
press that accelerator (found by bisection on the reference speed).

Each loop is broken at its command (loop at a time: the other loop closed), so the loop transfer
function is L = -(command out / command in), negative feedback convention; gain and phase margins
and crossover from `control.stability_margins` on L's frequency response, the closed loop's poles
(both loops closed), and the step response of L / (1 + L) (`control.step_info`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

import numpy as np

from hhbus_analysis.control_quality import cruise_mask
from hhbus_common.data_directory import DataDirectory
from hhbus_common.signals import VALVE_MODE_DRIVE, CycleReferenceSample, PlantStateSample
from hhbus_driver.cycles import load_cycle
from hhbus_driver.driver import make_driver
from hhbus_hst_ctrl.strategies import make_strategy
from hhbus_plant.components.step_kernel import (ROW_NAMES, S_ACCELERATION, S_SPEED, STATE_NAMES, T_ENCODER,
                                                T_QUANTUM, T_SIGMA)
from hhbus_plant.dynamic_plant import DynamicPlant, sample_from_row
from hhbus_plant.hst import max_tractive_torque
from hhbus_plant.maps import load_map
from hhbus_plant.vehicle import tractive_torque

DT = 0.01                 # s, the loop's step (lockstep at 100 Hz)
SETTLE_S = 3.0            # s, fast states settled with the vehicle speed held (12 line time constants)
WARM_UP_S = 1.0           # s, a strategy's or driver's filters on the settled state
RELATIVE_STEP = 1e-6      # central differences: h = RELATIVE_STEP * max(|x|, STEP_FLOOR)
STEP_FLOOR = 1e-2
INFLUENCE_TOL = 1e-9      # a scaled derivative below this is no dependence
SATURATION = 0.995        # a map optimum Dm at or above this is at the servo's stop
PLANT_INPUTS = ("accelerator_pedal", "brake_pedal", "motor_displacement_fraction", "pump_displacement_fraction")
STRATEGY_OUTPUTS = ("motor_displacement_fraction", "pump_displacement_fraction")
DRIVER_OUTPUTS = ("accelerator_pedal", "brake_pedal")
LOOPS = ("emotor_speed", "vehicle_speed")   # the e-motor speed loop (strategy), the speed loop (driver)
BREAK_AT = {"emotor_speed": "motor_displacement_fraction", "vehicle_speed": "accelerator_pedal"}
_DISCRETE_STATES = frozenset(("step", "mode", "violations", "rejected", "noise_index", "battery_limited"))
_SAMPLE_FLOATS = tuple(f.name for f in fields(PlantStateSample)
                       if (f.type if isinstance(f.type, str) else f.type.__name__) == "float")


# -- finite differences ------------------------------------------------------------------------------
def steps_of(x: np.ndarray) -> np.ndarray:
    """The central-difference steps of a point: RELATIVE_STEP x max(|x|, STEP_FLOOR)."""
    return RELATIVE_STEP * np.maximum(np.abs(np.asarray(x, dtype=float)), STEP_FLOOR)


def jacobians(step, x0, u0):
    """Central differences of a one-step map `step(x, u) -> (x_next, y)` at (x0, u0):
    (A, B, C, D) with x_next ~ A dx + B du and y ~ C dx + D du (y of the same step)."""
    x0, u0 = np.asarray(x0, dtype=float), np.asarray(u0, dtype=float)
    n, m = len(x0), len(u0)
    xn0, y0 = step(x0.copy(), u0.copy())
    A, C = np.zeros((len(xn0), n)), np.zeros((len(y0), n))
    B, D = np.zeros((len(xn0), m)), np.zeros((len(y0), m))
    for vec, h_all, (F, G), is_state in ((x0, steps_of(x0), (A, C), True), (u0, steps_of(u0), (B, D), False)):
        for j, h in enumerate(h_all):
            plus, minus = vec.copy(), vec.copy()
            plus[j] += h
            minus[j] -= h
            xp, yp = step(plus, u0.copy()) if is_state else step(x0.copy(), plus)
            xm, ym = step(minus, u0.copy()) if is_state else step(x0.copy(), minus)
            F[:, j] = (np.asarray(xp) - np.asarray(xm)) / (2.0 * h)
            G[:, j] = (np.asarray(yp) - np.asarray(ym)) / (2.0 * h)
    return A, B, C, D


def influential(A, C, x0, y0, outputs, states=None) -> list[int]:
    """The states the outputs `outputs` (indices of y) depend on, closed under "influences": state
    j is kept when a kept state's next value or a kept output depends on it (derivatives scaled by
    the magnitudes at the point; below INFLUENCE_TOL none). `states` limits the candidates."""
    sx, sy = np.maximum(np.abs(x0), 1.0), np.maximum(np.abs(y0), 1.0)
    candidates = set(range(A.shape[1]) if states is None else states)
    scaled_a = np.abs(A) * sx[None, :] / sx[:, None]
    scaled_c = np.abs(C) * sx[None, :] / sy[:, None]
    keep = {j for j in candidates if np.any(scaled_c[list(outputs), j] > INFLUENCE_TOL)}
    frontier = set(keep)
    while frontier:
        new = {j for j in candidates - keep if np.any(scaled_a[list(frontier), j] > INFLUENCE_TOL)}
        keep |= new
        frontier = new
    return sorted(keep)


# -- the plant -----------------------------------------------------------------------------------------
class LinearisablePlant:
    """`DynamicPlant` as a one-step map on its state array, for finite differences: the compiled
    step on a state set from outside (the plant's own `_vector`), the sensors' lags kept and their
    noise, quantisation and encoder timing left out (no slope)."""

    def __init__(self, params, dt: float = DT):
        self.params, self.dt = params, float(dt)
        self.plant = plant = DynamicPlant(params, dt)
        table = plant._sensor_table.copy()
        table[:, [T_SIGMA, T_ENCODER, T_QUANTUM]] = 0.0
        plant._sensor_table, plant._noisy = table, False
        self.state_names = STATE_NAMES
        self.continuous = [k for k, name in enumerate(STATE_NAMES) if name not in _DISCRETE_STATES]
        self._noise_index = STATE_NAMES.index("noise_index")
        self.row_names = ROW_NAMES

    def step(self, x, u, grade: float = 0.0):
        """(state after, the step's PlantStateSample row) of one step from state `x` with
        `u` = PLANT_INPUTS (valve mode DRIVE, inverter on)."""
        plant = self.plant
        plant._vector[:] = x
        # the noise block's row: the kernel reads noise[row] (zeros here, sigma 0) and counts on. The
        # plant draws the next block only when noisy, so the row is held at 0 (never past the block)
        plant._vector[self._noise_index] = 0.0
        row = plant.step_row(float(u[0]), float(u[1]), float(u[2]), float(u[3]), VALVE_MODE_DRIVE, True,
                             float(grade))
        return plant._vector.copy(), row.copy()

    def sample(self, row) -> PlantStateSample:
        return sample_from_row(np.asarray(row, dtype=float))


@dataclass
class OperatingPoint:
    """A trimmed point: the demand, the map's optimum, the settled plant state and its row."""
    torque: float                 # N*m, tractive torque demand at the wheels
    speed: float                  # m/s, vehicle speed (held)
    grade: float                  # rad
    accelerator: float            # 1, the pedal that asks for `torque`
    motor_fraction: float         # the map's optimal Dm
    pump_fraction: float          # the map's optimal Dp
    optimal_emotor_speed: float   # rad/s, the map's
    x: np.ndarray                 # the plant's state array (STATE_NAMES)
    row: np.ndarray               # the sample row of state x (ROW_NAMES)
    settle_residual: float        # the fast states' relative change over the last settling step
    saturated: bool               # Dm at the servo's stop: the e-motor speed loop is not linear there

    @property
    def u(self) -> np.ndarray:
        return np.array([self.accelerator, 0.0, self.motor_fraction, self.pump_fraction])


def trim(lp: LinearisablePlant, optimal_map, torque: float, speed: float, grade: float = 0.0,
         settle_s: float = SETTLE_S) -> OperatingPoint | None:
    """The operating point at (torque demand, vehicle speed), or None where the map has no
    feasible optimum or the pedal cannot ask for the torque."""
    w_opt, dm, dp, _, feasible = optimal_map.lookup_values(float(torque), float(speed), nearest=False)
    if not feasible or not math.isfinite(dm):
        return None
    t_max = float(max_tractive_torque(lp.params, float(speed)))
    accelerator = torque / t_max if t_max > 0.0 else math.inf
    if not 0.0 < accelerator <= 1.0:
        return None
    x_min = lp.params.motor.min_displacement_fraction
    dm = min(max(float(dm), x_min), 1.0)
    dp = min(max(float(dp), lp.params.pump.min_displacement_fraction), 1.0)
    lp.plant.reset(initial_speed=float(speed))
    x = lp.plant.state_vector()
    u = np.array([accelerator, 0.0, dm, dp])
    fast = [lp.state_names.index(n) for n in ("pressure", "x_m", "x_p", "emotor_speed", "emotor_torque")]
    residual = math.inf
    for _ in range(int(round(settle_s / lp.dt))):
        before = x[fast].copy()
        x, row = lp.step(x, u, grade)
        x[S_SPEED] = speed
        residual = float(np.max(np.abs(x[fast] - before) / np.maximum(np.abs(x[fast]), 1e-6)))
    # one more step: the state it leaves (speed held) and that state's sample row are the point
    x, row = lp.step(x, u, grade)
    x[S_SPEED] = speed
    row = _row_with_speed(lp, row, speed)
    return OperatingPoint(float(torque), float(speed), float(grade), float(accelerator), dm, dp, float(w_opt), x,
                          row, residual, dm >= SATURATION)


def _row_with_speed(lp, row, speed):
    row = row.copy()
    row[lp.row_names.index("vehicle_speed")] = speed
    return row


# -- strategies and drivers as state machines ------------------------------------------------------------
# parameters, maps, fuzzy systems and libraries: not searched for a controller's state
_OPAQUE_PACKAGES = ("hhbus_fuzzy", "hhbus_plant", "hhbus_common", "numpy", "scipy", "skfuzzy", "numba", "control",
                    "matplotlib", "builtins")


def _attribute_paths(obj, prefix=(), depth=3, seen=None) -> list[tuple]:
    """Paths to the finite float attributes (and the entries of small float arrays and lists) of
    `obj` and of the objects it holds (a plugin's too; not parameters, maps, fuzzy systems or
    library objects)."""
    seen = set() if seen is None else seen
    if id(obj) in seen or depth < 0:
        return []
    seen.add(id(obj))
    paths = []
    for name, value in sorted(vars(obj).items()):
        path = prefix + (name,)
        if isinstance(value, (float, np.floating)):
            if math.isfinite(value):
                paths.append(path)
        elif isinstance(value, np.ndarray) and value.dtype.kind == "f" and value.ndim == 1 and value.size <= 32:
            paths.extend(path + (k,) for k in range(value.size) if math.isfinite(value[k]))
        elif isinstance(value, list) and 0 < len(value) <= 32 and all(isinstance(v, float) for v in value):
            paths.extend(path + (k,) for k in range(len(value)) if math.isfinite(value[k]))
        elif hasattr(value, "__dict__") and not isinstance(value, type) and not callable(value):
            module = type(value).__module__ or ""
            if not module.startswith(_OPAQUE_PACKAGES):
                paths.extend(_attribute_paths(value, path, depth - 1, seen))
    return paths


def _get(obj, path):
    for p in path:
        obj = obj[p] if isinstance(p, int) else getattr(obj, p)
    return float(obj)


def _set(obj, path, value):
    for p in path[:-1]:
        obj = obj[p] if isinstance(p, int) else getattr(obj, p)
    last = path[-1]
    if isinstance(last, int):
        obj[last] = value
    else:
        setattr(obj, last, float(value))


class Machine:
    """A strategy (`command(state)`) or a driver (`command(reference, state)`) as a one-step map
    (internal state s, sample fields y) -> (s next, commands), on the object itself."""

    def __init__(self, obj, outputs: tuple[str, ...], reference: CycleReferenceSample | None = None):
        self.obj, self.outputs, self.reference = obj, outputs, reference
        self.paths = _attribute_paths(obj)

    def state(self) -> np.ndarray:
        return np.array([_get(self.obj, p) for p in self.paths])

    def load(self, s) -> None:
        for p, v in zip(self.paths, s):
            _set(self.obj, p, v)

    def call(self, sample: PlantStateSample):
        command = (self.obj.command(sample) if self.reference is None
                   else self.obj.command(self.reference, sample))
        return np.array([float(getattr(command, name)) for name in self.outputs])

    def step_fn(self, base_sample: PlantStateSample, fields_: tuple[str, ...]):
        """`step(s, y)` over the sample fields `fields_` (the rest of the sample at `base_sample`)."""
        def step(s, y):
            self.load(s)
            sample = replace(base_sample, **{name: float(v) for name, v in zip(fields_, y)})
            out = self.call(sample)
            return self.state(), out
        return step


def _finite_fields(sample) -> tuple[str, ...]:
    return tuple(n for n in _SAMPLE_FLOATS if math.isfinite(getattr(sample, n)))


@dataclass
class LinearBlock:
    """x+ = A x + B u, y = C x + D u, with the names of x, u and y."""
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    states: tuple
    inputs: tuple
    outputs: tuple


def linearise_machine(machine: Machine, sample: PlantStateSample) -> LinearBlock:
    """The machine's linear model about its present state and `sample`: its states kept where they
    change in a step and act on the commands; inputs every finite float field of the sample."""
    s0 = machine.state()
    names = _finite_fields(sample)
    y0 = np.array([getattr(sample, n) for n in names])
    step = machine.step_fn(sample, names)
    A, B, C, D = jacobians(step, s0, y0)
    machine.load(s0)
    # a state is one when it is updated (not a constant carried over) and acts on the commands
    moving = [j for j in range(len(s0))
              if not (abs(A[j, j] - 1.0) <= 1e-9 and np.all(np.delete(A[j], j) == 0.0) and np.all(B[j] == 0.0))]
    keep = influential(A, C, np.abs(s0) if len(s0) else s0, np.zeros(len(machine.outputs)),
                       range(len(machine.outputs)), moving) if len(s0) else []
    return LinearBlock(A[np.ix_(keep, keep)], B[keep], C[:, keep], D, tuple(".".join(map(str, machine.paths[j]))
                                                                          for j in keep), names, machine.outputs)


def linearise_plant(lp: LinearisablePlant, point: OperatingPoint, outputs: tuple[str, ...]) -> LinearBlock:
    """The plant's one-step map about `point`: states (kept as `influential` finds them) and the
    step's sample fields `outputs` as states of their own (the sample of step k+1 is what the
    commands of step k+1 read: the lockstep delay), inputs PLANT_INPUTS, outputs `outputs`."""
    cont = lp.continuous
    rows = [lp.row_names.index(n) for n in outputs]
    x0 = point.x

    def step(xc, u):
        x = x0.copy()
        x[cont] = xc
        x_next, row = lp.step(x, u, point.grade)
        return x_next[cont], row[rows]

    A, B, C, D = jacobians(step, x0[cont], point.u)
    keep = influential(A, C, x0[cont], point.row[rows], range(len(rows)))
    n, r = len(keep), len(rows)
    # augmented: z = [x kept; sample fields], z+ = [A x + B u; C x + D u], y = the sample fields
    Az = np.zeros((n + r, n + r))
    Az[:n, :n], Az[n:, :n] = A[np.ix_(keep, keep)], C[:, keep]
    Bz = np.vstack([B[keep], D])
    Cz = np.hstack([np.zeros((r, n)), np.eye(r)])
    names = tuple(lp.state_names[cont[j]] for j in keep) + tuple(f"sample.{o}" for o in outputs)
    return LinearBlock(Az, Bz, Cz, np.zeros((r, len(PLANT_INPUTS))), names, PLANT_INPUTS, outputs)


# -- trimming the controllers ----------------------------------------------------------------------------
_SPEED_FIELDS = ("vehicle_speed", "sensed_vehicle_speed")
_MOTOR_SPEED_FIELDS = ("motor_speed", "sensed_motor_speed")


def _ramp(sample: PlantStateSample, acceleration: float, steps: int):
    """The warm-up's samples: the sample's vehicle (and motor) speed advancing at `acceleration`,
    reaching the sample's own at the last (a bus passing through the point, so that a controller
    that differentiates the speed sees the acceleration the point has)."""
    ratio = sample.motor_speed / sample.vehicle_speed if sample.vehicle_speed > 0 else 0.0
    out = []
    for k in range(steps):
        dv = acceleration * DT * (k - (steps - 1))
        changes = {n: getattr(sample, n) + dv for n in _SPEED_FIELDS}
        changes.update({n: getattr(sample, n) + dv * ratio for n in _MOTOR_SPEED_FIELDS})
        out.append(replace(sample, **changes))
    return out


def warm_strategy(strategy, sample: PlantStateSample, point: OperatingPoint, acceleration: float = 0.0,
                  seconds: float = WARM_UP_S):
    """`strategy` reset and run on the settled sample (its speed ramped at `acceleration` up to the
    point's, `_ramp`), its held displacements kept at the point's."""
    holder = _holder(strategy)
    strategy.reset()
    for s in _ramp(sample, acceleration, max(1, int(round(seconds / DT)))):
        holder.motor_fraction, holder.pump_fraction = point.motor_fraction, point.pump_fraction
        strategy.command(s)
    holder.motor_fraction, holder.pump_fraction = point.motor_fraction, point.pump_fraction
    return strategy


def _holder(strategy):
    """The object that holds the strategy's displacements: the strategy, or the one a wrapper
    (`hhbus_hst_ctrl.contract.GuardedStrategy`: `inner`) holds."""
    obj = strategy
    while "motor_fraction" not in vars(obj) and hasattr(obj, "inner") and "inner" in vars(obj):
        obj = obj.inner
    return obj


def _driver_steady(driver, reference, sample, acceleration=0.0, seconds=WARM_UP_S):
    """`driver` reset and run on the reference and sample, both ramped at `acceleration` up to their
    own values: (driver, its last command)."""
    driver.reset()
    out = None
    steps = max(1, int(round(seconds / DT)))
    for k, s in enumerate(_ramp(sample, acceleration, steps)):
        ref = replace(reference, reference_speed=reference.reference_speed + acceleration * DT * (k - (steps - 1)))
        out = driver.command(ref, s)
    return driver, out


def warm_driver(driver, sample: PlantStateSample, point: OperatingPoint, acceleration: float):
    """`driver` on the reference (speed v_ref, `acceleration`) whose steady accelerator is
    the point's (bisection on v_ref within v +- 3 m/s; the nearest end where none is): (driver,
    reference, accelerator error)."""
    def reference_at(v_ref):
        return CycleReferenceSample(step=int(sample.step), reference_speed=float(v_ref),
                                    reference_acceleration=float(acceleration), road_grade=point.grade)

    def miss(v_ref):
        return _driver_steady(driver, reference_at(v_ref), sample, acceleration)[1].accelerator_pedal \
            - point.accelerator

    lo, hi = max(point.speed - 3.0, 0.0), point.speed + 3.0
    f_lo, f_hi = miss(lo), miss(hi)
    if f_lo * f_hi > 0.0:
        v_ref = lo if abs(f_lo) < abs(f_hi) else hi
    else:
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            f_mid = miss(mid)
            if (f_mid <= 0.0) == (f_lo <= 0.0):
                lo, f_lo = mid, f_mid
            else:
                hi = mid
        v_ref = 0.5 * (lo + hi)
    reference = reference_at(v_ref)
    d, out = _driver_steady(driver, reference, sample, acceleration)
    return d, reference, float(out.accelerator_pedal - point.accelerator)


# -- the loops -------------------------------------------------------------------------------------------
@dataclass
class LoopResult:
    """One loop at one point: margins of L = -(command out / command in), the step of L / (1 + L)."""
    loop: str
    gain_margin: float          # 1 (inf: the phase never crosses -180 deg)
    phase_margin_deg: float     # deg (inf: |L| never crosses 1)
    crossover_rad_s: float      # rad/s, the gain crossover (nan: none)
    phase_crossover_rad_s: float
    stability_margin: float     # the least distance of L to -1
    overshoot_pct: float
    settling_time_s: float
    dc_gain: float              # |L| at the lowest frequency analysed
    no_feedback: bool           # L is zero: the command does not read the measurement
    L: object = field(default=None, repr=False)
    unstable_open_loop: int = 0  # poles of L outside the unit circle (the other loop unstable there):
    #                              the margins then do not decide stability (Nyquist: the closed loop's poles do)

    @property
    def crossover_hz(self) -> float:
        return self.crossover_rad_s / (2.0 * math.pi)

    def as_dict(self) -> dict:
        out = {k: _json_number(getattr(self, k)) for k in (
            "gain_margin", "phase_margin_deg", "crossover_rad_s", "phase_crossover_rad_s", "stability_margin",
            "overshoot_pct", "settling_time_s", "dc_gain")}
        out["crossover_hz"] = _json_number(self.crossover_hz)
        out["gain_margin_db"] = _json_number(20.0 * math.log10(self.gain_margin) if self.gain_margin > 0 else -math.inf)
        out["no_feedback"] = self.no_feedback
        out["unstable_open_loop"] = self.unstable_open_loop
        return out


def _json_number(x):
    x = float(x)
    return x if math.isfinite(x) else (None if math.isnan(x) else ("inf" if x > 0 else "-inf"))


def frequency_grid(dt: float = DT, points: int = 1200) -> np.ndarray:
    """rad/s, from 0.01 rad/s to just below the Nyquist frequency pi / dt."""
    return np.logspace(-2, math.log10(0.999 * math.pi / dt), points)


def loop_margins(L, dt: float = DT, loop: str = "") -> LoopResult:
    """Margins (`control.stability_margins` on L's frequency response), crossover, and the step of
    L / (1 + L) (`control.step_info`) of a discrete SISO loop transfer function L."""
    import control

    omega = frequency_grid(dt)
    response = control.frequency_response(L, omega)
    mag = np.abs(np.asarray(response.complex).ravel())
    if not np.any(mag > 1e-12):
        return LoopResult(loop, math.inf, math.inf, math.nan, math.nan, 1.0, 0.0, 0.0, 0.0, True, L)
    gm, pm, sm, wpc, wgc, _ = control.stability_margins(control.frd(L, omega), returnall=False)
    gm, pm = float(gm), float(pm)
    wgc = float(wgc) if math.isfinite(pm) else math.nan
    wpc = float(wpc) if math.isfinite(gm) else math.nan
    T = control.feedback(L, 1)
    overshoot = settling = math.nan
    if math.isfinite(wgc) and np.all(np.abs(control.poles(T)) < 1.0):  # step_info needs a loop that acts
        steps = int(round(20.0 / dt))
        t = np.arange(steps) * dt
        response = control.step_response(T, T=t)
        info = control.step_info(response.outputs.ravel(), t, SettlingTimeThreshold=0.02)
        overshoot, settling = float(info["Overshoot"]), float(info["SettlingTime"])
    unstable = int(np.sum(np.abs(np.linalg.eigvals(L.A)) > 1.0 + 1e-9)) if L.nstates else 0
    return LoopResult(loop, gm, pm, wgc, wpc, float(sm), overshoot, settling, float(mag[0]), False, L, unstable)


@dataclass
class PointAnalysis:
    """Both loops at one operating point, and the closed loop's poles (both loops closed)."""
    point: OperatingPoint
    strategy: str
    driver: str
    loops: dict                # loop name -> LoopResult
    closed_loop_poles: np.ndarray
    spectral_radius: float     # the largest |z| of the closed loop's poles (>= 1: unstable)
    driver_trim_error: float   # the driver's steady accelerator less the point's
    label: str = ""

    def as_dict(self) -> dict:
        p = self.point
        dominant = self.closed_loop_poles[np.argmax(np.abs(self.closed_loop_poles))] if len(
            self.closed_loop_poles) else complex(0.0)
        s = np.log(complex(dominant)) / DT if dominant != 0 else complex(-math.inf)
        return {"label": self.label, "torque_nm": p.torque, "speed_mps": p.speed, "speed_kmh": p.speed * 3.6,
                "grade_rad": p.grade, "accelerator": p.accelerator, "motor_fraction": p.motor_fraction,
                "pump_fraction": p.pump_fraction, "optimal_emotor_speed_rad_s": p.optimal_emotor_speed,
                "saturated": p.saturated, "settle_residual": p.settle_residual,
                "driver_trim_error": self.driver_trim_error,
                "spectral_radius": self.spectral_radius,
                "dominant_pole_hz": abs(s.imag) / (2 * math.pi),
                "dominant_pole_damping": (-s.real / abs(s)) if abs(s) > 0 and math.isfinite(abs(s)) else None,
                "loops": {name: r.as_dict() for name, r in self.loops.items()}}


PLANT_SIGNALS = {"accelerator_pedal": "acc", "brake_pedal": "brake", "motor_displacement_fraction": "xm",
                 "pump_displacement_fraction": "xp"}
COMMAND_OF = {"xm": ("strategy", "xm_c"), "xp": ("strategy", "xp_c"), "acc": ("driver", "acc_c"),
              "brake": ("driver", "brake_c")}


def _system(block: LinearBlock, name: str, inputs, outputs, dt: float = DT):
    import control
    return control.ss(block.A, block.B, block.C, block.D, dt, inputs=list(inputs), outputs=list(outputs),
                      states=[f"{name}.{s}" for s in block.states] or None, name=name)


def open_loop(P, K, Dr, used, cut: str):
    """The interconnection of plant, strategy and driver with the plant input `cut` external and
    its command the output, every other plant input fed by its command: command out / `cut` in."""
    import control
    connections = [[f"strategy.{n}", f"plant.{n}"] for n in used] + [[f"driver.{n}", f"plant.{n}"] for n in used]
    connections += [[f"plant.{u}", f"{src}.{c}"] for u, (src, c) in COMMAND_OF.items() if u != cut]
    src, c = COMMAND_OF[cut]
    return control.interconnect([P, K, Dr], connections=connections, inplist=[f"plant.{cut}"],
                                outlist=[f"{src}.{c}"], inputs=[cut], outputs=[c], check_unused=False,
                                warn_duplicate=False)


class LoopAnalyser:
    """Trims, linearises and analyses the loops of one strategy and one driver about operating
    points: `analyse(torque, speed)`."""

    def __init__(self, params, strategy_name: str = "fuzzy", driver_variant: str = "ours", data=None,
                 optimal_map=None, strategy=None, driver=None, dt: float = DT):
        self.params, self.dt = params, float(dt)
        self.strategy_name, self.driver_variant = strategy_name, driver_variant
        data = DataDirectory.resolve(data if data is not None else params.source_directory, check=False)
        self.map = optimal_map if optimal_map is not None else load_map(data.optimal_map, params)
        self.strategy = strategy if strategy is not None else make_strategy(
            strategy_name, params, dt, optimal_map=self.map, data=data)
        self.driver = driver if driver is not None else make_driver(params, dt, data=data, variant=driver_variant)
        self.plant = LinearisablePlant(params, dt)

    def blocks(self, point: OperatingPoint):
        """The linear plant, strategy and driver about `point` (python-control systems named
        plant, strategy, driver) and the sample fields they exchange; the driver's trim error."""
        sample = self.plant.sample(point.row)
        acceleration = float(point.x[S_ACCELERATION])
        strategy = Machine(warm_strategy(self.strategy, sample, point, acceleration), STRATEGY_OUTPUTS)
        driver_obj, reference, trim_error = warm_driver(self.driver, sample, point, acceleration)
        driver = Machine(driver_obj, DRIVER_OUTPUTS, reference)
        k_block, d_block = linearise_machine(strategy, sample), linearise_machine(driver, sample)
        used = []
        for block in (k_block, d_block):
            used += [n for j, n in enumerate(block.inputs) if n not in used
                     and (np.any(block.D[:, j] != 0.0) or np.any(block.B[:, j] != 0.0))]
        used = tuple(used or ("sensed_emotor_speed",))
        k_block, d_block = _restrict(k_block, used), _restrict(d_block, used)
        P = _system(linearise_plant(self.plant, point, used), "plant", [PLANT_SIGNALS[n] for n in PLANT_INPUTS],
                    used, self.dt)
        K = _system(k_block, "strategy", used, ("xm_c", "xp_c"), self.dt)
        Dr = _system(d_block, "driver", used, ("acc_c", "brake_c"), self.dt)
        return P, K, Dr, used, trim_error

    def analyse(self, torque: float, speed: float, grade: float = 0.0, label: str = "") -> PointAnalysis | None:
        """Both loops at (torque demand N*m, speed m/s, grade rad); None where the point cannot be
        trimmed (infeasible in the map, or beyond the pedal)."""
        point = trim(self.plant, self.map, torque, speed, grade)
        if point is None:
            return None
        P, K, Dr, used, trim_error = self.blocks(point)
        loops = {}
        opened = None
        for loop in LOOPS:
            G = open_loop(P, K, Dr, used, PLANT_SIGNALS[BREAK_AT[loop]])
            opened = opened or G
            loops[loop] = loop_margins(-G, self.dt, loop)
        # both loops closed: the e-motor loop's opening closed again (no feedthrough: D = 0)
        A = opened.A + opened.B @ np.linalg.solve(np.eye(1) - opened.D, opened.C)
        poles = np.linalg.eigvals(A) if A.size else np.zeros(0)
        radius = float(np.max(np.abs(poles))) if len(poles) else 0.0
        return PointAnalysis(point, self.strategy_name, self.driver_variant, loops, poles, radius, trim_error, label)


def _restrict(block: LinearBlock, used: tuple) -> LinearBlock:
    idx = [block.inputs.index(n) for n in used]
    return LinearBlock(block.A, block.B[:, idx], block.C, block.D[:, idx], block.states, used, block.outputs)


# -- operating points: the map's grid and the cycles' cruise -------------------------------------------
CRUISE_CYCLES = ("bogota_urban", "sort1", "sort2", "sort3", "vecto_urban_9m")
CRUISE_MERGE = 0.5        # m/s: cruise segments closer than this in speed are one point


def grid_points(optimal_map, torques: int = 8, speeds: int = 8) -> list[tuple[float, float]]:
    """(torque, speed) mesh nodes of the optimal map: `torques` x `speeds` nodes spread evenly
    over the axes (5-90 % of the torque axis, 5-95 % of the speed axis), the feasible ones."""
    ti = np.unique(np.round(np.linspace(0.05, 0.90, torques) * (len(optimal_map.torque) - 1)).astype(int))
    vi = np.unique(np.round(np.linspace(0.05, 0.95, speeds) * (len(optimal_map.speed) - 1)).astype(int))
    return [(float(optimal_map.torque[i]), float(optimal_map.speed[j])) for i in ti for j in vi
            if optimal_map.feasible[i, j]]


def cruise_points(cycle, params, max_points: int = 6) -> list[tuple[float, float, float, float]]:
    """The cycle's steady-cruise points (torque, speed, grade, seconds spent): steady cruise as
    `hhbus_analysis.control_quality.cruise_mask` defines it, the cruise samples merged by speed
    (CRUISE_MERGE), the longest `max_points` that drive; the torque the road load there (eq. 5.9,
    5.11, a = 0)."""
    v, g, dt = np.asarray(cycle.speed, float), np.asarray(cycle.grade, float), float(cycle.dt)
    groups: list[list] = []   # [speed sum, grade sum, samples]
    for k in np.flatnonzero(cruise_mask(v, dt)):
        for grp in groups:
            if abs(grp[0] / grp[2] - v[k]) <= CRUISE_MERGE:
                grp[0] += v[k]; grp[1] += g[k]; grp[2] += 1   # noqa: E702
                break
        else:
            groups.append([v[k], g[k], 1])
    groups.sort(key=lambda grp: -grp[2])
    out = []
    for sv, sg, count in groups:
        speed, grade = sv / count, sg / count
        torque = float(tractive_torque(params.vehicle, float(speed), 0.0, float(grade)))
        if torque > 0.0:   # downhill cruise is braking or coasting: no drive loop
            out.append((torque, float(speed), float(grade), count * dt))
    return out[:max_points]


@dataclass
class LoopStudy:
    """One strategy and driver over the grid and the cruise points."""
    strategy: str
    driver: str
    grid: list          # PointAnalysis
    cruise: list        # PointAnalysis, label "cycle @ speed"
    torques: np.ndarray
    speeds: np.ndarray

    def points(self):
        return self.grid + self.cruise

    def worst(self, loop: str, points=None):
        """The point of the least phase margin of `loop` (then the least gain margin), saturated and
        no-feedback points last."""
        pts = [p for p in (points if points is not None else self.points())]
        return sorted(pts, key=lambda p: _severity(p, loop))

    def as_dict(self) -> dict:
        def worst(loop):
            ranked = self.worst(loop)
            return ranked[0].as_dict() if ranked else None
        return {"strategy": self.strategy, "driver": self.driver, "dt_s": DT,
                "worst": {loop: worst(loop) for loop in LOOPS},
                "grid": [p.as_dict() for p in self.grid], "cruise": [p.as_dict() for p in self.cruise]}


def _severity(p: PointAnalysis, loop: str):
    """Worst first: the least phase margin, then the least gain margin; last the points where the
    loop is open, where L itself is unstable (the margins do not apply) and, for the e-motor loop,
    where Dm is at its stop (the strategy's command is clamped there: no linear loop)."""
    r = p.loops[loop]
    inactive = r.no_feedback or not math.isfinite(r.phase_margin_deg) and not math.isfinite(r.gain_margin)
    clamped = loop == "emotor_speed" and p.point.saturated
    return (inactive or clamped or r.unstable_open_loop > 0,
            r.phase_margin_deg if math.isfinite(r.phase_margin_deg) else math.inf,
            r.gain_margin if math.isfinite(r.gain_margin) else math.inf)


def study(params, strategy_name: str = "fuzzy", driver_variant: str = "ours", cycles=CRUISE_CYCLES,
          torques: int = 8, speeds: int = 8, data=None, analyser=None, progress=None) -> LoopStudy:
    """Both loops of one strategy and driver over the map's grid and the cycles' cruise points."""
    an = analyser or LoopAnalyser(params, strategy_name, driver_variant, data=data)
    grid_nodes = grid_points(an.map, torques, speeds)
    cruise = []
    for name in cycles:
        cycle = load_cycle(name)
        for torque, speed, grade, seconds in cruise_points(cycle, params):
            cruise.append((torque, speed, grade, f"{cycle.name} @ {speed * 3.6:.1f} km/h ({seconds:.0f} s)"))
    todo = [(t, v, 0.0, "") for t, v in grid_nodes] + cruise
    results = []
    for k, (t, v, g, label) in enumerate(todo):
        r = an.analyse(t, v, g, label)
        results.append(r)
        if progress:
            progress(k + 1, len(todo))
    grid = [r for r, item in zip(results, todo) if r is not None and not item[3]]
    cruise_results = [r for r, item in zip(results, todo) if r is not None and item[3]]
    t_axis = np.unique([t for t, _ in grid_nodes])
    v_axis = np.unique([v for _, v in grid_nodes])
    return LoopStudy(strategy_name, driver_variant, grid, cruise_results, t_axis, v_axis)


# -- figures ---------------------------------------------------------------------------------------------
LOOP_TITLES = {"emotor_speed": "e-motor speed loop (strategy, cut at the Dm command)",
               "vehicle_speed": "speed loop (driver, cut at the accelerator)"}


def plot_margin_maps(st: LoopStudy, writer) -> list:
    """Heat maps of the phase margin and the gain margin of each loop over torque x speed (figs
    7.2-7.4's axes); hatched: Dm at its stop (the map's optimum is full displacement)."""
    plt = __import__("hhbus_common.figures", fromlist=["pyplot"]).pyplot()
    paths = []
    for loop in LOOPS:
        fig, axes = plt.subplots(1, 2, figsize=(12, 5.2))
        for ax, (key, label, cmap, lim) in zip(axes, (
                ("phase_margin_deg", "phase margin (deg)", "RdYlGn", (-60.0, 90.0)),
                ("gain_margin_db", "gain margin (dB)", "RdYlGn", (-12.0, 24.0)))):
            grid = np.full((len(st.torques), len(st.speeds)), np.nan)
            notes = np.full(grid.shape, "", dtype=object)   # "" no point; "-" no crossover or no feedback
            for p in st.grid:
                i = int(np.searchsorted(st.torques, p.point.torque))
                j = int(np.searchsorted(st.speeds, p.point.speed))
                r = p.loops[loop]
                value = r.phase_margin_deg if key == "phase_margin_deg" else (
                    20 * math.log10(r.gain_margin) if r.gain_margin > 0 else -math.inf)
                if r.no_feedback or not math.isfinite(value):
                    notes[i, j] = "-"
                elif r.unstable_open_loop:   # the margins do not decide stability there
                    notes[i, j] = f"({value:.0f})\nL unst."
                else:
                    grid[i, j] = np.clip(value, *lim)
                    notes[i, j] = f"{value:.0f}"
                if p.point.saturated:
                    notes[i, j] += "\nsat"
            kmh = st.speeds * 3.6
            ax.set_facecolor("white")
            inactive = np.ma.masked_where(~((notes != "") & np.isnan(grid)), np.ones_like(grid))
            ax.pcolormesh(_edges(kmh), _edges(st.torques), inactive, cmap="Greys", vmin=0.0, vmax=4.0,
                          shading="flat")
            im = ax.pcolormesh(_edges(kmh), _edges(st.torques), np.ma.masked_invalid(grid), cmap=cmap,
                               vmin=lim[0], vmax=lim[1], shading="flat")
            for i in range(grid.shape[0]):
                for j in range(grid.shape[1]):
                    if notes[i, j]:
                        ax.text(kmh[j], st.torques[i], notes[i, j], ha="center", va="center", fontsize=7)
            ax.set_xlabel("vehicle speed (km/h)")
            ax.set_ylabel("tractive torque demand (N m)")
            ax.set_title(f"{label}")
            fig.colorbar(im, ax=ax)
        fig.suptitle(f"{LOOP_TITLES[loop]}: strategy {st.strategy}, driver {st.driver}\n"
                     "grey: '-' no crossover or no feedback (loop open); 'L unst.' L has unstable poles (the other loop is\n"
                     "unstable there: the margin does not decide); sat: Dm at its stop; white: infeasible", fontsize=10)
        paths.append(writer.save(fig, f"loops_margin_map_{loop}.png"))
    return paths


def _edges(x):
    x = np.asarray(x, float)
    if len(x) == 1:
        return np.array([x[0] * 0.9, x[0] * 1.1])
    mid = 0.5 * (x[1:] + x[:-1])
    return np.concatenate([[x[0] - (mid[0] - x[0])], mid, [x[-1] + (x[-1] - mid[-1])]])


def plot_worst_bode(st: LoopStudy, writer) -> list:
    """Bode plot (`control.bode_plot`) of each loop's L at its worst point, margins marked."""
    import control
    plt = __import__("hhbus_common.figures", fromlist=["pyplot"]).pyplot()
    paths = []
    for loop in LOOPS:
        ranked = st.worst(loop)
        if not ranked or ranked[0].loops[loop].no_feedback:
            continue
        p = ranked[0]
        r = p.loops[loop]
        fig = plt.figure(figsize=(8, 6.5))
        omega = frequency_grid(DT, 800)
        L = control.ss(r.L.A, r.L.B, r.L.C, r.L.D, r.L.dt, name="L")
        control.bode_plot(control.frequency_response(L, omega), display_margins=True, Hz=True, dB=True,
                          title=f"{LOOP_TITLES[loop]}\n{st.strategy} / {st.driver}, worst point: T = "
                                f"{p.point.torque:.0f} N m, v = {p.point.speed * 3.6:.1f} km/h {p.label}")
        paths.append(writer.save(fig, f"loops_bode_{loop}.png"))
    return paths


# -- the nonlinear loop beside the linear one --------------------------------------------------------------
@dataclass
class HeldSpeedRun:
    """The nonlinear e-motor speed loop at a point (the strategy on the plant, the accelerator and
    the vehicle speed held, noise-free sensors), started with a Dm kick."""
    time: np.ndarray              # s
    emotor_speed: np.ndarray      # rad/s, the resolver's channel (lag only)
    motor_command: np.ndarray     # the strategy's Dm command
    period_s: float               # mean period of the last half's oscillation (nan: none)
    peak_to_peak: float           # rad/s, of the e-motor speed over the last half

    @property
    def relative_peak_to_peak(self) -> float:
        return self.peak_to_peak / float(np.mean(self.emotor_speed[len(self.emotor_speed) // 2:]))


def held_speed_run(analyser: LoopAnalyser, torque: float, speed: float, grade: float = 0.0, seconds: float = 4.0,
                   kick: float = 0.01) -> HeldSpeedRun | None:
    """The nonlinear counterpart of the e-motor loop's linear analysis at (torque, speed): the
    strategy in the loop on the plant's own step (`LinearisablePlant`: the lags, no noise or
    quantisation), the accelerator at the point's, the vehicle speed held, Dm kicked by `kick`.
    A limit cycle shows as a peak-to-peak that stays; its period is the mean zero-crossing period
    of the last half."""
    point = trim(analyser.plant, analyser.map, torque, speed, grade)
    if point is None:
        return None
    lp = analyser.plant
    sample = lp.sample(point.row)
    strategy = warm_strategy(analyser.strategy, sample, point)
    x, u = point.x.copy(), point.u.copy()
    strategy.motor_fraction = min(point.motor_fraction + kick, 1.0)
    n = int(round(seconds / lp.dt))
    w, cmd = np.empty(n), np.empty(n)
    col = lp.row_names.index("sensed_emotor_speed")
    for k in range(n):
        command = strategy.command(sample)
        u[2], u[3] = command.motor_displacement_fraction, command.pump_displacement_fraction
        before = x
        x, row = lp.step(x, u, grade)
        if not math.isfinite(row[col]):
            bad = [lp.state_names[j] for j in lp.continuous if not math.isfinite(x[j])]
            raise FloatingPointError(f"held_speed_run: step {k} at T = {torque:g} N m, v = {speed:g} m/s gave a "
                                     f"non-finite e-motor speed from commands {u.tolist()} (state before finite: "
                                     f"{bool(np.all(np.isfinite(before[lp.continuous])))}; non-finite after: {bad})")
        x[S_SPEED] = speed
        row = _row_with_speed(lp, row, speed)
        sample = lp.sample(row)
        w[k], cmd[k] = row[col], u[2]
    tail = w[n // 2:] - np.mean(w[n // 2:])
    crossings = np.flatnonzero(np.diff(np.signbit(tail)))
    period = 2.0 * lp.dt * float(np.mean(np.diff(crossings))) if len(crossings) >= 3 else math.nan
    return HeldSpeedRun(np.arange(1, n + 1) * lp.dt, w, cmd, period, float(np.ptp(w[n // 2:])))

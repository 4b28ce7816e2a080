"""The dynamic-programming bound (issue 14): the least battery energy any strategy can reach on the
quasi-static plant for a cycle, driven exactly as the cycle asks.

Demand: at every step k of the cycle (resampled to the DP step `dt`), the tractive torque of
eq. 5.9 and 5.11 at the cycle's speed, acceleration and grade (`hhbus_plant.vehicle`), as the thesis'
backward solution (section 5.3) has it. Cost of a step: the electric power at the battery terminals
times dt, from the plant's own physics:
- driving (T_T > 0): `hhbus_plant.hst.evaluate_hst` at (Dm, Dp), with the motor's inertia term
  (eq. 5.3) at the cycle's acceleration; a point beyond any limit is infeasible (infinite cost);
- not driving: the idle pump turned by the energised e-motor at the kinematic pump speed of
  (Dm, Dp) (`hhbus_plant.idle.pump_side`, tabulated over the pump speed), as the plant books it.
A step no displacement pair can carry (the demand beyond the envelope) costs nothing and is counted
(`uncarried_steps`): the bound stays a lower bound.

`drive_bound`: the state is (Dm, Dp) on an n x n grid; a decision moves each by at most the actuators'
rate limit x dt (`transmission.displacement_rate_limit`), so the cost-to-go recursion is
J_k(x) = c_k(x) dt + min_{|x' - x| <= r dt} J_{k+1}(x'): a box minimum, separable along the two axes
(`scipy.ndimage.minimum_filter1d`), the whole grid at once. The initial displacements are free.

`regeneration_bound`: with the accumulator (section 5.1.2), its gas volume the state (eq. 5.8), the
valve mode the decision at each step, as in the hydraulic-hybrid DP literature (Filipi, Kim et al.):
DRIVE at the best (Dm, Dp) of the step (the rate limit relaxed), REGENERATION while braking above
the minimum regeneration speed (the motor pumps into the accumulator: eq. 5.4/5.6 at the gas
pressure, Dm as the plant's brake blending sets it; the rest goes to the friction brakes), DISCHARGE
while driving (the accumulator drives the motor: eq. 5.5/5.7, Dm for the torque at the gas pressure,
if Dm <= 1 carries it); the pump side idles in every mode. Relaxations that keep it a bound: no
valve drop, no heat loss of the gas, the rate limit of DRIVE. Gas volume on a uniform grid, the
cost-to-go linearly interpolated between grid volumes. Starts at the precharge, the end state free
(the stored energy is not credited, as in `compare`).

Resolution: `converged` runs each bound on the grid and on the grid halved (2 n - 1 points) and
reports both and the relative change; the issue asks for < 0.5 %. The regeneration bound halves its
volume grid; its DRIVE option searches the drive bound's fine displacement grid on both, so never
using the accumulator is always among its paths and `dp_bound_regen` <= `dp_bound` exactly.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy.ndimage import minimum_filter1d

from hhbus_analysis.metrics import J_PER_KWH
from hhbus_plant import accumulator as ac
from hhbus_plant import hydraulic_units as hu
from hhbus_plant import idle
from hhbus_plant.hst import evaluate_hst
from hhbus_plant.params import BusParameters
from hhbus_plant.vehicle import motor_acceleration_from_vehicle, motor_speed_from_vehicle, tractive_torque, wheel_speed

BOUNDS = ("dp_bound", "dp_bound_regen")  # the rows of the bounds in compare and results
DEFAULT_DT = 0.1  # s: the rate limit (2.5 /s) then allows 0.25 per step
DEFAULT_GRID = 21  # displacement points per axis (`converged` adds 41)
DEFAULT_VOLUME_GRID = 101  # gas-volume points of the regeneration bound (`converged` adds 201)
IDLE_TABLE_POINTS = 400


@dataclass(frozen=True)
class BoundResult:
    variant: str  # dp_bound | dp_bound_regen
    cycle: str
    energy_electric_kwh: float
    dt: float
    grid: int  # displacement points per axis (drive) or gas-volume points (regeneration)
    steps: int
    uncarried_steps: int
    energy_coarse_kwh: float = math.nan  # the same bound on the grid twice as coarse (`converged`)
    convergence_pct: float = math.nan  # 100 (coarse - this) / this

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class CycleDemand:
    torque: np.ndarray  # N*m at the wheels, eq. 5.11
    speed: np.ndarray  # m/s
    motor_acceleration: np.ndarray  # rad/s^2
    dt: float
    name: str


def demand_for(params: BusParameters, cycle, dt: float | None = None) -> CycleDemand:
    """The cycle's tractive torque (eq. 5.9, 5.11) at the DP step dt (default DEFAULT_DT)."""
    dt = float(dt if dt is not None else DEFAULT_DT)
    if abs(cycle.dt - dt) > 1e-12:
        cycle = cycle.resample(dt)
    v = np.asarray(cycle.speed, dtype=float)
    a = np.asarray(cycle.acceleration, dtype=float)
    torque = np.asarray(tractive_torque(params.vehicle, v, a, np.asarray(cycle.grade, dtype=float)), dtype=float)
    torque = np.where((v > 0.0) | (a > 0.0), torque, 0.0)  # at rest and not launching: the brakes hold it
    return CycleDemand(torque=torque, speed=v, motor_acceleration=np.asarray(
        motor_acceleration_from_vehicle(params.vehicle, a), dtype=float), dt=dt, name=cycle.name)


def displacement_grid(params: BusParameters, n: int):
    return (np.linspace(params.motor.min_displacement_fraction, 1.0, n),
            np.linspace(params.pump.min_displacement_fraction, 1.0, n))


class _IdleTable:
    """Electric power of the idle pump side (`idle.pump_side`) over the pump speed, interpolated."""

    def __init__(self, params: BusParameters):
        top = params.pump.max_speed * 1.5
        self.speed = np.linspace(0.0, top, IDLE_TABLE_POINTS)
        self.power = np.array([idle.pump_side(params, w).electric for w in self.speed])

    def __call__(self, pump_speed):
        return np.interp(np.abs(pump_speed), self.speed, self.power)


def step_costs(params: BusParameters, demand: CycleDemand, k: int, xm: np.ndarray, xp: np.ndarray,
               idle_table: _IdleTable) -> np.ndarray:
    """Electric power (W) of step k at every (Dm, Dp) of the grid (n_m, n_p); inf where infeasible."""
    t, v = demand.torque[k], demand.speed[k]
    XM, XP = xm[:, None], xp[None, :]
    if t > 0.0:
        point = evaluate_hst(params, t, v, XM, XP, motor_acceleration=demand.motor_acceleration[k])
        power = np.where(point.feasible, np.asarray(point.electric_power, dtype=float), np.inf)
        return np.where(np.isfinite(power), power, np.inf)
    w_m = float(motor_speed_from_vehicle(params.vehicle, v))
    pump_speed = w_m * XM * params.motor.displacement / (XP * params.pump.displacement)
    return idle_table(pump_speed) + 0.0 * XP


CHUNK_STEPS = 256  # steps whose costs are evaluated at once (numpy over steps x Dm x Dp; ~30 MB at 41 x 41)


def chunk_costs(params: BusParameters, demand: CycleDemand, ks: np.ndarray, xm: np.ndarray, xp: np.ndarray,
                idle_table: _IdleTable) -> np.ndarray:
    """`step_costs` of the steps `ks` at once, (len(ks), n_m, n_p): the same numbers, element by element
    (evaluate_hst over the steps' axis too: 1.6x faster than step by step on sort1)."""
    t, v = demand.torque[ks], demand.speed[ks]
    XM, XP = xm[None, :, None], xp[None, None, :]
    w_m = np.asarray(motor_speed_from_vehicle(params.vehicle, v), dtype=float)[:, None, None]
    pump_speed = w_m * XM * params.motor.displacement / (XP * params.pump.displacement)
    out = idle_table(pump_speed) + 0.0 * XP
    driving = t > 0.0
    if driving.any():
        point = evaluate_hst(params, t[driving][:, None, None], v[driving][:, None, None], XM, XP,
                             motor_acceleration=demand.motor_acceleration[ks][driving][:, None, None])
        power = np.where(point.feasible, np.asarray(point.electric_power, dtype=float), np.inf)
        out[driving] = np.where(np.isfinite(power), power, np.inf)
    return out


def costs_backwards(params: BusParameters, demand: CycleDemand, xm: np.ndarray, xp: np.ndarray,
                    idle_table: _IdleTable):
    """(k, step_costs of k) for k = N-1 .. 0, evaluated CHUNK_STEPS at a time."""
    for end in range(len(demand.torque), 0, -CHUNK_STEPS):
        ks = np.arange(max(0, end - CHUNK_STEPS), end)
        block = chunk_costs(params, demand, ks, xm, xp, idle_table)
        for j in range(len(ks) - 1, -1, -1):
            yield int(ks[j]), block[j]


_BEST_DRIVES: dict = {}


def best_drives(params: BusParameters, demand: CycleDemand, xm: np.ndarray, xp: np.ndarray,
                idle_table: _IdleTable) -> tuple[np.ndarray, np.ndarray]:
    """Per step the least cost over the (Dm, Dp) grid and whether any pair carries it (`_best_drive`
    of every step), kept per process for the grid and the demand: `converged` runs the regeneration
    bound on two volume grids over the same displacement grid."""
    key = (id(params), demand.dt, demand.torque.tobytes(), xm.tobytes(), xp.tobytes())
    if key not in _BEST_DRIVES:
        n = len(demand.torque)
        best, carried = np.zeros(n), np.zeros(n, dtype=bool)
        for k, cost in costs_backwards(params, demand, xm, xp, idle_table):
            finite = np.isfinite(cost)
            if finite.any():
                best[k], carried[k] = float(cost[finite].min()), True
        _BEST_DRIVES.clear()  # one demand and grid at a time
        _BEST_DRIVES[key] = (params, best, carried)
    return _BEST_DRIVES[key][1], _BEST_DRIVES[key][2]


def drive_bound(params: BusParameters, cycle, dt: float | None = None, grid: int = DEFAULT_GRID) -> BoundResult:
    """Least electric energy in drive mode, displacements within their rate limits (module docstring)."""
    demand = demand_for(params, cycle, dt)
    xm, xp = displacement_grid(params, grid)
    idle_table = _IdleTable(params)
    reach = params.transmission.displacement_rate_limit * demand.dt
    hm = int(math.floor(reach / (xm[1] - xm[0]) + 1e-9))
    hp = int(math.floor(reach / (xp[1] - xp[0]) + 1e-9))
    cost_to_go = np.zeros((grid, grid))
    uncarried = 0
    for k, cost in costs_backwards(params, demand, xm, xp, idle_table):
        if not np.isfinite(cost).any():
            cost = np.zeros_like(cost)  # no pair carries the demand: counted, not charged
            uncarried += 1
        best_next = minimum_filter1d(minimum_filter1d(cost_to_go, 2 * hm + 1, axis=0, mode="nearest"),
                                     2 * hp + 1, axis=1, mode="nearest")
        cost_to_go = cost * demand.dt + best_next
    energy = float(np.min(cost_to_go))
    return BoundResult("dp_bound", demand.name, energy / J_PER_KWH, demand.dt, grid, len(demand.torque), uncarried)


def _best_drive(params, demand, k, xm, xp, idle_table) -> tuple[float, bool]:
    cost = step_costs(params, demand, k, xm, xp, idle_table)
    finite = np.isfinite(cost)
    return (float(cost[finite].min()), True) if finite.any() else (0.0, False)


def regeneration_bound(params: BusParameters, cycle, dt: float | None = None, volume_grid: int = DEFAULT_VOLUME_GRID,
                       displacement_points: int = 2 * DEFAULT_GRID - 1) -> BoundResult:
    """Least electric energy with the accumulator, its gas volume the DP state (module docstring).
    DRIVE's (Dm, Dp) are searched on `displacement_points` per axis, by default the drive bound's
    fine grid (`converged`): a coarser one could leave an all-DRIVE path above `dp_bound`."""
    demand = demand_for(params, cycle, dt)
    a, motor, vehicle = params.accumulator, params.motor, params.vehicle
    xm, xp = displacement_grid(params, displacement_points)
    idle_table = _IdleTable(params)
    v_full = float(ac.gas_volume_at(a, a.max_pressure))
    volumes = np.linspace(v_full, a.gas_volume, volume_grid)  # index -1: precharge (empty)
    pressure = np.asarray(ac.pressure_at(a, volumes), dtype=float)
    cost_to_go = np.zeros(volume_grid)
    uncarried = 0
    step = demand.dt
    drives, carries = best_drives(params, demand, xm, xp, idle_table)
    for k in range(len(demand.torque) - 1, -1, -1):
        t, v = float(demand.torque[k]), float(demand.speed[k])
        w_m = float(motor_speed_from_vehicle(vehicle, v))
        drive, carried = float(drives[k]), bool(carries[k])
        if t > 0.0 and not carried:
            uncarried += 1
        idle_power = float(idle_table(w_m * motor.min_displacement_fraction * motor.displacement / params.pump.displacement))
        options = [np.full(volume_grid, drive * step) + cost_to_go]  # DRIVE, the volume unchanged
        if t > 0.0 and v > 0.0:  # DISCHARGE: the motor at the gas pressure carries the torque
            hydraulic = t / (vehicle.differential_ratio * vehicle.differential_efficiency) \
                + motor.inertia * demand.motor_acceleration[k]
            x_m = (hydraulic + hu.torque_loss(motor, pressure, w_m)) / (motor.displacement * pressure)
            ok = (x_m <= 1.0) & (pressure > a.precharge_pressure * 1.02)
            x_m = np.clip(x_m, motor.min_displacement_fraction, 1.0)
            flow = hu.motor_flow(motor, pressure, x_m, w_m)
            new_volume = volumes + flow * step
            ok &= new_volume <= a.gas_volume
            go = np.interp(np.minimum(new_volume, a.gas_volume), volumes, cost_to_go)
            options.append(np.where(ok, idle_power * step + go, np.inf))
        elif t < 0.0 and v >= a.min_regeneration_speed:  # REGENERATION: the motor pumps into the gas
            wanted = -t * vehicle.differential_efficiency / vehicle.differential_ratio
            x_m = np.clip((wanted - hu.torque_loss(motor, pressure, w_m)) / (motor.displacement * pressure),
                          motor.min_displacement_fraction, 1.0)
            flow = np.maximum(hu.pump_flow(motor, pressure, x_m, w_m), 0.0)
            new_volume = np.maximum(volumes - flow * step, v_full)  # the relief spills the rest
            go = np.interp(new_volume, volumes, cost_to_go)
            options.append(idle_power * step + go)
        cost_to_go = np.min(options, axis=0)
    energy = float(cost_to_go[-1])  # from the precharge
    return BoundResult("dp_bound_regen", demand.name, energy / J_PER_KWH, demand.dt, volume_grid,
                       len(demand.torque), uncarried)


def converged(bound, params: BusParameters, cycle, dt: float | None = None, grid: int | None = None) -> BoundResult:
    """`bound` (drive_bound or regeneration_bound) on `grid` points and on the grid's spacing halved
    (2 grid - 1 points): the fine result, with the coarse one and the relative change (%)."""
    default = DEFAULT_GRID if bound is drive_bound else DEFAULT_VOLUME_GRID
    grid = int(grid or default)
    coarse = bound(params, cycle, dt, grid)
    fine = bound(params, cycle, dt, 2 * grid - 1)
    change = 100.0 * (coarse.energy_electric_kwh - fine.energy_electric_kwh) / fine.energy_electric_kwh \
        if fine.energy_electric_kwh > 0 else math.nan
    return BoundResult(fine.variant, fine.cycle, fine.energy_electric_kwh, fine.dt, fine.grid, fine.steps,
                       fine.uncarried_steps, energy_coarse_kwh=coarse.energy_electric_kwh, convergence_pct=change)


__all__ = ["BoundResult", "CycleDemand", "demand_for", "drive_bound", "regeneration_bound", "converged",
           "step_costs", "displacement_grid", "DEFAULT_DT", "DEFAULT_GRID", "DEFAULT_VOLUME_GRID"]

"""The dynamic-programming bound (issue 14): the least battery energy any strategy can reach on the
quasi-static plant for a cycle, driven exactly as the cycle asks.

Demand: at every step k of the cycle (resampled to the DP step `dt`), the tractive torque of
eq. 5.9 and 5.11 at the cycle's speed, acceleration and grade (`hhbus_plant.vehicle`), as the thesis'
backward solution (section 5.3) has it. Cost of a step: the electric power at the battery terminals
times dt, from the plant's own physics:
- driving (T_T > 0): the plant's HST point `hhbus_plant.hst_point.evaluate_point` at (Dm, Dp), with the motor's inertia term
  (eq. 5.3) at the cycle's acceleration; a point beyond any limit is infeasible (infinite cost);
- not driving: the idle pump turned by the energised e-motor at the kinematic pump speed of
  (Dm, Dp) (`hhbus_plant.idle.pump_side`, tabulated over the pump speed), as the plant books it.
A step no displacement pair can carry (the demand beyond the envelope) costs nothing and is counted
(`uncarried_steps`): the bound stays a lower bound.

`drive_bound`: the state is (Dm, Dp) on an n x n grid; a decision moves each by at most the actuators'
rate limit x dt (`transmission.displacement_rate_limit`), so the cost-to-go recursion is
J_k(x) = c_k(x) dt + min_{|x' - x| <= r dt} J_{k+1}(x'): a box minimum, separable along the two axes
(`drive_bound_kernel`, compiled: the grid's costs and the box minimum in one pass per step). The initial
displacements are free.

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
import sys
from dataclasses import asdict, dataclass

import numpy as np
from numba import njit

from hhbus_common.kernels import _max, _min, call_tree, recompile_call_tree, sources_key
from hhbus_analysis.metrics import J_PER_KWH
from hhbus_plant import accumulator as ac
from hhbus_plant import hst_point as qs
from hhbus_plant import idle, plant_kernels
from hhbus_plant.components.wilson import leakage_flow, torque_loss
from hhbus_plant.hst import point_constants
from hhbus_plant.hst_point import evaluate_point
from hhbus_plant.params import BusParameters
from hhbus_plant.vehicle import motor_acceleration_from_vehicle, tractive_torque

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


# SOURCE_KEY (set below the kernels) hashes the files of every njit function they call
# (hhbus_common.kernels.call_tree, read from the code) and of the modules whose constants they compile
_CONSTANT_MODULES = ("hhbus_plant.plant_kernels",)
_LIMITS = (qs.E_LIMIT_PRESSURE_RELIEF, qs.E_LIMIT_MOTOR_SPEED, qs.E_LIMIT_PUMP_SPEED, qs.E_LIMIT_EMOTOR_TORQUE,
           qs.E_LIMIT_EMOTOR_POWER, qs.E_LIMIT_EMOTOR_SPEED, qs.E_LIMIT_MOTOR_TORQUE)   # hst.LIMIT_NAMES
(L_RELIEF, L_MOTOR_SPEED, L_PUMP_SPEED, L_EM_TORQUE, L_EM_POWER, L_EM_SPEED, L_MOTOR_TORQUE) = _LIMITS


@njit(cache=True)
def source_key():
    """SOURCE_KEY as compiled."""
    return SOURCE_KEY


@njit(cache=True)
def grid_costs(c, torque, speed, motor_acc, xm, xp, idle_speed, idle_power, ev, cost):
    """Electric power (W) of one step at every (Dm, Dp) of the grid into `cost` (n_m, n_p), inf where a
    limit binds (hst.HstOperatingPoint.feasible); returns whether any pair carries the step. Driving:
    the HST point (`hst_point.evaluate_point`, the plant's own) with the motor's inertia term; not
    driving: the idle pump side at the kinematic pump speed of (Dm, Dp) (`_IdleTable`)."""
    carried = False
    if torque > 0.0:
        for i in range(xm.size):
            for j in range(xp.size):
                evaluate_point(c, ev, torque, speed, xm[i], xp[j], motor_acc, 0.0)
                if ev[L_RELIEF] + ev[L_MOTOR_SPEED] + ev[L_MOTOR_TORQUE] != 0.0:
                    cost[i, :] = math.inf   # a motor-side limit (pressure, speed, torque: Dm's alone) binds
                    break
                power = ev[qs.E_ELECTRIC_POWER]
                if ev[L_PUMP_SPEED] + ev[L_EM_TORQUE] + ev[L_EM_POWER] + ev[L_EM_SPEED] == 0.0 \
                        and math.isfinite(power):
                    cost[i, j] = power
                    carried = True
                else:
                    cost[i, j] = math.inf
        return carried
    w_m = speed / c[qs.F_WHEEL_RADIUS] * c[qs.C_N_DIF]
    for i in range(xm.size):
        for j in range(xp.size):
            pump_speed = w_m * xm[i] * c[qs.C_D_M] / (xp[j] * c[qs.C_D_P])
            cost[i, j] = np.interp(abs(pump_speed), idle_speed, idle_power)
            carried = carried or math.isfinite(cost[i, j])
    return carried


@njit(cache=True)
def drive_bound_kernel(c, torque, speed, motor_acc, xm, xp, reach_m, reach_p, idle_speed, idle_power, dt,
                       best_step, carried_step):
    """The drive bound's backward recursion J_k = c_k dt + min over the rate-limit box of J_{k+1}
    (module docstring): returns (min J_0, the steps no pair carries, charged nothing). Per step, the
    least cost over the grid into `best_step` and whether a pair carries it into `carried_step`
    (`best_drive_kernel`'s, for the regeneration bound on the same grid)."""
    nm, npp = xm.size, xp.size
    cost_to_go = np.zeros((nm, npp))
    along_m = np.empty((nm, npp))
    cost = np.empty((nm, npp))
    ev = np.zeros(plant_kernels.X_WORK + qs.N_EVAL)
    uncarried = 0
    for k in range(torque.size - 1, -1, -1):
        carried_step[k] = grid_costs(c, torque[k], speed[k], motor_acc[k], xm, xp, idle_speed, idle_power, ev, cost)
        if carried_step[k]:
            best_step[k] = cost.min()
        else:
            cost[:, :] = 0.0   # no pair carries the demand: counted, not charged
            best_step[k] = 0.0
            uncarried += 1
        for i in range(nm):    # the box minimum, Dm axis then Dp axis (scipy's minimum_filter1d, "nearest")
            lo, hi = max(0, i - reach_m), min(nm, i + reach_m + 1)
            for j in range(npp):
                best = cost_to_go[lo, j]
                for r in range(lo + 1, hi):
                    best = _min(best, cost_to_go[r, j])
                along_m[i, j] = best
        for i in range(nm):
            for j in range(npp):
                lo, hi = max(0, j - reach_p), min(npp, j + reach_p + 1)
                best = along_m[i, lo]
                for r in range(lo + 1, hi):
                    best = _min(best, along_m[i, r])
                cost_to_go[i, j] = cost[i, j] * dt + best
    return cost_to_go.min(), uncarried


@njit(cache=True)
def best_drive_kernel(c, torque, speed, motor_acc, xm, xp, idle_speed, idle_power, best, carried):
    """Per step the least cost over the (Dm, Dp) grid into `best` and whether any pair carries it into
    `carried` (the rate limit relaxed: the regeneration bound's DRIVE option)."""
    cost = np.empty((xm.size, xp.size))
    ev = np.zeros(plant_kernels.X_WORK + qs.N_EVAL)
    for k in range(torque.size):
        carried[k] = grid_costs(c, torque[k], speed[k], motor_acc[k], xm, xp, idle_speed, idle_power, ev, cost)
        best[k] = cost.min() if carried[k] else 0.0


_FRESH = []


def _kernel_inputs(params: BusParameters, demand: CycleDemand, idle_table: _IdleTable):
    """The compiled kernels' leading inputs; recompiles them once per process when their machine code
    embeds other sources than the files they call into hold now (numba's cache follows a function's
    own file only)."""
    if not _FRESH:
        if source_key() != SOURCE_KEY:   # every cache of the kernels' call trees flushed, then recompiled
            recompile_call_tree(source_key, *_KERNELS)
        _FRESH.append(True)
    return (point_constants(params), np.ascontiguousarray(demand.torque, dtype=float),
            np.ascontiguousarray(demand.speed, dtype=float),
            np.ascontiguousarray(demand.motor_acceleration, dtype=float))


def step_costs(params: BusParameters, demand: CycleDemand, k: int, xm: np.ndarray, xp: np.ndarray,
               idle_table: _IdleTable) -> np.ndarray:
    """Electric power (W) of step k at every (Dm, Dp) of the grid (n_m, n_p); inf where infeasible."""
    c, torque, speed, motor_acc = _kernel_inputs(params, demand, idle_table)
    cost = np.empty((len(xm), len(xp)))
    grid_costs(c, torque[k], speed[k], motor_acc[k], np.asarray(xm, dtype=float), np.asarray(xp, dtype=float),
               idle_table.speed, idle_table.power, np.zeros(plant_kernels.X_WORK + qs.N_EVAL), cost)
    return cost


_BEST_DRIVES: dict = {}


def best_drives(params: BusParameters, demand: CycleDemand, xm: np.ndarray, xp: np.ndarray,
                idle_table: _IdleTable) -> tuple[np.ndarray, np.ndarray]:
    """Per step the least cost over the (Dm, Dp) grid and whether any pair carries it
    (`best_drive_kernel`), kept per process for the grid and the demand: `converged` runs the
    regeneration bound on two volume grids over the same displacement grid."""
    key = _best_drives_key(params, demand, xm, xp)
    if key not in _BEST_DRIVES:
        n = len(demand.torque)
        best, carried = np.zeros(n), np.zeros(n, dtype=np.bool_)
        best_drive_kernel(*_kernel_inputs(params, demand, idle_table), xm, xp, idle_table.speed, idle_table.power,
                          best, carried)
        _keep_best_drives(params, demand, xm, xp, best, carried)
    return _BEST_DRIVES[key][1], _BEST_DRIVES[key][2]


def _best_drives_key(params, demand, xm, xp):
    return (id(params), demand.dt, demand.torque.tobytes(), xm.tobytes(), xp.tobytes())


def _keep_best_drives(params, demand, xm, xp, best, carried) -> None:
    """One demand and grid at a time: the drive bound on the fine grid leaves its per-step minima to the
    regeneration bound (`bounds`), which then evaluates no grid of its own."""
    _BEST_DRIVES.clear()
    _BEST_DRIVES[_best_drives_key(params, demand, xm, xp)] = (params, best, carried)


def drive_bound(params: BusParameters, cycle, dt: float | None = None, grid: int = DEFAULT_GRID,
                kernel=None) -> BoundResult:
    """Least electric energy in drive mode, displacements within their rate limits (module docstring).
    `kernel`: drive_bound_kernel by default; `hhbus_common.kernels.uncompiled(drive_bound_kernel)`
    runs the same source as Python (the oracle)."""
    demand = demand_for(params, cycle, dt)
    xm, xp = displacement_grid(params, grid)
    idle_table = _IdleTable(params)
    reach = params.transmission.displacement_rate_limit * demand.dt
    hm = int(math.floor(reach / (xm[1] - xm[0]) + 1e-9))
    hp = int(math.floor(reach / (xp[1] - xp[0]) + 1e-9))
    n = len(demand.torque)
    best, carried = np.zeros(n), np.zeros(n, dtype=np.bool_)
    energy, uncarried = (kernel or drive_bound_kernel)(*_kernel_inputs(params, demand, idle_table), xm, xp, hm, hp,
                                                       idle_table.speed, idle_table.power, demand.dt, best, carried)
    _keep_best_drives(params, demand, xm, xp, best, carried)
    return BoundResult("dp_bound", demand.name, float(energy) / J_PER_KWH, demand.dt, grid, len(demand.torque),
                       int(uncarried))


def regeneration_bound(params: BusParameters, cycle, dt: float | None = None, volume_grid: int = DEFAULT_VOLUME_GRID,
                       displacement_points: int = 2 * DEFAULT_GRID - 1, kernel=None) -> BoundResult:
    """Least electric energy with the accumulator, its gas volume the DP state (module docstring).
    DRIVE's (Dm, Dp) are searched on `displacement_points` per axis, by default the drive bound's
    fine grid (`converged`): a coarser one could leave an all-DRIVE path above `dp_bound`. `kernel`:
    regeneration_bound_kernel by default (`uncompiled(...)` for the oracle)."""
    demand = demand_for(params, cycle, dt)
    a = params.accumulator
    xm, xp = displacement_grid(params, displacement_points)
    idle_table = _IdleTable(params)
    v_full = float(ac.gas_volume_at(a, a.max_pressure))
    volumes = np.linspace(v_full, a.gas_volume, volume_grid)  # index -1: precharge (empty)
    pressure = np.asarray(ac.pressure_at(a, volumes), dtype=float)
    drives, carries = best_drives(params, demand, xm, xp, idle_table)
    c, torque, speed, motor_acc = _kernel_inputs(params, demand, idle_table)
    energy, uncarried = (kernel or regeneration_bound_kernel)(c, torque, speed, motor_acc, drives, carries, volumes,
                                                              pressure, idle_table.speed, idle_table.power, demand.dt)
    return BoundResult("dp_bound_regen", demand.name, float(energy) / J_PER_KWH, demand.dt, volume_grid,
                       len(demand.torque), int(uncarried))


@njit(cache=True)
def regeneration_bound_kernel(c, torque, speed, motor_acc, drives, carries, volumes, pressure, idle_speed,
                              idle_power, dt):
    """The regeneration bound's backward recursion over the gas volume (module docstring): per step the
    least of DRIVE (`drives`, the volume unchanged), DISCHARGE (eq. 5.5/5.7 at the gas pressure) and
    REGENERATION (eq. 5.4/5.6; the relief spills above the full volume), the cost-to-go linearly
    interpolated between the grid's volumes; returns (J_0 from the precharge, the uncarried steps)."""
    n_v = volumes.size
    d_m, g_m, cw_m, cp_m, tc_m = c[qs.C_D_M], c[qs.C_G_M], c[qs.C_CW_M], c[qs.C_CP_M], c[qs.C_TC_M]
    x_min, gas_volume, v_full = c[qs.F_X_MIN_M], c[qs.F_GAS_VOLUME_FULL], volumes[0]
    n_dif, eta_dif = c[qs.C_N_DIF], c[qs.C_ETA_DIF]
    cost_to_go = np.zeros(n_v)
    options = np.empty(n_v)
    uncarried = 0
    for k in range(torque.size - 1, -1, -1):
        t, v = torque[k], speed[k]
        w_m = v / c[qs.F_WHEEL_RADIUS] * n_dif
        if t > 0.0 and not carries[k]:
            uncarried += 1
        idle = np.interp(abs(w_m * x_min * d_m / c[qs.C_D_P]), idle_speed, idle_power)
        for i in range(n_v):
            options[i] = drives[k] * dt + cost_to_go[i]   # DRIVE, the volume unchanged
        if t > 0.0 and v > 0.0:   # DISCHARGE: the motor at the gas pressure carries the torque
            hydraulic = t / (n_dif * eta_dif) + c[qs.C_MOTOR_INERTIA] * motor_acc[k]
            for i in range(n_v):
                p = pressure[i]
                x_m = (hydraulic + torque_loss(cw_m, cp_m, tc_m, p, w_m)) / (d_m * p)
                ok = x_m <= 1.0 and p > c[qs.F_PRECHARGE_PRESSURE] * 1.02
                x_m = _min(_max(x_m, x_min), 1.0)
                new_volume = volumes[i] + (w_m * x_m * d_m + leakage_flow(g_m, p)) * dt
                if ok and new_volume <= gas_volume:
                    options[i] = _min(options[i], idle * dt + np.interp(new_volume, volumes, cost_to_go))
        elif t < 0.0 and v >= c[qs.C_MIN_REGENERATION_SPEED]:   # REGENERATION: the motor pumps into the gas
            wanted = -t * eta_dif / n_dif
            for i in range(n_v):
                p = pressure[i]
                x_m = _min(_max((wanted - torque_loss(cw_m, cp_m, tc_m, p, w_m)) / (d_m * p), x_min), 1.0)
                flow = _max(w_m * x_m * d_m - leakage_flow(g_m, p), 0.0)
                new_volume = _max(volumes[i] - flow * dt, v_full)   # the relief spills the rest
                options[i] = _min(options[i], idle * dt + np.interp(new_volume, volumes, cost_to_go))
        cost_to_go[:] = options
    return cost_to_go[-1], uncarried



#: the kernels whose machine code SOURCE_KEY vouches for, and the modules it comes from: every njit
#: function they call (hhbus_common.kernels.call_tree) and _CONSTANT_MODULES
_KERNELS = (grid_costs, drive_bound_kernel, best_drive_kernel, regeneration_bound_kernel)
SOURCE_MODULES = tuple(sorted({getattr(d, "py_func", d).__module__ for kernel in _KERNELS for d in call_tree(kernel)}
                              | {__name__} | set(_CONSTANT_MODULES)))
SOURCE_KEY = sources_key(*(sys.modules[name] for name in SOURCE_MODULES))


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


def bounds(params: BusParameters, cycle, dt: float | None = None) -> tuple[BoundResult, BoundResult]:
    """Both bounds with their convergence check (`converged`): the drive bound first, so that the
    regeneration bound's DRIVE option reads the drive bound's fine-grid minima instead of evaluating
    the grid again (half the cost of the pair)."""
    return converged(drive_bound, params, cycle, dt), converged(regeneration_bound, params, cycle, dt)


__all__ = ["BoundResult", "bounds", "CycleDemand", "demand_for", "drive_bound", "regeneration_bound", "converged",
           "step_costs", "displacement_grid", "DEFAULT_DT", "DEFAULT_GRID", "DEFAULT_VOLUME_GRID"]

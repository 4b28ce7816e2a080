"""Issue 14: the dynamic-programming bound (hhbus_analysis.dp_bound): brute force on a tiny cycle,
the grid-halving convergence, and the bound at or below every variant on every built-in cycle."""
import itertools
import math

import numpy as np
import pytest

from hhbus_analysis import dp_bound as dp
from hhbus_analysis.compare import add_bound_shares, add_savings, bound_results, run_variant
from hhbus_driver.cycles import DrivingCycle, list_cycles, load_cycle, write_cycle_csv
from hhbus_plant.params import load_parameters


@pytest.fixture(scope="module")
def params():
    from hhbus_analysis.compare import with_plant_model
    return with_plant_model(load_parameters(), "quasi_static")


def test_drive_bound_equals_brute_force_on_a_tiny_cycle(params):
    """4 steps, a 4 x 4 displacement grid, one grid cell per step of rate limit: every admissible
    sequence of (Dm, Dp) enumerated (16^4) and the cheapest equals the DP's value."""
    dt = 0.15  # 2.5 /s x 0.15 s = 0.375 >= one cell of 0.3: moves of at most one cell per axis
    speed = np.array([5.0, 5.1, 5.2, 5.25])  # 0.3-0.7 m/s^2
    cycle = DrivingCycle.from_speed("tiny", "test", speed, dt)
    n = 4
    result = dp.drive_bound(params, cycle, dt=dt, grid=n)
    demand = dp.demand_for(params, cycle, dt)
    xm, xp = dp.displacement_grid(params, n)
    table = dp._IdleTable(params)
    costs = [dp.step_costs(params, demand, k, xm, xp, table) for k in range(len(speed))]
    assert all(np.isfinite(c).any() for c in costs)
    best = math.inf
    states = list(itertools.product(range(n), range(n)))
    for path in itertools.product(states, repeat=len(speed)):
        if any(abs(a[0] - b[0]) > 1 or abs(a[1] - b[1]) > 1 for a, b in zip(path, path[1:])):
            continue
        best = min(best, sum(costs[k][path[k]] for k in range(len(speed))) * dt)
    assert result.uncarried_steps == 0
    assert result.energy_electric_kwh * 3.6e6 == pytest.approx(best, rel=1e-12)
    # the rate limit binds: without it the bound is the sum of the per-step minima, lower or equal
    assert best >= sum(c.min() for c in costs) * dt - 1e-9


def test_grid_halving_moves_the_bounds_less_than_half_a_percent(params):
    cycle = load_cycle("sort1")
    drive = dp.converged(dp.drive_bound, params, cycle)
    regen = dp.converged(dp.regeneration_bound, params, cycle)
    for b in (drive, regen):
        assert abs(b.convergence_pct) < 0.5, b
        assert b.energy_electric_kwh > 0.0 and b.uncarried_steps == 0
    assert drive.grid == 2 * dp.DEFAULT_GRID - 1 and regen.grid == 2 * dp.DEFAULT_VOLUME_GRID - 1
    assert regen.energy_electric_kwh < drive.energy_electric_kwh  # the accumulator can only help


def _head(name, seconds, tmp_path):
    """The first `seconds` of a built-in cycle, ending at rest (speed ramped down at 1 m/s^2)."""
    cycle = load_cycle(name)
    k = int(round(seconds / cycle.dt))
    speed = np.array(cycle.speed[:k + 1])
    tail = np.arange(speed[-1], 0.0, -1.0 * cycle.dt)[1:]
    speed = np.concatenate([speed, tail, [0.0]])
    grade = np.concatenate([cycle.grade[:k + 1], np.full(len(speed) - k - 1, cycle.grade[k])])
    path = tmp_path / f"{name}_head.csv"
    write_cycle_csv(DrivingCycle.from_speed(f"{name}_head", f"first {seconds:g} s of {name}", speed, cycle.dt,
                                            grade=grade), path)
    return path


@pytest.mark.parametrize("name", list_cycles())
def test_bound_is_at_or_below_every_variant(tmp_path, name):
    """On the first 100 s of every built-in cycle (to keep the test short; the full cycles are in
    docs/results.md) at 20 Hz: dp_bound <= every drive variant, dp_bound_regen <= fuzzy+regen."""
    path = str(_head(name, 100.0, tmp_path))
    results = [run_variant(v, path, dt=0.05) for v in ("fixed", "ideal", "fuzzy", "fuzzy_thesis", "fuzzy+regen")]
    results += bound_results(path)
    add_savings(results)
    add_bound_shares(results)
    by = {r.variant: r.summary for r in results}
    for v in ("fixed", "ideal", "fuzzy", "fuzzy_thesis"):
        assert by["dp_bound"]["energy_electric_kwh"] <= by[v]["energy_electric_kwh"], (name, v)
    assert by["dp_bound_regen"]["energy_electric_kwh"] <= by["fuzzy+regen"]["energy_electric_kwh"], name
    # never using the accumulator is one of the regeneration bound's paths, on the same displacement grid
    assert by["dp_bound_regen"]["energy_electric_kwh"] <= by["dp_bound"]["energy_electric_kwh"]
    assert by["fixed"]["saving_pct_of_bound"] == 0.0
    assert by["dp_bound"]["saving_pct_of_bound"] == pytest.approx(100.0)


def test_regeneration_bound_never_above_the_drive_bound_without_regeneration(params, tmp_path):
    """The first 60 s of bogota_urban give the accumulator nothing to gain: the regeneration bound
    must then equal the drive bound, not exceed it (it did by 1.3e-6 kWh while its DRIVE option
    searched a coarser displacement grid than dp_bound's)."""
    cycle = load_cycle(str(_head("bogota_urban", 60.0, tmp_path)))
    drive = dp.converged(dp.drive_bound, params, cycle)
    regen = dp.converged(dp.regeneration_bound, params, cycle)
    assert regen.energy_electric_kwh <= drive.energy_electric_kwh
    assert regen.energy_electric_kwh == pytest.approx(drive.energy_electric_kwh, rel=1e-3)


def test_step_costs_equal_the_hst_evaluation_over_the_grid(params):
    """The compiled grid costs (with their motor-side early exit) equal `hst.evaluate_hst` over the whole
    grid, the feasibility flags applied, at every step of the first 60 s of sort1; the idle steps equal
    the idle table at the kinematic pump speed."""
    from hhbus_plant.hst import evaluate_hst
    cycle = load_cycle("sort1")
    demand = dp.demand_for(params, cycle)
    xm, xp = dp.displacement_grid(params, 9)
    table = dp._IdleTable(params)
    driving = 0
    for k in range(0, 600, 3):
        cost = dp.step_costs(params, demand, k, xm, xp, table)
        t, v = demand.torque[k], demand.speed[k]
        if t > 0.0:
            driving += 1
            point = evaluate_hst(params, t, v, xm[:, None], xp[None, :], motor_acceleration=demand.motor_acceleration[k])
            expected = np.where(point.feasible, point.electric_power, np.inf)
        else:
            w_m = v / params.vehicle.wheel_radius * params.vehicle.differential_ratio
            expected = table(w_m * xm[:, None] * params.motor.displacement / (xp[None, :] * params.pump.displacement))
        np.testing.assert_array_equal(cost, expected, err_msg=f"step {k}")
    assert driving > 50


def test_compiled_bounds_equal_their_uncompiled_source(params, tmp_path):
    """The compiled DP kernels against the same source run as Python (hhbus_common.kernels.uncompiled),
    bit for bit, on the first 20 s of bogota_urban (its launches and a braking) on a 5 x 5 grid."""
    from hhbus_common.kernels import uncompiled
    cycle = load_cycle(str(_head("bogota_urban", 20.0, tmp_path)))
    compiled = dp.drive_bound(params, cycle, grid=5)
    oracle = dp.drive_bound(params, cycle, grid=5, kernel=uncompiled(dp.drive_bound_kernel))
    assert compiled == oracle and compiled.energy_electric_kwh > 0.0
    regen = dp.regeneration_bound(params, cycle, volume_grid=21, displacement_points=5)
    regen_oracle = dp.regeneration_bound(params, cycle, volume_grid=21, displacement_points=5,
                                         kernel=uncompiled(dp.regeneration_bound_kernel))
    assert regen == regen_oracle and regen.energy_electric_kwh <= compiled.energy_electric_kwh

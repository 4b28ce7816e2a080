"""The quasi-static plant's energy balance closes to first order in its step (docs/comparison.md:
the QS plant's residual). It books each step's powers at the step's start (explicit Euler) while the
kinetic energy is exact, so every speed change dv leaves about m_eq dv^2 / 2 unbooked: a residual
proportional to dt that halves with it, and the electric energy converges as the step shrinks."""
from dataclasses import replace

import pytest

from hhbus_analysis.compiled_loop import run_compiled
from hhbus_analysis.variants import variant
from hhbus_driver.cycles import load_cycle
from hhbus_driver.cycles.cycle import DrivingCycle
from hhbus_plant.params import load_parameters


@pytest.fixture(scope="module")
def balances():
    params = load_parameters()
    quasi_static = replace(params, plant=replace(params.plant, model="quasi_static"))
    full = load_cycle("sort1")
    n = int(round(12.0 / full.dt)) + 1   # a launch from rest to about 5 m/s
    cycle = DrivingCycle.from_speed("sort1_12s", "first 12 s of sort1", full.speed[:n], full.dt)
    return {dt: run_compiled(cycle, quasi_static, dt, variant=variant("fixed")).plant.energy_balance()
            for dt in (0.02, 0.01, 0.005)}


def test_the_residual_is_first_order_in_the_step(balances):
    r = {dt: b["residual"] for dt, b in balances.items()}
    assert r[0.01] < 0.0   # the battery is charged less than the kinetic energy gained (start-of-step powers)
    assert r[0.02] / r[0.01] == pytest.approx(2.0, rel=0.05)
    assert r[0.01] / r[0.005] == pytest.approx(2.0, rel=0.05)
    assert abs(r[0.01]) < 1e-3 * balances[0.01]["electric"]


def test_the_electric_energy_converges_with_the_step(balances):
    e = {dt: b["electric"] for dt, b in balances.items()}
    first, second = e[0.01] - e[0.02], e[0.005] - e[0.01]
    assert first > 0.0 and second > 0.0
    # first order (Richardson's ratio 2; 2.4 measured: the driver's closed loop changes with the step too)
    assert 1.5 < first / second < 3.0
    assert second < 1e-3 * e[0.005]

"""The energy balance closes on every built-in cycle for every variant (issue 13).

Sources (the battery's cells, the accumulator's release) less sinks (road load, friction brakes,
kinetic energy and every loss term of `Plant.energy_balance`, each from its own model: charge
pump, idle/coast losses, axle spin, valve A, accumulator heat, battery) within 0.5 % of the wheel
energy. In-process, the first BALANCE_SECONDS of each cycle, for both plant models and every HST
variant, the accumulator's (fuzzy+regen) included: each model has the valve modes (the electric bus
has one model). The runs are the compiled loop's (`run_compiled`, what the studies run): its plant is
the objects' plant, stepped by the kernel the objects' step calls, left as after the same steps, and
tests/test_compiled_loop.py shows its every state and energy balance equal to run_closed_loop's bit
for bit for each variant; the balance is the plant's books, not the loop's (issue 26: the suite's
time, 176 s -> 30 s of the suite's total at a load of 6-9).
"""
import pytest

from hhbus_analysis.compare import with_plant_model
from hhbus_analysis.compiled_loop import run_compiled
from hhbus_analysis.variants import variant as find_variant
from hhbus_driver.cycles import DrivingCycle, list_cycles, load_cycle
from hhbus_plant.electric_drive import ElectricDrivePlant
from hhbus_plant.dynamic_plant import DynamicPlant
from hhbus_plant.params import PLANT_MODELS
from hhbus_plant.plant import Plant

BALANCE_SECONDS = 60.0  # every cycle's first launch, cruise and stop; whole cycles: test_dynamic_plant, test_regeneration
DT = 0.01
VARIANTS = ("fixed", "ideal", "fuzzy", "pi", "fuzzy+regen", "electric")


def _short(name):
    cycle = load_cycle(name, dt=DT)
    seconds = 120.0 if name == "bogota_urban" else BALANCE_SECONDS  # its first coast comes after 60 s
    n = min(len(cycle), int(round(seconds / DT)))
    return DrivingCycle(name=name, source=cycle.source, time=cycle.time[:n], speed=cycle.speed[:n],
                        acceleration=cycle.acceleration[:n], grade=cycle.grade[:n], dt=DT)


@pytest.mark.parametrize("model", PLANT_MODELS)
@pytest.mark.parametrize("cycle_name", list_cycles())
def test_balance_closes_within_half_a_percent_of_wheel_energy(params, cycle_name, model):
    cycle = _short(cycle_name)
    params = with_plant_model(params, model)
    for variant in VARIANTS:
        regeneration = variant.endswith("+regen")
        if variant == "electric" and model != "quasi_static":
            continue  # one model of the electric bus
        result = run_compiled(cycle, params, DT, variant=variant).closed_loop()
        v = find_variant(variant)  # the strategy and regeneration the objects' runs of this test had
        assert v.regeneration == regeneration
        assert v.strategy == ("fixed" if variant == "electric" else variant.partition("+")[0])
        plant = ElectricDrivePlant if variant == "electric" else DynamicPlant if model == "dynamic" else Plant
        assert type(result.plant) is plant, (variant, model, type(result.plant))  # the plant model asked for
        e = result.plant.energy_balance()
        assert e["wheel"] > 0.0
        assert abs(e["residual"]) <= 0.005 * e["wheel"], (variant, 100 * e["residual"] / e["wheel"])
        # each issue-13 term is booked, physical, and the battery's own books agree
        for term in ("charge_pump", "differential_spin", "battery_loss", "accumulator_heat", "valve_loss", "idle_coast"):
            assert e[term] >= 0.0, (variant, term)
        assert e["differential_spin"] > 0.0 and e["battery_loss"] > 0.0 and e["idle_coast"] > 0.0, variant
        assert e["battery_internal"] == pytest.approx(e["electric"] + e["battery_loss"], rel=1e-9, abs=1e-3)
        if variant != "electric":
            assert e["charge_pump"] > 0.0, variant
        if regeneration:  # every window holds a regenerative stop: the accumulator's terms are booked
            assert e["accumulator_in"] > 0.0 and e["valve_loss"] > 0.0, variant
        final = result.states[-1]
        assert final.energy_idle_coast_loss == pytest.approx(e["idle_coast"])
        assert 0.0 <= final.battery_state_of_charge <= 1.0

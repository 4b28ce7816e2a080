"""Issue 17: `./hhbus run --transmission power_split` through the node graph in lockstep records
exactly the plant states of the in-process loop (every PlantState field, regenerating)."""
from __future__ import annotations

from graph_support import assert_states_equal, hhbus_run, recorded_states, requires_ros

pytestmark = requires_ros

CYCLE, DURATION, RATE = "square", 8.0, 100.0


def test_power_split_graph_equals_inprocess_loop(tmp_path):
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_driver.cycle_node import truncate_cycle
    from hhbus_driver.cycles import load_cycle
    from hhbus_hst_ctrl.strategies import make_strategy
    from hhbus_plant.params import load_parameters
    from hhbus_plant.transmissions import make_transmission_plant

    out = tmp_path / "run"
    proc = hhbus_run(out, "--cycle", CYCLE, "--duration", str(DURATION), "--transmission", "power_split",
                     "--regeneration", "--rate", str(RATE))
    assert proc.returncode == 0, proc.stderr + proc.stdout
    params, dt = load_parameters(), 1.0 / RATE
    result = run_closed_loop(truncate_cycle(load_cycle(CYCLE, dt=dt), DURATION), "power_split", params, dt=dt,
                             strategy=make_strategy("power_split", params, dt, regeneration=True),
                             plant=make_transmission_plant(params, dt, "power_split"))
    assert_states_equal(recorded_states(out), result.states)
    assert max(s.tractive_torque for s in result.states) > 0.0  # it did drive

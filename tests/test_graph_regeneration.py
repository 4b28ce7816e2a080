"""The three valve modes run in the node graph, are recorded, and equal the in-process loop (issue 9),
on the dynamic plant (the default; issue 13, brief H1)."""
from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest

from graph_support import hhbus_run, requires_ros

pytestmark = requires_ros

# launch, regenerative stop (from 17.4 s), assisted launch (from 45.3 s). square's launch at 55 s is no longer
# assisted: its 70 % pedal outgrows the 0.25-full accumulator while the motor pre-strokes (docs/controller.md)
CYCLE, DURATION, RATE = "sort1", 50.0, 100.0


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("regen") / "run"
    proc = hhbus_run(out, "--cycle", CYCLE, "--duration", str(DURATION), "--strategy", "fuzzy",
                     "--regeneration", "--rate", str(RATE), "--plant-model", "dynamic")
    assert proc.returncode == 0, proc.stderr + proc.stdout
    return out


def test_all_valve_modes_recorded_and_equal_to_inprocess(run_dir):
    from hhbus_bringup.bag import read_messages
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_driver.cycle_node import truncate_cycle
    from hhbus_driver.cycles import load_cycle
    from hhbus_hst_ctrl.strategies import make_strategy
    from hhbus_plant.params import load_parameters
    from hhbus_common.signals import PLANT_MODEL_DYNAMIC, PlantStateSample

    recorded = []
    for _t, _ts, m in read_messages(run_dir / "bag", ["/hhbus/plant/state"]):
        if recorded and m.step == recorded[-1].step:
            continue  # a state republished while the plant waited (docs/plant_contract.md)
        recorded.append(m)
    assert {int(m.valve_mode) for m in recorded} == {0, 1, 2}
    commands = [m for _t, _ts, m in read_messages(run_dir / "bag", ["/hhbus/hst/command"])]
    assert {int(m.valve_mode) for m in commands} >= {1, 2}
    params = load_parameters().with_plant("dynamic")
    assert {int(m.plant_model) for m in recorded} == {PLANT_MODEL_DYNAMIC}
    cycle = truncate_cycle(load_cycle(CYCLE, dt=1.0 / RATE), DURATION)
    strategy = make_strategy("fuzzy", params, 1.0 / RATE, regeneration=True)
    result = run_closed_loop(cycle, "fuzzy", params, dt=1.0 / RATE, strategy=strategy)
    assert len(recorded) == len(result.states)
    names = [f.name for f in fields(PlantStateSample)]
    for msg, sample in zip(recorded, result.states):
        a = np.array([float(getattr(msg, n)) for n in names])
        b = np.array([float(getattr(sample, n)) for n in names])
        assert ((a == b) | (np.isnan(a) & np.isnan(b))).all(), sample.step
    s = recorded[-1]
    assert s.energy_accumulator >= 0 and s.accumulator_pressure <= params.accumulator.max_pressure
    assert max(m.accumulator_pressure for m in recorded) > 1.1 * params.accumulator.precharge_pressure


def test_summary_names_the_regenerative_variant(run_dir):
    import json
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["strategy"] == "fuzzy+regen"

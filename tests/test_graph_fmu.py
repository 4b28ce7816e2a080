"""Our exported FMU as the graph's plant (`./hhbus run --plant fmu:FILE.fmu`, issue 28, docs/fmu.md):
fmpy steps it in lockstep in the plant node's place, and the recorded states equal the plant's (the
in-process loop's, which the plant node's run equals bit for bit: tests/test_graph_lockstep.py) within
1e-9."""
from __future__ import annotations

import numpy as np

from graph_support import hhbus_run, read_json, recorded_states, requires_ros

pytestmark = requires_ros

CYCLE, DURATION, RATE = "sort1", 3.0, 100.0


def test_exported_fmu_as_the_plant_equals_the_plant(tmp_path):
    from dataclasses import fields

    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_common.signals import PlantStateSample
    from hhbus_driver.cycle_node import truncate_cycle
    from hhbus_driver.cycles import load_cycle
    from hhbus_plant.fmu.export import export_fmu
    from hhbus_plant.params import load_parameters

    fmu = export_fmu(tmp_path / "plant.fmu", "dynamic", dt=1.0 / RATE)
    out = tmp_path / "run"
    proc = hhbus_run(out, "--plant", f"fmu:{fmu}", "--cycle", CYCLE, "--duration", str(DURATION),
                     "--rate", str(RATE), "--no-plots")
    assert proc.returncode == 0, proc.stderr + proc.stdout
    import yaml
    plant_params = yaml.safe_load((out / "params" / "plant.yaml").read_text())["plant_node"]["ros__parameters"]
    assert plant_params["fmu_path"] == str(fmu) and plant_params["fmu_map"] == ""
    assert "fmu plant:" in (out / "logs" / "graph.log").read_text()

    cycle = truncate_cycle(load_cycle(CYCLE, dt=1.0 / RATE), DURATION)
    loop = run_closed_loop(cycle, "fuzzy", load_parameters(), dt=1.0 / RATE)
    recorded = recorded_states(out)
    names = [f.name for f in fields(PlantStateSample)]
    a = np.array([[float(getattr(m, n)) for n in names] for m in recorded])
    b = np.array([[float(getattr(s, n)) for n in names] for s in loop.states])
    assert a.shape == b.shape
    assert (np.isnan(a) == np.isnan(b)).all()
    err = np.where(np.isnan(b), 0.0, np.abs(a - b) / np.maximum(1.0, np.abs(b)))
    assert err.max() <= 1e-9, (err.max(), names[int(np.argmax(err.max(axis=0)))])
    assert recorded[-1].distance > 1.0
    assert read_json(out / "summary.json")["plant_model"] == "dynamic"

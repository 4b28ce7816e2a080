"""Issue 14: the thesis' controller (`fuzzy_thesis`, absolute Dm, sensors only), alone and with the
thesis' driver (`--driver thesis`: fig 7.11 alone, eq. 7.1, no look-ahead), through the node graph
in lockstep records exactly the plant states of the in-process loop."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from graph_support import (assert_states_equal, graph_env, hhbus_run, launch_run_config, recorded_states, requires_ros,
                           unique_domain_id)

pytestmark = requires_ros

CYCLE, DURATION, RATE = "square", 8.0, 100.0


def test_fuzzy_thesis_graph_equals_inprocess_loop(tmp_path):
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_driver.cycle_node import truncate_cycle
    from hhbus_driver.cycles import load_cycle
    from hhbus_plant.params import load_parameters

    out = tmp_path / "run"
    proc = hhbus_run(out, "--cycle", CYCLE, "--duration", str(DURATION), "--strategy", "fuzzy_thesis",
                     "--rate", str(RATE))
    assert proc.returncode == 0, proc.stderr + proc.stdout
    result = run_closed_loop(truncate_cycle(load_cycle(CYCLE, dt=1.0 / RATE), DURATION), "fuzzy_thesis",
                             load_parameters(), dt=1.0 / RATE)
    assert_states_equal(recorded_states(out), result.states)
    assert max(s.motor_displacement_fraction for s in result.states) > 0.5  # it did drive


@pytest.mark.parametrize("processes", ["composed", "separate"])
def test_thesis_driver_graph_equals_inprocess_loop(tmp_path, processes):
    """The `thesis` variant of compare: fuzzy_thesis with the thesis' driver, on the graph (all
    nodes in one process, and a process per node: both read driver_variant from their params file)."""
    from hhbus_analysis.simulation import run_closed_loop
    from hhbus_driver.cycle_node import truncate_cycle
    from hhbus_driver.cycles import load_cycle
    from hhbus_driver.driver import make_driver
    from hhbus_plant.params import load_parameters

    out = tmp_path / "run"
    proc = hhbus_run(out, "--cycle", CYCLE, "--duration", str(DURATION), "--strategy", "fuzzy_thesis",
                     "--driver", "thesis", "--rate", str(RATE), "--no-plots", "--processes", processes)
    assert proc.returncode == 0, proc.stderr + proc.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert (summary["driver_variant"], summary["processes"]) == ("thesis", processes)
    params, dt = load_parameters(), 1.0 / RATE
    cycle = truncate_cycle(load_cycle(CYCLE, dt=dt), DURATION)
    result = run_closed_loop(cycle, "fuzzy_thesis", params, dt=dt, driver=make_driver(params, dt, variant="thesis"))
    assert_states_equal(recorded_states(out), result.states)
    ours = run_closed_loop(cycle, "fuzzy_thesis", params, dt=dt)
    assert [s.vehicle_speed for s in ours.states] != [s.vehicle_speed for s in result.states]  # another driver


def test_bad_driver_variant_exits_2_naming_it(tmp_path):
    out = tmp_path / "run"
    proc = hhbus_run(out, "--cycle", CYCLE, "--duration", "1", "--driver", "tesis")
    assert proc.returncode == 2, proc.stderr + proc.stdout
    assert "--driver" in proc.stderr and "'tesis'" in proc.stderr and "thesis" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_driver_node_refuses_an_unknown_variant():
    """A hand-started driver_node with a bad driver_variant stops at start, exit 2, naming it."""
    proc = subprocess.run([sys.executable, "-m", "hhbus_driver.driver_node", "--ros-args",
                           "-p", "driver_variant:=tesis"], env=graph_env(unique_domain_id()),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr + proc.stdout
    assert "driver_variant" in proc.stderr and "'tesis'" in proc.stderr


def test_a_run_whose_driver_node_refuses_its_variant_names_the_parameter(tmp_path):
    """Past the CLI's check (a parameter override), the composed graph's driver_node refuses the
    variant when the launcher configures it (issue 28's lifecycle): launch() raises the LifecycleError
    that names the node and its own message, not the empty bag's, and leaves no run directory."""
    out = tmp_path / "run"
    proc = launch_run_config(f"cycle='square', duration_s=1.0, out={str(out)!r}, progress=False, plots=False, "
                             "node_params={'driver': {'driver_variant': 'tesis'}}", timeout=120)
    assert proc.returncode != 0, proc.stdout
    assert "LifecycleError: node driver_node failed to configure: parameter 'driver_variant': unknown driver " \
           "'tesis' (choose one of ours, thesis" in proc.stderr
    assert not out.exists()


def test_compare_graph_runs_the_thesis_variant_on_the_graph(tmp_path):
    """`compare --graph --variants thesis`: the graph's table row is the in-process one (the issue-13
    columns too, but the balance, which only the in-process plant has), and no in-process notice."""
    from hhbus_analysis.compare import TABLE_COLUMNS, run_variant

    cycle = tmp_path / "short.csv"
    cycle.write_text("time_s,speed_kmh\n0,0\n1,0\n6,25\n9,25\n12,0\n")
    out = tmp_path / "compare"
    proc = subprocess.run([sys.executable, "-m", "hhbus_bringup.cli", "compare", "--graph", "--variants", "thesis",
                           "--cycle", str(cycle), "--no-bound", "--out", str(out)],
                          env=graph_env(unique_domain_id()), capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr + proc.stdout
    assert "no graph counterpart" not in proc.stderr
    graph = json.loads((out / "compare.json").read_text())
    assert graph["mode"] == "ROS 2 graph, lockstep"
    row = graph["variants"]["thesis"]
    expected = run_variant("thesis", str(cycle), dt=1.0 / RATE).summary
    keys = [key for key, _, _ in TABLE_COLUMNS if key not in ("balance_residual_pct", "saving_pct", "saving_pct_of_bound")]
    assert {k: row[k] for k in keys} == {k: expected[k] for k in keys}
    assert row["coast_policy"] == "hold" and row["energy_electric_kwh"] > 0
    assert row["balance_residual_pct"] is None and expected["balance_residual_pct"] is not None  # the graph's row
    assert np.isclose(row["battery_loss_kwh"], expected["battery_loss_kwh"], rtol=1e-9, atol=1e-12)

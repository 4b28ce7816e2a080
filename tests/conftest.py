"""Put every colcon package source directory on sys.path, so core tests run without a build."""
import os
import sys
from pathlib import Path

import pytest

_SRC = Path(__file__).resolve().parents[1] / "ros2_ws" / "src"
for _pkg in sorted(_SRC.iterdir()) if _SRC.is_dir() else []:
    if _pkg.is_dir() and str(_pkg) not in sys.path:
        sys.path.insert(0, str(_pkg))

# Under pytest-xdist (the Makefile's PYTEST_ARGS: -n 3 --dist loadfile) every test file is one unit
# of work, so a module's fixtures (a compare, a recorded run) are built once, on one worker. The units
# go out heaviest first (longest processing time first), so the workers end close together:
# _FILE_SECONDS holds each heavy file's measured seconds (`--durations`, issue 15; a graph file spends
# about half of its time waiting for ROS processes); a file not in it comes after them, in collection
# order. The ROS graph files are units like any other: each run leases a ROS domain of its own
# (hhbus_bringup.domains), so graph tests on several workers at once are isolated. The order only
# decides when a file runs, never what it proves; a stale table costs wall time, not results.
# `pytest tests -n 3 --dist loadfile --durations=0` at a30a4f6, load 5-10 (30 min, kernels recompiled as other
# engineers edited them), each file's setup + call + teardown summed; the files issue 26 made cheaper at
# that run's figure times their measured ratio alone (compiled_loop, energy_balance, data_directory, fmu,
# power_split, dynamic_plant, dynamic_regeneration)
_FILE_SECONDS = {
    "test_sweep.py": 401, "test_results_table.py": 302, "test_freewheel.py": 208, "test_graph_thesis.py": 201,
    "test_plugins.py": 191, "test_report.py": 168, "test_plant_kernel.py": 151, "test_graph_faults.py": 146,
    "test_can_graph.py": 145, "test_graph_lockstep.py": 142, "test_graph_isolation.py": 117, "test_api.py": 116,
    "test_strategies.py": 107, "test_sizing.py": 102, "test_can_trace.py": 94, "test_data_directory.py": 90,
    "test_fuzzy_engine.py": 86, "test_graph_network.py": 86, "test_fuzz_parsers.py": 75, "test_compiled_loop.py": 75,
    "test_graph_regeneration.py": 72, "test_mismatch.py": 67, "test_graph_replay.py": 66, "test_cycles.py": 64,
    "test_selection.py": 60, "test_report_stream.py": 54, "test_graph_run_args.py": 50,
    "test_graph_lifecycle.py": 50, "test_can_faults.py": 49, "test_graph_power_split.py": 42,
    "test_live_view.py": 40, "test_bag_disk_full.py": 39, "test_dp_bound.py": 35, "test_fmu.py": 35,
    "test_kernels.py": 33, "test_graph_fmu.py": 30, "test_energy_balance.py": 30, "test_graph_qos_watchdog.py": 30,
    "test_plant_kernels.py": 29, "test_export.py": 29, "test_graph_realtime.py": 27, "test_dynamic_plant.py": 25,
    "test_workspace_cli.py": 23, "test_install_tree.py": 21, "test_graph_plant_contract.py": 20,
    "test_driver.py": 19, "test_bag_writer.py": 19, "test_regeneration.py": 18, "test_can_tcp.py": 18,
    "test_batch.py": 17, "test_loop_analysis.py": 16, "test_bag_faults.py": 15, "test_power_split.py": 15,
    "test_control_loops.py": 14, "test_report_reading.py": 13, "test_diagnostics_flat.py": 12,
    "test_cdr_codec.py": 11, "test_plant_oracle.py": 11, "test_fuzzy_oracle.py": 10, "test_compare_loop.py": 10,
    "test_architecture.py": 8,
}


def pytest_collection_modifyitems(session, config, items):
    """On an xdist worker: the files heaviest first (each file's tests keep their order)."""
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        return
    first = {}
    for index, item in enumerate(items):
        first.setdefault(item.nodeid.split("::", 1)[0], index)

    def key(item):
        path = item.nodeid.split("::", 1)[0]
        return -_FILE_SECONDS.get(path.rsplit("/", 1)[-1], 0), first[path]
    items.sort(key=key)


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_make_scheduler(config, log):
    if config.getvalue("dist") != "loadfile":
        return None  # xdist's own scheduler
    from xdist.scheduler import LoadFileScheduling
    config.option.loadscopereorder = False  # the collection's order (above), not the number of tests
    return LoadFileScheduling(config, log)

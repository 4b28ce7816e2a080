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
_FILE_SECONDS = {  # `pytest tests -n 2 --dist loadfile --durations=0` at 22912dc, load 4-6
    "test_energy_balance.py": 108, "test_strategies.py": 69, "test_graph_faults.py": 58,
    "test_dp_bound.py": 56, "test_graph_thesis.py": 46, "test_data_directory.py": 45,
    "test_graph_isolation.py": 38, "test_can_graph.py": 35, "test_freewheel.py": 33,
    "test_plant_kernel.py": 32, "test_graph_lockstep.py": 29, "test_selection.py": 28,
    "test_graph_replay.py": 27, "test_regeneration.py": 24, "test_power_split.py": 23,
    "test_dynamic_plant.py": 20, "test_dynamic_regeneration.py": 19, "test_sweep.py": 19,
    "test_fuzzy_engine.py": 17, "test_graph_regeneration.py": 17, "test_report.py": 17, "test_sizing.py": 16,
    "test_results_table.py": 16, "test_cycles.py": 15, "test_graph_realtime.py": 15,
    "test_plant_oracle.py": 15, "test_live_view.py": 14, "test_graph_power_split.py": 12,
    "test_kernels.py": 12, "test_batch.py": 10, "test_mismatch.py": 9, "test_driver.py": 9,
    "test_graph_plant_contract.py": 9, "test_can_tcp.py": 7, "test_graph_run_args.py": 7,
    # issue 28/30 (measured alone at a load of 10-12, so about twice what a quiet machine takes)
    "test_can_faults.py": 110, "test_can_trace.py": 80, "test_export.py": 35,
    "test_fmu.py": 42, "test_graph_fmu.py": 29,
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

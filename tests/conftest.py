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
# `make test PYTEST_ARGS="-q -n 3 --dist loadfile -p no:cacheprovider --durations=0"` at stop 37 (446 s of
# pytest, load about 2): each file's setup + call + teardown summed, the files of 7 s or more
_FILE_SECONDS = {
    "test_plugins.py": 118, "test_sweep.py": 79, "test_graph_thesis.py": 58, "test_graph_faults.py": 56,
    "test_graph_lockstep.py": 51, "test_can_graph.py": 45, "test_graph_isolation.py": 44, "test_api.py": 43,
    "test_graph_network.py": 42, "test_plant_kernel.py": 39, "test_compiled_loop.py": 34, "test_fmu.py": 32,
    "test_data_directory.py": 31, "test_freewheel.py": 28, "test_fuzz_parsers.py": 27, "test_can_trace.py": 24,
    "test_report.py": 24, "test_fuzzy_engine.py": 23, "test_strategies.py": 22, "test_report_stream.py": 19,
    "test_can_faults.py": 18, "test_graph_replay.py": 17, "test_graph_lifecycle.py": 17,
    "test_graph_qos_watchdog.py": 17, "test_graph_regeneration.py": 15, "test_sizing.py": 14,
    "test_results_table.py": 14, "test_graph_run_args.py": 13, "test_install_tree.py": 13,
    "test_control_transients.py": 12, "test_cycles.py": 11, "test_compare_figures.py": 11,
    "test_bag_disk_full.py": 11, "test_loop_analysis.py": 10, "test_architecture.py": 10,
    "test_graph_power_split.py": 10, "test_graph_realtime.py": 10, "test_selection.py": 10,
    "test_live_view.py": 9, "test_plant_kernels.py": 9, "test_dp_bound.py": 9, "test_control_loops.py": 9,
    "test_can_tcp.py": 8, "test_mismatch.py": 8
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


class SignalStateLeak(UserWarning):
    """A test left the process's SIGINT/SIGTERM handling other than it found it (restored after it)."""


@pytest.fixture(scope="session")
def params():
    """The repository's parameter set (maps/, hhbus_plant.params.load_parameters), loaded once: a
    frozen BusParameters, shared by every test that does not load its own."""
    from hhbus_plant.params import load_parameters  # deferred: the plant's package after sys.path is set above
    return load_parameters()


@pytest.fixture(autouse=True)
def _signal_state_kept(request):
    """Every test leaves SIGINT and SIGTERM as it found them (handler and mask): a test that ignored or
    blocked SIGINT in the pytest process made later tests' children (a sweep, can.logger) run through
    their Ctrl-C, as a process inherits an ignored or blocked signal. A change is restored and reported
    as a SignalStateLeak warning naming the test."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    watched = (signal.SIGINT, signal.SIGTERM)
    handlers = {s: signal.getsignal(s) for s in watched}
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, [])
    yield
    changed = [f"{signal.Signals(s).name} handler {signal.getsignal(s)!r} (was {h!r})"
               for s, h in handlers.items() if signal.getsignal(s) != h]
    now = signal.pthread_sigmask(signal.SIG_SETMASK, mask)
    if set(now) & set(watched) != set(mask) & set(watched):
        changed.append(f"blocked {sorted(signal.Signals(s).name for s in now)} (was {sorted(signal.Signals(s).name for s in mask)})")
    for s, h in handlers.items():
        if h is not None and signal.getsignal(s) != h:
            signal.signal(s, h)
    if changed:
        import warnings
        warnings.warn(SignalStateLeak(f"{request.node.nodeid} left {'; '.join(changed)}: restored"))

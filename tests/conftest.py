"""Put every colcon package source directory on sys.path, so core tests run without a build."""
import sys
from pathlib import Path

import pytest

_SRC = Path(__file__).resolve().parents[1] / "ros2_ws" / "src"
for _pkg in sorted(_SRC.iterdir()) if _SRC.is_dir() else []:
    if _pkg.is_dir() and str(_pkg) not in sys.path:
        sys.path.insert(0, str(_pkg))

# Under pytest-xdist (the Makefile's PYTEST_ARGS: -n 2 --dist loadfile) every test file is one unit
# of work, so a module's fixtures (a compare, a recorded run) are built once, on one worker; the files
# that start ROS graphs, lease ROS domains or time a realtime loop form a single unit, run one after
# another on one worker, so they never compete with each other for the CPU (the other worker runs the
# plain-Python files beside them). (`--dist loadgroup` with xdist_group marks would say the same, but
# xdist 3.8 cannot rename pytest 9's node ids, so its groups are silently ignored.)
_ROS_FILES = {"test_can_graph.py", "test_can_tcp.py", "test_can_virtual.py", "test_data_directory.py",
              "test_domains.py", "test_live_view.py", "test_msgs_dds.py", "test_node_parameters.py"}


def is_ros_test_file(name: str) -> bool:
    return name.startswith("test_graph_") or name in _ROS_FILES


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_make_scheduler(config, log):
    if config.getvalue("dist") != "loadfile":
        return None  # xdist's own scheduler
    from xdist.scheduler import LoadFileScheduling

    class RosFilesTogether(LoadFileScheduling):
        def _split_scope(self, nodeid: str) -> str:
            path = nodeid.split("::", 1)[0]
            return "the ROS graph files" if is_ros_test_file(path.rsplit("/", 1)[-1]) else path

    return RosFilesTogether(config, log)

"""The hhbus graph for a full ROS 2 Jazzy install: ``ros2 launch hhbus_bringup hhbus.launch.py``.

The five nodes of ``./hhbus run`` (docs/ros_conventions.md), each a process of its own with its
parameter file from share/hhbus_bringup/config (the nodes' declared defaults: lockstep at 100 Hz,
bogota_urban, the fuzzy driver and controller, the full graph's discovery-gate counts), the
recorder writing the rosbag2 directory ``bag``. DDS keeps to the loopback (the Fast DDS profile
share/hhbus_bringup/config/fastdds_loopback.xml) unless ``fastdds_profile`` names another. When the
plant exits (the cycle finished, or a fault) the launch shuts down, and the recorder closes the bag.

    ros2 launch hhbus_bringup hhbus.launch.py bag:=/tmp/run1/bag cycle:=sort2 strategy:=ideal
    ros2 launch hhbus_bringup hhbus.launch.py mode:=realtime rate_hz:=100.0 qos_deadline_periods:=3.0

What ``./hhbus run`` adds and this file does not: a ROS domain of the run's own, the progress
bar, summary.json and the figures (``./hhbus report BAG`` draws them from the bag afterwards), and
the lifecycle transitions: these nodes configure and activate themselves (lifecycle_managed false,
the parameter files' default; docs/ros_conventions.md).
The wheels of this repository have no ``launch`` package, so this file is checked by
tests/test_launch_file.py (it compiles; every executable, package and file it names exists).
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import (DeclareLaunchArgument, EmitEvent, RegisterEventHandler,
                            SetEnvironmentVariable)
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

#: (package, executable, node name, parameter file): the start order of ./hhbus run
NODES = (
    ("hhbus_bringup", "recorder_node", "recorder_node", "recorder_node.yaml"),
    ("hhbus_driver", "cycle_node", "cycle_node", "cycle_node.yaml"),
    ("hhbus_driver", "driver_node", "driver_node", "driver_node.yaml"),
    ("hhbus_hst_ctrl", "hst_ctrl_node", "hst_ctrl_node", "hst_ctrl_node.yaml"),
    ("hhbus_plant", "plant_node", "plant_node", "plant_node.yaml"),
)
#: launch argument -> (default, the nodes that take it as a parameter of the same name); an empty
#: default would reach the node as a null parameter (launch_ros reads values as YAML), so the data
#: directory stays the parameter files' (maps_dir "", the installed share/hhbus_plant/maps)
ARGUMENTS = {
    "mode": ("lockstep", ("cycle_node", "plant_node")),
    "rate_hz": ("100.0", ("cycle_node", "driver_node", "hst_ctrl_node", "plant_node")),
    "cycle": ("bogota_urban", ("cycle_node",)),
    "duration_s": ("0.0", ("cycle_node",)),
    "strategy": ("fuzzy", ("hst_ctrl_node",)),
    "driver_variant": ("ours", ("driver_node",)),
    # realtime: the DDS watchdog's deadline and liveliness lease in periods (0 = none; ./hhbus run sets 3)
    "qos_deadline_periods": ("0.0", ("cycle_node", "driver_node", "hst_ctrl_node", "plant_node")),
}


def generate_launch_description():
    share = get_package_share_directory("hhbus_bringup")
    config = os.path.join(share, "config")
    actions = [
        DeclareLaunchArgument("bag", default_value="hhbus_bag",
                              description="the rosbag2 directory the recorder writes (must not exist)"),
        DeclareLaunchArgument("fastdds_profile", default_value=os.path.join(config, "fastdds_loopback.xml"),
                              description="the Fast DDS XML profile (default: every socket on 127.0.0.1)"),
        SetEnvironmentVariable("FASTRTPS_DEFAULT_PROFILES_FILE", LaunchConfiguration("fastdds_profile")),
        # LOCALHOST would make rmw_fastrtps add a UDP transport on every interface: the profile decides
        SetEnvironmentVariable("ROS_AUTOMATIC_DISCOVERY_RANGE", "SYSTEM_DEFAULT"),
    ]
    for name, (default, _nodes) in ARGUMENTS.items():
        actions.append(DeclareLaunchArgument(name, default_value=default))
    plant = None
    for package, executable, node_name, params in NODES:
        overrides = {arg: LaunchConfiguration(arg) for arg, (_d, nodes) in ARGUMENTS.items() if node_name in nodes}
        if node_name == "recorder_node":
            overrides["output"] = LaunchConfiguration("bag")
        node = Node(package=package, executable=executable, name=node_name, output="screen",
                    parameters=[os.path.join(config, params), overrides])
        actions.append(node)
        if node_name == "plant_node":
            plant = node
    # the plant ends the run (exit 0 after the finished reference, non-zero on a fault)
    actions.append(RegisterEventHandler(OnProcessExit(target_action=plant,
                                                      on_exit=[EmitEvent(event=Shutdown(reason="plant_node exited"))])))
    return LaunchDescription(actions)

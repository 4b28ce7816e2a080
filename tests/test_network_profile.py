"""The Fast DDS profiles of hhbus_bringup.network (issue 30): the shipped loopback profile, the
--network one, and --network's errors."""
from __future__ import annotations

import os
import socket
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from hhbus_bringup import network
from hhbus_common.errors import ArgumentError

ROOT = Path(__file__).resolve().parents[1]
NS = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}


def _whitelist(xml: str) -> list[str]:
    root = ET.fromstring(xml)
    return [a.text for a in root.findall(".//f:interfaceWhiteList/f:address", NS)]


def test_shipped_loopback_profile_is_the_generated_one():
    text = (ROOT / "config" / network.LOOPBACK_PROFILE_NAME).read_text()
    assert text == network.profile_xml()
    assert network.loopback_profile_path() == ROOT / "config" / network.LOOPBACK_PROFILE_NAME


def test_loopback_profile_allows_127_only_with_unicast_discovery():
    root = ET.fromstring(network.profile_xml())
    assert _whitelist(network.profile_xml()) == ["127.0.0.1"]
    assert root.find(".//f:useBuiltinTransports", NS).text == "false"
    kinds = [t.text for t in root.findall(".//f:transport_descriptor/f:type", NS)]
    assert kinds == ["UDPv4", "SHM"]
    meta = root.findall(".//f:metatrafficUnicastLocatorList//f:address", NS)
    peers = root.findall(".//f:initialPeersList//f:address", NS)
    assert [a.text for a in meta] == ["127.0.0.1"] and [a.text for a in peers] == ["127.0.0.1"]
    assert root.find(".//f:metatrafficMulticastLocatorList", NS) is None
    assert int(root.find(".//f:maxInitialPeersRange", NS).text) >= 6  # a separate-processes run


def _an_interface() -> tuple[str, str] | None:
    import psutil
    for name, addrs in psutil.net_if_addrs().items():
        for a in addrs:
            if a.family == socket.AF_INET and not a.address.startswith("127."):
                return name, a.address
    return None


def test_network_flag_accepts_address_subnet_and_interface(tmp_path):
    found = _an_interface()
    if found is None:
        pytest.skip("no network interface besides the loopback")
    name, address = found
    assert network.interface_address(address) == address
    assert network.interface_address(f"{address}/32") == address
    assert network.interface_address(name) == address
    env = network.dds_environment(tmp_path, address)
    profile = Path(env["FASTRTPS_DEFAULT_PROFILES_FILE"])
    assert profile.parent == tmp_path and env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SYSTEM_DEFAULT"
    assert _whitelist(profile.read_text()) == ["127.0.0.1", address]
    # on the network, discovery is Fast DDS' default (multicast on the allowed interfaces)
    assert ET.fromstring(profile.read_text()).find(".//f:initialPeersList", NS) is None


@pytest.mark.parametrize("spec, message", [
    ("203.0.113.0/24", "no interface of this machine is in 203.0.113.0/24"),
    ("not-an-interface", "is neither an IPv4 address, a subnet nor an interface"),
    ("::1", "only IPv4 is supported"),
])
def test_network_flag_errors_name_the_interfaces(spec, message):
    with pytest.raises(ArgumentError) as err:
        network.interface_address(spec)
    assert str(err.value).startswith("argument --network: ")
    assert message in str(err.value) and "lo 127.0.0.1" in str(err.value)


def test_the_profile_sets_the_writers_heartbeat():
    root = ET.fromstring(network.profile_xml())
    writer = root.find(".//f:data_writer", NS)
    assert writer is not None and writer.get("is_default_profile") == "true"
    period = writer.find("f:times/f:heartbeatPeriod", NS)
    assert int(period.find("f:sec", NS).text) + int(period.find("f:nanosec", NS).text) * 1e-9 == network.HEARTBEAT_PERIOD_S


def test_a_reader_in_another_process_acknowledges_within_the_heartbeat(tmp_path):
    """A reliable sample read in another process (in a run: the launcher's probe, a separate node) is
    acknowledged at the writer's next heartbeat: within 1.5 s with the profile's 50 ms, where Fast
    DDS' default 3 s made every node's exit wait out its 1 s ack timeout per publisher
    (GraphNode.before_exit). A recorder process reads; each of five states, written one after the
    other, is acknowledged within 1.5 s (the default 3 s fails it from the second on). Two
    participants of one process would not show it: Fast DDS delivers between them intra-process and
    acknowledges at once."""
    from graph_support import graph_env, requires_ros, ros_available, unique_domain_id, wait_for
    if not ros_available():
        pytest.skip(requires_ros.kwargs["reason"])
    if os.environ.get(network.PROFILE_ENV[0]) != str(network.loopback_profile_path()):
        pytest.skip("a DDS profile other than the shipped one is in force")
    import subprocess
    import sys

    import rclpy
    from hhbus_msgs.msg import PlantState
    from rclpy.duration import Duration

    from hhbus_node_shell.qos import graph_qos

    domain = unique_domain_id()
    reader = subprocess.Popen([sys.executable, "-m", "hhbus_bringup.recorder_node", "--ros-args",
                               "-p", f"output:={tmp_path / 'bag'}", "-p", "topics:=['/hhbus/plant/state']"],
                              env=graph_env(domain), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    try:
        node = rclpy.create_node("ack_writer", context=context)
        pub = node.create_publisher(PlantState, "/hhbus/plant/state", graph_qos())
        wait_for(lambda: pub.get_subscription_count() >= 1, 60, "the recorder's subscription")
        acked = []
        for k in range(5):
            pub.publish(PlantState(step=k))
            acked.append(pub.wait_for_all_acked(Duration(seconds=1.5)))
        assert all(acked), acked
    finally:
        rclpy.shutdown(context=context)
        reader.terminate()
        reader.wait(timeout=30)

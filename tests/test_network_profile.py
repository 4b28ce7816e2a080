"""The Fast DDS profiles of hhbus_bringup.network (issue 30): the shipped loopback profile, the
--network one, and --network's errors."""
from __future__ import annotations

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

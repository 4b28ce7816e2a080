"""Who can reach the graph (issue 30): the Fast DDS profile of a run, loopback only by default.

Fast DDS in the PyPI wheels is built without DDS Security, so nothing authenticates a participant:
what keeps a stranger off the graph is that no socket of a run listens on an address the stranger
can send to. The profile written here (``profile_xml``) replaces Fast DDS's builtin transports
(UDPv4 on every interface + shared memory) with

- a UDPv4 transport whose ``interfaceWhiteList`` holds only 127.0.0.1 (every UDP socket, the
  discovery ones included, binds 127.0.0.1), and
- the shared-memory transport (no socket at all; the data between the processes of a run),

and, for the loopback form, unicast-only discovery: the participant's metatraffic locator is
127.0.0.1 and its initial peers are 127.0.0.1 (``MAX_INITIAL_PEERS`` participant ids per domain),
so no multicast socket is opened either.

``ROS_AUTOMATIC_DISCOVERY_RANGE`` must not be LOCALHOST with this profile: rmw_fastrtps then adds
a UDPv4 transport of its own (measured: a socket on 0.0.0.0 and one on the machine's address per
participant). tools/env.sh sets ``FASTRTPS_DEFAULT_PROFILES_FILE`` to ``config/fastdds_loopback.xml``
(= ``profile_xml(())``) and the range to SYSTEM_DEFAULT (the profile decides) unless the user set
either. ``--network ADDR|SUBNET|IFACE`` (``./hhbus run``) writes a profile that also allows that
interface, with multicast discovery on it: the one explicit way to reach another host.
"""
from __future__ import annotations

import argparse
import ipaddress
import os
import socket
import sys
from pathlib import Path
from xml.sax.saxutils import escape

from hhbus_common.data_directory import share_directory
from hhbus_common.errors import ArgumentError
from hhbus_common.files import atomic_write

LOOPBACK = "127.0.0.1"
#: participant ids per domain the loopback discovery announces itself to (Fast DDS' default is 4;
#: a separate-processes run has 6 participants, a test adds strays and probes)
MAX_INITIAL_PEERS = 32
PROFILE_ENV = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")  # Fast DDS 2.x reads the first
RANGE_ENV = "ROS_AUTOMATIC_DISCOVERY_RANGE"
LOOPBACK_PROFILE_NAME = "fastdds_loopback.xml"
#: s between a reliable writer's heartbeats while a sample is unacknowledged (Fast DDS' default: 3 s).
#: A reader in another process acknowledges at the next heartbeat, so a node ending its run waited
#: up to 1 s per publisher for its last samples' acks (before_exit; ~2 s at the end of every run,
#: and the fault diagnostic 1.9-2.9 s); a repair of a lost sample also waits for it. No heartbeat is
#: sent while everything is acknowledged.
HEARTBEAT_PERIOD_S = 0.05


def profile_xml(network_addresses: tuple[str, ...] = ()) -> str:
    """The Fast DDS XML profile (default participant profile) allowing 127.0.0.1 and
    ``network_addresses`` (interface IPv4 addresses of this machine); loopback-only discovery when
    there are none, the default multicast discovery on the allowed interfaces otherwise."""
    allowed = [LOOPBACK] + [a for a in network_addresses if a != LOOPBACK]
    whitelist = "".join(f"\n          <address>{escape(a)}</address>" for a in allowed)
    if network_addresses:
        builtin = ""
    else:
        locator = f"<locator><udpv4><address>{LOOPBACK}</address></udpv4></locator>"
        builtin = (f"""
        <builtin>
          <metatrafficUnicastLocatorList>{locator}</metatrafficUnicastLocatorList>
          <initialPeersList>{locator}</initialPeersList>
        </builtin>""")
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<!-- hhbus: who can reach the graph (hhbus_bringup.network, docs/ros_conventions.md).
     UDPv4 only on {', '.join(allowed)}, plus shared memory; Fast DDS' builtin transports off. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>hhbus_udpv4</transport_id>
        <type>UDPv4</type>
        <maxInitialPeersRange>{MAX_INITIAL_PEERS}</maxInitialPeersRange>
        <interfaceWhiteList>{whitelist}
        </interfaceWhiteList>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>hhbus_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="hhbus" is_default_profile="true">
      <rtps>{builtin}
        <participantID>-1</participantID>
        <userTransports>
          <transport_id>hhbus_udpv4</transport_id>
          <transport_id>hhbus_shm</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
    <data_writer profile_name="hhbus_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod><sec>0</sec><nanosec>{round(HEARTBEAT_PERIOD_S * 1e9)}</nanosec></heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
"""


def interface_address(spec: str) -> str:
    """The IPv4 address of this machine that ``--network`` names: an address of one of its
    interfaces (192.168.1.20), a subnet holding one (192.168.1.0/24) or an interface name (eth0).
    An ArgumentError names what matched nothing, with the interfaces there are."""
    import psutil  # deferred: psutil, only for --network (the launcher imports this module at CLI startup)

    addresses = {name: [a.address for a in addrs if a.family == socket.AF_INET]
                 for name, addrs in psutil.net_if_addrs().items()}
    known = ", ".join(f"{n} {'/'.join(a)}" for n, a in sorted(addresses.items()) if a) or "none"
    spec = str(spec).strip()
    if spec in addresses and addresses[spec]:
        return addresses[spec][0]
    try:
        net = ipaddress.ip_network(spec, strict=False)
    except ValueError:
        raise ArgumentError(f"argument --network: {spec!r} is neither an IPv4 address, a subnet nor an "
                            f"interface of this machine (interfaces: {known})") from None
    if net.version != 4:
        raise ArgumentError(f"argument --network: {spec}: only IPv4 is supported (interfaces: {known})")
    for addrs in addresses.values():
        for a in addrs:
            if ipaddress.ip_address(a) in net:
                return a
    raise ArgumentError(f"argument --network: no interface of this machine is in {spec} (interfaces: {known})")


def loopback_profile_path() -> Path | None:
    """The shipped loopback profile: the repository's config/, else share/hhbus_bringup/config of
    an install tree (hhbus_common.data_directory.share_directory)."""
    here = Path(__file__).resolve()
    for parent in here.parents:
        if (parent / "config" / LOOPBACK_PROFILE_NAME).is_file():
            return parent / "config" / LOOPBACK_PROFILE_NAME
    share = share_directory("hhbus_bringup")
    if share is not None and (share / "config" / LOOPBACK_PROFILE_NAME).is_file():
        return share / "config" / LOOPBACK_PROFILE_NAME
    return None


def dds_environment(work: Path, network: str = "") -> dict:
    """The environment a run's processes (and the launcher's own participant) get: ``network``
    "" keeps the loopback profile (the user's own profile, if FASTRTPS_DEFAULT_PROFILES_FILE is set,
    stays in force); otherwise a profile allowing that interface is written to
    ``work/fastdds_profile.xml``. Returns the variables to set (ROS_AUTOMATIC_DISCOVERY_RANGE
    SYSTEM_DEFAULT: the profile decides, see the module docstring)."""
    env: dict[str, str] = {}
    if network:
        address = interface_address(network)
        path = Path(work) / "fastdds_profile.xml"
        atomic_write(path, profile_xml((address,)))
        env.update({name: str(path) for name in PROFILE_ENV})
        env[RANGE_ENV] = "SYSTEM_DEFAULT"
        return env
    if not os.environ.get(PROFILE_ENV[0]):
        path = loopback_profile_path()
        if path is not None:
            env.update({name: str(path) for name in PROFILE_ENV})
            if os.environ.get(RANGE_ENV, "LOCALHOST") == "LOCALHOST":
                env[RANGE_ENV] = "SYSTEM_DEFAULT"
    return env


def main(argv=None) -> int:
    """``python -m hhbus_bringup.network [--network ADDR|SUBNET|IFACE]``: print the profile (for a
    node started by hand: ``export FASTRTPS_DEFAULT_PROFILES_FILE=`` the file it went to)."""
    ap = argparse.ArgumentParser(prog="python -m hhbus_bringup.network", description=main.__doc__)
    ap.add_argument("--network", default="", metavar="ADDR|SUBNET|IFACE")
    args = ap.parse_args(argv)
    try:
        sys.stdout.write(profile_xml((interface_address(args.network),) if args.network else ()))
    except ArgumentError as exc:
        print(f"hhbus: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

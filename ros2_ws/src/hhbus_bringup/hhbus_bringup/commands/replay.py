"""``hhbus replay BAG [--topics T ...] [--rate X]``: republish a recorded bag onto the graph.

Original timing scaled by X (2 = twice as fast), /clock included when recorded; only the given
topics with --topics. BAG is a rosbag2 directory or a run directory holding bag/.

The replay runs on a ROS domain of its own, free on this machine (printed: start the nodes under
test with that ROS_DOMAIN_ID), or joins a known one with --domain N.
"""
from __future__ import annotations

import argparse
import sys

from hhbus_bringup.domains import join_domain, lease_domain

NAME = "replay"


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(NAME, help="replay a recorded bag onto the graph", description=__doc__)
    p.add_argument("bag", help="rosbag2 directory (or a run directory with bag/)")
    p.add_argument("--topics", nargs="+", default=None, help="only these topics (default: all)")
    p.add_argument("--rate", type=float, default=1.0, help="time scale: 1 original timing, 10 ten times faster")
    p.add_argument("--domain", type=int, default=None, metavar="N",
                   help="join the known ROS domain N (default: a domain of the replay's own, printed)")
    p.add_argument("--wait-subscribers", type=int, default=1,
                   help="matched subscriptions each /hhbus topic needs before the first message (default 1)")
    return p


def run(args) -> int:
    from hhbus_bringup.replay import replay  # deferred: rclpy, rosbags (CLI startup)

    with (join_domain(args.domain) if args.domain is not None else lease_domain()) as lease:
        if not lease.joined:
            print(f"replay: on ROS domain {lease.domain_id} (start the nodes under test with "
                  f"ROS_DOMAIN_ID={lease.domain_id}, or give --domain N)", file=sys.stderr, flush=True)
        sent = replay(args.bag, topics=args.topics, rate=args.rate, wait_subscribers=args.wait_subscribers,
                      domain_id=lease.domain_id)
    for topic, n in sorted(sent.items()):
        print(f"{topic:28s} {n:8d} messages")
    return 0

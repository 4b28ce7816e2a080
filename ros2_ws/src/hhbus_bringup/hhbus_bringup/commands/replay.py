"""``hhbus replay BAG [--topics T ...] [--rate X]``: republish a recorded bag onto the graph.

Original timing scaled by X (2 = twice as fast), /clock included when recorded; only the given
topics with --topics. BAG is a rosbag2 directory or a run directory holding bag/.
"""
from __future__ import annotations

import argparse

NAME = "replay"


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(NAME, help="replay a recorded bag onto the graph", description=__doc__)
    p.add_argument("bag", help="rosbag2 directory (or a run directory with bag/)")
    p.add_argument("--topics", nargs="+", default=None, help="only these topics (default: all)")
    p.add_argument("--rate", type=float, default=1.0, help="time scale: 1 original timing, 10 ten times faster")
    p.add_argument("--wait-subscribers", type=int, default=1,
                   help="matched subscriptions each /hhbus topic needs before the first message (default 1)")
    return p


def run(args) -> int:
    from hhbus_bringup.replay import replay

    sent = replay(args.bag, topics=args.topics, rate=args.rate, wait_subscribers=args.wait_subscribers)
    for topic, n in sorted(sent.items()):
        print(f"{topic:28s} {n:8d} messages")
    return 0

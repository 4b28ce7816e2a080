"""A stray node: a `DriverCommand` publisher that belongs to no run, to check a run's isolation
(issue 19; tests/test_graph_isolation.py, bench/discovery.py).

    python -m hhbus_node_shell.stray [--topic T] [--node-name N] [--lifetime-s S]

It creates its publisher on `ROS_DOMAIN_ID` with a QoS that matches every reader of the graph (the
graph's, and a realtime run's DDS watchdog: the shortest deadline and lease any run requests, as a
stranger that means harm would offer), prints ``up`` once it exists,
spins for `lifetime_s` and exits (a stray left behind by a killed test ends by itself).
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time

import rclpy
from hhbus_msgs.msg import DriverCommand

from hhbus_node_shell.parameters import MAX_RATE_HZ
from hhbus_node_shell.qos import watchdog_qos

TOPIC = "/hhbus/driver/command"
NODE_NAME = "stray_pedal"


def start(env: dict, topic: str = TOPIC, node_name: str = NODE_NAME, lifetime_s: float = 60.0) -> subprocess.Popen:
    """Start a stray in its own process with `env` (its ROS_DOMAIN_ID); returns once it is up."""
    proc = subprocess.Popen([sys.executable, "-m", "hhbus_node_shell.stray", "--topic", topic, "--node-name", node_name,
                             "--lifetime-s", f"{lifetime_s:g}"], env=env, stdout=subprocess.PIPE, text=True)
    line = proc.stdout.readline().strip()
    if line != "up":
        proc.kill()
        proc.wait(10)
        raise RuntimeError(f"the stray {node_name} did not start (it said {line!r})")
    return proc


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--topic", default=TOPIC)
    ap.add_argument("--node-name", default=NODE_NAME)
    ap.add_argument("--lifetime-s", type=float, default=60.0)
    args = ap.parse_args(argv)

    rclpy.init()
    node = rclpy.create_node(args.node_name)
    node.create_publisher(DriverCommand, args.topic, watchdog_qos(1.0 / MAX_RATE_HZ, 1.0))
    print("up", flush=True)
    deadline = time.monotonic() + args.lifetime_s
    try:
        while time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.1)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""How long DDS takes to discover a participant that was on the domain first (issue 19).

A stray `DriverCommand` publisher is started on a leased domain (`hhbus_bringup.domains`); then,
`--trials` times, a fresh participant is created and the time until it sees the stray's publisher
is measured. A run that joins a domain (`./hhbus run --domain N`) keeps its gates shut for
`graph_parameters.DISCOVERY_WINDOW_S` after each node started, so that a stranger already there is
refused at the gate: this bench prints the latencies beside that window. Fast DDS finds a
participant that does not answer the newcomer's announcements only at that participant's own next
periodic announcement (every 3 s by default), hence the spread. Last line: a JSON object.

    tools/env.sh python bench/discovery.py [--trials 8] [--settle 0.5]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for pkg in (ROOT / "ros2_ws" / "src").iterdir():
    if pkg.is_dir() and str(pkg) not in sys.path:
        sys.path.insert(0, str(pkg))

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=8)
    ap.add_argument("--settle", type=float, default=0.5, help="s between the stray's start and the first trial")
    args = ap.parse_args(argv)

    import rclpy
    from rclpy.context import Context

    from hhbus_bringup.domains import lease_domain
    from hhbus_bringup.graph_parameters import DISCOVERY_WINDOW_S
    from hhbus_node_shell.stray import TOPIC, start as start_stray

    lease = lease_domain()
    env = dict(os.environ, ROS_DOMAIN_ID=str(lease.domain_id), PYTHONUNBUFFERED="1")
    stray = start_stray(env, lifetime_s=600.0)
    latencies = []
    try:
        time.sleep(args.settle)
        for i in range(args.trials):
            context = Context()
            t0 = time.monotonic()
            rclpy.init(context=context, domain_id=lease.domain_id)
            node = rclpy.create_node(f"hhbus_discovery_probe_{i}", context=context)
            while node.count_publishers(TOPIC) < 1 and time.monotonic() - t0 < 10.0:
                time.sleep(0.005)
            latencies.append(time.monotonic() - t0)
            node.destroy_node()
            rclpy.shutdown(context=context)
            print(f"trial {i + 1}/{args.trials}: {latencies[-1]:.3f} s", file=sys.stderr, flush=True)
            time.sleep(0.3)
    finally:
        stray.kill()
        stray.wait(10)
        lease.release()
    worst = max(latencies)
    print(f"discovery of a participant already on the domain: min {min(latencies):.2f} s, "
          f"max {worst:.2f} s over {len(latencies)} trials; the joined-domain gate window is "
          f"{DISCOVERY_WINDOW_S:g} s (margin {DISCOVERY_WINDOW_S - worst:+.2f} s)")
    print(json.dumps({"discovery_latency_s": latencies, "max_s": worst, "window_s": DISCOVERY_WINDOW_S,
                      "load_average": os.getloadavg()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""A skeleton of the lockstep graph (issue 15): what the topology alone costs, without the physics.

The same five nodes (cycle_node, driver_node, hst_ctrl_node, plant_node, recorder_node), the same
topics, QoS (hhbus_node_shell.qos.graph_qos) and hhbus_msgs types, the same handshake (the plant
publishes state k and /clock; the cycle answers the state with reference k, the driver answers
reference k + state k with its command, the controller answers the state with its command; the plant
publishes state k+1 once it holds the three commands of step k), the recorder subscribes every
topic serialized (raw) and counts, EventsExecutor. The callbacks only answer: no physics, no fuzzy
system, messages reused. Forms (`--form`):
- `separate_clock`: every node its own process; every node but the plant has use_sim_time (rclpy's
  /clock subscription), as the real lockstep graph;
- `separate_no_clock`: every node its own process, no use_sim_time (the recorder still records /clock);
- `composed`: all five in one process on one EventsExecutor, use_sim_time as the real graph;
- `composed_no_clock`: the same without use_sim_time;
- `separate_raw`, `composed_raw`: no use_sim_time, and every callback on the serialized bytes (raw
  subscriptions, the step read from the CDR, the answer a pre-serialized message with its step and
  stamp written in), as the real nodes handle their messages since hhbus_node_shell.cdr.SampleCodec
  (issue 15): the topology's floor, with no rclpy message object at all.
Every run leases its ROS domain from hhbus_bringup.domains, as `./hhbus run` does.

    tools/env.sh python bench/graph_skeleton.py [--forms separate_clock,composed] [--steps 3000]

Prints, per form, steps/s, the real-time factor at 100 Hz, the deliveries per step (counted by
every subscription) and the CPU time per step of all its processes (from each process's first
callback to its end: on a loaded machine the load-independent figure); last line a JSON object.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

FORMS = ("separate_clock", "separate_no_clock", "composed", "composed_no_clock", "separate_raw", "composed_raw")
NODES = ("recorder", "cycle", "driver", "hst_ctrl", "plant")
RATE_HZ = 100.0
#: subscriptions per topic key, the real graph's (hhbus_bringup.graph_parameters.SUBSCRIBES) without the probe
SUBSCRIBES = {"recorder": ("reference", "state", "driver", "hst", "clock"),
              "cycle": ("state",), "driver": ("reference", "state"), "hst_ctrl": ("state",),
              "plant": ("reference", "driver", "hst")}


def _topics():
    from hhbus_node_shell.topics import TOPIC_CLOCK, TOPIC_DRIVER, TOPIC_HST, TOPIC_REFERENCE, TOPIC_STATE
    return {"reference": TOPIC_REFERENCE, "state": TOPIC_STATE, "driver": TOPIC_DRIVER, "hst": TOPIC_HST,
            "clock": TOPIC_CLOCK}


def _types():
    from hhbus_msgs.msg import CycleReference, DriverCommand, HstCommand, PlantState
    from rosgraph_msgs.msg import Clock
    return {"reference": CycleReference, "state": PlantState, "driver": DriverCommand, "hst": HstCommand,
            "clock": Clock}


def expected_subscribers(key: str, sim_time: bool) -> int:
    n = sum(key in topics for topics in SUBSCRIBES.values())
    return n + (4 if key == "clock" and sim_time else 0)  # rclpy's /clock subscription in 4 nodes


class RawMessage:
    """A pre-serialized message of `msg_type` whose stamp and step are written in place (the raw
    forms' answer: what the real nodes publish, bytes, without building them field by field)."""

    def __init__(self, msg_type):
        from rclpy.serialization import serialize_message

        from hhbus_node_shell.cdr import cdr_header_end
        self.buf = bytearray(serialize_message(msg_type()))
        self.has_step = hasattr(msg_type(), "step")
        self.step_at = 4 + ((cdr_header_end(self.buf) + 7) & ~7) if self.has_step else None

    def bytes_at(self, k: int, stamp_ns: int) -> bytes:
        import struct
        struct.pack_into("<iI", self.buf, 4, stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)
        if self.has_step:
            struct.pack_into("<Q", self.buf, self.step_at, k)
        return bytes(self.buf)


def make_node(name: str, steps: int, sim_time: bool, raw: bool = False):
    """One skeleton node (rclpy is initialised by the caller); `raw`: callbacks on CDR bytes."""
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from hhbus_node_shell.cdr import cdr_stamp_ns, cdr_step
    from hhbus_node_shell.qos import graph_qos

    topics, types = _topics(), _types()
    overrides = [Parameter("use_sim_time", Parameter.Type.BOOL, True)] if sim_time and name != "plant" else []
    node = Node(f"{name}_node", parameter_overrides=overrides)
    node.received = {k: 0 for k in SUBSCRIBES[name]}
    node.finished = False
    node.result = {}
    qos = graph_qos()
    pubs = {}
    out_keys = {"cycle": ("reference",), "driver": ("driver",), "hst_ctrl": ("hst",), "plant": ("state", "clock"),
                "recorder": ()}[name]
    for key in out_keys:
        pubs[key] = node.create_publisher(types[key], topics[key], qos)
    msgs = {key: RawMessage(types[key]) if raw else types[key]() for key in out_keys}
    dt_ns = int(round(1e9 / RATE_HZ))
    step_of = cdr_step if raw else (lambda msg: msg.step)

    def stamp(msg, k):
        t = k * dt_ns
        target = msg.clock if hasattr(msg, "clock") else msg.header.stamp
        target.sec, target.nanosec = t // 1_000_000_000, t % 1_000_000_000

    def publish(key, answered):
        """The reused message of `key`, with the step and stamp of the message it answers."""
        m = msgs[key]
        if raw:
            pubs[key].publish(m.bytes_at(cdr_step(answered), cdr_stamp_ns(answered)))
            return
        m.step = answered.step
        m.header.stamp = answered.header.stamp
        pubs[key].publish(m)

    def count(key):
        node.received[key] += 1
        if _CPU[0] is None:
            _CPU[0] = time.process_time()

    if name == "recorder":
        def on_raw(key):
            def cb(data):
                count(key)
                if key == "state" and _step_of_raw(data) >= steps:
                    node.finished = True
            return cb
        for key in SUBSCRIBES[name]:
            node.create_subscription(types[key], topics[key], on_raw(key), qos, raw=True)
    elif name in ("cycle", "hst_ctrl"):  # each answers the state with its one message
        out = out_keys[0]

        def on_state(msg):
            count("state")
            if step_of(msg) >= steps:
                node.finished = True
                return
            publish(out, msg)
        node.create_subscription(types["state"], topics["state"], on_state, qos, raw=raw)
    elif name == "driver":  # answers reference k and state k
        pending = {"reference": -1, "state": -1}

        def answer(key):
            def cb(msg):
                count(key)
                k = step_of(msg)
                if key == "state" and k >= steps:
                    node.finished = True
                    return
                pending[key] = k
                if pending["reference"] == pending["state"]:
                    publish("driver", msg)
            return cb
        for key in ("reference", "state"):
            node.create_subscription(types[key], topics[key], answer(key), qos, raw=raw)
    else:  # plant: the time master
        held = {"reference": -1, "driver": -1, "hst": -1}
        node.k = 0
        node.t_first = node.t_last = None

        def publish_state(k):
            if raw:
                pubs["clock"].publish(msgs["clock"].bytes_at(k, k * dt_ns))
                pubs["state"].publish(msgs["state"].bytes_at(k, k * dt_ns))
                return
            stamp(msgs["clock"], k)
            pubs["clock"].publish(msgs["clock"])
            m = msgs["state"]
            m.step = k
            m.time = k / RATE_HZ
            stamp(m, k)
            pubs["state"].publish(m)

        def command(key):
            def cb(msg):
                count(key)
                held[key] = step_of(msg)
                if all(v == node.k for v in held.values()):
                    node.k += 1
                    publish_state(node.k)
                    if node.k >= steps:
                        node.t_last = time.perf_counter()
                        node.finished = True
            return cb
        for key in ("reference", "driver", "hst"):
            node.create_subscription(types[key], topics[key], command(key), qos, raw=raw)
        node.publish_state = publish_state
    node.publishers_ = pubs
    return node


_CPU = [None]  # this process's CPU time (s) at its first callback (the plant's: at state 0)


def _step_of_raw(data: bytes) -> int:
    """The step of a serialized PlantState (hhbus_node_shell.cdr)."""
    from hhbus_node_shell.cdr import cdr_step
    return int(cdr_step(data))


def _matched(nodes, sim_time: bool) -> bool:
    """Every publisher of the graph sees its subscribers, every subscription its publisher."""
    keys = {"reference", "state", "driver", "hst", "clock"}
    for node in nodes:
        for key, pub in node.publishers_.items():
            if pub.get_subscription_count() < expected_subscribers(key, sim_time):
                return False
        topics = _topics()
        for key in node.received:
            if key in keys and node.count_publishers(topics[key]) < 1:
                return False
    return True


def run_process(names: list[str], steps: int, sim_time: bool, result_path: str, timeout_s: float,
                raw: bool = False) -> int:
    """The main of one skeleton process (one node, or all five composed)."""
    import rclpy
    from rclpy.experimental.events_executor import EventsExecutor

    rclpy.init()
    try:
        nodes = [make_node(n, steps, sim_time, raw) for n in names]
        executor = EventsExecutor()
        for node in nodes:
            executor.add_node(node)
        plant = next((n for n in nodes if n.get_name() == "plant_node"), None)
        deadline = time.monotonic() + timeout_s
        if plant is not None:  # wait for the graph (every endpoint of every process), then a settle
            while not _matched([plant], sim_time) and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.05)
            others_ready = time.monotonic() + 1.0
            while time.monotonic() < others_ready:
                executor.spin_once(timeout_sec=0.05)
            plant.t_first = time.perf_counter()
            _CPU[0] = time.process_time()
            plant.publish_state(0)
        while not all(n.finished for n in nodes) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        cpu_s = time.process_time() - (_CPU[0] if _CPU[0] is not None else time.process_time())
        # drain: the recorder's last messages
        end = time.monotonic() + 0.3
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        out = {"received": {n.get_name(): n.received for n in nodes},
               "finished": all(n.finished for n in nodes), "cpu_s": cpu_s}
        if plant is not None and plant.t_last is not None:
            out["wall_s"] = plant.t_last - plant.t_first
            out["steps"] = plant.k
        Path(result_path).write_text(json.dumps(out))
        return 0 if out["finished"] else 1
    finally:
        rclpy.try_shutdown()


def run_skeleton(form: str, steps: int = 3000, timeout_s: float = 120.0) -> dict:
    """One form of the skeleton: {steps_per_s, rtf, deliveries_per_step, clock_share, wall_s}."""
    from hhbus_bringup.domains import lease_domain
    from hhbus_bringup.processes import child_environment

    if form not in FORMS:
        raise ValueError(f"--form {form!r} is not one of {', '.join(FORMS)}")
    sim_time = not (form.endswith("no_clock") or form.endswith("raw"))
    raw = form.endswith("raw")
    groups = [list(NODES)] if form.startswith("composed") else [[n] for n in NODES]
    tmp = Path(tempfile.mkdtemp(prefix="hhbus-skeleton-"))
    with lease_domain() as lease:
        env = child_environment({"ROS_DOMAIN_ID": str(lease.domain_id)})
        procs = []
        for i, group in enumerate(groups):
            argv = [sys.executable, __file__, "--node", ",".join(group), "--steps", str(steps),
                    "--sim-time", str(int(sim_time)), "--raw", str(int(raw)), "--result", str(tmp / f"{i}.json"),
                    "--timeout", str(timeout_s)]
            procs.append(subprocess.Popen(argv, env=env, pass_fds=(lease.fd,)))
        codes = [p.wait(timeout=timeout_s + 30) for p in procs]
    results = [json.loads((tmp / f"{i}.json").read_text()) for i in range(len(groups)) if (tmp / f"{i}.json").is_file()]
    if any(codes) or len(results) != len(groups):
        raise RuntimeError(f"skeleton {form}: a process failed (exit {codes}); results in {tmp}")
    plant = next(r for r in results if "wall_s" in r)
    received: dict[str, int] = {}
    for r in results:
        for counts in r["received"].values():
            for key, n in counts.items():
                received[key] = received.get(key, 0) + n
    clock = sum(n for key, n in received.items() if key == "clock")
    # rclpy's /clock subscription is not counted by the callbacks: it gets every /clock message too
    clock += (4 if sim_time else 0) * (steps + 1)
    total = sum(n for key, n in received.items() if key != "clock") + clock
    sps = plant["steps"] / plant["wall_s"]
    return {"form": form, "steps": plant["steps"], "wall_s": plant["wall_s"], "steps_per_s": sps,
            "rtf": sps / RATE_HZ, "deliveries_per_step": total / plant["steps"],
            "cpu_us_per_step": 1e6 * sum(r["cpu_s"] for r in results) / plant["steps"],
            "clock_deliveries_share": clock / total if total else 0.0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--forms", default=",".join(FORMS[:3]))
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--node", default=None, help=argparse.SUPPRESS)  # a skeleton process (internal)
    ap.add_argument("--sim-time", type=int, default=1, help=argparse.SUPPRESS)
    ap.add_argument("--raw", type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument("--result", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--timeout", type=float, default=120.0, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.node:
        return run_process(args.node.split(","), args.steps, bool(args.sim_time), args.result, args.timeout,
                           bool(args.raw))
    out = {}
    for form in [f for f in args.forms.split(",") if f]:
        r = run_skeleton(form, args.steps)
        out[form] = r
        print(f"skeleton {form:18s}: {r['steps_per_s']:7.0f} steps/s, RTF {r['rtf']:5.1f}x at 100 Hz, "
              f"{r['deliveries_per_step']:.1f} deliveries/step ({100 * r['clock_deliveries_share']:.0f} % /clock), "
              f"CPU {r['cpu_us_per_step']:.0f} us/step (all processes)")
    print(json.dumps(out, sort_keys=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

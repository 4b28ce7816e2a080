"""Helper process of tests/test_msgs_dds.py: publish or receive every hhbus_msgs type over DDS.

    python tests/dds_roundtrip_node.py pub   # fills one message of each type, publishes it,
                                             # prints {"sent": ..., "defaults": ...} as JSON,
                                             # then stays up until its stdin is closed
    python tests/dds_roundtrip_node.py sub   # waits for all of them, prints {"received": ...}

Run under tools/env.sh (ROS environment). Both sides wait for discovery by matched
endpoints (get_subscription_count / get_publisher_count) with a deadline, never a sleep.
QoS: reliable, transient local, depth 1, so a message published right after matching
still reaches a reader whose own side of the match completes a little later.
"""
from __future__ import annotations

import importlib
import json
import math
import os
import select
import sys
import time

import rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosidl_parser.definition import (AbstractNestedType, AbstractString, Array, BasicType,
                                      NamespacedType)

TYPES = (
    ("hhbus_msgs.msg", "CycleReference"),
    ("hhbus_msgs.msg", "PlantState"),
    ("hhbus_msgs.msg", "DriverCommand"),
    ("hhbus_msgs.msg", "HstCommand"),
    ("diagnostic_msgs.msg", "DiagnosticArray"),
    ("rosgraph_msgs.msg", "Clock"),
)
QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                 reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
DEADLINE_S = float(os.environ.get("HHBUS_TEST_DEADLINE_S", "30"))


def message_class(module: str, name: str):
    return getattr(importlib.import_module(module), name)


def topic(name: str) -> str:
    return f"/hhbus_test/{name}"


def _value(slot, k: int):
    """A distinct, non-default, exactly representable value for a field of type `slot`."""
    if isinstance(slot, BasicType):
        t = slot.typename
        if t in ("double", "float", "long double"):
            return 1.25 * k + 0.125
        if t == "boolean":
            return k % 2 == 1
        if t == "octet":
            return bytes([k % 250 + 1])
        if t in ("char", "uint8"):
            return k % 250 + 1
        if t == "int8":
            return -(k % 120) - 1
        if t == "uint16":
            return 40000 + k
        if t == "int16":
            return -20000 - k
        if t == "uint32":
            return 2**31 + k
        if t == "int32":
            return -(2**30) - k
        if t == "uint64":
            return 2**40 + k
        if t == "int64":
            return -(2**40) - k
        raise NotImplementedError(f"basic type {t}")
    if isinstance(slot, AbstractString):
        return f"Bogotá-{k}"
    if isinstance(slot, NamespacedType):
        return fill(message_class(".".join(slot.namespaces), slot.name), k)
    if isinstance(slot, AbstractNestedType) and not isinstance(slot, Array):
        return [_value(slot.value_type, 10 * k + j) for j in range(2)]
    raise NotImplementedError(f"field type {slot!r}")


def fill(cls, seed: int):
    """A message of type `cls` with every field set from `seed` (recursively)."""
    msg = cls()
    for i, (name, slot) in enumerate(zip(cls.get_fields_and_field_types(), cls.SLOT_TYPES)):
        setattr(msg, name, _value(slot, 100 * seed + i + 1))
    return msg


def plain(msg):
    """Message -> JSON-able nested dict (NaN and inf as strings)."""
    if hasattr(msg, "get_fields_and_field_types"):
        return {name: plain(getattr(msg, name)) for name in msg.get_fields_and_field_types()}
    if isinstance(msg, (bytes, bytearray)):
        return list(msg)
    if isinstance(msg, float):
        return repr(msg) if not math.isfinite(msg) else msg
    if isinstance(msg, (list, tuple)) or type(msg).__name__ == "array":
        return [plain(v) for v in msg]
    if hasattr(msg, "tolist"):
        return msg.tolist()
    return msg


def sample_messages() -> dict:
    out = {}
    for seed, (module, name) in enumerate(TYPES, start=1):
        msg = fill(message_class(module, name), seed)
        if name == "HstCommand":
            msg.reference_emotor_speed = float("nan")  # documented: NaN when the map has none
        out[name] = msg
    return out


def _wait(predicate, what: str) -> float:
    t0 = time.monotonic()
    while not predicate():
        if time.monotonic() - t0 > DEADLINE_S:
            raise TimeoutError(f"{what} not within {DEADLINE_S} s")
        time.sleep(0.01)  # polling interval of a condition with a deadline, not a fixed wait
    return time.monotonic() - t0


def publisher_main(node) -> dict:
    msgs = sample_messages()
    pubs = {name: node.create_publisher(type(msg), topic(name), QOS) for name, msg in msgs.items()}
    discovery_s = _wait(lambda: all(p.get_subscription_count() >= 1 for p in pubs.values()),
                        "a subscription on every test topic")
    for name, msg in msgs.items():
        pubs[name].publish(msg)
    acked = all(p.wait_for_all_acked(rclpy.duration.Duration(seconds=DEADLINE_S))
                for p in pubs.values())
    defaults = {name: plain(type(msg)()) for name, msg in msgs.items()}
    result = {"sent": {n: plain(m) for n, m in msgs.items()}, "defaults": defaults,
              "discovery_s": discovery_s, "acked": acked}
    print(json.dumps(result), flush=True)
    # Stay up (the writer keeps the samples) until the test closes our stdin.
    ready, _, _ = select.select([sys.stdin], [], [], DEADLINE_S)
    if ready:
        sys.stdin.read()
    return result


def subscriber_main(node) -> dict:
    received: dict = {}
    subs = []
    for module, name in TYPES:
        cls = message_class(module, name)
        subs.append(node.create_subscription(
            cls, topic(name), lambda msg, name=name: received.setdefault(name, plain(msg)), QOS))
    discovery_s = _wait(lambda: all(s.get_publisher_count() >= 1 for s in subs),
                        "a publisher on every test topic")
    t0 = time.monotonic()
    while len(received) < len(TYPES):
        if time.monotonic() - t0 > DEADLINE_S:
            missing = sorted({n for _, n in TYPES} - set(received))
            raise TimeoutError(f"no message on {missing} within {DEADLINE_S} s")
        rclpy.spin_once(node, timeout_sec=0.1)
    result = {"received": received, "discovery_s": discovery_s,
              "receive_s": time.monotonic() - t0}
    print(json.dumps(result), flush=True)
    return result


def main(argv: list[str]) -> int:
    if len(argv) != 2 or argv[1] not in ("pub", "sub"):
        print("usage: dds_roundtrip_node.py pub|sub", file=sys.stderr)
        return 2
    rclpy.init()
    node = rclpy.create_node(f"hhbus_test_{argv[1]}")
    try:
        (publisher_main if argv[1] == "pub" else subscriber_main)(node)
    except TimeoutError as exc:
        print(f"dds_roundtrip_node {argv[1]}: {exc}", file=sys.stderr)
        return 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))

"""Replay a recorded bag onto the graph: ``./hhbus replay BAG [--topics ...] [--rate X]``.

Publishes the bag's messages (the recorded CDR bytes, unchanged) with their original timing
(log time = the messages' header stamps) scaled by 1/X, in bag order, optionally only some
topics. /clock is republished from the bag when it holds it, so nodes with use_sim_time follow
the replayed time. Before the first message it waits until every replayed topic has at least
``wait_subscribers`` matched subscriptions (default 1), so nothing is lost to discovery.

Open-loop testing: replay /hhbus/plant/state into a controller node alone and compare its
commands with the recorded ones (tests/test_graph_replay.py).
"""
from __future__ import annotations

import time

import rclpy
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor

from hhbus_common.errors import ArgumentError
from hhbus_bringup.bag import TOPIC_TYPES, BagError, bag_dir, read_raw, topic_counts
from hhbus_bringup.bag_check import verify_mcap
from hhbus_bringup.recorder_node import message_class
from hhbus_node_shell.qos import graph_qos


REPLAY_SETTLE_S = 0.5  # s after the subscriptions matched before the first message
#: s the replay waits, after its last message, for every subscriber to acknowledge every message.
#: A reliable sample lost in transport (a starved reader's socket buffer full) is resent at the
#: writer's next heartbeat; leaving earlier destroys the writer with the repair still due, and the
#: subscriber never sees the tail of the bag (a CI run once lost a controller's last 191 states).
REPLAY_ACK_TIMEOUT_S = 30.0


def replay(bag, topics=None, rate: float = 1.0, wait_subscribers: int = 1, discovery_timeout_s: float = 30.0,
           progress=None, domain_id: int | None = None,
           ack_timeout_s: float = REPLAY_ACK_TIMEOUT_S) -> dict[str, int]:
    """Republish ``bag``; returns the number of messages published per topic, once every matched
    subscriber has acknowledged all of them (a BagError naming the topics when one has not within
    ``ack_timeout_s``)."""
    if not (rate > 0):
        raise ArgumentError(f"argument --rate: {rate!r} must be > 0 (1 = original timing)")
    available = topic_counts(bag)
    # all or nothing: a damaged chunk is found before the first message goes out, not half-way
    for mcap in sorted(bag_dir(bag).glob("*.mcap")):
        verify_mcap(mcap)
    wanted = list(available) if not topics else list(topics)
    unknown = [t for t in wanted if t not in available]
    if unknown:
        raise ArgumentError(f"argument --topics: {', '.join(unknown)} not in {bag} "
                            f"(it holds {', '.join(sorted(available))})")
    for t in wanted:
        if t not in TOPIC_TYPES:
            raise BagError(f"{bag}: topic {t} has no known type")
    own_context = not rclpy.ok()
    if own_context:
        rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO, domain_id=domain_id)
    node = rclpy.create_node("hhbus_replay")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    sent = {t: 0 for t in wanted}
    try:
        pubs = {t: node.create_publisher(message_class(TOPIC_TYPES[t]), t, graph_qos()) for t in wanted}
        deadline = time.monotonic() + discovery_timeout_s
        # /clock and /diagnostics may have no listener; the topics under /hhbus must
        must_match = [t for t in wanted if t.startswith("/hhbus/")] or wanted
        while any(pubs[t].get_subscription_count() < wait_subscribers for t in must_match):
            if time.monotonic() > deadline:
                missing = [t for t in must_match if pubs[t].get_subscription_count() < wait_subscribers]
                raise BagError(f"replay: no subscriber matched {', '.join(missing)} within {discovery_timeout_s:g} s")
            executor.spin_once(timeout_sec=0.02)
        # the subscribers' side of the match lags ours (asymmetric discovery): settle as the
        # graph's DiscoveryGate does, else the first samples can be lost
        settle_end = time.monotonic() + REPLAY_SETTLE_S
        while time.monotonic() < settle_end:
            executor.spin_once(timeout_sec=0.02)
        t0_wall = None
        t0_bag = None
        for topic, _msgtype, ts, data in read_raw(bag, wanted):
            if t0_wall is None:
                t0_wall, t0_bag = time.monotonic(), ts
            due = t0_wall + (ts - t0_bag) * 1e-9 / rate
            while True:
                left = due - time.monotonic()
                if left <= 0:
                    break
                executor.spin_once(timeout_sec=min(left, 0.05))
            pubs[topic].publish(data)
            sent[topic] += 1
            if progress is not None:
                progress(topic, ts)
        ack_deadline = time.monotonic() + ack_timeout_s
        unacked = [t for t, pub in pubs.items()
                   if not pub.wait_for_all_acked(Duration(seconds=max(ack_deadline - time.monotonic(), 0.0)))]
        if unacked:
            raise BagError(f"replay: the subscribers of {', '.join(unacked)} did not acknowledge every message "
                           f"within {ack_timeout_s:g} s of the last one; they may have missed some")
    finally:
        node.destroy_node()
        if own_context:
            rclpy.try_shutdown()
    return sent

"""The discovery gate: publications wait until every expected endpoint has matched."""
from __future__ import annotations

import time
from typing import Callable

from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node

GATE_SETTLE_S = 0.25  # s the gate stays closed after every endpoint matched (see DiscoveryGate._poll)
NAME_WAIT_S = 1.0  # s a refusal waits for a stranger's node name (ros_discovery_info lags its endpoints)
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"


class DiscoveryGate:
    """Holds publications until every publisher has matched its expected subscriptions.

    Reliable volatile DDS delivers a sample to every subscription its writer had matched when
    the sample was written. The launcher (or a node's YAML) gives each publisher the number of
    subscriptions it must see (e.g. the plant state: driver, hst_ctrl, cycle, recorder); until
    then ``publish`` queues, and a 10 ms steady timer flushes the queue once all are matched.
    Once open the gate costs one attribute test per publish. It also counts every message sent
    per topic (the counting test compares those counts with the bag).

    Strangers (``refuse_strangers``, set by the launcher, which knows its graph exactly): an
    endpoint count above the expected one (another graph, a stray node on a joined domain) keeps
    the gate shut and calls the ``on_stranger`` callbacks with a message naming the topic and the
    endpoints found; the node then ends with exit 2 before its first step. After the gate opened,
    a 0.2 s steady watch reports any endpoint that matches later (``strangers``): the node shows
    it on /diagnostics (ERROR). rclpy's EventsExecutor in these wheels cannot deliver message
    info (the publisher's GID) to a callback, so a late stranger is detected by its endpoint,
    not by its messages.

    A domain the run joins (``--domain N``) may hold participants from before the run started; the
    run's own endpoints can all match (a composed graph matches within its own participant at
    once) before DDS has discovered those. ``discovery_window_s`` (set by the launcher for a joined
    domain) keeps the gate shut that long after the node started, so the strangers already on the
    domain are seen at the gate, not after it.
    """

    def __init__(self, node: Node):
        self.node = node
        self._pubs: list[tuple] = []  # (publisher, expected, topic)
        self._subs: list[tuple] = []  # (subscription, expected, topic)
        self.open = False
        self._queue: list[tuple] = []
        self.sent: dict[str, int] = {}
        self._topic: dict = {}  # publisher -> its topic name (Publisher.topic_name asks rcl each time)
        self.opened_at: float | None = None
        self._on_open: list[Callable[[], None]] = []
        self._all_matched_at: float | None = None
        self.refuse_strangers = False
        self.strangers: dict[str, list[str]] = {}  # topic -> endpoints matched after the gate opened
        self._on_stranger: list[Callable[[str], None]] = []
        self._known: dict[str, set[str]] = {}  # topic -> endpoint descriptions present at the gate
        self._refused = False
        self.discovery_window_s = 0.0  # s after start before the gate may open (a joined domain)
        self.held = False  # a managed node's gate stays shut until the node is active (GraphNode)
        self._started_at = time.monotonic()
        self._excess_since: float | None = None
        self._timer = node.create_timer(0.01, self._poll, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._watch = None

    def add_publisher(self, publisher, expected: int):
        self._pubs.append((publisher, int(expected), publisher.topic_name))
        self._topic[publisher] = publisher.topic_name
        self.sent.setdefault(publisher.topic_name, 0)
        return publisher

    def add_subscription(self, subscription, expected: int):
        self._subs.append((subscription, int(expected), subscription.topic_name))
        return subscription

    def on_open(self, callback: Callable[[], None]) -> None:
        if self.open:
            callback()
        else:
            self._on_open.append(callback)

    def release(self) -> None:
        """A managed node became active: the gate may open, GATE_SETTLE_S after every expected endpoint
        matched from now on (endpoints created at configure may have matched before any poll)."""
        self.held = False
        self._all_matched_at = None

    def on_stranger(self, callback: Callable[[str], None]) -> None:
        self._on_stranger.append(callback)

    def _endpoints(self, topic: str, kind: str) -> list[str]:
        """'<namespace>/<node> (gid ...)' of every publisher or subscription on ``topic``."""
        infos = (self.node.get_publishers_info_by_topic(topic) if kind == "publishers"
                 else self.node.get_subscriptions_info_by_topic(topic))
        out = []
        for info in infos:
            ns = info.node_namespace.rstrip("/")
            gid = bytes(info.endpoint_gid).hex()[:16]
            out.append(f"{ns}/{info.node_name or '?'} (gid {gid})")
        return sorted(out)

    def excess(self) -> list[str]:
        """One line per endpoint kind and topic with more endpoints than the graph expects."""
        out = []
        for pub, expected, topic in self._pubs:
            n = pub.get_subscription_count()
            if n > expected:
                out.append(f"{topic}: {n} subscriptions, the graph expects {expected}: "
                           + ", ".join(self._endpoints(topic, "subscriptions")))
        for sub, expected, topic in self._subs:
            n = sub.get_publisher_count()
            if n > expected:
                out.append(f"{topic}: {n} publishers, the graph expects {expected}: "
                           + ", ".join(self._endpoints(topic, "publishers")))
        return out

    def _snapshot(self) -> dict[str, set[str]]:
        known: dict[str, set[str]] = {}
        for _pub, _expected, topic in self._pubs:
            known.setdefault(topic, set()).update(self._endpoints(topic, "subscriptions"))
        for _sub, _expected, topic in self._subs:
            known.setdefault(topic, set()).update(self._endpoints(topic, "publishers"))
        return known

    def _watch_strangers(self) -> None:
        for pub, expected, topic in self._pubs:
            if pub.get_subscription_count() > expected:
                self._note_strangers(topic, self._endpoints(topic, "subscriptions"))
        for sub, expected, topic in self._subs:
            if sub.get_publisher_count() > expected:
                self._note_strangers(topic, self._endpoints(topic, "publishers"))

    def _note_strangers(self, topic: str, endpoints: list[str]) -> None:
        """Endpoints whose GID was not on ``topic`` at the gate are strangers; one noted before its
        node's name was known (ros_discovery_info lags the endpoint, over a second on a loaded
        machine) is renamed once the name arrives."""
        known = {_gid(e) for e in self._known.get(topic, set())}
        new = [e for e in endpoints if _gid(e) not in known]
        if new:
            seen = self.strangers.setdefault(topic, [])
            for e in new:
                same = next((i for i, s in enumerate(seen) if _gid(s) == _gid(e)), None)
                if same is None:
                    seen.append(e)
                elif UNKNOWN_NODE in seen[same] and UNKNOWN_NODE not in e:
                    seen[same] = e

    def strangers_unnamed(self) -> bool:
        """Whether a stranger is still known by its GID only (its node's name has not arrived)."""
        return any(UNKNOWN_NODE in e for seen in self.strangers.values() for e in seen)

    def missing(self) -> list[str]:
        out = []
        for pub, expected, topic in self._pubs:
            n = pub.get_subscription_count()
            if n < expected:
                out.append(f"{topic}: {n}/{expected} subscriptions matched")
        for sub, expected, topic in self._subs:
            n = sub.get_publisher_count()
            if n < expected:
                out.append(f"{topic}: {n}/{expected} publishers matched")
        return out

    def _poll(self):
        if self.open:
            self._timer.cancel()
            return
        if self._refused:
            return
        now = time.monotonic()
        if self.refuse_strangers:
            excess = self.excess()
            if not excess:
                self._excess_since = None
            elif UNKNOWN_NODE in "".join(excess) and now - (self._excess_since or now) < NAME_WAIT_S:
                # the endpoint is known before its node's name: wait a little to name the stranger
                self._excess_since = self._excess_since or now
                return
            else:
                self._refused = True
                self._timer.cancel()
                message = "unexpected endpoints (another graph or a stray node): " + "; ".join(excess)
                for cb in self._on_stranger:
                    cb(message)
                return
        if self.missing():
            self._all_matched_at = None
            return
        # DDS discovery is asymmetric: this writer sees a reader matched a little before that
        # reader has matched this writer, and a sample sent in between is lost. Opening the gate
        # GATE_SETTLE_S after everything matched covers that (localhost SEDP: ~10 ms); the plant's
        # and the cycle node's resend covers whatever is left.
        if self._all_matched_at is None:
            self._all_matched_at = now
        if (now - self._all_matched_at < GATE_SETTLE_S or now - self._started_at < self.discovery_window_s
                or self.held):
            return
        self.open = True
        self.opened_at = time.monotonic()
        self._timer.cancel()
        if self.refuse_strangers:
            self._known = self._snapshot()
            self._watch = self.node.create_timer(0.2, self._watch_strangers,
                                                 clock=Clock(clock_type=ClockType.STEADY_TIME))
        queue, self._queue = self._queue, []
        for pub, msg in queue:
            self._publish(pub, msg)
        callbacks, self._on_open = self._on_open, []
        for cb in callbacks:
            cb()

    def _publish(self, pub, msg):
        pub.publish(msg)
        self.sent[self._topic[pub]] += 1

    def publish(self, pub, msg) -> None:
        if self.open:
            pub.publish(msg)
            self.sent[self._topic[pub]] += 1
        else:
            self._queue.append((pub, msg))

    def wait_for_acks(self, timeout_s: float = 2.0) -> None:
        for pub, _expected, _topic in self._pubs:
            try:
                pub.wait_for_all_acked(Duration(seconds=timeout_s))
            except Exception:  # noqa: BLE001 - best effort at shutdown
                pass


def _gid(endpoint: str) -> str:
    """The GID of an endpoint description '<namespace>/<node> (gid ...)'."""
    return endpoint.rpartition("(gid ")[2]

"""The DDS QoS events of a node's topics: deadlines missed, liveliness lost, incompatible QoS
(issue 28: the realtime watchdog on DDS deadline and liveliness QoS, docs/realtime.md).

A ``QosWatch`` hands rclpy the event callbacks of each watched subscription and publisher
(``SubscriptionEventCallbacks`` / ``PublisherEventCallbacks``, the ``event_callbacks=`` of
``create_subscription`` / ``create_publisher``) and keeps, per topic, what DDS reported:

- ``deadline_missed``: the requested deadline of a subscription missed (no sample within the
  deadline), the running total DDS counts;
- ``offered_deadline_missed``: the offered deadline of a publisher missed (this node did not publish);
- ``alive`` / ``liveliness_lost``: the publishers of a subscription's topic alive now, and how often one
  was lost (its participant did not assert liveliness within the lease: the process died or froze);
- ``incompatible``: a publisher whose QoS cannot match a subscription (e.g. no deadline offered), or
  the reverse: such an endpoint never delivers a sample here.

The callbacks run on the executor's thread and only count; the node decides what a count means
(the plant: its safe state, hhbus_plant.plant_node). ``values()`` are the flat /diagnostics keys.
"""
from __future__ import annotations

from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks


class QosWatch:
    """Counts of the DDS deadline, liveliness and incompatible-QoS events per topic."""

    def __init__(self):
        self.deadline_missed: dict[str, int] = {}
        self.offered_deadline_missed: dict[str, int] = {}
        self.alive: dict[str, int] = {}
        self.liveliness_lost: dict[str, int] = {}
        self.incompatible: dict[str, int] = {}
        self.watched: list[str] = []

    def subscription(self, topic: str) -> SubscriptionEventCallbacks:
        """The event callbacks of a subscription on ``topic``: requested deadline, liveliness changed,
        requested incompatible QoS."""
        self.watched.append(topic)
        self.deadline_missed.setdefault(topic, 0)
        self.liveliness_lost.setdefault(topic, 0)

        def on_deadline(info) -> None:
            self.deadline_missed[topic] = int(info.total_count)

        def on_liveliness(info) -> None:
            self.alive[topic] = int(info.alive_count)
            if info.not_alive_count_change > 0:
                self.liveliness_lost[topic] += int(info.not_alive_count_change)

        def on_incompatible(info) -> None:
            self.incompatible[topic] = int(info.total_count)

        return SubscriptionEventCallbacks(deadline=on_deadline, liveliness=on_liveliness,
                                          incompatible_qos=on_incompatible)

    def publisher(self, topic: str) -> PublisherEventCallbacks:
        """The event callbacks of a publisher on ``topic``: offered deadline, offered incompatible QoS."""
        self.offered_deadline_missed.setdefault(topic, 0)

        def on_deadline(info) -> None:
            self.offered_deadline_missed[topic] = int(info.total_count)

        def on_incompatible(info) -> None:
            self.incompatible[topic] = int(info.total_count)

        return PublisherEventCallbacks(deadline=on_deadline, incompatible_qos=on_incompatible)

    def lost(self, topic: str) -> bool:
        """True when every publisher of ``topic`` that was alive has lost its liveliness."""
        return self.alive.get(topic, 1) == 0 and self.liveliness_lost.get(topic, 0) > 0

    def values(self) -> dict:
        """Flat /diagnostics values: ``qos.deadline_missed:<topic>`` (count) and the like."""
        out: dict = {}
        for key, counts in (("deadline_missed", self.deadline_missed), ("liveliness_lost", self.liveliness_lost),
                            ("alive", self.alive), ("offered_deadline_missed", self.offered_deadline_missed),
                            ("incompatible_qos", self.incompatible)):
            out.update({f"qos.{key}:{topic}": int(n) for topic, n in sorted(counts.items())})
        return out

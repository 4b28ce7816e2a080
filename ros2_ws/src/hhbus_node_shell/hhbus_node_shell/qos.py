"""The QoS of every graph topic (reliable, volatile, keep-last), and in realtime the watchdog's
DDS deadline and liveliness (issue 28, docs/realtime.md#the-dds-watchdog-deadline-and-liveliness-qos)."""
from __future__ import annotations

from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy

#: History depth of every graph topic. In lockstep at most ``lookahead + 1`` messages per topic
#: are outstanding between handshake partners; the depth is for the recorder, which is not part
#: of the handshake and may lag: reliable keep-last only drops a sample once ``QOS_DEPTH`` newer
#: ones are unacknowledged (10,000 messages = 5 s of lockstep at 2,000 steps/s, 10 s of realtime
#: at 1 kHz), which the recorder never falls behind by.
QOS_DEPTH = 10000
#: the shortest liveliness lease (s): rmw_fastrtps asserts AUTOMATIC liveliness every 2/3 of the
#: lease per participant, so a lease of a few periods at 1-2 kHz (1.5-3 ms) would send a WLP
#: message every 1-2 ms from each process; 20 ms is two periods at 100 Hz
LIVELINESS_MIN_LEASE_S = 0.02


def graph_qos(depth: int = QOS_DEPTH) -> QoSProfile:
    """Reliable, volatile, keep-last ``depth``: the QoS of every /hhbus topic, /clock and /diagnostics."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def liveliness_lease_s(period_s: float, periods: float) -> float:
    """The AUTOMATIC liveliness lease of the realtime watchdog: ``periods`` periods, at least
    LIVELINESS_MIN_LEASE_S."""
    return max(period_s * periods, LIVELINESS_MIN_LEASE_S)


def watchdog_qos(period_s: float, periods: float, depth: int = QOS_DEPTH) -> QoSProfile:
    """graph_qos plus the realtime watchdog: a DDS ``deadline`` of ``periods`` periods (a topic
    published once per period misses it when ``periods`` periods pass without a sample) and
    AUTOMATIC ``liveliness`` with the lease ``liveliness_lease_s`` (the publishing participant is
    lost when its process dies or freezes that long). ``periods`` <= 0: graph_qos.

    A reader's requested deadline and lease must be at least its writer's offered ones, or the two
    do not match (DDS request/offer): every node of a realtime run gets the same ``periods``."""
    qos = graph_qos(depth)
    if periods > 0:
        qos.deadline = Duration(nanoseconds=int(round(period_s * periods * 1e9)))
        qos.liveliness = LivelinessPolicy.AUTOMATIC
        qos.liveliness_lease_duration = Duration(nanoseconds=int(round(liveliness_lease_s(period_s, periods) * 1e9)))
    return qos

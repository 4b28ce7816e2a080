"""Shared shell of the hhbus node modules (the only non-``*_node.py`` module here that imports rclpy).

It lives in ``hhbus_plant`` because that is the base package every node package depends on
(``hhbus_driver``, ``hhbus_hst_ctrl`` and ``hhbus_bringup`` import it; the dependency direction
of docs/ARCHITECTURE.md forbids the plant importing bringup). No physics here: topic names, QoS,
sample <-> message copying (generic, by ``dataclasses.fields``), the discovery gate that holds
publications until the expected subscriptions are matched, /diagnostics helpers, per-topic send
counters and the ``main()`` runner every node uses (rclpy init/shutdown, signals, exit status).
"""
from __future__ import annotations

import json
import math
import os
import signal
import struct
import sys
import time
from dataclasses import fields
from pathlib import Path
from typing import Callable

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

# --------------------------------------------------------------------------------------- topics
TOPIC_REFERENCE = "/hhbus/cycle/reference"
TOPIC_STATE = "/hhbus/plant/state"
TOPIC_DRIVER = "/hhbus/driver/command"
TOPIC_HST = "/hhbus/hst/command"
TOPIC_CLOCK = "/clock"
TOPIC_DIAGNOSTICS = "/diagnostics"

#: ROS type names of every topic the graph uses (the recorder and replay use this table).
TOPIC_TYPES = {
    TOPIC_REFERENCE: "hhbus_msgs/msg/CycleReference",
    TOPIC_STATE: "hhbus_msgs/msg/PlantState",
    TOPIC_DRIVER: "hhbus_msgs/msg/DriverCommand",
    TOPIC_HST: "hhbus_msgs/msg/HstCommand",
    TOPIC_CLOCK: "rosgraph_msgs/msg/Clock",
    TOPIC_DIAGNOSTICS: "diagnostic_msgs/msg/DiagnosticArray",
}

# ------------------------------------------------------------------------------------------ QoS
#: History depth of every graph topic. In lockstep at most ``lookahead + 1`` messages per topic
#: are outstanding between handshake partners; the depth is for the recorder, which is not part
#: of the handshake and may lag: reliable keep-last only drops a sample once ``QOS_DEPTH`` newer
#: ones are unacknowledged (10,000 messages = 5 s of lockstep at 2,000 steps/s, 10 s of realtime
#: at 1 kHz), which the recorder never falls behind by.
QOS_DEPTH = 10000


def graph_qos(depth: int = QOS_DEPTH) -> QoSProfile:
    """Reliable, volatile, keep-last ``depth``: the QoS of every /hhbus topic, /clock and /diagnostics."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


# ------------------------------------------------------------------------------------- samples
_FIELDS_CACHE: dict[type, tuple[str, ...]] = {}


def _names(sample_type) -> tuple[str, ...]:
    names = _FIELDS_CACHE.get(sample_type)
    if names is None:
        names = tuple(f.name for f in fields(sample_type))
        _FIELDS_CACHE[sample_type] = names
    return names


_CASTS: dict[tuple[type, str], Callable] = {}


_INT_RANGES = {"uint8": (0, 2**8 - 1), "uint16": (0, 2**16 - 1), "uint32": (0, 2**32 - 1),
               "uint64": (0, 2**64 - 1), "int8": (-2**7, 2**7 - 1), "int16": (-2**15, 2**15 - 1),
               "int32": (-2**31, 2**31 - 1), "int64": (-2**63, 2**63 - 1), "byte": (0, 255), "char": (0, 255)}


def _int_cast(msg_type, name: str, lo: int, hi: int):
    def cast(value):
        v = int(value)
        if not lo <= v <= hi:  # the rosidl setters do not check ranges: serialisation would wrap
            raise ValueError(f"{msg_type.__name__}.{name} = {v} is outside {lo}..{hi}")
        return v
    return cast


def _cast_for(msg, name: str):
    kind = type(msg).get_fields_and_field_types().get(name, "")
    if kind == "boolean":
        return bool
    if kind in _INT_RANGES:
        return _int_cast(type(msg), name, *_INT_RANGES[kind])
    return float


def sample_to_msg(sample, msg, stamp: Time | None = None):
    """Copy every field of a ``hhbus_plant.signals`` sample into the ROS message ``msg``.

    Integers outside the field's range raise ValueError (rosidl would wrap them silently)."""
    for name in _names(type(sample)):
        value = getattr(sample, name)
        key = (type(msg), name)
        cast = _CASTS.get(key)
        if cast is None:
            cast = _CASTS[key] = _cast_for(msg, name)
        setattr(msg, name, cast(value))
    if stamp is not None:
        msg.header.stamp = stamp
    return msg


def msg_to_sample(msg, sample_type):
    """Build a ``hhbus_plant.signals`` sample from the same-named fields of a ROS message."""
    return sample_type(**{name: getattr(msg, name) for name in _names(sample_type)})


def time_msg(t_seconds: float) -> Time:
    """builtin_interfaces/Time of a simulated time in seconds (rounded to the nanosecond)."""
    ns = int(round(t_seconds * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def stamp_of(step: int, dt: float) -> Time:
    """The stamp of lockstep step k: t_k = k * dt, computed from integers so it never drifts."""
    dt_ns = int(round(dt * 1e9))
    ns = step * dt_ns
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def all_finite(sample) -> bool:
    for name in _names(type(sample)):
        v = getattr(sample, name)
        if isinstance(v, float) and not math.isfinite(v):
            return False
    return True


# ------------------------------------------------------------------ CDR peeks (no deserialising)
def cdr_stamp_ns(data: bytes) -> int:
    """Nanoseconds of the leading builtin_interfaces/Time of a CDR message.

    Every graph message starts with a std_msgs/Header (or, /clock, the Time itself), so the
    stamp sits right after the 4-byte encapsulation header; byte 1 gives the endianness.
    """
    fmt = "<iI" if data[1] == 1 else ">iI"
    sec, nsec = struct.unpack_from(fmt, data, 4)
    return sec * 1_000_000_000 + nsec


def cdr_header_end(data: bytes) -> int:
    """Offset (from the CDR body start) right after std_msgs/Header (stamp + frame_id string)."""
    fmt = "<I" if data[1] == 1 else ">I"
    (strlen,) = struct.unpack_from(fmt, data, 4 + 8)
    return 8 + 4 + strlen


def cdr_step_and_time(data: bytes) -> tuple[int, float]:
    """(step, time) of a serialized hhbus_msgs/PlantState without deserialising it."""
    end = cdr_header_end(data)
    off = (end + 7) & ~7
    fmt = "<Qd" if data[1] == 1 else ">Qd"
    return struct.unpack_from(fmt, data, 4 + off)


def cdr_step(data: bytes) -> int:
    """``step`` (the uint64 right after the header) of any serialized hhbus_msgs message."""
    end = cdr_header_end(data)
    off = (end + 7) & ~7
    return struct.unpack_from("<Q" if data[1] == 1 else ">Q", data, 4 + off)[0]


# ----------------------------------------------------------------------------- discovery gate
GATE_SETTLE_S = 0.25  # s the gate stays closed after every endpoint matched (see DiscoveryGate._poll)


class DiscoveryGate:
    """Holds publications until every publisher has matched its expected subscriptions.

    Reliable volatile DDS delivers a sample to every subscription its writer had matched when
    the sample was written. The launcher (or a node's YAML) gives each publisher the number of
    subscriptions it must see (e.g. the plant state: driver, hst_ctrl, cycle, recorder); until
    then ``publish`` queues, and a 10 ms steady timer flushes the queue once all are matched.
    Once open the gate costs one attribute test per publish. It also counts every message sent
    per topic (the counting test compares those counts with the bag).
    """

    def __init__(self, node: Node):
        self.node = node
        self._pubs: list[tuple] = []  # (publisher, expected, topic)
        self._subs: list[tuple] = []  # (subscription, expected, topic)
        self.open = False
        self._queue: list[tuple] = []
        self.sent: dict[str, int] = {}
        self.opened_at: float | None = None
        self._on_open: list[Callable[[], None]] = []
        self._all_matched_at: float | None = None
        self._timer = node.create_timer(0.01, self._poll, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def add_publisher(self, publisher, expected: int):
        self._pubs.append((publisher, int(expected), publisher.topic_name))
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
        if self.missing():
            self._all_matched_at = None
            return
        # DDS discovery is asymmetric: this writer sees a reader matched a little before that
        # reader has matched this writer, and a sample sent in between is lost. Opening the gate
        # GATE_SETTLE_S after everything matched covers that (localhost SEDP: ~10 ms); the plant's
        # and the cycle node's resend covers whatever is left.
        now = time.monotonic()
        if self._all_matched_at is None:
            self._all_matched_at = now
        if now - self._all_matched_at < GATE_SETTLE_S:
            return
        self.open = True
        self.opened_at = time.monotonic()
        self._timer.cancel()
        queue, self._queue = self._queue, []
        for pub, msg in queue:
            self._publish(pub, msg)
        callbacks, self._on_open = self._on_open, []
        for cb in callbacks:
            cb()

    def _publish(self, pub, msg):
        pub.publish(msg)
        self.sent[pub.topic_name] += 1

    def publish(self, pub, msg) -> None:
        if self.open:
            pub.publish(msg)
            self.sent[pub.topic_name] += 1
        else:
            self._queue.append((pub, msg))

    def wait_for_acks(self, timeout_s: float = 2.0) -> None:
        from rclpy.duration import Duration
        for pub, _expected, _topic in self._pubs:
            try:
                pub.wait_for_all_acked(Duration(seconds=timeout_s))
            except Exception:  # noqa: BLE001 - best effort at shutdown
                pass


# ------------------------------------------------------------------------------ diagnostics
LEVELS = {"ok": DiagnosticStatus.OK, "warn": DiagnosticStatus.WARN,
          "error": DiagnosticStatus.ERROR, "stale": DiagnosticStatus.STALE}


def diagnostic_array(stamp: Time, name: str, level: str, message: str, values: dict,
                     hardware_id: str = "hhbus") -> DiagnosticArray:
    arr = DiagnosticArray()
    arr.header.stamp = stamp
    st = DiagnosticStatus()
    st.level = LEVELS[level]
    st.name = name
    st.message = message
    st.hardware_id = hardware_id
    st.values = [KeyValue(key=str(k), value=_kv(v)) for k, v in values.items()]
    arr.status = [st]
    return arr


def _kv(v) -> str:
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (dict, list)):
        return json.dumps(v, sort_keys=True)
    return str(v)


def steady_clock() -> Clock:
    return Clock(clock_type=ClockType.STEADY_TIME)


def declare(node: Node, name: str, default):
    """declare_parameter + value in one call."""
    return node.declare_parameter(name, default).value


def expected_counts(node: Node, prefix: str, topics: dict[str, int]) -> dict[str, int]:
    """Declare ``<prefix>.<key>`` integer parameters (defaults ``topics``) and return their values."""
    return {key: int(declare(node, f"{prefix}.{key}", int(default))) for key, default in topics.items()}


# ---------------------------------------------------------------------------------- runner
class GraphNode(Node):
    """Base of the hhbus nodes: a done future (exit code), a gate, stats and diagnostics."""

    def __init__(self, name: str, **kwargs):
        super().__init__(name, **kwargs)
        self.done: Future = Future()
        self.gate = DiscoveryGate(self)
        self.stats_file = str(declare(self, "stats_file", ""))
        self.executor_name = str(declare(self, "executor", "events"))
        self._diag_pub = self.gate.add_publisher(
            self.create_publisher(DiagnosticArray, TOPIC_DIAGNOSTICS, graph_qos()),
            int(declare(self, "expected_subscribers.diagnostics", 0)))
        # a short steady timer so Python signal handlers run promptly even when the graph is idle
        self.create_timer(0.1, lambda: None, clock=steady_clock())
        # status on /diagnostics at 1 Hz (wall clock in both modes)
        self.create_timer(1.0, self.report_diagnostics, clock=steady_clock())

    def declare_rate(self) -> float:
        """The fixed step rate every node shares: parameter `rate_hz`, 10..1000 Hz (default 100)."""
        rate = float(declare(self, "rate_hz", 100.0))
        if not 10.0 <= rate <= 1000.0:
            raise ValueError(f"parameter 'rate_hz': {rate} is outside 10..1000 Hz")
        return rate

    def report_diagnostics(self) -> None:
        """The 1 Hz status; subclasses add their own values."""
        self.publish_diagnostic("ok" if self.gate.open else "warn",
                                "running" if self.gate.open else "waiting for discovery",
                                {**{f"sent:{t}": n for t, n in self.gate.sent.items()},
                                 **({} if self.gate.open else {"missing": self.gate.missing()})})

    # -- lifecycle
    def finish(self, code: int, reason: str = "") -> None:
        if reason:
            (self.get_logger().error if code else self.get_logger().info)(reason)
        if not self.done.done():
            self.done.set_result(int(code))

    def drain(self, executor) -> None:
        """Called after spinning ends, context alive, with the executor (the recorder drains here)."""

    def before_exit(self) -> None:
        """Called with the context still alive after spinning ends (subclasses drain/flush here)."""
        self.gate.wait_for_acks(1.0)

    def diagnostics_stamp(self) -> Time:
        return self.get_clock().now().to_msg()

    def publish_diagnostic(self, level: str, message: str, values: dict, stamp: Time | None = None):
        self.gate.publish(self._diag_pub, diagnostic_array(
            stamp if stamp is not None else self.diagnostics_stamp(),
            self.get_name(), level, message, values))

    def stats(self) -> dict:
        return {"node": self.get_name(), "sent": dict(self.gate.sent)}


def make_executor(name: str):
    if name == "events":
        from rclpy.experimental.events_executor import EventsExecutor
        return EventsExecutor()
    if name == "single":
        return SingleThreadedExecutor()
    raise ValueError(f"parameter 'executor': unknown executor {name!r} (expected 'events' or 'single')")


def run_node(factory: Callable[[], GraphNode], argv: list[str] | None = None) -> int:
    """The main() of every hhbus node: init, spin until done or SIGINT/SIGTERM, flush, shutdown.

    Exit status: the node's own code (0 done, non-zero fault), 0 when stopped by SIGINT/SIGTERM,
    2 on a parameter error, 1 on an unexpected exception.
    """
    argv = sys.argv if argv is None else argv
    rclpy.init(args=argv, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = None
    code = 0
    try:
        try:
            node = factory()
        except ValueError as exc:  # HhbusError and parameter errors: one line, status 2
            print(f"error: {exc}", file=sys.stderr)
            return 2

        def _stop(signum, _frame):
            node.finish(0, f"stopping on signal {signal.Signals(signum).name}")

        signal.signal(signal.SIGINT, _stop)
        signal.signal(signal.SIGTERM, _stop)
        # everything built at start-up (maps, fuzzy systems, plant) is long-lived: move it out of
        # the collector's view so a full collection never pauses a step
        import gc
        gc.collect()
        gc.freeze()
        executor = make_executor(node.executor_name)
        executor.add_node(node)
        try:
            if node.executor_name == "events":
                while not node.done.done():
                    executor.spin_once(timeout_sec=0.1)
            else:
                executor.spin_until_future_complete(node.done)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        code = node.done.result() if node.done.done() else 0
        try:
            node.drain(executor)
            node.before_exit()
        except Exception as exc:  # noqa: BLE001
            print(f"{node.get_name()}: error while finishing: {exc}", file=sys.stderr)
            code = code or 1
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 0
    finally:
        if node is not None:
            if node.stats_file:
                write_json_atomic(node.stats_file, {**node.stats(), "exit_code": code})
            try:
                node.destroy_node()
            except Exception:  # noqa: BLE001
                pass
        rclpy.try_shutdown()
    return code


def write_json_atomic(path: str | os.PathLike, data) -> None:
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
    tmp.replace(path)

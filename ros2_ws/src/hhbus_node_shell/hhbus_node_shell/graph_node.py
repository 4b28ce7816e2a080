"""GraphNode (the base of every hhbus node) and run_node (the main() every node uses):
rclpy init/shutdown, signals, executor choice, exit status, the stats file."""
from __future__ import annotations

import faulthandler
import gc
import signal
import sys
from typing import Callable

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.exceptions import InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental.events_executor import EventsExecutor
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.task import Future

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult

from hhbus_common.files import write_json_atomic
from hhbus_node_shell.conversions import time_of_ns
from hhbus_node_shell.diagnostics import diagnostic_array
from hhbus_node_shell.gate import DiscoveryGate
from hhbus_node_shell.parameters import MAX_RATE_HZ, check_runtime, descriptor, range_text, spec_of
from hhbus_node_shell.qos import graph_qos, watchdog_qos
from hhbus_node_shell.qos_watch import QosWatch
from hhbus_node_shell.topics import TOPIC_DIAGNOSTICS


def steady_clock() -> Clock:
    return Clock(clock_type=ClockType.STEADY_TIME)


def declare(node: Node, name: str, default):
    """declare_parameter + value in one call, with the parameter's descriptor (description with
    the unit, range, read-only: hhbus_node_shell.parameters); a value out of range is a ValueError."""
    try:
        return node.declare_parameter(name, default, descriptor(name, default)).value
    except InvalidParameterValueException:
        given = getattr(node, "_parameter_overrides", {}).get(name)
        value = given.value if given is not None else default
        raise ValueError(f"parameter {name!r}: {value} is outside {range_text(spec_of(name))} "
                         f"({spec_of(name).description})") from None


def expected_counts(node: Node, prefix: str, topics: dict[str, int]) -> dict[str, int]:
    """Declare ``<prefix>.<key>`` integer parameters (defaults ``topics``) and return their values."""
    return {key: int(declare(node, f"{prefix}.{key}", int(default))) for key, default in topics.items()}


#: the highest step rate of the graph (issue 29: a HIL rig closes its loops at 1-2 kHz): parameters.MAX_RATE_HZ
#: (imported above; graph_node.MAX_RATE_HZ stays)
#: exit status of a node that refused to start because of unexpected endpoints (a usage error)
EXIT_STRANGER = 2
#: how long a node that ends with a fault waits for its /diagnostics to be acknowledged (before_exit)
FAULT_DIAGNOSTIC_ACK_S = 10.0


class GraphNode(LifecycleNode):
    """Base of the hhbus nodes: a done future (exit code), a gate, stats and diagnostics.

    A managed (lifecycle) node (docs/ros_conventions.md#lifecycle-managed-nodes): the constructor
    reads the parameters, *configure* (unconfigured -> inactive) runs ``configure_node`` (what a node
    builds there: its endpoints and its core, or a failure with the reason, which leaves it
    unconfigured), *activate* (inactive -> active) lets its discovery gate open (the publications
    go out once every expected endpoint matched). Who triggers them: with ``lifecycle_managed`` (set
    by ./hhbus run) the launcher, over ``/<node>/change_state`` (what ``ros2 lifecycle set`` calls);
    without it (a node started by hand, the launch file: the fallback) the node itself, configure
    right after it is built (``run_nodes``) and activate when its gate opens. When the run is over
    ``run_nodes`` triggers *deactivate* and *cleanup*. ``/<node>/get_state`` answers where it is;
    ``lifecycle`` (the states passed) is in the stats file."""

    def __init__(self, name: str, **kwargs):
        super().__init__(name, **kwargs)
        self.lifecycle: list[str] = ["unconfigured"]
        self.done: Future = Future()
        # the stamp (ns) of the last message this node answered (a lockstep node has no clock of its
        # own: it takes time from the stamps it answers, issue 15); its diagnostics carry it
        self.last_input_stamp_ns: int | None = None
        self.gate = DiscoveryGate(self)
        self.gate.on_open(self._activate)  # first of the gate's callbacks: self-driven, activation is the gate opening
        # the launcher drives configure and activate (change_state); the gate opens only once active
        self.lifecycle_managed = bool(declare(self, "lifecycle_managed", False))
        self.gate.held = self.lifecycle_managed
        self.configure_error: str | None = None
        # `ros2 param set` / set_parameters: applied where safe, else refused with a reason (parameters.py)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        # the launcher knows its graph exactly: more endpoints than expected is a stranger
        self.gate.refuse_strangers = bool(declare(self, "refuse_strangers", False))
        self.gate.on_stranger(lambda message: self.finish(EXIT_STRANGER, message))
        # on a joined domain, participants from before the run must be discovered at the gate
        self.gate.discovery_window_s = float(declare(self, "discovery_window_s", 0.0))
        self.stats_file = str(declare(self, "stats_file", ""))
        # the DDS deadline / liveliness events of the topics between the nodes (realtime: declare_rate)
        self.qos_watch = QosWatch()
        self.watchdog_periods = 0.0
        self.topic_qos = graph_qos()
        self.executor_name = str(declare(self, "executor", "events"))
        self._diag_pub = self.gate.add_publisher(
            self.create_publisher(DiagnosticArray, TOPIC_DIAGNOSTICS, graph_qos()),
            int(declare(self, "expected_subscribers.diagnostics", 0)))
        # a short steady timer so Python signal handlers run promptly even when the graph is idle
        self.create_timer(0.1, lambda: None, clock=steady_clock())
        # status on /diagnostics at 1 Hz (wall clock in both modes)
        self.create_timer(1.0, self.report_diagnostics, clock=steady_clock())

    def declare_rate(self) -> float:
        """The fixed step rate every node shares: parameter `rate_hz`, 10..MAX_RATE_HZ (2000) Hz (default 100).

        With it `qos_deadline_periods` (0 = off, the lockstep default; ./hhbus run sets it in realtime):
        the topics between the nodes then carry the watchdog's DDS deadline and AUTOMATIC liveliness of
        that many periods (hhbus_node_shell.qos.watchdog_qos), their events counted in ``qos_watch``."""
        rate = float(declare(self, "rate_hz", 100.0))
        if not 10.0 <= rate <= MAX_RATE_HZ:
            raise ValueError(f"parameter 'rate_hz': {rate} is outside 10..{MAX_RATE_HZ:g} Hz")
        self.watchdog_periods = float(declare(self, "qos_deadline_periods", 0.0))
        self.topic_qos = watchdog_qos(1.0 / rate, self.watchdog_periods)
        return rate

    def graph_publisher(self, msg_type, topic: str):
        """A publisher of a topic between the nodes: ``topic_qos``; with the watchdog on, its offered
        deadline and incompatible-QoS events counted (``qos_watch``)."""
        if self.watchdog_periods > 0:
            return self.create_publisher(msg_type, topic, self.topic_qos,
                                         event_callbacks=self.qos_watch.publisher(topic))
        return self.create_publisher(msg_type, topic, self.topic_qos)

    def graph_subscription(self, msg_type, topic: str, callback):
        """A raw (CDR bytes) subscription of a topic between the nodes: ``topic_qos``; with the watchdog
        on, its requested deadline, liveliness and incompatible-QoS events counted (``qos_watch``)."""
        if self.watchdog_periods > 0:
            return self.create_subscription(msg_type, topic, callback, self.topic_qos, raw=True,
                                            event_callbacks=self.qos_watch.subscription(topic))
        return self.create_subscription(msg_type, topic, callback, self.topic_qos, raw=True)

    def report_diagnostics(self) -> None:
        """The 1 Hz status; subclasses add their own values."""
        strangers = self.gate.strangers
        level = "error" if strangers else ("ok" if self.gate.open else "warn")
        message = ("unexpected endpoints joined the graph: " + "; ".join(
            f"{t}: {', '.join(e)}" for t, e in sorted(strangers.items())) if strangers
            else "running" if self.gate.open else "waiting for discovery")
        self.publish_diagnostic(level, message,
                                {**{f"sent:{t}": n for t, n in self.gate.sent.items()},
                                 **({} if self.gate.open else {"missing": self.gate.missing()}),
                                 **({"strangers": strangers} if strangers else {}),
                                 **self.qos_watch.values()})

    def _on_set_parameters(self, parameters):
        """A runtime change: a runtime parameter (parameters.SPECS ``runtime``) is assigned to the
        attribute the node reads where it uses it, anything else is refused with the reason. During
        declaration (the parameter not declared yet) every value is accepted: rclpy checks the range."""
        changes = [p for p in parameters if self.has_parameter(p.name)]
        for p in changes:
            reason = check_runtime(p.name, p.value)
            if reason:
                self.get_logger().warning(f"refused: {reason}")
                return SetParametersResult(successful=False, reason=reason)
        for p in changes:
            attribute = spec_of(p.name).runtime
            old = getattr(self, attribute)
            setattr(self, attribute, type(old)(p.value))
            self.get_logger().info(f"parameter {p.name!r}: {old!r} -> {getattr(self, attribute)!r}, applied at runtime")
        return SetParametersResult(successful=True)

    # -- the managed node's transitions (self-driven: run_nodes and the gate trigger them)
    def _transition(self, state: str) -> TransitionCallbackReturn:
        self.lifecycle.append(state)
        return TransitionCallbackReturn.SUCCESS

    def configure_node(self) -> None:
        """What the node builds at *configure* (subclasses: endpoints and core); a ValueError (a
        parameter, a plugin that fails to construct) or any other exception fails the transition."""

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self.configure_node()
        except Exception as exc:  # noqa: BLE001 - the reason goes to the log and to whoever drives the node
            self.configure_error = str(exc) if isinstance(exc, ValueError) else f"{type(exc).__name__}: {exc}"
            self.get_logger().error(f"configure failed: {self.configure_error}")
            return TransitionCallbackReturn.FAILURE
        return self._transition("inactive")

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        super().on_activate(state)
        self.gate.release()  # managed: the gate may open now (once every expected endpoint matched)
        return self._transition("active")

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        super().on_deactivate(state)
        return self._transition("inactive")

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._transition("unconfigured")

    def _activate(self) -> None:
        # self-driven: configured by run_nodes (a node built elsewhere stays as it is); managed: active already
        if self.lifecycle[-1] == "inactive" and not self.lifecycle_managed:
            self.trigger_activate()

    def end_lifecycle(self) -> None:
        """active -> inactive -> unconfigured at the end of the run (best effort at shutdown)."""
        for state, trigger in (("active", self.trigger_deactivate), ("inactive", self.trigger_cleanup)):
            if self.lifecycle[-1] == state:
                try:
                    trigger()
                except Exception:  # noqa: BLE001 - the context may be going down
                    return

    # -- lifecycle
    @staticmethod
    def warm_up_core(core) -> None:
        """`core.warm_up()` where the core has one (the driver's and the strategies' fuzzy kernels):
        called at configure, so that the node's first answer to a realtime graph or a bench is not a
        first-call cost."""
        warm_up = getattr(core, "warm_up", None)
        if callable(warm_up):
            warm_up()

    def finish(self, code: int, reason: str = "") -> None:
        if reason:
            (self.get_logger().error if code else self.get_logger().info)(reason)
        if not self.done.done():
            self.done.set_result(int(code))

    def stop_threads(self) -> None:
        """Called once the run is over, before the node leaves the executor: stop and join any thread of
        the node's own (the plant's realtime period thread)."""

    def drain(self, executor) -> None:
        """Called after spinning ends, context alive, with the executor (the recorder drains here)."""

    def before_exit(self) -> None:
        """Called with the context still alive after spinning ends (subclasses drain/flush here).

        A node that ends with a fault first waits until its /diagnostics (the fatal diagnostic)
        are acknowledged by every reader (the recorder, the launcher's probe), up to
        FAULT_DIAGNOSTIC_ACK_S: a reliable reader in another process acknowledges at the writer's
        next heartbeat (Fast DDS' default period 3 s: 1.9-2.9 s after the fault; the run's profile
        sets 50 ms, hhbus_bringup.network.HEARTBEAT_PERIOD_S), and a sample still unacknowledged
        when its writer leaves the graph can be lost (the bag then missed the lockstep timeout's
        ERROR under load)."""
        if self.done.done() and self.done.result():
            try:
                self._diag_pub.wait_for_all_acked(Duration(seconds=FAULT_DIAGNOSTIC_ACK_S))
            except Exception:  # noqa: BLE001 - best effort at shutdown, as gate.wait_for_acks
                pass
        self.gate.wait_for_acks(1.0)

    def diagnostics_stamp(self) -> Time:
        """The step this node is at (the stamp it last answered), else its clock's now."""
        if self.last_input_stamp_ns is not None:
            return time_of_ns(self.last_input_stamp_ns)
        return self.get_clock().now().to_msg()

    def publish_diagnostic(self, level: str, message: str, values: dict, stamp: Time | None = None):
        self.gate.publish(self._diag_pub, diagnostic_array(
            stamp if stamp is not None else self.diagnostics_stamp(),
            self.get_name(), level, message, values))

    def stats(self) -> dict:
        return {"node": self.get_name(), "sent": dict(self.gate.sent), "strangers": dict(self.gate.strangers),
                "lifecycle": list(self.lifecycle), "lifecycle_managed": self.lifecycle_managed,
                **({"configure_error": self.configure_error} if self.configure_error else {})}


def make_executor(name: str):
    if name == "events":
        return EventsExecutor()
    if name == "single":
        return SingleThreadedExecutor()
    raise ValueError(f"parameter 'executor': unknown executor {name!r} (expected 'events' or 'single')")


def run_node(factory: Callable[[], GraphNode], argv: list[str] | None = None) -> int:
    """The main() of every hhbus node: init, spin until done or SIGINT/SIGTERM, flush, shutdown.

    Exit status: the node's own code (0 done, non-zero fault), 0 when stopped by SIGINT/SIGTERM,
    2 on a parameter error, 1 on an unexpected exception.
    """
    return run_nodes([factory], argv)


def _result(node: GraphNode) -> int | None:
    return node.done.result() if node.done.done() else None


def _release(executor, nodes: list[GraphNode]) -> None:
    """Before any node is destroyed: every node's own threads stopped (the plant's period thread), then
    every node taken off the executor and the executor shut down, so that no DDS listener thread
    hands the executor an event (a QoS event of the watchdog, a message) of an entity being freed
    (rclpy's EventsExecutor with event callbacks: ros2/rclpy#1644; a 10-min realtime soak ended in
    glibc's "corrupted double-linked list" when the nodes were destroyed while still on it)."""
    for node in nodes:
        try:
            node.stop_threads()
        except Exception:  # noqa: BLE001 - best effort at shutdown
            pass
    if executor is None:
        return
    for node in nodes:
        try:
            executor.remove_node(node)
        except Exception:  # noqa: BLE001
            pass
    try:
        executor.shutdown()
    except Exception:  # noqa: BLE001
        pass


def run_nodes(factories: list[Callable[[], GraphNode]], argv: list[str] | None = None) -> int:
    """Several nodes in one process on one executor (a composed graph, as ROS 2 component
    containers run them), or one node (``run_node``). The nodes stay separate nodes talking over
    topics; each gets its own parameters (``--params-file`` sections by node name).

    Spins until the first node (the lead: the plant in a composed graph) is done, any node ends
    with a fault, or SIGINT/SIGTERM; then every node drains (the recorder until idle) and flushes.
    Exit status: the first non-zero node code (the lead's first), else 0; 2 on a parameter error.
    """
    argv = sys.argv if argv is None else argv
    # a crash in rclpy's or the DDS's C++ (a teardown race) prints every thread's Python stack to the log
    faulthandler.enable()
    rclpy.init(args=argv, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    nodes: list[GraphNode] = []
    code = 0
    executor = None
    try:
        try:
            for factory in factories:
                nodes.append(factory())
                if not nodes[-1].lifecycle_managed:  # self-driven: unconfigured -> inactive now
                    nodes[-1].trigger_configure()
                    if nodes[-1].configure_error:
                        raise ValueError(nodes[-1].configure_error)
        except ValueError as exc:  # HhbusError and parameter errors: one line, status 2
            print(f"error: {exc}", file=sys.stderr)
            return 2
        lead = nodes[0]

        def _stop(signum, _frame):
            for node in nodes:
                node.finish(0, f"stopping on signal {signal.Signals(signum).name}")

        signal.signal(signal.SIGINT, _stop)
        signal.signal(signal.SIGTERM, _stop)
        # everything built at start-up (maps, fuzzy systems, plant) is long-lived: move it out of
        # the collector's view so a full collection never pauses a step
        gc.collect()
        gc.freeze()
        executor = make_executor(lead.executor_name)
        for node in nodes:
            executor.add_node(node)

        # the run is over once the lead is done or any node ends with a fault: the nodes' done
        # futures say so once (a list to test, not every future after each of the ~12 events of a
        # lockstep step, issue 15)
        over: list[bool] = []

        def _ends_run(node: GraphNode):
            def on_done(done: Future) -> None:
                if node is lead or done.result():
                    over.append(True)
            return on_done

        for node in nodes:
            node.done.add_done_callback(_ends_run(node))
        try:
            if lead.executor_name == "events" or len(nodes) > 1:
                while not over:
                    executor.spin_once(timeout_sec=0.1)
            else:
                executor.spin_until_future_complete(lead.done)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        codes = [_result(n) or 0 for n in nodes]
        code = next((c for c in codes if c), 0)
        # the run is over: the nodes' own threads (the plant's realtime period thread) stop first, so that
        # the drain below and the teardown run on this thread alone (a realtime run's composed graph once
        # died by SIGSEGV after its cycle had finished, the period thread still running through the drain)
        for node in nodes:
            try:
                node.stop_threads()
            except Exception:  # noqa: BLE001 - best effort at shutdown
                pass
        # no timer publishes any more (a 1 Hz /diagnostics firing in the drain's last
        # spin would be sent but never taken by the recorder, and the bag would miss one message)
        for node in nodes:
            for timer in list(node.timers):
                timer.cancel()
        # drain every node first (the recorder spins the shared executor until idle, so the
        # other nodes' last callbacks and publications still happen and are recorded), then flush
        for stage in ("drain", "before_exit"):
            for node in nodes:
                try:
                    node.drain(executor) if stage == "drain" else node.before_exit()
                except Exception as exc:  # noqa: BLE001
                    print(f"{node.get_name()}: error while finishing: {exc}", file=sys.stderr)
                    code = code or 1
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 0
    finally:
        _release(executor, nodes)
        for node in nodes:
            node.end_lifecycle()
            if node.stats_file:
                write_json_atomic(node.stats_file, {**node.stats(), "exit_code": _result(node) or 0})
            try:
                node.destroy_node()
            except Exception:  # noqa: BLE001
                pass
        rclpy.try_shutdown()
    return code

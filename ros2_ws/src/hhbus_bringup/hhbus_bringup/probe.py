"""What the launcher watches a run with: the progress bar and an in-launcher rclpy node (the probe)
that follows the plant's progress and collects /diagnostics."""
from __future__ import annotations

import sys
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from hhbus_msgs.msg import PlantState
from rclpy.executors import SingleThreadedExecutor

from hhbus_bringup.run_summary import diagnostic_level
from hhbus_node_shell.cdr import cdr_step_and_time
from hhbus_node_shell.qos import graph_qos
from hhbus_node_shell.topics import TOPIC_DIAGNOSTICS, TOPIC_STATE


class Progress:
    """The run's progress on stderr: a bar redrawn in place on a terminal; one line per 5 % of the
    cycle when stderr is a file or a pipe (a log gets 20 lines, not thousands)."""

    LINE_STEP = 0.05

    def __init__(self, total_s: float, enabled: bool, stream=None):
        self.total = total_s
        self.enabled = enabled
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.last = 0.0
        self.lines = 0  # 5 % steps written (not a terminal)

    def update(self, sim_s: float, wall_s: float, force: bool = False):
        if not self.enabled:
            return
        frac = min(1.0, sim_s / self.total) if self.total > 0 else 1.0
        rtf = sim_s / wall_s if wall_s > 0 else 0.0
        if not self.tty:
            reached = int(frac / self.LINE_STEP + 1e-9)
            if reached > self.lines:
                self.lines = reached
                self.stream.write(f"progress {100 * reached * self.LINE_STEP:3.0f} %: {sim_s:.2f}/{self.total:.2f} s "
                                  f"simulated, {rtf:.1f}x real time\n")
                self.stream.flush()
            return
        now = time.monotonic()
        if not force and now - self.last < 0.2:
            return
        self.last = now
        bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
        self.stream.write(f"\r[{bar}] {sim_s:7.2f}/{self.total:.2f} s simulated, {rtf:6.1f}x real time ")
        self.stream.flush()

    def done(self):
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()


class Probe:
    """In-launcher rclpy node: follows the state (step, time) and collects /diagnostics."""

    def __init__(self, follow_state: bool = True, domain_id: int | None = None):
        self._rclpy = rclpy
        self._peek = cdr_step_and_time
        rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO, domain_id=domain_id)
        self.node = rclpy.create_node("hhbus_launcher_probe")
        if follow_state:  # without a local plant: the end is state N (costs one callback per step)
            self.node.create_subscription(PlantState, TOPIC_STATE, self._on_state, graph_qos(), raw=True)
        self.node.create_subscription(DiagnosticArray, TOPIC_DIAGNOSTICS, self._on_diag, graph_qos())
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.step = -1
        self.sim_time = 0.0
        self.first_state_wall: float | None = None
        self.errors: list[tuple[str, str]] = []
        self.recorder_counts: dict[str, int] = {}

    def _on_state(self, data: bytes):
        step, t = self._peek(data)
        if self.first_state_wall is None:
            self.first_state_wall = time.monotonic()
        if step > self.step:
            self.step, self.sim_time = int(step), float(t)

    def _on_diag(self, msg):
        for st in msg.status:
            if diagnostic_level(st.level) >= 2:
                self.errors.append((st.name, st.message))
            if st.name == "plant_node":
                values = {kv.key: kv.value for kv in st.values}
                if "step" in values and "sim_time_s" in values:
                    if self.first_state_wall is None:
                        self.first_state_wall = time.monotonic() - float(values.get("wall_time_s", 0.0))
                    step = int(values["step"])
                    if step > self.step:
                        self.step, self.sim_time = step, float(values["sim_time_s"])
            if st.name == "recorder_node":
                for kv in st.values:
                    if kv.key.startswith("count:"):
                        self.recorder_counts[kv.key[6:]] = int(kv.value)

    def spin(self, timeout: float = 0.05):
        self.executor.spin_once(timeout_sec=timeout)

    def close(self):
        try:
            self.node.destroy_node()
        finally:
            self._rclpy.try_shutdown()

"""cycle_node: publishes the driving-cycle reference, one CycleReference per plant step.

Thin shell over ``hhbus_driver.cycles.load_cycle``. Reference k is cycle sample k
(``DrivingCycle.reference(k)``, ``finished`` on the last one). The node is driven by the plant's
steps in both modes: on PlantState k it publishes every reference up to k + ``lookahead``
(default 1), so reference k+1 is already at the driver when state k+1 arrives. References do not
depend on the state, so this pipelining changes no number of the step order in
docs/ARCHITECTURE.md; it only takes one message hop off the lockstep critical path.
"""
from __future__ import annotations

import time

from hhbus_msgs.msg import CycleReference, PlantState

from hhbus_node_shell.cdr import SampleCodec, cdr_step
from hhbus_node_shell.conversions import step_stamp_ns
from hhbus_common.process_exit import exit_process
from hhbus_node_shell.graph_node import GraphNode, declare, expected_counts, run_node, steady_clock
from hhbus_node_shell.topics import TOPIC_REFERENCE, TOPIC_STATE
from hhbus_common.signals import CycleReferenceSample
from hhbus_driver.cycles import load_cycle

RESEND_AFTER_S = 1.0  # wall s without a new plant state before the pending references go out again


def truncate_cycle(cycle, duration_s: float):
    """The first ``duration_s`` seconds of a cycle (samples unchanged; 0 or more = the whole cycle):
    ``DrivingCycle.head``."""
    return cycle.head(duration_s)


class CycleNode(GraphNode):
    def __init__(self):
        super().__init__("cycle_node")
        self.rate_hz = self.declare_rate()
        self.dt = 1.0 / self.rate_hz
        self.mode = str(declare(self, "mode", "lockstep"))
        name = str(declare(self, "cycle", "bogota_urban"))
        duration = float(declare(self, "duration_s", 0.0))
        self.lookahead = max(0, int(declare(self, "lookahead", 1)))
        subs = expected_counts(self, "expected_subscribers", {"reference": 0})
        self.cycle = truncate_cycle(load_cycle(name, dt=self.dt), duration)
        self.n = len(self.cycle)
        self.pub = self.gate.add_publisher(self.graph_publisher(CycleReference, TOPIC_REFERENCE), subs["reference"])
        # raw: only the step index is needed, read from the CDR bytes without deserialising
        self.graph_subscription(PlantState, TOPIC_STATE, self._on_state)
        self.next_step = 0
        self.last_state_step = -1
        self.last_state_wall = time.monotonic()
        self.resent = 0
        self._codec = SampleCodec(CycleReference, CycleReferenceSample)
        self.create_timer(RESEND_AFTER_S / 2, self._resend_if_stalled, clock=steady_clock())
        self.get_logger().info(f"cycle {self.cycle.name!r}: {self.n} steps of {self.dt:g} s")

    def _publish(self, j: int):
        stamp_ns = step_stamp_ns(j, self.dt) if self.mode == "lockstep" else self.get_clock().now().nanoseconds
        self.gate.publish(self.pub, self._codec.encode(self.cycle.reference(j), stamp_ns))
        self.last_input_stamp_ns = stamp_ns

    def _on_state(self, data: bytes):
        k = cdr_step(data)
        if k > self.last_state_step:
            self.last_state_step, self.last_state_wall = k, time.monotonic()
        last = min(self.n - 1, k + self.lookahead)
        while self.next_step <= last:
            self._publish(self.next_step)
            self.next_step += 1

    def _resend_if_stalled(self):
        """Self-healing of the handshake (as the plant's): a reference lost to asymmetric DDS
        discovery at start would stall the graph; while no new state has come for RESEND_AFTER_S,
        the references not yet answered are published again (consumers take each step once)."""
        now = time.monotonic()
        if self.next_step == 0 or now - self.last_state_wall <= RESEND_AFTER_S:
            return
        self.last_state_wall = now
        for j in range(max(self.last_state_step, 0), self.next_step):
            self._publish(j)
            self.resent += 1

    def stats(self) -> dict:
        out = super().stats()
        out.update({"cycle": self.cycle.name, "steps": self.n, "published_up_to": self.next_step - 1,
                    "resent": self.resent})
        return out


def main(args=None) -> int:
    return run_node(CycleNode, args)


if __name__ == "__main__":
    exit_process(main())

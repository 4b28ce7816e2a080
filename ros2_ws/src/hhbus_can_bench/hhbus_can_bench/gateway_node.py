"""can_gateway_node: the graph's plant over CAN (docs/can_bench.md, docs/plant_contract.md).

Toward the graph it is ``hhbus_plant.plant_node`` itself (same node name, topics, QoS, parameters,
lockstep handshake, realtime watchdog and safe state): the class derives from ``PlantNode`` and only
swaps the plant core for ``CanPlant``, which does each step over the bench link. What the link adds:

- lockstep: the bench's answer is awaited (the command resent every ``can_resend_s``); none within
  ``step_timeout_s`` -> ERROR "bench timeout ..." on /diagnostics, exit 3 (as a lockstep timeout).
- realtime: a period whose command the bench does not answer within ``can_answer_window`` periods
  publishes no state; ``stale_periods`` such periods in a row (a silent bench, lost frames) -> the
  safe state: the contract's safe commands go to the bench every period, ERROR "bench silent ..."
  on /diagnostics (values ``step``, ``silent_ms``), exit 4 after ``fault_exit_after_s``.
- bad frames (checksum, alive counter, length, range) are dropped and counted: a WARN on /diagnostics
  at each increase; the bench's own safe state (its status frame) is an ERROR.
- the link's figures (frames, bad and lost frames, bus load, answer time) are in every status.
"""
from __future__ import annotations

import time

from hhbus_common.data_directory import DataDirectory
from hhbus_common.process_exit import exit_process
from hhbus_node_shell.graph_node import declare, run_node
from hhbus_plant.params import load_parameters
from hhbus_plant.plant_node import EXIT_STALE, EXIT_TIMEOUT, PlantNode
from hhbus_can_bench.bench import BenchSimulator
from hhbus_can_bench.buses import open_bus
from hhbus_can_bench.can_plant import BenchLate, BenchTimeout, CanPlant
from hhbus_can_bench.protocol import DEFAULT_DBC, BenchProtocol
from hhbus_can_bench.trace import traced


class CanGatewayNode(PlantNode):
    def __init__(self):
        super().__init__()  # node name plant_node: the contract's status name and parameter section
        interface = str(declare(self, "can_interface", "virtual"))
        channel = str(declare(self, "can_channel", "hhbus"))
        dbc = str(declare(self, "can_dbc", "")) or str(DEFAULT_DBC)
        answer_window = float(declare(self, "can_answer_window", 0.8))
        resend_s = float(declare(self, "can_resend_s", 0.2))
        can_log = str(declare(self, "can_log", ""))  # a trace of every frame: FILE.blf|.asc|.log (trace.py)
        if not 0.05 <= answer_window <= 0.95:
            raise ValueError(f"parameter 'can_answer_window': {answer_window} is outside 0.05..0.95 periods")
        self.bench = None
        if bool(declare(self, "can_simulated_bench", False)):
            # the bench simulator in this process (python-can's virtual bus is in-process): a
            # self-contained `./hhbus run --plant can --can-interface virtual`
            if interface != "virtual":
                raise ValueError("parameter 'can_simulated_bench': only with can_interface virtual")
            params = load_parameters(DataDirectory.resolve(str(self.get_parameter("maps_dir").value)))
            self.bench = BenchSimulator(open_bus(interface, channel), params, self.rate_hz, BenchProtocol(dbc),
                                        plant_model=str(self.get_parameter("plant_model").value) or None)
            self.bench.start_thread()
        self.bus = traced(open_bus(interface, channel), can_log)
        self.plant = CanPlant(self.bus, self.rate_hz, BenchProtocol(dbc), realtime=self.mode == "realtime",
                              step_timeout_s=self.step_timeout_s if self.step_timeout_s > 0 else 5.0,
                              resend_s=resend_s, answer_window=answer_window)
        self.state = self.plant.initial_state()  # resets the bench; BenchTimeout (exit 2) if none answers
        self.k = int(self.state.step)
        self.held_displacement = (float(self.state.motor_displacement_fraction),
                                  float(self.state.pump_displacement_fraction))
        self.missed_answers = 0
        self.silent_ms = float("nan")
        self.bad_reported = 0
        self.bench_safe_reported = False
        self.get_logger().info(f"can gateway: {interface} {channel}, DBC {dbc}, bench at state 0")

    # ---- lockstep: a bench that does not answer is a lockstep timeout
    def _step_once(self) -> bool:
        try:
            return super()._step_once()
        except BenchTimeout as exc:
            self.fail(EXIT_TIMEOUT, f"bench timeout: {exc}", {"step": self.k, **self.plant.link_values()})
            return False

    # ---- realtime: periods without an answer -> safe state
    def _tick(self):
        try:
            super()._tick()
            self.missed_answers = 0
        except BenchLate:
            self.missed_answers += 1
            now = time.monotonic()
            if self.missed_answers >= self.stale_periods and self.fault is None:
                self.fault = "bench"
                self.fault_since = now
                self.safe_since_step = self.k
                self.silent_ms = (now - self.plant.last_state_at) * 1e3
                text = (f"bench silent: no state frame for {self.missed_answers} periods "
                        f"({self.silent_ms:.1f} ms); safe state from step {self.k} (accelerator 0, brake "
                        f"{self.safe_brake:g}, displacement held, sent to the bench every period)")
                self.publish_diagnostic("error", text, {"step": self.k, "stale": ["bench"], "safe_state": True,
                                                        "silent_ms": self.silent_ms, **self.plant.link_values()})
                self.get_logger().error(text)
            if self.fault is not None and now - self.fault_since >= self.fault_exit_after_s:
                self.finished = True
                self.report_diagnostics()
                self.finish(EXIT_STALE, f"safe state held {self.fault_exit_after_s:g} s after stale {self.fault}")

    def _publish_state(self):
        super()._publish_state()
        link = self.plant.counters
        if link.bad_frames > self.bad_reported:
            self.bad_reported = link.bad_frames
            self.publish_diagnostic("warn", f"bad CAN frames: {link.bad_frames} ({link.last_bad})",
                                    {"step": self.k, **self.plant.link_values()})
        status = self.plant.status or {}
        if status.get("bench_safe_state") and not self.bench_safe_reported:
            self.bench_safe_reported = True
            self.publish_diagnostic("error", f"the bench reports its own safe state at step {self.k}",
                                    {"step": self.k, **self.plant.link_values()})

    def _values(self, wall: float, sim: float) -> dict:
        values = super()._values(wall, sim)
        if isinstance(self.plant, CanPlant):
            values.update(self.plant.link_values())
            values["silent_ms"] = self.silent_ms
        return values

    def destroy_node(self):
        try:
            if self.bench is not None:
                self.bench.stop()
            self.bus.shutdown()
        except Exception:  # noqa: BLE001
            pass
        return super().destroy_node()


def main(args=None) -> int:
    return run_node(CanGatewayNode, args)


if __name__ == "__main__":
    exit_process(main())

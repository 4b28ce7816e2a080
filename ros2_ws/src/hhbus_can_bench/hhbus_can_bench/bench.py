"""The CAN-side bench simulator: the plant core (``hhbus_plant.plant.Plant``, or the dynamic plant
that ``make_plant`` picks) behind a python-can bus, same DBC.

It behaves as a bench's real-time computer would (docs/can_bench.md):
- HHBUS_CONTROL request 1: a fresh plant, state 0 sent (state frames, then HHBUS_BENCH_STATUS).
- HHBUS_COMMAND k with k = its step: one plant step, state k+1 sent. A command of the step before
  (the gateway resending after a lost state frame) is answered with the state it has; others are
  ignored.
- Bad frames (checksum, length, alive counter repeated, a value outside the DBC range) are dropped
  and counted; so are alive-counter gaps (lost frames). Both are in every status frame.
- realtime: two command periods in a row without a valid command (no valid command for
  ``command_timeout_periods`` = 2.5 periods, counted from the first command after a reset; one lost
  command is a gap of 2 periods between valid ones and is tolerated, as the gateway tolerates one
  unanswered period) -> its own safe state
  (accelerator 0, brake ``safe_brake_pedal``, displacements held), stepped at its own period and
  flagged (``bench_safe_state``) until a reset.
ROS-free.
"""
from __future__ import annotations

import threading
import time

import can

from hhbus_common.signals import VALVE_MODE_DRIVE, DriverCommandSample, HstCommandSample
from hhbus_plant.dynamic_plant import make_plant
from hhbus_can_bench.protocol import COMMAND, CONTROL, REQUEST_RESET, STATUS, BenchProtocol, Endpoint


class BenchSimulator:
    def __init__(self, bus: can.BusABC, params, rate_hz: float, protocol: BenchProtocol | None = None,
                 command_timeout_periods: float = 2.5, safe_brake_pedal: float = 1.0, plant_model: str | None = None):

        self.bus = bus
        self.params = params
        self.rate_hz = float(rate_hz)
        self.dt = 1.0 / self.rate_hz
        self.protocol = protocol or BenchProtocol()
        self.protocol.check_rate(self.rate_hz)
        self.endpoint = Endpoint(self.protocol)
        # the plant the plant node would run (hhbus_plant.dynamic_plant.make_plant: the parameters'
        # plant.model unless ``plant_model`` names one), fresh at every reset
        self.plant_factory = lambda: make_plant(params, self.dt, plant_model or None)
        self.plant_factory()  # a bad model name fails here, not at the first reset
        self.command_timeout_periods = float(command_timeout_periods)
        self.safe_brake_pedal = float(safe_brake_pedal)
        self.plant = None
        self.state = None
        self.realtime = False
        self.safe_state = False
        self.safe_since_s: float | None = None
        self.last_command_s: float | None = None
        self.command_timeouts = 0
        self.unencodable_states = 0  # state values outside the DBC's range, sent as not available
        self.last_unencodable = ""
        self.steps = 0
        self.states: list = []  # every state sent (unquantised), for tests and the bench's own log
        self.keep_states = False
        self.held = (1.0, 1.0)
        self._stop = threading.Event()

    # ---- frames out
    def _send_state(self) -> None:
        for name, values in self.protocol.state_frame_values(self.state, on_unencodable=self._count_unencodable):
            self.bus.send(self.endpoint.pack(name, values))
        c = self.endpoint.counters
        self.bus.send(self.endpoint.pack(STATUS, {
            "step": int(self.state.step), "rate_hz": self.rate_hz, "bench_safe_state": int(self.safe_state),
            "bad_frames": c.bad_frames, "lost_frames": c.lost_frames,
            "command_timeouts": self.command_timeouts, "state_frames": len(self.protocol.state_frames)}))

    def _count_unencodable(self, name, value):
        self.unencodable_states += 1
        self.last_unencodable = f"{name} = {value!r}"

    def _record(self):
        if self.keep_states:
            self.states.append(self.state)

    # ---- frames in
    def handle(self, msg: can.Message) -> None:
        unpacked = self.endpoint.accept(msg)
        if unpacked is None:
            return
        name, values = unpacked
        if name == CONTROL and int(values["request"]) == REQUEST_RESET:
            self.plant = self.plant_factory()
            self.state = self.plant.initial_state()
            self.realtime = bool(values["realtime"])
            self.safe_state, self.safe_since_s = False, None
            self.last_command_s = None  # the watchdog arms with the first command (the answer to state 0)
            self.held = (float(self.state.motor_displacement_fraction), float(self.state.pump_displacement_fraction))
            self.states = []
            self._record()
            self._send_state()
        elif name == COMMAND and self.state is not None:
            k = int(values["step"])
            if k == self.state.step and not self.safe_state:
                driver, hst, road_grade = self.protocol.command_from_values(values)
                self.last_command_s = time.monotonic()
                self._step(driver, hst, road_grade)
            elif k == self.state.step - 1:
                self.last_command_s = time.monotonic()
                self._send_state()  # the gateway lost the answer: the same state again

    def _step(self, driver, hst, road_grade) -> None:
        if hst.motor_displacement_fraction == hst.motor_displacement_fraction:  # not NaN
            self.held = (float(hst.motor_displacement_fraction), float(hst.pump_displacement_fraction))
        self.state = self.plant.step(driver, hst, road_grade)
        self.steps += 1
        self._record()
        self._send_state()

    def _safe_step(self) -> None:
        k = int(self.state.step)
        driver = DriverCommandSample(step=k, accelerator_pedal=0.0, brake_pedal=self.safe_brake_pedal,
                                     pedal_compression=-self.safe_brake_pedal)
        hst = HstCommandSample(step=k, motor_displacement_fraction=self.held[0],
                               pump_displacement_fraction=self.held[1], reference_emotor_speed=float("nan"),
                               valve_mode=VALVE_MODE_DRIVE)
        self._step(driver, hst, float(self.state.road_grade))

    def poll(self, timeout: float) -> None:
        """Handle frames for up to ``timeout`` s; in realtime also the bench's own watchdog."""
        deadline = time.monotonic() + timeout
        while True:
            # the frames already received first: a bench thread that was itself held up (a loaded
            # machine) must not find the gateway silent while its command waits in the queue
            msg = self.bus.recv(timeout=0.0)
            while msg is not None:
                self.handle(msg)
                msg = self.bus.recv(timeout=0.0)
            now = time.monotonic()
            if self.realtime and self.state is not None and self.last_command_s is not None:
                silent = now - self.last_command_s
                if not self.safe_state and silent >= self.command_timeout_periods * self.dt:
                    self.safe_state, self.safe_since_s = True, now
                    self.command_timeouts += 1
                    self.next_safe_tick = now
                if self.safe_state and now >= self.next_safe_tick:
                    self.next_safe_tick += self.dt
                    self._safe_step()
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return
            wait = remaining if not self.realtime else min(remaining, self.dt / 4)
            msg = self.bus.recv(timeout=wait)
            if msg is not None:
                self.handle(msg)

    def serve(self, stop: threading.Event | None = None, duration_s: float | None = None) -> None:
        """Answer frames until ``stop`` is set (or ``duration_s`` passed)."""
        stop = stop or self._stop
        end = None if duration_s is None else time.monotonic() + duration_s
        while not stop.is_set() and (end is None or time.monotonic() < end):
            self.poll(0.05)

    def start_thread(self) -> threading.Thread:
        thread = threading.Thread(target=self.serve, name="can-bench", daemon=True)
        thread.start()
        return thread

    def stop(self) -> None:
        self._stop.set()

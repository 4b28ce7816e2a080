"""CAN faults injected on purpose, on the wire between the gateway and the bench (issue 30; the matrix:
bench/can_faults.py, docs/can_bench.md "Faults").

``FaultInjector`` decides, frame by frame, what the bus does to a frame: each frame of either
direction is hit with probability ``rate`` (seeded, so a case is repeatable) once the fault is on
(from the gateway's command of step ``onset_step``: the step is read from the command frames).
``FaultyHub`` is the ``tcp`` segment's hub (``hhbus_can_bench.buses.CanTcpHub``'s forwarding) with an
injector between the clients: the gateway and the bench stay unchanged and see only what a faulty bus
would hand them. The faults:

- ``drop``: the frame is lost.
- ``bad_crc``: byte 0 (the CRC-8 SAE J1850) is wrong (xor 0x5A): the receiver drops it as bad.
- ``stale_counter``: the frame carries the alive counter of the frame before it of its identifier (the
  sender's counter stuck), CRC recomputed: the receiver drops it as a repeated counter.
- ``late``: the frame is delivered 1-5 periods late (uniform, whole periods).
- ``duplicate``: the frame is delivered twice, back to back (the second is a repeated counter).
- ``reorder``: the frame is held and delivered right after the next frame of the same sender (the
  two swap places; a frame of the same identifier then arrives with an older alive counter).
- ``error_passive``: the sender's controller is error-passive: an error frame goes on the bus before
  the frame (receivers ignore it: ``ignored_frames``) and the frame comes one frame time later
  (the retransmission after the error; suspend transmission included).
- ``bus_off``: the sender's controller goes bus-off: the frame and every frame that sender sends for
  ``restart_s`` (socketcan's ``restart-ms``, 100 ms here) are lost, then it is back.

ROS-free.
"""
from __future__ import annotations

import heapq
import random
import time
from dataclasses import dataclass, field

import can

from hhbus_can_bench.buses import CanTcpHub, _pack, _unpack
from hhbus_can_bench.protocol import _crc, frame_time_s

FAULTS = ("drop", "bad_crc", "stale_counter", "late", "duplicate", "reorder", "error_passive", "bus_off")
COMMAND_ID = 0x100


@dataclass
class FaultCounts:
    """What the injector did (frames seen after the onset, frames hit, and per effect)."""
    frames: int = 0
    hit: int = 0
    lost: int = 0  # dropped, or lost while bus-off
    bus_off_events: int = 0
    error_frames: int = 0
    first_hit_step: int | None = None  # the step of the gateway's last command when the first frame was hit
    first_hit_time: float | None = None  # and the wall time (time.time(), as realtime stamps /diagnostics)

    def as_dict(self) -> dict:
        return dict(vars(self))


@dataclass
class FaultInjector:
    """What the bus does to each frame: ``apply(sender, msg, now)`` -> [(delay_s, msg), ...]."""
    kind: str
    rate: float
    period_s: float
    seed: int = 0
    onset_step: int = 0  # the fault is on from the gateway's command of this step on
    restart_s: float = 0.1  # bus-off recovery
    counts: FaultCounts = field(default_factory=FaultCounts)

    def __post_init__(self):
        if self.kind not in FAULTS:
            raise ValueError(f"fault {self.kind!r}: not one of {', '.join(FAULTS)}")
        if not 0.0 <= self.rate <= 1.0:
            raise ValueError(f"fault rate {self.rate}: outside 0..1")
        self.random = random.Random(self.seed)
        self.last_counter: dict = {}  # (sender, id) -> alive counter of its last frame
        self.held: dict = {}  # sender -> frame held back (reorder)
        self.bus_off_until: dict = {}  # sender -> time
        self.last_step = 0

    def active(self, now: float) -> bool:
        return self.last_step >= self.onset_step

    def apply(self, sender, msg: can.Message, now: float) -> list[tuple[float, can.Message]]:
        data = bytes(msg.data)
        if msg.arbitration_id == COMMAND_ID and len(data) >= 6:
            self.last_step = int.from_bytes(data[2:6], "little")
        key = (sender, msg.arbitration_id)
        previous = self.last_counter.get(key)
        if len(data) >= 2:
            self.last_counter[key] = data[1] & 0x0F
        if not self.active(now) or msg.is_error_frame:
            return [(0.0, msg)] + self._release_held(sender)
        c = self.counts
        c.frames += 1
        if self.kind == "bus_off" and now < self.bus_off_until.get(sender, 0.0):
            c.lost += 1
            return []
        if self.random.random() >= self.rate:
            return [(0.0, msg)] + self._release_held(sender)
        c.hit += 1
        if c.first_hit_step is None:
            c.first_hit_step, c.first_hit_time = self.last_step, time.time()
        kind = self.kind
        if kind == "drop":
            c.lost += 1
            return self._release_held(sender)
        if kind == "bad_crc":
            return self._release_held(sender) + [(0.0, _with_data(msg, bytes([data[0] ^ 0x5A]) + data[1:]))]
        if kind == "stale_counter":
            if previous is None:
                return [(0.0, msg)]
            body = bytearray(data)
            body[1] = (body[1] & 0xF0) | previous
            body[0] = _crc(msg.arbitration_id, bytes(body))
            self.last_counter[key] = previous
            return self._release_held(sender) + [(0.0, _with_data(msg, bytes(body)))]
        if kind == "late":
            return self._release_held(sender) + [(self.random.randint(1, 5) * self.period_s, msg)]
        if kind == "duplicate":
            return self._release_held(sender) + [(0.0, msg), (0.0, msg)]
        if kind == "reorder":
            if sender in self.held:  # already holding one: this frame goes first, then the held one
                return [(0.0, msg)] + self._release_held(sender)
            self.held[sender] = msg
            return []
        if kind == "error_passive":
            c.error_frames += 1
            error = can.Message(arbitration_id=0, is_error_frame=True, is_fd=False, data=b"")
            return self._release_held(sender) + [(0.0, error), (frame_time_s(len(data)), msg)]
        # bus_off
        c.bus_off_events += 1
        c.lost += 1
        self.bus_off_until[sender] = now + self.restart_s
        self.held.pop(sender, None)
        return []

    def _release_held(self, sender) -> list[tuple[float, can.Message]]:
        msg = self.held.pop(sender, None)
        return [] if msg is None else [(0.0, msg)]


def _with_data(msg: can.Message, data: bytes) -> can.Message:
    return can.Message(timestamp=msg.timestamp, arbitration_id=msg.arbitration_id, data=data,
                       is_extended_id=msg.is_extended_id, is_fd=msg.is_fd, bitrate_switch=msg.bitrate_switch)


class FaultyHub(CanTcpHub):
    """The ``tcp`` segment's hub with a :class:`FaultInjector` on every frame it forwards."""

    def __init__(self, injector: FaultInjector, host: str = "127.0.0.1", port: int = 0):
        self.injector = injector
        self._due: list = []  # (time, sequence, sender, record bytes)
        self._sequence = 0
        super().__init__(host, port)

    def _timeout(self) -> float:
        return 0.05 if not self._due else max(0.0, min(0.05, self._due[0][0] - time.monotonic()))

    def _tick(self) -> None:
        self._release(time.monotonic())

    def _forward(self, sender, records: list[bytes]) -> None:
        now = time.monotonic()
        for record in records:
            for delay, msg in self.injector.apply(sender, _unpack(record), now):
                self._sequence += 1
                heapq.heappush(self._due, (now + delay, self._sequence, sender, _pack(msg)))
        self._release(time.monotonic())

    def _release(self, now: float) -> None:
        while self._due and self._due[0][0] <= now:
            _t, _seq, sender, record = heapq.heappop(self._due)
            self._send_to_others(sender, record)
            self.frames_forwarded += 1

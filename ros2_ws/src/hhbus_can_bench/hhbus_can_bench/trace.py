"""CAN traces of the bench link (``--can-log FILE.blf|.asc|.log``; docs/can_bench.md "Traces").

``TracedBus`` wraps the bus an end of the link uses (the gateway's, or the bench's) and hands
every frame it sends and receives to python-can's ``can.Logger``, which picks the format from the
suffix: Vector BLF (``.blf``), Vector ASC (``.asc``), candump's log (``.log``). Sent frames are
logged with ``is_rx=False`` (BLF and ASC keep the direction: ``Tx``/``Rx``), each with the time it
was sent or received. The trace is written under a temporary name beside FILE
(``.FILE.partial.<suffix>``) and moved to FILE when the bus shuts down, so FILE is never a trace
cut short; a killed process leaves the partial file (readable up to its last flushed block).
ROS-free.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

import can

from hhbus_can_bench.protocol import CanProtocolError

TRACE_SUFFIXES = (".blf", ".asc", ".log")


def check_trace_path(path) -> Path:
    """FILE's suffix names a format python-can writes and its directory exists; else a user error."""
    p = Path(path)
    if p.suffix.lower() not in TRACE_SUFFIXES:
        raise CanProtocolError(f"argument --can-log: {p}: the suffix must be one of {', '.join(TRACE_SUFFIXES)} "
                               "(BLF, ASC, candump log)")
    if not p.parent.is_dir():
        raise CanProtocolError(f"argument --can-log: {p.parent} is not a directory")
    return p


class TracedBus(can.BusABC):
    """A bus that logs every frame sent and received on ``bus`` to ``path`` (can.Logger)."""

    def __init__(self, bus: can.BusABC, path, **kwargs):
        self.path = check_trace_path(path).resolve()
        self.partial = self.path.with_name(f".{self.path.stem}.partial{self.path.suffix}")
        try:
            self.logger = can.Logger(str(self.partial))
        except (OSError, ValueError) as exc:
            raise CanProtocolError(f"argument --can-log: cannot write {self.path}: {exc}") from None
        self.bus = bus
        self.frames_logged = 0
        self.channel_info = f"{bus.channel_info} (traced to {self.path.name})"
        self._closed = False
        super().__init__(channel=getattr(bus, "channel", None), **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.bus.send(msg, timeout)
        logged = can.Message(timestamp=time.time(), arbitration_id=msg.arbitration_id, data=msg.data,
                             is_extended_id=msg.is_extended_id, is_fd=msg.is_fd, bitrate_switch=msg.bitrate_switch,
                             is_error_frame=msg.is_error_frame, is_remote_frame=msg.is_remote_frame,
                             is_rx=False, channel=msg.channel)
        self.logger(logged)
        self.frames_logged += 1

    def _recv_internal(self, timeout):
        msg = self.bus.recv(timeout)
        if msg is not None:
            if not msg.timestamp:
                msg.timestamp = time.time()
            msg.is_rx = True
            self.logger(msg)
            self.frames_logged += 1
        return msg, False

    def shutdown(self) -> None:
        """Shut the inner bus down, close the trace and move it to its name."""
        if self._closed:
            return
        self._closed = True
        try:
            super().shutdown()
            self.bus.shutdown()
        finally:
            self.logger.stop()
            os.replace(self.partial, self.path)


def traced(bus: can.BusABC, path) -> can.BusABC:
    """``bus`` itself when ``path`` is empty, else the bus with its trace."""
    return TracedBus(bus, path) if path else bus

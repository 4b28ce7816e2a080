"""recorder_node: records every graph topic to a rosbag2 directory (MCAP storage).

Raw (serialized) subscriptions (``raw=True``) on every /hhbus topic, /clock and /diagnostics;
the received CDR bytes go unchanged into ``hhbus_bringup.bag.BagWriter`` (rosbags, rosbag2 v9,
MCAP, message definitions embedded). The log time of a message is its own header stamp (read from
the first 12 CDR bytes, no deserialisation): simulated time in lockstep, wall time in realtime.

On SIGINT/SIGTERM it stops, drains what DDS still holds (until nothing arrived for
``drain_idle_s``), closes the bag (summary, metadata.yaml) and exits 0. On SIGKILL the MCAP file
keeps every chunk written so far (see hhbus_bringup.bag for the loss bound). Chunks are compressed
by parameter ``compression`` (zstd, lz4, none; ``./hhbus run --bag-compression``). A write the OS
refuses (disk full) stops the recording: an error on /diagnostics, exit status EXIT_BAG_FAILED,
the chunks closed before it kept for ``hhbus bag recover`` (docs/faults.md).
"""
from __future__ import annotations

import importlib
import os
import time

from hhbus_node_shell.cdr import cdr_stamp_ns
from hhbus_common.process_exit import exit_process
from hhbus_node_shell.graph_node import GraphNode, declare, expected_counts, run_node, steady_clock
from hhbus_node_shell.qos import graph_qos
from hhbus_node_shell.topics import TOPIC_KEYS, TOPIC_TYPES

from hhbus_bringup.bag import (DEFAULT_CHUNK_BYTES, DEFAULT_CHUNK_PERIOD_S, DEFAULT_COMPRESSION, BagError,
                               BagWriter)

#: the recorder's exit status when the bag could not be written (disk full)
EXIT_BAG_FAILED = 3


def message_class(type_name: str):
    pkg, _msg, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


class RecorderNode(GraphNode):
    def __init__(self):
        super().__init__("recorder_node")
        output = str(declare(self, "output", ""))
        if not output:
            raise ValueError("parameter 'output': the bag directory to create is required")
        topics = list(declare(self, "topics", list(TOPIC_TYPES)))
        unknown = [t for t in topics if t not in TOPIC_TYPES]
        if unknown:
            raise ValueError(f"parameter 'topics': unknown topic(s) {', '.join(unknown)} "
                             f"(known: {', '.join(TOPIC_TYPES)})")
        self.drain_idle_s = float(declare(self, "drain_idle_s", 0.3))
        self.drain_max_s = float(declare(self, "drain_max_s", 10.0))
        chunk_bytes = int(declare(self, "chunk_bytes", DEFAULT_CHUNK_BYTES))
        chunk_period = float(declare(self, "chunk_period_s", DEFAULT_CHUNK_PERIOD_S))
        compression = str(declare(self, "compression", DEFAULT_COMPRESSION))
        custom = {"hhbus.recorder": "hhbus_bringup.recorder_node"}
        if os.environ.get("ROS_DOMAIN_ID") is not None:  # the run's own domain (hhbus_bringup.domains)
            custom["hhbus.ros_domain_id"] = os.environ["ROS_DOMAIN_ID"]
        self.bag = BagWriter(output, {t: TOPIC_TYPES[t] for t in topics}, chunk_bytes, chunk_period,
                             custom_data=custom, compression=compression)
        self.last_rx = time.monotonic()
        qos = graph_qos()
        # the publishers of its graph, per topic (the launcher knows them): the gate checks them,
        # so a stranger on a recorded topic stops the run before its first step
        expected = expected_counts(self, "expected_publishers", {TOPIC_KEYS[t]: 0 for t in topics})
        for topic in topics:
            self.gate.add_subscription(self.create_subscription(
                message_class(TOPIC_TYPES[topic]), topic, self._writer_for(topic), qos, raw=True),
                expected[TOPIC_KEYS[topic]])
        self.create_timer(0.1, self._tick, clock=steady_clock())
        self.get_logger().info(f"recording {len(topics)} topics to {output}")
        # the live view (./hhbus run --live): the same bytes to Foxglove's WebSocket protocol
        live_port = int(declare(self, "live_port", -1))  # -1: off; 0: any free port
        self.live = None
        if live_port >= 0:
            from hhbus_bringup.live_view import DEFAULT_LIVE_HOST, LiveView  # deferred: foxglove-sdk, only with --live
            host = str(declare(self, "live_host", DEFAULT_LIVE_HOST))
            self.live = LiveView({t: TOPIC_TYPES[t] for t in topics}, host=host, port=live_port)
            self.get_logger().info(f"live view: ws://{self.live.host}:{self.live.port} (Foxglove)")

    def _bag_failed(self, exc: BagError) -> None:
        """A write the OS refused (disk full): an error on /diagnostics (the launcher's message) and
        the run ends with a fault; the bag keeps its closed chunks (``hhbus bag recover``)."""
        self.publish_diagnostic("error", f"recording stopped: {exc}", {"chunks": self.bag.chunks_written})
        self.finish(EXIT_BAG_FAILED, f"recording stopped: {exc}")

    def _tick(self) -> None:
        try:
            self.bag.tick()
        except BagError as exc:
            self._bag_failed(exc)

    def _writer_for(self, topic: str):
        write = self.bag.write

        def callback(data: bytes):
            stamp = cdr_stamp_ns(data)
            try:
                write(topic, stamp, data)
            except BagError as exc:
                self._bag_failed(exc)
            if self.live is not None:
                self.live.log(topic, stamp, data)
            self.last_rx = time.monotonic()
        return callback

    def report_diagnostics(self):
        counts = self.bag.counts()
        self.publish_diagnostic("ok", f"recording, {sum(counts.values())} messages",
                                {**{f"count:{t}": n for t, n in counts.items()},
                                 "chunks": self.bag.chunks_written})

    def drain(self, executor) -> None:
        start = time.monotonic()
        self.last_rx = start  # idle counted from the drain: what was just published (a final error) is still taken
        while (time.monotonic() - self.last_rx < self.drain_idle_s
               and time.monotonic() - start < self.drain_max_s):
            executor.spin_once(timeout_sec=0.05)

    def before_exit(self) -> None:
        try:
            self.bag.close()
        except BagError as exc:
            self._bag_failed(exc)
        if self.live is not None:
            self.live.close()

    def stats(self) -> dict:
        out = super().stats()
        out["recorded"] = self.bag.counts()
        if self.live is not None:
            out["live_view"] = {"host": self.live.host, "port": self.live.port, "sent": self.live.sent}
        return out


def main(args=None) -> int:
    return run_node(RecorderNode, args)


if __name__ == "__main__":
    exit_process(main())

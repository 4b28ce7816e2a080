"""The live view: the graph's topics served to Foxglove over its WebSocket protocol (foxglove-sdk).

``./hhbus run --live [--live-port 8765] [--live-host 127.0.0.1]``. The recorder, which already
receives every topic's serialized (CDR) bytes, hands each message to ``LiveView.log`` as well:
no extra DDS endpoint, no deserialisation. Each topic is one Foxglove channel with message encoding
``cdr`` and its ``ros2msg`` schema (the definition the bag embeds, from the same rosbags typestore),
and each message's log time is the one the bag gets (its header stamp: simulated time in lockstep).
So the layout docs/foxglove/hhbus_layout.json reads the live stream and a recorded bag alike.

It binds to 127.0.0.1 unless told otherwise. A channel nobody subscribes to costs one check.
"""
from __future__ import annotations

import foxglove
from foxglove import Schema

from hhbus_bringup.bag import typestore

DEFAULT_LIVE_HOST = "127.0.0.1"
DEFAULT_LIVE_PORT = 8765


class LiveView:
    def __init__(self, topics: dict[str, str], host: str = DEFAULT_LIVE_HOST, port: int = DEFAULT_LIVE_PORT,
                 name: str = "hhbus"):
        store = typestore()
        self.context = foxglove.Context()
        self.channels = {}
        for topic, msgtype in topics.items():
            msgdef, _hash = store.generate_msgdef(msgtype, ros_version=2)
            schema = Schema(name=msgtype, encoding="ros2msg", data=msgdef.encode())
            self.channels[topic] = foxglove.Channel(topic, schema=schema, message_encoding="cdr",
                                                    context=self.context)
        self.server = foxglove.start_server(name=name, host=host, port=port, context=self.context)
        self.host, self.port = host, self.server.port
        self.sent = 0

    def log(self, topic: str, log_time_ns: int, data: bytes) -> None:
        channel = self.channels[topic]
        if channel.has_sinks():
            channel.log(data if isinstance(data, bytes) else bytes(data), log_time=log_time_ns)
            self.sent += 1

    def close(self) -> None:
        self.server.stop()

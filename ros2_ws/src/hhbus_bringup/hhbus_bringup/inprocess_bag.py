"""Record an in-process closed-loop run as a rosbag2 (MCAP) directory with the graph's topics and
types, so `hhbus report` and any bag tool read in-process and graph runs alike (no rclpy)."""
from __future__ import annotations

from dataclasses import fields
from pathlib import Path

from hhbus_bringup.bag import BagWriter, typestore

TOPIC_TYPES = {
    "/hhbus/cycle/reference": "hhbus_msgs/msg/CycleReference",
    "/hhbus/driver/command": "hhbus_msgs/msg/DriverCommand",
    "/hhbus/hst/command": "hhbus_msgs/msg/HstCommand",
    "/hhbus/plant/state": "hhbus_msgs/msg/PlantState",
}


def _message(store, msgtype: str, sample, stamp_ns: int):
    types = store.types
    header = types["std_msgs/msg/Header"](
        stamp=types["builtin_interfaces/msg/Time"](sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000),
        frame_id="")
    values = {f.name: getattr(sample, f.name) for f in fields(sample)}
    return types[msgtype](header=header, **values)


def write_run_bag(result, path, **options) -> dict[str, int]:
    """Write `result` (hhbus_analysis.simulation.ClosedLoopResult) to the bag directory `path`.
    Step k's reference and commands are stamped t_k; state k at t_k. Returns counts per topic.
    `options`: BagWriter's (chunk_bytes, compression)."""
    store = typestore()
    path = Path(path)
    writer = BagWriter(path, TOPIC_TYPES, custom_data={"hhbus.source": "in-process", "hhbus.cycle": result.cycle_name,
                                                       "hhbus.strategy": result.strategy}, **options)
    dt_ns = round(result.dt * 1e9)
    try:
        streams = (("/hhbus/plant/state", result.states), ("/hhbus/cycle/reference", result.references),
                   ("/hhbus/driver/command", result.driver_commands), ("/hhbus/hst/command", result.hst_commands))
        for k in range(len(result.states)):
            for topic, samples in streams:
                if k < len(samples):
                    stamp = samples[k].step * dt_ns
                    msg = _message(store, TOPIC_TYPES[topic], samples[k], stamp)
                    writer.write(topic, stamp, bytes(store.serialize_cdr(msg, TOPIC_TYPES[topic])))
    finally:
        writer.close()
    return writer.counts()

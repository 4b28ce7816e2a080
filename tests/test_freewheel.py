"""The `freewheel` coast policy (issue 13): HstCommand.emotor_enabled end to end.

(a) the message, the bags and the CAN codec carry the bit; old bags read it as true.
"""
from __future__ import annotations

import math
from pathlib import Path

import pytest

from hhbus_common.signals import DriverCommandSample, HstCommandSample

ROOT = Path(__file__).resolve().parents[1]


# ---- (a) the bit on every path


@pytest.mark.parametrize("enabled", [True, False])
def test_hst_command_message_round_trip_carries_emotor_enabled(enabled):
    from rclpy.serialization import deserialize_message, serialize_message

    from hhbus_msgs.msg import HstCommand
    from hhbus_node_shell.conversions import msg_to_sample, sample_to_msg

    sample = HstCommandSample(step=7, motor_displacement_fraction=0.1, pump_displacement_fraction=0.1,
                              reference_emotor_speed=math.nan, valve_mode=0, emotor_enabled=enabled)
    msg = sample_to_msg(sample, HstCommand())
    assert msg.emotor_enabled is enabled
    back = msg_to_sample(deserialize_message(serialize_message(msg), HstCommand), HstCommandSample)
    assert back.emotor_enabled is enabled and back.step == 7


def test_hst_command_default_is_enabled():
    from hhbus_msgs.msg import HstCommand
    assert HstCommandSample(0, 1.0, 1.0, 0.0).emotor_enabled is True
    assert HstCommand().emotor_enabled is False  # rosidl's default: every writer sets the field


def test_bag_recorded_before_the_field_reads_enabled(tmp_path):
    """A bag whose HstCommand definition has no emotor_enabled decodes by its own definition and
    the sample takes the default (True)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from hhbus_bringup.bag import read_messages
    from hhbus_node_shell.conversions import msg_to_sample

    definition = (ROOT / "ros2_ws/src/hhbus_msgs/msg/HstCommand.msg").read_text()
    assert "bool emotor_enabled" in definition
    old_definition = definition.split("bool emotor_enabled")[0]
    old = get_typestore(Stores.ROS2_JAZZY)
    old.register(get_types_from_msg(old_definition, "hhbus_msgs/msg/HstCommand"))
    types = old.types
    msg = types["hhbus_msgs/msg/HstCommand"](
        header=types["std_msgs/msg/Header"](stamp=types["builtin_interfaces/msg/Time"](sec=0, nanosec=10_000_000),
                                            frame_id=""),
        step=1, motor_displacement_fraction=0.5, pump_displacement_fraction=1.0, reference_emotor_speed=200.0,
        valve_mode=0)
    bag = tmp_path / "bag"
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection("/hhbus/hst/command", "hhbus_msgs/msg/HstCommand", typestore=old)
        writer.write(conn, 10_000_000, old.serialize_cdr(msg, "hhbus_msgs/msg/HstCommand"))
    (decoded,) = [m for _t, _ts, m in read_messages(bag)]
    sample = msg_to_sample(decoded, HstCommandSample)
    assert sample.emotor_enabled is True and sample.motor_displacement_fraction == 0.5


def test_msg_to_sample_still_refuses_a_missing_required_field():
    from types import SimpleNamespace

    from hhbus_node_shell.conversions import msg_to_sample
    with pytest.raises(AttributeError, match="reference_emotor_speed"):
        msg_to_sample(SimpleNamespace(step=1, motor_displacement_fraction=1.0, pump_displacement_fraction=1.0),
                      HstCommandSample)


@pytest.mark.parametrize("enabled", [True, False])
def test_can_command_frame_carries_emotor_enabled(enabled):
    pytest.importorskip("cantools")
    from hhbus_can_bench.protocol import COMMAND, BenchProtocol, Endpoint

    protocol = BenchProtocol()
    sig = protocol.command_signals["emotor_enabled"]
    assert sig.bits == 1 and not sig.is_float
    driver = DriverCommandSample(5, 0.0, 0.2, -0.2)
    hst = HstCommandSample(5, 0.1, 0.1, math.nan, 0, emotor_enabled=enabled)
    sender, receiver = Endpoint(protocol), Endpoint(protocol)
    frame = sender.pack(COMMAND, protocol.command_values(driver, hst, 0.01))
    name, values = receiver.unpack(frame)
    _driver, back, _grade = protocol.command_from_values(values)
    assert name == COMMAND and back.emotor_enabled is enabled
    assert protocol.quantise_command(driver, hst, 0.01)[1].emotor_enabled is enabled
    # the bit is its own: flipping it changes the frame (and with it the checksum) and nothing else
    other = sender.pack(COMMAND, protocol.command_values(driver, HstCommandSample(5, 0.1, 0.1, math.nan, 0,
                                                                                  emotor_enabled=not enabled), 0.01))
    assert receiver.unpack(other)[1]["emotor_enabled"] == int(not enabled)

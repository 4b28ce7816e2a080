"""hhbus_node_shell.cdr.SampleCodec (issue 15: the nodes' messages as CDR bytes, no rclpy message
objects) against the reference path it replaces: ``serialize_message(sample_to_msg(...))`` and
``msg_to_sample(deserialize_message(...))``, on every field of every graph message type, NaN,
infinities, integer limits, defaults, any frame_id and both byte orders."""
from __future__ import annotations

import math
import struct
from dataclasses import MISSING, dataclass, fields

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from graph_support import requires_ros

pytestmark = requires_ros

#: CDR size (= alignment) of each primitive in the hhbus messages, written out here on purpose:
#: the padding oracle below must not reuse the codec's own table
SIZES = {"boolean": 1, "uint8": 1, "uint32": 4, "uint64": 8, "double": 8}
INT_MAX = {"uint8": 2**8 - 1, "uint32": 2**32 - 1, "uint64": 2**64 - 1}

any_float = st.floats(allow_nan=True, allow_infinity=True, width=64)


def _types():
    from hhbus_common.signals import (CycleReferenceSample, DriverCommandSample, HstCommandSample,
                                      PlantStateSample)
    from hhbus_msgs.msg import CycleReference, DriverCommand, HstCommand, PlantState
    return [(PlantState, PlantStateSample), (CycleReference, CycleReferenceSample),
            (DriverCommand, DriverCommandSample), (HstCommand, HstCommandSample)]


TYPE_NAMES = ["PlantState", "CycleReference", "DriverCommand", "HstCommand"]


def _pad_offsets(msg_type) -> set[int]:
    """Byte offsets of the alignment padding of a message with an empty frame_id (body from 13)."""
    off, pads = 13, set()
    for kind in list(msg_type.get_fields_and_field_types().values())[1:]:
        while off % SIZES[kind]:
            pads.add(4 + off)
            off += 1
        off += SIZES[kind]
    return pads


def _bits(v):
    return struct.pack("<d", v) if isinstance(v, float) else (type(v), v)


def _field_value(kind: str, draw):
    if kind == "boolean":
        return draw(st.booleans())
    if kind in INT_MAX:
        return draw(st.sampled_from([0, INT_MAX[kind]]) | st.integers(0, INT_MAX[kind]))
    return draw(any_float | st.sampled_from([0.0, -0.0, 5e-324, -1.7976931348623157e308]))


@st.composite
def samples(draw, index: int):
    msg_type, sample_type = _types()[index]
    kinds = msg_type.get_fields_and_field_types()
    kwargs = {}
    for f in fields(sample_type):
        # a field with a default may be left to it (the message then carries the sample's default)
        if f.default is not MISSING and draw(st.booleans()):
            continue
        kwargs[f.name] = _field_value(kinds[f.name], draw)
    return sample_type(**kwargs)


stamps = st.integers(0, 2**31 - 1).map(lambda s: s * 1_000_000_000) | st.integers(0, (2**31 - 1) * 10**9 + 999_999_999)


@pytest.mark.parametrize("index", range(4), ids=TYPE_NAMES)
@settings(max_examples=80, deadline=None)
@given(data=st.data(), stamp_ns=stamps, frame_id=st.text(st.characters(min_codepoint=32, max_codepoint=126),
                                                          max_size=13))
def test_codec_equals_the_rclpy_path_on_every_field(index, data, stamp_ns, frame_id):
    from rclpy.serialization import deserialize_message, serialize_message

    from hhbus_node_shell.cdr import SampleCodec
    from hhbus_node_shell.conversions import msg_to_sample, sample_to_msg, time_of_ns

    msg_type, sample_type = _types()[index]
    sample = data.draw(samples(index))
    codec = SampleCodec(msg_type, sample_type)
    msg = sample_to_msg(sample, msg_type(), time_of_ns(stamp_ns))
    # encode: rclpy's bytes, its padding (left uninitialised by rclpy's serialize_message) as zeros,
    # which is what the graph's publishers put on the wire (the bags recorded before the codec)
    reference = serialize_message(msg)
    pads = _pad_offsets(msg_type)
    encoded = codec.encode(sample, stamp_ns)
    assert encoded == bytes(0 if i in pads else b for i, b in enumerate(reference))
    assert all(encoded[i] == 0 for i in pads)
    # decode: any frame_id (the body's alignment moves with it)
    msg.header.frame_id = frame_id
    wire = serialize_message(msg)
    decoded, expected = codec.decode(wire), msg_to_sample(deserialize_message(wire, msg_type), sample_type)
    assert type(decoded) is sample_type
    assert [_bits(getattr(decoded, f.name)) for f in fields(sample_type)] == \
        [_bits(getattr(expected, f.name)) for f in fields(sample_type)]
    assert [_bits(getattr(codec.decode(encoded), f.name)) for f in fields(sample_type)] == \
        [_bits(getattr(sample, f.name)) for f in fields(sample_type)]


def test_big_endian_bytes_decode():
    from hhbus_common.signals import CycleReferenceSample
    from hhbus_msgs.msg import CycleReference

    from hhbus_node_shell.cdr import SampleCodec

    # CDR_BE, stamp 7 s 5 ns, frame_id "ab" (length 3 with the NUL), step at body offset 16
    data = (b"\x00\x00\x00\x00" + struct.pack(">iII", 7, 5, 3) + b"ab\x00" + b"\x00"
            + struct.pack(">Qddd?", 42, 1.5, -0.25, math.inf, True))
    sample = SampleCodec(CycleReference, CycleReferenceSample).decode(data)
    assert sample == CycleReferenceSample(42, 1.5, -0.25, math.inf, True)


def test_values_struct_refuses_take_the_reference_casts():
    from hhbus_common.signals import HstCommandSample
    from hhbus_msgs.msg import HstCommand
    from rclpy.serialization import serialize_message

    from hhbus_node_shell.cdr import SampleCodec
    from hhbus_node_shell.conversions import sample_to_msg

    codec = SampleCodec(HstCommand, HstCommandSample)
    loose = HstCommandSample(3.0, 1, "0.5", 0.0, valve_mode=2.0, emotor_enabled=0)  # what sample_to_msg casts
    pads = _pad_offsets(HstCommand)
    reference = serialize_message(sample_to_msg(loose, HstCommand()))
    assert codec.encode(loose, 0) == bytes(0 if i in pads else b for i, b in enumerate(reference))
    with pytest.raises(ValueError, match=r"HstCommand.valve_mode = 300 is outside 0..255"):
        codec.encode(HstCommandSample(1, 0.5, 0.5, 0.0, 300), 0)
    with pytest.raises(ValueError, match=r"HstCommand.step = -1 is outside"):
        codec.encode(HstCommandSample(-1, 0.5, 0.5, 0.0), 0)
    with pytest.raises(ValueError, match=r"HstCommand: stamp 2147483648000000000 ns is outside builtin_interfaces/Time"):
        codec.encode(HstCommandSample(1, 0.5, 0.5, 0.0), 2**31 * 10**9)


def test_a_sample_without_some_message_fields_sends_the_message_defaults():
    from hhbus_msgs.msg import HstCommand
    from rclpy.serialization import deserialize_message

    from hhbus_node_shell.cdr import SampleCodec

    @dataclass(frozen=True)
    class Displacements:  # a client's own sample: no valve_mode, no emotor_enabled
        step: int
        motor_displacement_fraction: float
        pump_displacement_fraction: float
        reference_emotor_speed: float

    msg = deserialize_message(SampleCodec(HstCommand, Displacements).encode(Displacements(9, 0.25, 1.0, math.nan),
                                                                            12_000_000_000), HstCommand)
    assert (msg.step, msg.motor_displacement_fraction, msg.pump_displacement_fraction) == (9, 0.25, 1.0)
    assert math.isnan(msg.reference_emotor_speed)
    assert (msg.valve_mode, msg.emotor_enabled) == (0, True)  # the .msg's defaults
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (12, 0)


def test_clock_bytes_and_refusals():
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock
    from diagnostic_msgs.msg import DiagnosticArray
    from hhbus_common.signals import PlantStateSample
    from hhbus_msgs.msg import PlantState

    from hhbus_node_shell.cdr import SampleCodec, clock_cdr
    from hhbus_node_shell.conversions import time_of_ns

    for ns in (0, 10_000_000, 2**31 * 10**9 - 1):
        assert clock_cdr(ns) == serialize_message(Clock(clock=time_of_ns(ns)))
    with pytest.raises(TypeError, match="does not start with a std_msgs/Header"):
        SampleCodec(Clock, PlantStateSample)
    with pytest.raises(TypeError, match="non-primitive fields: status"):
        SampleCodec(DiagnosticArray, PlantStateSample)
    codec = SampleCodec(PlantState, PlantStateSample)
    data = codec.encode(PlantStateSample(**{f.name: 0 for f in fields(PlantStateSample)}), 0)
    with pytest.raises(ValueError, match=r"PlantState: 100 CDR bytes do not decode"):
        codec.decode(data[:100])

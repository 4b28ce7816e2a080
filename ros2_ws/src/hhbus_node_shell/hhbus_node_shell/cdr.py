"""Serialized (CDR) graph messages: peeks (stamp, step) and the samples' codec.

The graph's messages are plain CDR (XCDR1, what rmw_fastrtps writes: a 4-byte encapsulation
header, then the fields, each aligned to its own size counted from the body start). Every graph
message starts with a std_msgs/Header (or, /clock, the Time itself), so the stamp sits right after
the encapsulation header; byte 1 gives the endianness.

``SampleCodec`` turns a ``hhbus_common.signals`` sample straight into the CDR bytes of its message
and back, with one ``struct`` call each way (issue 15: the rclpy message setters and the C
conversions cost ~200 us per lockstep step for PlantState alone). Its layout is read from the
message class (``get_fields_and_field_types``), so the .msg files stay the one definition; the bytes
equal ``serialize_message(sample_to_msg(...))`` with its alignment padding zero (as the graph's
publishers wrote it; rclpy's serialize_message leaves it uninitialised) and a decode equals
``msg_to_sample`` of the deserialised message (tests/test_cdr_codec.py): the bags and the lockstep
numbers are unchanged.
"""
from __future__ import annotations

import operator
import struct
from dataclasses import fields

from hhbus_node_shell.conversions import cast_for

ENCAPSULATION_LE = b"\x00\x01\x00\x00"  # CDR_LE, no options (what rmw_fastrtps writes on x86)


def cdr_stamp_ns(data: bytes) -> int:
    """Nanoseconds of the leading builtin_interfaces/Time of a CDR message."""
    fmt = "<iI" if data[1] == 1 else ">iI"
    sec, nsec = struct.unpack_from(fmt, data, 4)
    return sec * 1_000_000_000 + nsec


def cdr_header_end(data: bytes) -> int:
    """Offset (from the CDR body start) right after std_msgs/Header (stamp + frame_id string)."""
    fmt = "<I" if data[1] == 1 else ">I"
    (strlen,) = struct.unpack_from(fmt, data, 4 + 8)
    return 8 + 4 + strlen


def cdr_step_and_time(data: bytes) -> tuple[int, float]:
    """(step, time) of a serialized hhbus_msgs/PlantState without deserialising it."""
    end = cdr_header_end(data)
    off = (end + 7) & ~7
    fmt = "<Qd" if data[1] == 1 else ">Qd"
    return struct.unpack_from(fmt, data, 4 + off)


def cdr_step(data: bytes) -> int:
    """``step`` (the uint64 right after the header) of any serialized hhbus_msgs message."""
    end = cdr_header_end(data)
    off = (end + 7) & ~7
    return struct.unpack_from("<Q" if data[1] == 1 else ">Q", data, 4 + off)[0]


_NS_PER_S = 1_000_000_000
_STAMP = struct.Struct("<iI")
_EMPTY_FRAME_ID = b"\x01\x00\x00\x00"  # little-endian string length 1: frame_id "" (its NUL)


def clock_cdr(stamp_ns: int) -> bytes:
    """The CDR bytes of rosgraph_msgs/Clock at ``stamp_ns`` (= serialize_message of that Clock)."""
    return ENCAPSULATION_LE + _STAMP.pack(*divmod(stamp_ns, _NS_PER_S))


#: struct code of each primitive ROS field type (its size is its CDR alignment)
PRIMITIVES = {"boolean": "?", "octet": "B", "byte": "B", "char": "B", "uint8": "B", "int8": "b",
              "uint16": "H", "int16": "h", "uint32": "I", "int32": "i", "uint64": "Q", "int64": "q",
              "float": "f", "double": "d", "float32": "f", "float64": "d"}


def _layout(codes: list[str], start: int) -> str:
    """struct format (no byte order) of fields ``codes`` from body offset ``start``, with the pads."""
    out, off = [], start
    for code in codes:
        size = struct.calcsize(code)
        pad = -off % size
        if pad:
            out.append(f"{pad}x")
        out.append(code)
        off += pad + size
    return "".join(out)


class SampleCodec:
    """CDR bytes <-> sample of one graph message type (a std_msgs/Header, then primitive fields).

    ``encode(sample, stamp_ns)`` gives the bytes rclpy would serialise from
    ``sample_to_msg(sample, msg_type(), stamp)`` (frame_id empty, padding zero; message fields the
    sample lacks keep the message's defaults); ``decode(data)`` gives ``msg_to_sample`` of the deserialised
    message, whatever its frame_id and byte order. A value ``struct`` refuses (an out-of-range
    integer, a float for an integer field) goes through the reference casts of
    ``hhbus_node_shell.conversions``, which convert it as ``sample_to_msg`` does or raise its
    ValueError naming the field."""

    def __init__(self, msg_type, sample_type):
        kinds = msg_type.get_fields_and_field_types()
        names = list(kinds)
        if not names or kinds[names[0]] != "std_msgs/Header":
            raise TypeError(f"SampleCodec: {msg_type.__name__} does not start with a std_msgs/Header")
        body = names[1:]
        unsupported = [f"{n} ({kinds[n]})" for n in body if kinds[n] not in PRIMITIVES]
        if unsupported:
            raise TypeError(f"SampleCodec: {msg_type.__name__} has non-primitive fields: {', '.join(unsupported)}")
        sample_names = [f.name for f in fields(sample_type)]
        extra = [n for n in sample_names if n not in kinds]
        if extra:
            raise TypeError(f"SampleCodec: {sample_type.__name__} fields {', '.join(extra)} are not in "
                            f"{msg_type.__name__}")
        self.msg_type, self.sample_type = msg_type, sample_type
        self._codes = [PRIMITIVES[kinds[n]] for n in body]
        # encode: the sample's values in message order; a field the sample lacks: the message default
        defaults = msg_type()
        self._sample_fields = [n for n in body if n in sample_names]
        self._getter = operator.attrgetter(*self._sample_fields) if len(self._sample_fields) > 1 else (
            lambda s, _n=self._sample_fields[0]: (getattr(s, _n),))
        self._complete = self._sample_fields == body
        self._defaults = {n: getattr(defaults, n) for n in body}
        # the header with frame_id "" (length 1: the NUL), then the body from offset 13
        self._encode = struct.Struct("<iII1x" + _layout(self._codes, 13))
        self._body = body
        # decode: per byte order and body start (mod 8, the largest alignment) one struct
        self._decoders: dict[tuple[bool, int], struct.Struct] = {}
        self._positional = body == sample_names
        self._sample_index = [body.index(n) for n in sample_names]
        self._casts = None

    # -- encode
    def encode(self, sample, stamp_ns: int) -> bytes:
        sec, nsec = divmod(stamp_ns, _NS_PER_S)
        values = self._getter(sample)
        try:
            if self._complete:
                return ENCAPSULATION_LE + self._encode.pack(sec, nsec, 1, *values)
            return ENCAPSULATION_LE + self._encode.pack(sec, nsec, 1, *self._with_defaults(values))
        except struct.error:
            values = self._cast(self._with_defaults(values))  # raises naming a field out of range
        try:
            return ENCAPSULATION_LE + self._encode.pack(sec, nsec, 1, *values)
        except struct.error:
            raise ValueError(f"{self.msg_type.__name__}: stamp {stamp_ns} ns is outside builtin_interfaces/Time") from None

    def _with_defaults(self, values) -> list:
        given = dict(zip(self._sample_fields, values))
        return [given[n] if n in given else self._defaults[n] for n in self._body]

    def _cast(self, values) -> list:
        """The reference casts (sample_to_msg's): int(), float(), bool() with the range checks."""
        if self._casts is None:
            self._casts = [cast_for(self.msg_type, n) for n in self._body]
        return [cast(v) for cast, v in zip(self._casts, values)]

    # -- decode
    def decode(self, data: bytes):
        if data[1] == 1 and data[12:16] == _EMPTY_FRAME_ID:  # what the graph's nodes send: one struct call
            try:
                values = self._encode.unpack_from(data, 4)[3:]
            except struct.error as exc:
                raise ValueError(f"{self.msg_type.__name__}: {len(data)} CDR bytes do not decode ({exc})") from None
        else:
            values = self._decode_any(data)
        if self._positional:
            return self.sample_type(*values)
        return self.sample_type(*[values[i] for i in self._sample_index])

    def _decode_any(self, data: bytes) -> tuple:
        """The body's values whatever the byte order and the frame_id."""
        little = data[1] == 1
        start = cdr_header_end(data)
        skip = start & 7  # the body is read from the 8-aligned offset at or before the header's end
        key = (little, skip)
        unpack = self._decoders.get(key)
        if unpack is None:
            unpack = self._decoders[key] = struct.Struct(
                ("<" if little else ">") + (f"{skip}x" if skip else "") + _layout(self._codes, skip))
        try:
            return unpack.unpack_from(data, 4 + start - skip)
        except struct.error as exc:
            raise ValueError(f"{self.msg_type.__name__}: {len(data)} CDR bytes do not decode ({exc})") from None

"""Sample <-> message copies (generic, by ``dataclasses.fields``) and stamps of lockstep steps.

The copies are the reference path (replay, tests, any client with rclpy messages); the nodes' hot
path is ``hhbus_node_shell.cdr.SampleCodec`` (sample <-> CDR bytes), which equals them (issue 15)."""
from __future__ import annotations

from dataclasses import MISSING, fields
from typing import Callable

from builtin_interfaces.msg import Time

_FIELDS_CACHE: dict[type, tuple[str, ...]] = {}


def _names(sample_type) -> tuple[str, ...]:
    names = _FIELDS_CACHE.get(sample_type)
    if names is None:
        names = tuple(f.name for f in fields(sample_type))
        _FIELDS_CACHE[sample_type] = names
    return names


_CASTS: dict[tuple[type, str], Callable] = {}


_INT_RANGES = {"uint8": (0, 2**8 - 1), "uint16": (0, 2**16 - 1), "uint32": (0, 2**32 - 1),
               "uint64": (0, 2**64 - 1), "int8": (-2**7, 2**7 - 1), "int16": (-2**15, 2**15 - 1),
               "int32": (-2**31, 2**31 - 1), "int64": (-2**63, 2**63 - 1), "byte": (0, 255), "char": (0, 255)}


def _int_cast(msg_type, name: str, lo: int, hi: int):
    def cast(value):
        v = int(value)
        if not lo <= v <= hi:  # the rosidl setters do not check ranges: serialisation would wrap
            raise ValueError(f"{msg_type.__name__}.{name} = {v} is outside {lo}..{hi}")
        return v
    return cast


def cast_for(msg_type, name: str):
    """The cast of field ``name`` of ``msg_type`` (bool, a range-checked int, else float)."""
    kind = msg_type.get_fields_and_field_types().get(name, "")
    if kind == "boolean":
        return bool
    if kind in _INT_RANGES:
        return _int_cast(msg_type, name, *_INT_RANGES[kind])
    return float


def sample_to_msg(sample, msg, stamp: Time | None = None):
    """Copy every field of a ``hhbus_common.signals`` sample into the ROS message ``msg``.

    Integers outside the field's range raise ValueError (rosidl would wrap them silently)."""
    for name in _names(type(sample)):
        value = getattr(sample, name)
        key = (type(msg), name)
        cast = _CASTS.get(key)
        if cast is None:
            cast = _CASTS[key] = cast_for(type(msg), name)
        setattr(msg, name, cast(value))
    if stamp is not None:
        msg.header.stamp = stamp
    return msg


_REQUIRED_CACHE: dict[type, tuple[str, ...]] = {}


def _required(sample_type) -> tuple[str, ...]:
    names = _REQUIRED_CACHE.get(sample_type)
    if names is None:
        names = tuple(f.name for f in fields(sample_type) if f.default is MISSING and f.default_factory is MISSING)
        _REQUIRED_CACHE[sample_type] = names
    return names


def msg_to_sample(msg, sample_type):
    """Build a ``hhbus_common.signals`` sample from the same-named fields of a ROS message. A
    field with a default that the message lacks (a bag recorded before the field was added, e.g.
    HstCommand.emotor_enabled) takes the default; a missing field without one raises."""
    names = _names(sample_type)
    try:
        return sample_type(**{name: getattr(msg, name) for name in names})
    except AttributeError:
        pass
    missing = [n for n in _required(sample_type) if not hasattr(msg, n)]
    if missing:
        raise AttributeError(f"{type(msg).__name__} lacks {', '.join(missing)} for {sample_type.__name__}")
    return sample_type(**{name: getattr(msg, name) for name in names if hasattr(msg, name)})


def step_stamp_ns(step: int, dt: float) -> int:
    """The stamp of lockstep step k in nanoseconds: t_k = k * dt, from integers so it never drifts."""
    return step * int(round(dt * 1e9))


def time_of_ns(ns: int) -> Time:
    """builtin_interfaces/Time of a stamp in nanoseconds."""
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def stamp_of(step: int, dt: float) -> Time:
    """The stamp of lockstep step k (``step_stamp_ns``) as a builtin_interfaces/Time."""
    return time_of_ns(step_stamp_ns(step, dt))


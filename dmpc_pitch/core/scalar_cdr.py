"""The CDR bytes of the loop's small messages: std_msgs/Float64 and rosgraph_msgs/Clock.

The nodes of the loop publish and read these serialized (``nodes.msgs``): a Float64 is a
4-byte encapsulation header and one float64, and building or reading a message object
costs more than the rest of a hop through the middleware (docs/latency.md). Plain CDR
(XCDR1, what rclpy writes) in either byte order is read here; anything else is left to
rclpy's deserializer (``float64_from_cdr`` returns None).

- Float64: ``data`` (float64) at 0, counted from the end of the encapsulation header;
- Clock: ``clock`` = builtin_interfaces/Time: ``sec`` (int32) at 0, ``nanosec`` (uint32) at 4.
"""

from __future__ import annotations

import struct

from .imu_cdr import BYTE_ORDER, ENCAPSULATION_BYTES, LITTLE_ENDIAN

_F64 = struct.Struct("<4sd")
_TIME = struct.Struct("<4siI")
_VALUE = {o: struct.Struct(o + "d") for o in "<>"}
_STAMP = {o: struct.Struct(o + "iI") for o in "<>"}
FLOAT64_BYTES = ENCAPSULATION_BYTES + 8
CLOCK_BYTES = ENCAPSULATION_BYTES + 8


def float64_cdr(x: float) -> bytes:
    """std_msgs/Float64 with ``data`` = x, little-endian plain CDR."""
    return _F64.pack(LITTLE_ENDIAN, x)


def float64_from_cdr(data: bytes) -> float | None:
    """``data`` of a serialized Float64 in plain CDR; None for another encapsulation or a
    short buffer (rclpy's deserializer then decides)."""
    order = BYTE_ORDER.get(bytes(data[:2]))
    if order is None or len(data) < FLOAT64_BYTES:
        return None
    return _VALUE[order].unpack_from(data, ENCAPSULATION_BYTES)[0]


def clock_from_cdr(data: bytes) -> int | None:
    """The time of a serialized Clock [ns] in plain CDR; None as ``float64_from_cdr``."""
    order = BYTE_ORDER.get(bytes(data[:2]))
    if order is None or len(data) < CLOCK_BYTES:
        return None
    sec, nsec = _STAMP[order].unpack_from(data, ENCAPSULATION_BYTES)
    return sec * 1_000_000_000 + nsec


def clock_cdr(t_ns: int) -> bytes:
    """rosgraph_msgs/Clock at ``t_ns`` (>= 0), little-endian plain CDR."""
    return _TIME.pack(LITTLE_ENDIAN, t_ns // 1_000_000_000, t_ns % 1_000_000_000)

"""Messages <-> numbers: sensor_msgs/Imu and diagnostic_msgs/DiagnosticArray (translation only).

Sensor side (``ImuWriter``): REP-103 body FLU, so the paper's nose-up pitch rate Q is
``angular_velocity.y = -Q`` and the paper's Theta is a rotation of ``-Theta`` about +y,
``orientation = (x, y, z, w) = (0, sin(-Theta/2), 0, cos(-Theta/2))``. The orientation is
the sensor's own integration of its measured rate (core.sensor), not the true pitch.
Roll and yaw (and their rates) are zero by the longitudinal model and reported with the
same variance as pitch. Linear acceleration is not produced: its covariance element 0
is -1 (Imu.msg: "no estimate"), the rest zero.

Controller side (``imu_sample_from_cdr``, ``imu_sample``): the fields the core
TelemetryFilter validates, as plain numbers; ``diagnostic_array``: the Supervisor's Health
as a DiagnosticArray.

The controller takes its Imu serialized and reads the fields straight from the CDR bytes
(``imu_sample_from_cdr``): rclpy's deserialization builds a message of nine objects and
three numpy arrays per sample, about ten times the cost of the telemetry checks and the
law together. The layout is fixed (Imu.msg: a header with one string, then 37 float64;
``core.imu_cdr`` describes it); anything else (another encapsulation, a short buffer)
goes through rclpy's deserializer, so the result is the same either way (tested on
random messages).
"""

from __future__ import annotations

import importlib
import math
import operator
import struct

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import Imu
from std_msgs.msg import Float64

from ..core.imu_cdr import (
    BODY,
    BODY_BYTES,
    BODY_DOUBLES,
    BYTE_ORDER,
    ENCAPSULATION_BYTES,
    HEAD,
    HEAD_BYTES,
    INDEX,
    LITTLE_ENDIAN,
    body_offset,
)
from ..core.scalar_cdr import clock_from_cdr, float64_from_cdr
from ..core.supervisor import Health
from ..core.telemetry import ImuSample, rep103_imu


def _deserialized(data: bytes, msg_type):
    """rclpy's reading of bytes the direct reading leaves to it; None where it cannot."""
    from rclpy.serialization import deserialize_message

    try:
        return deserialize_message(bytes(data), msg_type)
    except Exception:  # noqa: BLE001 - whatever rclpy raises on bytes it cannot read
        return None


def float64_value(data: bytes) -> float:
    """``data`` of a serialized std_msgs/Float64 (``core.scalar_cdr``; another encapsulation
    through rclpy's deserializer); bytes neither can read give NaN, which every reader of
    the loop already refuses as non-finite (the controller's reference, the actuator's
    command: ``core.limits``)."""
    x = float64_from_cdr(data)
    if x is None:
        msg = _deserialized(data, Float64)
        x = math.nan if msg is None else msg.data
    return x


def clock_ns(data: bytes) -> int | None:
    """The time of a serialized rosgraph_msgs/Clock [ns] (``core.scalar_cdr``; another
    encapsulation through rclpy's deserializer); None for bytes neither can read."""
    t = clock_from_cdr(data)
    if t is None:
        from rosgraph_msgs.msg import Clock

        msg = _deserialized(data, Clock)
        t = None if msg is None else stamp_ns(msg.clock)
    return t


def stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class ImuWriter:
    """Numbers -> Imu. One message object is reused (rclpy serializes on publish)."""

    def __init__(self, frame_id: str, rate_variance: float, orientation_variance: float):
        m = Imu()
        m.header.frame_id = frame_id
        m.angular_velocity_covariance = [rate_variance, 0.0, 0.0, 0.0, rate_variance, 0.0,
                                         0.0, 0.0, rate_variance]
        m.orientation_covariance = [orientation_variance, 0.0, 0.0, 0.0, orientation_variance, 0.0,
                                    0.0, 0.0, orientation_variance]
        m.linear_acceleration_covariance = [-1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        self.msg = m
        self._static: tuple | None = None           # the bytes that never change (cdr)

    def cdr(self, t_ns: int, rate_rad_s: float, pitch_rad: float) -> bytes:
        """The same message serialized (plain little-endian CDR, what rclpy publishes), packed
        directly: the publisher sends these bytes without rclpy's serializer (a third of the
        sensor's work per sample)."""
        if self._static is None:
            m = self.msg
            frame = m.header.frame_id.encode() + b"\0"
            body = [0.0] * BODY_DOUBLES
            for name in ("orientation_covariance", "angular_velocity_covariance",
                         "linear_acceleration_covariance"):
                for i, v in enumerate(getattr(m, name)):
                    body[INDEX[f"{name}.{i}"]] = v
            body = BODY["<"].pack(*body)
            q0, q1, w0, w1 = _ORIENTATION + _ANGULAR_VELOCITY
            self._static = (len(frame), frame + bytes(body_offset(len(frame)) - HEAD_BYTES - len(frame))
                            + body[:q0], body[q1:w0], body[w1:])
        n, head, between, tail = self._static
        qx, qy, qz, qw, wy = rep103_imu(pitch_rad, rate_rad_s)
        sec, nsec = divmod(int(t_ns), 1_000_000_000)
        return b"".join((LITTLE_ENDIAN, HEAD["<"].pack(sec, nsec, n), head,
                         _Q.pack(qx, qy, qz, qw), between, _W.pack(0.0, wy, 0.0), tail))

    def message(self, t_ns: int, rate_rad_s: float, pitch_rad: float) -> Imu:
        m = self.msg
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(t_ns), 1_000_000_000)
        qx, qy, qz, qw, wy = rep103_imu(pitch_rad, rate_rad_s)   # REP-103: +y is nose-down
        m.angular_velocity.y = wy
        m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w = qx, qy, qz, qw
        return m


def _span(field: str, n: int) -> tuple[int, int]:
    """Byte span of ``field``'s ``n`` float64 within the body (``core.imu_cdr``)."""
    first = INDEX[f"{field}.x"]
    return 8 * first, 8 * (first + n)


_ORIENTATION, _ANGULAR_VELOCITY = _span("orientation", 4), _span("angular_velocity", 3)
_Q, _W = struct.Struct("<4d"), struct.Struct("<3d")
#: the body's float64 an ImuSample takes, in the order of its fields after the frame id
_PICK = operator.itemgetter(*(INDEX[f] for f in (
    "orientation.x", "orientation.y", "orientation.z", "orientation.w", "orientation_covariance.0",
    "angular_velocity.x", "angular_velocity.y", "angular_velocity.z", "angular_velocity_covariance.0")))
_FRAME = ENCAPSULATION_BYTES + HEAD_BYTES                  # where the frame id's characters start


def imu_sample_from_cdr(data: bytes) -> ImuSample:
    """``imu_sample`` of a serialized Imu, read from the bytes (module doc)."""
    order = BYTE_ORDER.get(bytes(data[:2]))
    if order is not None and len(data) >= _FRAME:
        sec, nsec, n = HEAD[order].unpack_from(data, ENCAPSULATION_BYTES)
        body = ENCAPSULATION_BYTES + body_offset(n)
        if n >= 1 and body + BODY_BYTES <= len(data) and data[_FRAME + n - 1] == 0:
            try:
                frame = bytes(data[_FRAME:_FRAME + n - 1]).decode()
            except UnicodeDecodeError:
                frame = None
            if frame is not None:
                qx, qy, qz, qw, ocov, wx, wy, wz, wcov = _PICK(BODY[order].unpack_from(data, body))
                return ImuSample(stamp_ns=sec * 1_000_000_000 + nsec, frame_id=frame, qx=qx, qy=qy,
                                 qz=qz, qw=qw, orientation_cov0=ocov, wx_rad_s=wx, wy_rad_s=wy,
                                 wz_rad_s=wz, rate_cov0=wcov)
    from rclpy.serialization import deserialize_message

    return imu_sample(deserialize_message(bytes(data), Imu))


def imu_sample(msg) -> ImuSample:
    """The fields of an Imu that the telemetry rules read; stamp in integer ns."""
    q, w, h = msg.orientation, msg.angular_velocity, msg.header
    return ImuSample(stamp_ns=h.stamp.sec * 1_000_000_000 + h.stamp.nanosec, frame_id=h.frame_id,
                     qx=q.x, qy=q.y, qz=q.z, qw=q.w, orientation_cov0=msg.orientation_covariance[0],
                     wx_rad_s=w.x, wy_rad_s=w.y, wz_rad_s=w.z,
                     rate_cov0=msg.angular_velocity_covariance[0])


def _text(v) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def diagnostic_array(health: Health, name: str, hardware_id: str, stamp) -> DiagnosticArray:
    """One DiagnosticStatus named ``name`` with every counter of the health report."""
    status = DiagnosticStatus()
    status.level = bytes([health.level])
    status.name = name
    status.hardware_id = hardware_id
    status.message = health.message
    status.values = [KeyValue(key=k, value=_text(v)) for k, v in health.values.items()]
    arr = DiagnosticArray()
    arr.header.stamp = stamp
    arr.status = [status]
    return arr


def message_class(msgtype: str):
    """The Python class of ``pkg/msg/Name``; ValueError if it is not installed."""
    try:
        pkg, kind, name = msgtype.split("/")
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ValueError, ImportError, AttributeError):
        raise ValueError(f"message type {msgtype!r}: expected an installed pkg/msg/Type") from None

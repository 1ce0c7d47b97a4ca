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
law together. The layout is fixed (Imu.msg: a header with one string, then 37 float64);
anything else (another encapsulation, a short buffer) goes through rclpy's
deserializer, so the result is the same either way (tested on random messages).
"""

from __future__ import annotations

import importlib
import math
import struct

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import Imu

from ..core.supervisor import Health
from ..core.telemetry import ImuSample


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
            head = struct.pack("<I", len(frame)) + frame
            head += bytes(((12 + len(frame) + 7) & ~7) - 12 - len(frame))   # doubles are 8-aligned
            self._static = (head, struct.pack("<9d", *m.orientation_covariance),
                            struct.pack("<9d", *m.angular_velocity_covariance),
                            struct.pack("<3d9d", 0.0, 0.0, 0.0, *m.linear_acceleration_covariance))
        head, ocov, wcov, acc = self._static
        half = -0.5 * pitch_rad
        sec, nsec = divmod(int(t_ns), 1_000_000_000)
        return b"".join((b"\x00\x01\x00\x00", struct.pack("<iI", sec, nsec), head,
                         struct.pack("<4d", 0.0, math.sin(half), 0.0, math.cos(half)), ocov,
                         struct.pack("<3d", 0.0, -rate_rad_s, 0.0), wcov, acc))

    def message(self, t_ns: int, rate_rad_s: float, pitch_rad: float) -> Imu:
        m = self.msg
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(t_ns), 1_000_000_000)
        m.angular_velocity.y = -rate_rad_s                    # REP-103: +y is nose-down
        half = -0.5 * pitch_rad                               # rotation of -Theta about +y
        m.orientation.y = math.sin(half)
        m.orientation.w = math.cos(half)
        return m


#: CDR encapsulation kinds (XCDR1, plain) -> struct byte order
_CDR_ORDER = {b"\x00\x00": ">", b"\x00\x01": "<"}
_HEAD = {o: struct.Struct(o + "iII") for o in "<>"}        # stamp.sec, stamp.nanosec, len(frame_id)
_BODY = {o: struct.Struct(o + "37d") for o in "<>"}        # orientation .. linear_acceleration_covariance


def imu_sample_from_cdr(data: bytes) -> ImuSample:
    """``imu_sample`` of a serialized Imu, read from the bytes (module doc)."""
    order = _CDR_ORDER.get(bytes(data[:2]))
    if order is not None and len(data) >= 16:
        sec, nsec, n = _HEAD[order].unpack_from(data, 4)
        body = 4 + ((12 + n + 7) & ~7)                       # doubles are 8-aligned after the header
        if n >= 1 and body + 296 <= len(data) and data[16 + n - 1] == 0:
            try:
                frame = bytes(data[16:16 + n - 1]).decode()
            except UnicodeDecodeError:
                frame = None
            if frame is not None:
                v = _BODY[order].unpack_from(data, body)
                # orientation x y z w, its covariance [0], angular velocity x y z, its covariance [0]
                return ImuSample(stamp_ns=sec * 1_000_000_000 + nsec, frame_id=frame, qx=v[0], qy=v[1],
                                 qz=v[2], qw=v[3], orientation_cov0=v[4], wx_rad_s=v[13], wy_rad_s=v[14],
                                 wz_rad_s=v[15], rate_cov0=v[16])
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

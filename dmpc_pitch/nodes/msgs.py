"""Messages <-> numbers: sensor_msgs/Imu and diagnostic_msgs/DiagnosticArray (translation only).

Sensor side (``ImuWriter``): REP-103 body FLU, so the paper's nose-up pitch rate Q is
``angular_velocity.y = -Q`` and the paper's Theta is a rotation of ``-Theta`` about +y,
``orientation = (x, y, z, w) = (0, sin(-Theta/2), 0, cos(-Theta/2))``. The orientation is
the sensor's own integration of its measured rate (core.sensor), not the true pitch.
Roll and yaw (and their rates) are zero by the longitudinal model and reported with the
same variance as pitch. Linear acceleration is not produced: its covariance element 0
is -1 (Imu.msg: "no estimate"), the rest zero.

Controller side (``imu_sample``): the fields the core TelemetryFilter validates, as plain
numbers; ``diagnostic_array``: the Supervisor's Health as a DiagnosticArray.
"""

from __future__ import annotations

import math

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

    def message(self, t_ns: int, rate_rad_s: float, pitch_rad: float) -> Imu:
        m = self.msg
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(t_ns), 1_000_000_000)
        m.angular_velocity.y = -rate_rad_s                    # REP-103: +y is nose-down
        half = -0.5 * pitch_rad                               # rotation of -Theta about +y
        m.orientation.y = math.sin(half)
        m.orientation.w = math.cos(half)
        return m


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

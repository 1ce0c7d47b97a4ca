"""Imu bytes -> numbers: the controller's direct CDR reading equals rclpy's deserialization."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu

from dmpc_pitch.nodes.msgs import ImuWriter, imu_sample, imu_sample_from_cdr

FIELDS = ("stamp_ns", "frame_id", "qx", "qy", "qz", "qw", "orientation_cov0", "wx_rad_s", "wy_rad_s",
          "wz_rad_s", "rate_cov0")


def _same(a, b) -> bool:
    """Field by field, floats by their bits (NaN payloads and -0.0 included)."""
    for f in FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        if isinstance(x, float):
            if struct.pack("<d", x) != struct.pack("<d", y):
                return False
        elif x != y:
            return False
    return True


floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
#: frame ids a publisher can send: UTF-8 text without NUL (a CDR string ends at its NUL)
FRAMES = st.text(st.characters(exclude_categories=("Cs",), exclude_characters="\x00"), max_size=30)


@settings(max_examples=300, deadline=None)
@given(sec=st.integers(-2**31, 2**31 - 1), nsec=st.integers(0, 2**32 - 1),
       frame=st.text(max_size=40), vals=st.lists(floats, min_size=37, max_size=37))
def test_direct_reading_equals_rclpy(sec, nsec, frame, vals):
    m = Imu()
    m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id = sec, nsec, frame
    m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w = vals[0:4]
    m.orientation_covariance = vals[4:13]
    m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = vals[13:16]
    m.angular_velocity_covariance = vals[16:25]
    m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z = vals[25:28]
    m.linear_acceleration_covariance = vals[28:37]
    data = serialize_message(m)
    assert _same(imu_sample_from_cdr(data), imu_sample(deserialize_message(data, Imu)))


def test_the_sensors_messages_read_back():
    w = ImuWriter("imu_link", 1e-6, 2e-6)
    data = serialize_message(w.message(12_345_678_901, 0.25, -0.05))
    s = imu_sample_from_cdr(data)
    assert s.stamp_ns == 12_345_678_901 and s.frame_id == "imu_link"
    assert s.wy_rad_s == -0.25 and s.rate_cov0 == 1e-6 and s.orientation_cov0 == 2e-6
    assert math.isclose(s.qy, math.sin(0.025)) and math.isclose(s.qw, math.cos(0.025))


def test_other_encodings_go_through_rclpy_and_garbage_raises():
    data = bytearray(serialize_message(ImuWriter("imu", 1e-6, 1e-6).message(5, 0.1, 0.0)))
    xcdr2 = bytes([0, 7]) + bytes(data[2:])          # not plain CDR: the direct reading stands aside
    with pytest.raises(Exception):                    # noqa: B017 - rclpy's own error, whatever it is
        imu_sample_from_cdr(xcdr2[:20])
    for bad in (b"", b"\x00\x01\x00\x00", bytes(data[:40]), b"\x00\x01\x00\x00" + b"\xff" * 12):
        with pytest.raises(Exception):                # noqa: B017
            imu_sample_from_cdr(bad)


@settings(max_examples=200, deadline=None)
@given(t_ns=st.integers(0, (2**31 - 1) * 10**9), rate=floats, pitch=st.floats(-3.0, 3.0),  # int32 sec
       frame=FRAMES, var=st.floats(0.0, 1.0))
def test_the_sensors_packed_bytes_are_the_message(t_ns, rate, pitch, frame, var):
    """What the sensor publishes (packed directly) decodes, with rclpy, to the message it means."""
    w = ImuWriter(frame, var, 2 * var)
    data = w.cdr(t_ns, rate, pitch)
    got, want = deserialize_message(data, Imu), w.message(t_ns, rate, pitch)
    assert _same(imu_sample(got), imu_sample(want))
    assert list(got.linear_acceleration_covariance) == list(want.linear_acceleration_covariance)
    assert list(got.angular_velocity_covariance) == list(want.angular_velocity_covariance)
    assert list(got.orientation_covariance) == list(want.orientation_covariance)
    assert (got.linear_acceleration.x, got.linear_acceleration.y, got.linear_acceleration.z) == (0, 0, 0)
    assert len(data) == len(serialize_message(want))


@settings(max_examples=200, deadline=None)
@given(x=floats, t_ns=st.integers(0, (2**31 - 1) * 10**9 + 999_999_999))
def test_float64_and_clock_bytes_are_rclpys(x, t_ns):
    """core.scalar_cdr: what the loop's nodes publish serialized is rclpy's serialization, and
    the nodes' reading of it gives the value back, bit for bit, in either byte order."""
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64

    from dmpc_pitch.core.scalar_cdr import clock_cdr, float64_cdr
    from dmpc_pitch.nodes.msgs import float64_value

    data = float64_cdr(x)
    assert data == serialize_message(Float64(data=x))
    assert struct.pack("<d", float64_value(data)) == struct.pack("<d", x)
    big = b"\x00\x00\x00\x00" + struct.pack(">d", x)
    assert struct.pack("<d", float64_value(big)) == struct.pack("<d", x)
    c = Clock()
    c.clock.sec, c.clock.nanosec = divmod(t_ns, 1_000_000_000)
    assert clock_cdr(t_ns) == serialize_message(c)


def test_float64_bytes_nobody_can_read_are_nan():
    """Not plain CDR, or short: rclpy's deserializer decides; what it cannot read either is
    NaN, which every reader of the loop refuses (never an exception in a callback)."""
    from dmpc_pitch.core.scalar_cdr import float64_from_cdr
    from dmpc_pitch.nodes.msgs import float64_value

    for bad in (b"", b"\x00\x01\x00\x00", b"\x00\x01\x00\x00\x01\x02", b"\x07\x07\x00\x00" + bytes(8)):
        assert float64_from_cdr(bad) is None
        assert math.isnan(float64_value(bad))


def test_clock_bytes_read_back_and_unreadable_ones_are_none():
    """nodes.msgs.clock_ns: the time of a serialized Clock (the controller's and the reference's
    sim clock), in either byte order; bytes nobody can read give None (the clock stays)."""
    from rosgraph_msgs.msg import Clock

    from dmpc_pitch.nodes.msgs import clock_ns

    c = Clock()
    c.clock.sec, c.clock.nanosec = 12, 345_678_901
    assert clock_ns(serialize_message(c)) == 12_345_678_901
    assert clock_ns(b"\x00\x00\x00\x00" + struct.pack(">iI", 12, 345_678_901)) == 12_345_678_901
    for bad in (b"", b"\x00\x01\x00\x00\x01", b"\x07\x07\x00\x00" + bytes(8)):
        assert clock_ns(bad) is None

"""The CDR byte layout of sensor_msgs/Imu: the one description of it.

Every reader and writer of raw Imu bytes uses it: the sensor node's packing and the
controller's direct reading (``nodes.msgs``), the recording's fast decoding
(``analysis.log``), the synthesized recordings (``bag.synth``).

Plain CDR (XCDR1, what rclpy publishes): a 4-byte encapsulation header whose first two
bytes give the byte order, then, counted from the end of that header (the 8-byte
alignment of the doubles is counted from there too):

- std_msgs/Header: stamp sec (int32) at 0, nanosec (uint32) at 4, the frame_id's length
  L (uint32, with its NUL) at 8, its characters at 12;
- from q0 = align8(12 + L) (``body_offset``), 37 float64 (``BODY_FIELDS``): orientation
  x y z w, orientation_covariance (9), angular_velocity x y z,
  angular_velocity_covariance (9), linear_acceleration x y z,
  linear_acceleration_covariance (9); the message ends at q0 + 296 (``BODY_BYTES``).
"""

from __future__ import annotations

import struct

#: bytes of the encapsulation header before the message
ENCAPSULATION_BYTES = 4
#: the encapsulation header's first two bytes (plain CDR) -> struct byte order
BYTE_ORDER = {b"\x00\x00": ">", b"\x00\x01": "<"}
#: the encapsulation header of little-endian plain CDR (what this package writes)
LITTLE_ENDIAN = b"\x00\x01\x00\x00"

#: bytes of the header before the frame_id's characters: stamp sec, nanosec, frame_id length
HEAD_BYTES = 12
#: byte order -> struct of (stamp sec, stamp nanosec, frame_id length incl. its NUL)
HEAD = {o: struct.Struct(o + "iII") for o in "<>"}

#: the float64 fields after the header, in order: (name, element names)
BODY_FIELDS = (
    ("orientation", ("x", "y", "z", "w")),
    ("orientation_covariance", tuple(str(i) for i in range(9))),
    ("angular_velocity", ("x", "y", "z")),
    ("angular_velocity_covariance", tuple(str(i) for i in range(9))),
    ("linear_acceleration", ("x", "y", "z")),
    ("linear_acceleration_covariance", tuple(str(i) for i in range(9))),
)
#: 'field.element' -> index among the body's float64 ('angular_velocity.y' -> 14)
INDEX: dict[str, int] = {f"{name}.{e}": i for i, (name, e) in enumerate(
    (name, e) for name, elements in BODY_FIELDS for e in elements)}
BODY_DOUBLES = len(INDEX)                 # 37
BODY_BYTES = 8 * BODY_DOUBLES             # 296
#: byte order -> struct of the body's float64, in the order of ``BODY_FIELDS``
BODY = {o: struct.Struct(f"{o}{BODY_DOUBLES}d") for o in "<>"}


def body_offset(frame_len):
    """Offset of the first float64 from the end of the encapsulation header, for a frame_id
    of ``frame_len`` bytes with its NUL (an int, or a numpy integer array)."""
    return (HEAD_BYTES + frame_len + 7) & ~7

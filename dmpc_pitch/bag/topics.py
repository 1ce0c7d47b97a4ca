"""CDR facts of message types the bag tools read without deserializing (stamps).

The loop's topics and types themselves are in ``config.topics``.
"""

from __future__ import annotations

#: types whose first field is std_msgs/Header: the stamp sits at CDR offset 4 (sec, nanosec)
HEADER_FIRST: frozenset[str] = frozenset({
    "sensor_msgs/msg/Imu",
    "diagnostic_msgs/msg/DiagnosticArray",
    "sensor_msgs/msg/JointState",
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/TwistStamped",
    "geometry_msgs/msg/Vector3Stamped",
    "geometry_msgs/msg/QuaternionStamped",
    "std_msgs/msg/Header",
})

#: types that are a builtin_interfaces/Time at CDR offset 4 (the time they carry)
TIME_FIRST: frozenset[str] = frozenset({"rosgraph_msgs/msg/Clock", "builtin_interfaces/msg/Time"})

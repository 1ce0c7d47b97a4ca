"""The loop's topics: one table of keys, default names and message types.

Names are relative (a namespace or a remap moves them) except /clock and /diagnostics.
The nodes create their endpoints from it, the recorder subscribes to it before any
publisher is seen, the replay and the analysis read it. docs/topics.md has the QoS
and what each message stands for.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Topic:
    name: str        # default name (relative unless it starts with '/')
    msgtype: str     # ROS 2 message type, pkg/msg/Name

    @property
    def absolute(self) -> str:
        return self.name if self.name.startswith("/") else "/" + self.name


TOPICS: dict[str, Topic] = {
    "clock": Topic("/clock", "rosgraph_msgs/msg/Clock"),
    "pitch_true": Topic("pitch/true", "std_msgs/msg/Float64"),
    "rate_true": Topic("pitch_rate/true", "std_msgs/msg/Float64"),
    "command": Topic("fin/command", "std_msgs/msg/Float64"),
    "deflection": Topic("fin/deflection", "std_msgs/msg/Float64"),
    "imu": Topic("imu", "sensor_msgs/msg/Imu"),
    "reference": Topic("pitch/reference", "std_msgs/msg/Float64"),
    "pitch_measured": Topic("pitch/measured", "std_msgs/msg/Float64"),
    "diagnostics": Topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray"),
}

#: what a recording of the loop holds: absolute name -> type (no pitch/measured: optional input)
LOOP_TOPICS: dict[str, str] = {t.absolute: t.msgtype for k, t in TOPICS.items() if k != "pitch_measured"}

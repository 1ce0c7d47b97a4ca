"""A minimal rclpy relay: the baseline ``dmpc-pitch bench --only controller`` sets the
controller against.

    python -m dmpc_pitch.bench.relay_node STATS.json [--ros-args ...]

Subscribes ``imu`` (``sensor_msgs/Imu``, deserialized by rclpy, as a plain node does) and
for every sample publishes ``relay/out`` (``std_msgs/Float64``: the sample's stamp in
seconds, so a receiver can tell its end-to-end latency); ``rclpy.spin`` on the default
executor. On SIGINT it writes its in-node latency (callback entry -> published, monotonic
clock) as ``{"arrival_to_out_ns": [...]}`` to STATS.json.
"""

from __future__ import annotations

import json
import sys
import time


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0].startswith("-"):
        print("usage: python -m dmpc_pitch.bench.relay_node STATS.json [--ros-args ...]", file=sys.stderr)
        return 2
    out_path, ros_args = argv[0], argv[1:]
    import rclpy
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Imu
    from std_msgs.msg import Float64

    rclpy.init(args=["relay", *ros_args])
    node = rclpy.create_node("relay")
    pub = node.create_publisher(Float64, "relay/out", 10)
    out = Float64()
    lat: list[int] = []

    def on_imu(m: Imu) -> None:
        t = time.monotonic_ns()
        out.data = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
        pub.publish(out)
        lat.append(time.monotonic_ns() - t)

    node.create_subscription(Imu, "imu", on_imu, qos_profile_sensor_data)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        with open(out_path, "w") as f:
            json.dump({"arrival_to_out_ns": lat}, f)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""simulator: the simulator side of the loop (actuator, sensor, plant) in one process.

    ros2 run dmpc_pitch simulator --ros-args --params-file config/dmpc_nominal.yaml \
        -p use_sim_time:=true
    dmpc-pitch run --sim-process ...

As in ROS 2 composition, each node stays the node it is: its own name, parameters (by node
name in the params files, or ``-p plant:duration_s:=8.0``), topics and statistics; only the
process and the executor are shared (``nodes.base.run_nodes``). The messages between them
still go through the middleware; what is saved is two processes' start-up and wake-ups and
their DDS participants. On a flight computer the controller runs alone; this is for the
simulation.

When the plant ends a sim-time run, the process runs on until the sensor has taken every
state the plant sent, then waits (as the plant does for its own last states) until every
reader has acknowledged the sensor's last Imu samples: the process's end takes the Imu
writer with it, and a controller or recorder that is behind would lose the tail.
"""

from __future__ import annotations

import sys

from rclpy.duration import Duration

from ..config.kinds import COMPOSED
from .actuator_node import ActuatorNode
from .base import run_nodes
from .plant_node import ACK_WAIT_S, PlantNode
from .sensor_node import SensorNode

NAME = "simulator"
CLASSES = {"actuator": ActuatorNode, "sensor": SensorNode, "plant": PlantNode}


def drained(nodes: list) -> bool:
    """Sim time: the sensor has taken every state the plant published, and its readers have
    its last Imu samples (at most ACK_WAIT_S for a dead one); real time: nothing is owed (the
    plant runs until it is stopped)."""
    by_kind = {n.kind: n for n in nodes}
    plant, sensor = by_kind["plant"], by_kind["sensor"]
    if not plant.sim:
        return True
    if sensor.rates.count < plant.stats.counters.get("steps", 0):
        return False
    sensor.pub.wait_for_all_acked(Duration(seconds=ACK_WAIT_S))
    return True


def main(args: list[str] | None = None) -> int:
    return run_nodes([(k, CLASSES[k]) for k in COMPOSED[NAME].nodes], NAME, args, drained=drained)


if __name__ == "__main__":
    sys.exit(main())

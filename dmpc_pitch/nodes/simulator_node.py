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
state the plant sent (its last Imu samples reach the controller), at most ``DRAIN_S``.
"""

from __future__ import annotations

import sys

from ..config.kinds import COMPOSED
from .actuator_node import ActuatorNode
from .base import run_nodes
from .plant_node import PlantNode
from .sensor_node import SensorNode

NAME = "simulator"
CLASSES = {"actuator": ActuatorNode, "sensor": SensorNode, "plant": PlantNode}


def drained(nodes: list) -> bool:
    """Sim time: the sensor has taken every state the plant published (real time: nothing
    is owed: the plant runs until it is stopped)."""
    by_kind = {n.kind: n for n in nodes}
    plant, sensor = by_kind["plant"], by_kind["sensor"]
    if not plant.sim:
        return True
    return sensor.rates.count >= plant.stats.counters.get("steps", 0)


def main(args: list[str] | None = None) -> int:
    return run_nodes([(k, CLASSES[k]) for k in COMPOSED[NAME].nodes], NAME, args, drained=drained)


if __name__ == "__main__":
    sys.exit(main())

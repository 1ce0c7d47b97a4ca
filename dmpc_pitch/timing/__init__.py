"""ROS-free rules of time in the node graph, and the timing statistics.

- ``lockstep``: sim-time, which sample a message stands for (counted streams), when the
  actuator may publish, which Imu sample pairs with which reference;
- ``realtime``: real time, the grid a sample time falls on, the tick a command belongs to;
- ``stats``: timer periods, latencies and counters of a node, written as JSON;
- ``proc``: CPU time of processes and threads, from /proc (benches, the launcher).

The nodes call these; the tests exercise them without ROS.
"""

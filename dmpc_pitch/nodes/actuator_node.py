"""actuator: delay Td, fin limit, Ga(s) of eq. (11) (core Actuator) as a node.

Takes fin commands [rad] on /fin/command, publishes the achieved deflection delta_a [rad]
on /fin/deflection at the physics rate, ONE STEP AHEAD: the message published at t_j is
delta_a(t_j + dt). That is possible because Ga's input is the command delayed by Td, which
is known in advance, and it is what the plant's FOH step [t_j, t_j + dt] needs.

The delay is measured from the sample time t_k of the command, not from its arrival:
- sim-time: the k-th command received is u(k), issued at t_k = k Ts; delta_a(t_i) is
  published as soon as every command it depends on (t_k <= t_i - Td) has arrived, so the
  physics runs ahead of the controller by up to Td and the result equals the offline loop;
- real time: a command is attributed to the controller tick it was published in
  (t_k = floor(publish time / Ts) Ts, the DDS source timestamp; with the ``events``
  executor, which gives no message info, the tick it arrived in); if it arrives later than
  t_k + Td - dt it takes effect at the next physics step instead of t_k + Td (counted as
  ``late_commands``). The controller counts the commands it published a period or more
  after their sample (``late_publish``): those belong to a later tick.
  It starts (publishes its first deflection) once /fin/command has a publisher matched:
  the plant flies from its first deflection, so no command is given before the path from
  the controller to the body is closed (docs/architecture.md, "Starting in real time").
"""

from __future__ import annotations

import sys
import time

from std_msgs.msg import Float64

from ..core.actuator import Actuator
from ..core.params import ActuatorParams
from ..core.scalar_cdr import float64_cdr
from ..timing.lockstep import ActuatorGate
from ..timing.realtime import CommandAttribution
from .base import GraphNode, run
from .msgs import float64_value


class ActuatorNode(GraphNode):
    def __init__(self, args: list[str]):
        super().__init__("actuator", args)
        p = self.config[ActuatorParams]
        self.act = Actuator(p)
        delay_ns = int(round(p.delay_s * 1e9))
        self.Ts_ns, self.dt_ns = self.timing.Ts_ns, self.timing.dt_ns
        self.pub = self.loop_publisher(Float64, "deflection")
        if self.sim or self.runtime.executor == "events":
            self.sub = self.float64_subscription("command", self.on_command)
        else:
            self.sub = self.loop_subscription(Float64, "command", self.on_command_info, raw=True)
        self.get_logger().info(f"actuator: Td = {p.delay_s * 1e3:g} ms, limit = {p.limit_rad:g} rad, "
                               f"{self.timing.physics_rate_hz:g} Hz, "
                               f"{'sim-time' if self.sim else 'real time'}")
        if self.sim:
            self.keep_own_clock()
            self.gate = ActuatorGate(self.Ts_ns, self.dt_ns, delay_ns)
            self.publish_allowed()
        else:
            self.started = False
            self.attribution = CommandAttribution(self.Ts_ns, self.dt_ns, delay_ns)
            self.timer = self.aligned_timer(self.dt_ns, self.on_timer)

    # -- sim-time ------------------------------------------------------------------------
    def publish_allowed(self) -> None:
        t = None
        for t in self.gate.due():
            self.pub.publish(float64_cdr(self.act.step(t)))
        if t is not None:
            self.set_clock_ns(t)

    # -- real time -----------------------------------------------------------------------
    def on_timer(self) -> None:
        self.stats.period("physics_timer", self.dt_ns).record(time.monotonic_ns())
        t = self.grid_time(self.dt_ns)
        if not self.started:
            if self.sub.get_publisher_count() < 1:      # nobody to take commands from yet
                return
            self.started = True
            self.act.reset(t)
            self.attribution.start(t)
            self.check_sources(force=True)       # its source: the publisher it started on
        target = t + self.dt_ns
        if target <= self.act.t_ns:
            return
        if target - self.act.t_ns > self.dt_ns:
            self.stats.count("late_steps", (target - self.act.t_ns) // self.dt_ns - 1)
        self.pub.publish(float64_cdr(self.act.step(target)))

    # -- both ----------------------------------------------------------------------------
    def on_command_info(self, data: bytes, info: dict) -> None:
        self.on_command(float64_value(data), info.get("source_timestamp"))

    def on_command(self, command_rad: float, published_ns: int | None = None) -> None:
        if self.sim:
            self.act.command(self.gate.command_time(), command_rad)
            self.publish_allowed()
            return
        arrival = self.now_ns()
        t_k = self.attribution.tick_of(published_ns if published_ns else arrival)
        self.act.command(t_k, command_rad)
        self.stats.sample("command_latency").record(arrival - t_k)
        if published_ns:
            self.stats.sample("transport").record(arrival - published_ns)
        applied, late = self.attribution.applied_at(t_k, self.act.t_ns, self.started)
        if late:
            self.stats.count("late_commands")
        self.stats.sample("loop_delay").record(applied - t_k)


def main(args: list[str] | None = None) -> int:
    return run(ActuatorNode, "actuator", args)


if __name__ == "__main__":
    sys.exit(main())

"""reference: the pitch setpoint profile (core Reference) as a node, on /pitch/reference [rad].

- sim-time: one message per controller tick, the k-th being w(t_k), t_k = k Ts, published
  up to ``LOOKAHEAD_TICKS`` ahead of the clock (the controller pairs the k-th reference
  with the Imu stamped t_k, so the values, not the arrival times, decide the result). The
  clock is read from an own reliable, transient-local /clock subscription
  (``keep_own_clock``: it sets the node's clock too), not from the node's TimeSource
  (best-effort, volatile): a late match or a lost sample would otherwise leave the stream
  short and stall the lockstep.
- real time: at every tick (aligned timer) the value w(t - t_start); the controller uses
  the latest. t_start is the first tick after the first message on ``start_on`` (default
  imu: the simulated plant publishes only once the fins are connected, so the profile
  starts with the closed loop, as in the offline loop; with real telemetry, with the data) or after
  ``start_timeout_s`` without one (a warning); with ``start_on`` = '' the node's first
  tick. Nothing is published before t_start.
"""

from __future__ import annotations

import sys
import time

from std_msgs.msg import Float64

from ..config.schema import ReferenceRunParams
from ..config.topics import LOOP_TOPICS
from ..core.reference import Reference, ReferenceParams
from ..core.scalar_cdr import float64_cdr
from .base import CLOCK_QOS, GraphNode, run, subscriber_qos
from .msgs import message_class

#: how far ahead of the clock the sim-time stream runs [ticks]
LOOKAHEAD_TICKS = 10


class ReferenceNode(GraphNode):
    def __init__(self, args: list[str]):
        super().__init__("reference", args)
        p = self.config[ReferenceParams]
        self.ref = Reference(p)
        self.Ts_ns = self.timing.Ts_ns
        self.pub = self.loop_publisher(Float64, "reference")
        self.k = 0
        self.t_start = None
        self.get_logger().info(f"reference: {p.kind}, amplitude {p.amplitude_rad:g} rad, "
                               f"duration {p.duration_s:g} s, {'sim-time' if self.sim else 'real time'}")
        if self.sim and self.runtime.queue_depth < LOOKAHEAD_TICKS + 2:
            self.get_logger().warning(f"queue_depth {self.runtime.queue_depth} < {LOOKAHEAD_TICKS + 2}: "
                                      "a late controller may miss references")
        if self.sim:
            self.keep_own_clock(CLOCK_QOS)      # its clock from its own /clock reader: on_clock_ns
            self.publish_ahead(0)
        else:
            run_p = self.config[ReferenceRunParams]
            self.start_on, self.start_timeout_s = run_p.start_on, run_p.start_timeout_s
            self.start_sub, self.start_heard = None, not self.start_on
            self.waiting_since = time.monotonic()
            if self.start_on:
                # made here, never from a callback: an entity made while the EventsExecutor
                # spins left it spinning without sleep (a whole core, seen at SCHED_FIFO)
                # the type by the loop's own name (a namespace or a remap moves the topic, not
                # what it carries: /v1/imu and /telemetry/imu are still the loop's imu)
                msgtype = LOOP_TOPICS.get("/" + self.start_on.lstrip("/"))
                if msgtype is None:
                    raise ValueError(f"start_on = {self.start_on!r} (resolved "
                                     f"{self.resolve_topic_name(self.start_on)}): expected one of "
                                     f"the loop's topics ({', '.join(sorted(LOOP_TOPICS))}) or ''")
                self.start_sub = self.create_subscription(
                    message_class(msgtype), self.start_on, self.on_start,
                    subscriber_qos(False, 1, sensor_data=True), raw=True)
            self.timer = self.aligned_timer(self.Ts_ns, self.on_timer)

    # -- real time: when the profile starts ---------------------------------------------

    def on_start(self, _data: bytes) -> None:
        self.start_heard = True

    def ready_to_start(self) -> bool:
        if self.start_heard:
            return True
        waited = time.monotonic() - self.waiting_since
        if waited < self.start_timeout_s:
            return False
        self.get_logger().warning(f"no message on {self.resolve_topic_name(self.start_on)} after "
                                  f"{waited:.1f} s: the profile starts now (start_on:='' starts at once)")
        return True

    def on_clock_ns(self, t_ns: int) -> None:
        self.publish_ahead(t_ns)

    def publish_ahead(self, now_ns: int) -> None:
        last = now_ns // self.Ts_ns + LOOKAHEAD_TICKS
        while self.k <= last:
            self.pub.publish(float64_cdr(self.ref.value_rad(self.k * self.Ts_ns)))
            self.k += 1

    def on_timer(self) -> None:
        self.stats.period("tick_timer", self.Ts_ns).record(time.monotonic_ns())
        t = self.grid_time(self.Ts_ns)
        if self.t_start is None:
            if not self.ready_to_start():
                return
            self.t_start = t
            if self.start_sub is not None:      # it served: destroyed from the timer
                self.destroy_subscription(self.start_sub)
                self.start_sub = None
                self.get_logger().info(f"profile starts: {self.resolve_topic_name(self.start_on)} "
                                       f"after {time.monotonic() - self.waiting_since:.2f} s")
        self.pub.publish(float64_cdr(self.ref.value_rad(t - self.t_start)))


def main(args: list[str] | None = None) -> int:
    return run(ReferenceNode, "reference", args)


if __name__ == "__main__":
    sys.exit(main())

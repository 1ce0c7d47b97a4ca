"""plant: the rocket body (core LinearBody / NonlinearBody) as a node.

Publishes the true pitch Theta [rad] and rate Q [rad/s] (paper signs, nose-up positive)
at every physics step, and in sim-time the clock.

- sim-time: the plant is the clock source. It publishes t_0 (after ``wait_subscribers``),
  then advances one physics step per fin deflection received: the i-th deflection
  message is delta_a(t_i), and the body moves from t_{i-1} to t_i with the deflection
  interpolated linearly (FOH), exactly as ``sim.closed_loop``.
- real time: a physics-rate timer on the system clock; at t_j the body moves to t_j with
  the latest deflection received (the actuator sent delta_a(t_j) one step ahead). The
  flight (t_0, the first state) starts at the first tick after the first deflection
  arrived (``wait_fins_s``): before that the loop is not closed, and a controller that
  ran on the states would command fins the body does not feel. At ``duration_s`` it says
  "end of run" and, with ``coast_s``, flies on until it is stopped: the controllers are
  stopped first, with their telemetry still flowing.
"""

from __future__ import annotations

import sys
import time
from collections import deque

from rclpy.duration import Duration
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64

from ..config.build import body_from_config
from ..config.scenario import LoopParams
from ..config.schema import PlantRunParams
from ..config.topics import TOPICS
from ..core.params import RocketParams
from ..core.scalar_cdr import clock_cdr, float64_cdr
from ..timing.lockstep import CountedStream
from .air_data import AirDataPublisher
from .base import GraphNode, publisher_qos, run

#: clock time after which the run counts as warmed up (stats: steady_speed)
WARM_UP_NS = 1_000_000_000
#: end of run: longest wait for the readers to acknowledge the last states [s]
ACK_WAIT_S = 10.0


class PlantNode(GraphNode):
    def __init__(self, args: list[str]):
        super().__init__("plant", args)
        rocket = self.config[RocketParams]
        self.body = body_from_config(self.config)
        self.run_p: PlantRunParams = self.config[PlantRunParams]
        self.dt_ns = self.timing.dt_ns
        self.end_ns = int(round(self.run_p.duration_s * 1e9)) or None
        self.pub_pitch = self.loop_publisher(Float64, "pitch_true")
        self.pub_rate = self.loop_publisher(Float64, "rate_true")
        self.air_data = AirDataPublisher.for_plant(self, self.body, self.timing.Ts_ns,
                                                   publisher_qos(self.runtime.queue_depth))
        self.progress_every_ns = int(round(self.run_p.progress_s * 1e9))
        self.next_progress_ns = self.progress_every_ns
        self.t0_ns: int | None = None          # clock time of the first state
        self.last_ns = 0
        self.wall_start = None
        self.last_progress_wall = None
        self.warm_mono_ns = None
        self.coast_end_ns: int | None = None    # real time: flying on after the end of run
        self.create_subscription_for_mode()
        self.get_logger().info(f"plant ({self.config[LoopParams].body}, CLalpha x{rocket.CLalpha_factor}, "
                               f"CLdelta x{rocket.CLdelta_factor}) at {self.timing.physics_rate_hz:g} Hz, "
                               f"{'sim-time' if self.sim else 'real time'}")

    def create_subscription_for_mode(self) -> None:
        self.sub = self.float64_subscription("deflection", self.on_deflection)
        if self.sim:
            self.keep_own_clock()          # it makes /clock: its clock is the time it publishes
            # the loop QoS (keep-last queue_depth): a depth-1 history lost /clock samples to
            # readers outside the lockstep (recorder); depth-1 readers still get the latest
            qos = publisher_qos(self.runtime.queue_depth)
            self.pub_clock = self.create_publisher(Clock, TOPICS["clock"].name, qos)
            self.pending: deque[float] = deque()
            self.started = False
            self.deflections = CountedStream(self.dt_ns, offset=1)   # the i-th is delta_a(t_(i+1))
            self.wait_started = time.monotonic()
            self.start_timer = self.create_timer(0.02, self.try_start, clock=self.wall)
            self.try_start()
        else:
            self.deflection_rad = 0.0
            self.fins_heard = not self.run_p.wait_fins_s > 0
            self.wait_started = time.monotonic()
            self.timer = self.aligned_timer(self.dt_ns, self.on_timer)

    # -- sim-time ------------------------------------------------------------------------
    def try_start(self) -> None:
        if self.started:
            return
        need = self.run_p.wait_subscribers
        have = self.pub_pitch.get_subscription_count()
        if have < need and time.monotonic() - self.wait_started < self.run_p.wait_timeout_s:
            return
        if have < need:
            self.get_logger().warning(f"starting with {have} of {need} subscribers on /pitch/true "
                                      f"after {self.run_p.wait_timeout_s:g} s")
        self.start_timer.cancel()
        self.started = True
        self.wall_start = time.monotonic()
        self.t0_ns = 0
        self.body.reset(0)
        self.publish_state(0)
        while self.pending and not self.finished:
            self.advance(self.pending.popleft())

    def on_deflection(self, deflection_rad: float) -> None:
        if not self.sim:
            self.deflection_rad = deflection_rad
            self.fins_heard = True
            return
        if not self.started:
            self.pending.append(deflection_rad)
            return
        self.advance(deflection_rad)

    def advance(self, deflection_rad: float) -> None:
        """The i-th deflection is delta_a(t_i): move the body to t_i (FOH)."""
        if self.finished:
            return
        t = self.deflections.next_ns()
        self.body.step(t, deflection_rad)
        self.publish_state(t)

    # -- real time -----------------------------------------------------------------------
    def on_timer(self) -> None:
        if self.finished:                 # ended (a tick the same spin still runs)
            return
        now = time.monotonic_ns()
        self.stats.period("physics_timer", self.dt_ns).record(now)
        t = self.grid_time(self.dt_ns)
        if self.t0_ns is None:
            waited = time.monotonic() - self.wait_started
            if not self.fins_heard:
                if waited < self.run_p.wait_fins_s:
                    return
                self.get_logger().warning(f"no fin deflection after {waited:.1f} s: the flight starts "
                                          "with the fins at 0")
            elif self.run_p.wait_fins_s > 0:
                self.get_logger().info(f"fins connected after {waited:.2f} s: the flight starts")
            self.t0_ns = t
            self.wall_start = time.monotonic()
            self.body.reset(t)
            self.publish_state(t)
            return
        if t <= self.last_ns:
            return
        if t - self.last_ns > self.dt_ns:
            self.stats.count("late_steps", (t - self.last_ns) // self.dt_ns - 1)
        self.body.step(t, self.deflection_rad)
        self.publish_state(t)

    # -- both ----------------------------------------------------------------------------
    def publish_state(self, t_ns: int) -> None:
        rate, pitch = self.body.output()
        self.last_ns = t_ns
        if self.sim and (self.run_p.clock_every_step or t_ns % self.timing.Ts_ns == 0):
            self.pub_clock.publish(clock_cdr(t_ns))
            self.set_clock_ns(t_ns)
        if self.air_data is not None:
            self.air_data.publish(t_ns)
        self.pub_pitch.publish(float64_cdr(pitch))       # serialized here (core.scalar_cdr)
        self.pub_rate.publish(float64_cdr(rate))
        self.stats.count("steps")
        elapsed = t_ns - self.t0_ns
        if self.warm_mono_ns is None and elapsed >= WARM_UP_NS:
            self.warm_mono_ns = time.monotonic_ns()          # start-up of the others is over
            self.stats.counters.update(warm_sim_s=elapsed * 1e-9, warm_mono_ns=self.warm_mono_ns)
        if self.progress_every_ns and elapsed >= self.next_progress_ns:
            self.next_progress_ns += self.progress_every_ns
            now = time.monotonic()
            wall = now - (self.last_progress_wall or self.wall_start)
            self.last_progress_wall = now
            speed = (f"  ({self.progress_every_ns * 1e-9 / wall:.2f}x real time)"
                     if self.sim and wall > 0 else "")
            self.get_logger().info(f"progress t = {elapsed * 1e-9:.3f} s  pitch = {pitch:.6f} rad  "
                                   f"rate = {rate:.6f} rad/s{speed}")
        if self.coast_end_ns is not None:
            if elapsed >= self.coast_end_ns:
                self.get_logger().info(f"not stopped within {self.run_p.coast_s:g} s of the end: exiting")
                self.leave()
        elif self.end_ns is not None and elapsed >= self.end_ns:
            self.end_of_run(elapsed)

    def end_of_run(self, elapsed_ns: int) -> None:
        wall = time.monotonic() - self.wall_start
        end = time.monotonic_ns()
        self.stats.counters.update(sim_s=elapsed_ns * 1e-9, wall_s=wall, end_mono_ns=end)
        if self.warm_mono_ns is not None and end > self.warm_mono_ns:
            self.stats.counters["steady_speed"] = ((elapsed_ns * 1e-9 - self.stats.counters["warm_sim_s"])
                                                   / ((end - self.warm_mono_ns) * 1e-9))
        speed = f", {elapsed_ns * 1e-9 / wall:.2f}x real time" if self.sim and wall > 0 else ""
        self.get_logger().info(f"end of run at t = {elapsed_ns * 1e-9:.3f} s ({wall:.2f} s wall{speed})")
        if not self.sim and self.run_p.coast_s > 0:
            # a plant that stopped here would starve the controllers of telemetry before they are
            # stopped: their watchdog would trip (a false ERROR at the end of every flight)
            self.coast_end_ns = elapsed_ns + int(round(self.run_p.coast_s * 1e9))
            self.get_logger().info(f"flying on until stopped (at most {self.run_p.coast_s:g} s)")
            return
        self.leave()

    def leave(self) -> None:
        # every reader gets the last states before the plant goes (a slow observer on a busy
        # machine took more than 2 s to acknowledge a 1000 Hz stream); bounded for a dead one
        for pub in (self.pub_pitch, self.pub_rate):
            pub.wait_for_all_acked(Duration(seconds=ACK_WAIT_S))
        self.finish(0)


def main(args: list[str] | None = None) -> int:
    return run(PlantNode, "plant", args)


if __name__ == "__main__":
    sys.exit(main())

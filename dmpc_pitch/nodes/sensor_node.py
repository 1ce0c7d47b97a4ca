"""sensor: rate sensor Gs(s) of eq. (11) and its integrated pitch (core RateSensor) as a node.

Follows the true rate Q on /pitch_rate/true at the physics rate (FOH between samples),
and every Imu period (``imu_rate_hz``, 100 Hz by default: the law's rate) publishes
sensor_msgs/Imu stamped with the sample time, carrying the measured rate and pitch
(REP-103 signs, ``msgs.ImuWriter``), with the sensor noise of its parameters
(``core.sensor.SensorNoise``: none by default).

- sim-time: the i-th rate message is Q(t_i), t_i = i dt; the sample at t_0 is the
  sensor's initial output (as ``sim.closed_loop``).
- real time: a rate message is Q at the physics grid time it arrives in.
"""

from __future__ import annotations

import sys

from sensor_msgs.msg import Imu

from ..config.loading import check_lockstep_imu
from ..config.schema import ImuParams
from ..core.params import SensorParams
from ..core.sensor import RateSensor, SensorNoise
from ..timing.lockstep import CountedStream
from .base import GraphNode, run
from .msgs import ImuWriter


class SensorNode(GraphNode):
    def __init__(self, args: list[str]):
        super().__init__("sensor", args)
        self.sensor = RateSensor(self.config[SensorParams])
        ip = self.config[ImuParams]
        self.noise = SensorNoise(self.config[SensorParams], ip.imu_rate_hz)
        self.writer = ImuWriter(ip.frame_id, ip.angular_velocity_variance, ip.orientation_variance)
        self.dt_ns = self.timing.dt_ns
        self.period_ns = int(round(1e9 / ip.imu_rate_hz))       # a multiple of dt (validated)
        if self.sim:
            check_lockstep_imu(ip.imu_rate_hz, self.timing.Ts_ns)
            self.keep_own_clock()
        self.pub = self.loop_publisher(Imu, "imu")
        self.sub = self.float64_subscription("rate_true", self.on_rate)
        self.rates = CountedStream(self.dt_ns)           # sim-time: the i-th is Q(t_i)
        self.last_t = None
        self.last_tick = None
        self.get_logger().info(f"sensor: Imu at {ip.imu_rate_hz:g} Hz in frame '{ip.frame_id}', "
                               f"{'sim-time' if self.sim else 'real time'}")

    def on_rate(self, rate_rad_s: float) -> None:
        if self.sim:
            t = self.rates.next_ns()
            if t == 0:
                rate_m, pitch_m = self.sensor.output()
            else:
                rate_m, pitch_m = self.sensor.step(t, rate_rad_s)
            if t % self.period_ns == 0:
                self.pub.publish(self.writer.cdr(t, *self.noise.apply(rate_m, pitch_m)))
                self.set_clock_ns(t)
            return
        t = self.grid_time(self.dt_ns)
        if self.last_t is None:
            self.sensor.reset(t)
        elif t < self.last_t:
            return
        self.last_t = t
        rate_m, pitch_m = self.sensor.step(t, rate_rad_s)
        tick = t // self.period_ns
        if self.last_tick is None or tick > self.last_tick:
            self.last_tick = tick
            self.pub.publish(self.writer.cdr(t, *self.noise.apply(rate_m, pitch_m)))


def main(args: list[str] | None = None) -> int:
    return run(SensorNode, "sensor", args)


if __name__ == "__main__":
    sys.exit(main())

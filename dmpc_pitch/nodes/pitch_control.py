"""The node both controllers are: Imu + reference in, fin command out, health out.

A law tick's command is computed when the Imu sample that completes the tick arrives (no
timer period of latency): ``on_imu`` -> ``msgs.imu_sample`` (message -> numbers) -> the
core Supervisor (telemetry validation, the law's tick grid at Ts whatever the Imu rate,
reference limits, the law, the clamp; docs/telemetry.md) -> /fin/command. The law is any
``core.laws.ControlLaw`` built from the node's configuration
(``config.build.law_from_config``); run-time changes of its parameters go to
``law.retune``. The period timer is the watchdog: in real time it publishes the safe
command when no valid Imu came for ``safety.watchdog_periods`` periods. Health goes to
/diagnostics every ``safety.diagnostics_period_s``; the Supervisor's state changes are
logged once each, refusals at most once a second with what was received and expected.

- sim-time: the reference for law tick k is the k-th reference message, and for a
  scheduled law the flight condition the k-th air-data pair (``timing.lockstep.SamplePairing``,
  ``air_data``); exactly one command is published per law tick
  (ticks a sample completes late, or a refused sample's, get the held command), so the
  actuator's k-th command is u(k).
- real time: the latest reference received is used; at most one command per law tick
  (a refused sample gives none: the watchdog answers when telemetry stops).
"""

from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import Imu
from std_msgs.msg import Float64

from ..config.build import law_from_config, law_params
from ..config.schema import FIN_LIMIT, SAFETY, TELEMETRY, NodeConfig
from ..config.topics import TOPICS
from ..core.scalar_cdr import float64_cdr
from ..core.supervisor import ERROR, WARN, Supervisor, TakeOverWait
from ..timing.lockstep import SamplePairing
from .air_data import AirDataSubscriber, AirDataWait
from .base import TIME_SOURCE_QOS, GraphNode, publisher_qos, subscriber_qos
from .msgs import diagnostic_array, imu_sample_from_cdr


class PitchControlNode(GraphNode):
    """A controller node: the law of its configuration inside the core Supervisor."""

    def __init__(self, kind: str, args: list[str]):
        super().__init__(kind, args)
        self.Ts_ns = self.timing.Ts_ns
        if self.sim:           # the clock from /clock as rclpy's TimeSource would, read serialized
            self.keep_own_clock(TIME_SOURCE_QOS)
        self.sup = Supervisor(law_from_config(self.config), self.config[FIN_LIMIT].limit_rad,
                              self.timing.Ts_s, self.config[SAFETY], self.config[TELEMETRY],
                              lockstep=self.sim)
        self.pub = self.loop_publisher(Float64, "command")
        # serialized: read straight from the bytes (msgs.imu_sample_from_cdr)
        self.sub_imu = self.loop_subscription(Imu, "imu", self.on_imu, sensor_data=True, raw=True)
        self.sub_ref = self.float64_subscription("reference", self.on_reference)
        scheduled = getattr(self.law, "flight", None) is not None
        self.pairing = SamplePairing(self._tick_index, air_data=self.sim and scheduled)
        self.air_data = AirDataSubscriber.for_law(self, self.law,
                                                  subscriber_qos(self.sim, self.runtime.queue_depth),
                                                  self.pairing if self.sim else None, self.run_ready)
        if self.pairing.air_data:      # made here, never from a callback (EventsExecutor)
            self.air_wait = AirDataWait(time.monotonic())
            self.air_timer = self.create_timer(0.25, self.check_air_data, clock=self.wall)
        self.command_rad = 0.0
        self.last_arrival_ns = None
        self.sub_fins = None
        self.fins_wait = None
        if not self.sim:             # a restart takes over from the fins (until its first command)
            self.sub_fins = self.float64_subscription("deflection", self.on_deflection)
            self.fins_wait = TakeOverWait(self.config[SAFETY].takeover_wait_s, time.monotonic_ns())
        if self.config[TELEMETRY].pitch_source == "topic":
            self.sub_pitch = self.float64_subscription("pitch_measured", self.on_pitch)
        diag_s = self.config[SAFETY].diagnostics_period_s
        if diag_s > 0:
            # transient-local: a recorder that matches late still gets the first reports
            self.diag_pub = self.create_publisher(DiagnosticArray, TOPICS["diagnostics"].name,
                                                  publisher_qos(10))
            self.diag_name = f"{self.get_name()}: telemetry and failsafe"
            self.diag_timer = self.create_timer(diag_s, self.publish_diagnostics)
        # sim time: the commands follow the samples (lockstep), no watchdog: no timer
        self.timer = None if self.sim else self.aligned_timer(self.Ts_ns, self.on_tick)

    @property
    def law(self):
        return self.sup.law

    # -- parameters ----------------------------------------------------------------------
    def apply_runtime(self, new: NodeConfig, changes: dict) -> None:
        """Run-time tuning: the law takes its new parameters, keeping its state."""
        self.law.retune(law_params(new))
        self.get_logger().info(f"retuned at run time: {', '.join(f'{k} = {v}' for k, v in changes.items())}")

    # -- inputs --------------------------------------------------------------------------
    def on_reference(self, value_rad: float) -> None:
        if self.sim:
            self.pairing.add_reference(value_rad)
            self.run_ready()
        else:
            self.sup.set_reference(value_rad)

    def on_deflection(self, deflection_rad: float) -> None:
        """Real time, until the first command: fins away from 0 mean another controller
        drove them; start from there without a jump (Supervisor.take_over)."""
        if self.sup.u_rad is None and deflection_rad != 0.0:
            self.sup.take_over(deflection_rad)
        self.fins_wait.heard()

    def on_pitch(self, pitch_rad: float) -> None:
        self.sup.on_pitch(pitch_rad, self.now_ns())

    def on_imu(self, data: bytes) -> None:
        try:
            tel = imu_sample_from_cdr(data)
        except Exception as exc:          # not an Imu rclpy can read: refused, counted, never a crash
            self.stats.count("undecodable_samples")
            self.sup.filter.undecodable(str(exc))
            self.get_logger().warning(f"Imu sample refused: undecodable ({len(data)} bytes): {exc}",
                                      throttle_duration_sec=1.0)
            return
        if not self.sim:
            self.last_arrival_ns = now = time.monotonic_ns()
            if self.waiting_for_fins(now):
                return
            self.compute(tel, True)
            return
        self.pairing.add_sample(tel.stamp_ns, tel)
        self.run_ready()

    def waiting_for_fins(self, now_ns: int) -> bool:
        """Real time, before the first command: hold the sample until the fin position is
        heard (core.supervisor.TakeOverWait); says once how the wait ended."""
        w = self.fins_wait
        if w.done:
            return False
        if self.sup.u_rad is not None:      # a command is out already (the start-up timeout's)
            w.done, w.outcome = True, "a command is out"
            return False
        if w.hold(now_ns, self.sub_fins.get_publisher_count()):
            self.stats.count("takeover_held_samples")
            self.sup.held_for_takeover()
            return True
        if w.held or w.outcome == "timed out":
            self.get_logger().warning(
                f"no fin position on {self.sub_fins.topic_name} within "
                f"{self.config[SAFETY].takeover_wait_s:g} s of the first sample "
                f"(safety.takeover_wait_s; {w.outcome}, {w.held} samples held): "
                f"starting from the law's own start, not from the fins")
        return False

    def _tick_index(self, stamp_ns) -> int | None:
        """sim-time: the reference index of the tick a sample would complete (None: none)."""
        if not isinstance(stamp_ns, int):
            return None
        t = self.sup.tick_due(stamp_ns)
        return None if t is None else t // self.Ts_ns

    def run_ready(self) -> None:
        """sim-time: every sample whose tick's inputs are in, in order."""
        for tel, ref, air in self.pairing.ready():
            if ref is not None:
                self.sup.set_reference(ref)
            if air is not None:
                k, V, rho = air
                self.air_data.feed(k * self.Ts_ns, V, rho)
            self.compute(tel, False)

    def check_air_data(self) -> None:
        """sim-time, scheduled law: stop waiting for a flight condition nobody publishes."""
        p = self.pairing
        verdict = "done" if not p.air_data else self.air_wait.poll(
            time.monotonic(), self.count_publishers(TOPICS["clock"].name) > 0,
            self.air_data.publisher_count(), p.n_airspeed + p.n_density)
        if verdict == "wait":
            return
        self.air_timer.cancel()
        if verdict == "give_up":
            waited = time.monotonic() - self.air_wait.start_s
            self.get_logger().warning(
                f"no publisher on {self.air_data.sub_v.topic_name} after {waited:.1f} s: the flight "
                "condition is taken as it arrives (stamped on arrival); until then the law flies "
                "its design point")
            p.stop_air_data()
            self.run_ready()

    # -- the law -------------------------------------------------------------------------
    def compute(self, tel, live: bool) -> None:
        sup = self.sup
        u = sup.on_imu(tel, self.now_ns())
        if sup.last_reason is not None:
            self.stats.count("refused_samples")
            self.get_logger().warning(f"Imu sample refused: {sup.last_reason}: {sup.last_detail}",
                                      throttle_duration_sec=1.0)
        if u is not None:
            if self.sim:                  # lockstep: every tick its command, held ones first
                held = float64_cdr(self.command_rad)
                for _ in range(sup.ticks_done - 1):
                    self.pub.publish(held)
            self.command_rad = u
            self.pub.publish(float64_cdr(u))
            if live and sup.last_reason is None:       # real time: stamp -> command out
                out_ns = time.monotonic_ns()
                self.stats.sample("arrival_to_command").record(out_ns - self.last_arrival_ns, out_ns)
                late_ns = self.now_ns() - tel.stamp_ns
                self.stats.sample("sample_to_command").record(late_ns)
                if late_ns >= self.Ts_ns:            # the actuator gives it to a later tick
                    self.stats.count("late_publish")
        self.log_events()

    def log_events(self) -> None:
        """The Supervisor's state changes, once each (one call site per severity: rclpy's
        logger refuses a call site whose severity changes)."""
        log = self.get_logger()
        for level, text in self.sup.take_events():
            if level == ERROR:
                log.error(text)
            elif level == WARN:
                log.warning(text)
            else:
                log.info(text)

    def publish_diagnostics(self) -> None:
        health = self.sup.health()
        arr = diagnostic_array(health, self.diag_name, self.sub_imu.topic_name,
                               self.get_clock().now().to_msg())
        if self.air_data is not None:
            arr.status.append(self.air_data.status(f"{self.get_name()}: flight condition"))
        self.diag_pub.publish(arr)

    def close(self) -> None:
        """The Supervisor's counters (trips, refusals, held ticks, ...) go into the stats too."""
        self.stats.counters.update({f"supervisor_{k}": v for k, v in self.sup.values().items()
                                    if isinstance(v, (int, float)) and not isinstance(v, bool)})
        super().close()

    def on_tick(self) -> None:
        """Period watchdog (real time); a served take-over subscription is dropped here."""
        if self.sim:
            return
        trips = self.sup.counts["watchdog_trips"]
        safe = self.sup.on_timer(self.now_ns())          # watchdog (docs/telemetry.md)
        if self.sup.counts["watchdog_trips"] != trips:   # when: a bench tells start/end from the run
            self.stats.sample("watchdog_trip").record(0)
        if safe is not None:
            self.command_rad = safe
            self.pub.publish(float64_cdr(safe))
        self.log_events()
        if self.sub_fins is not None and self.sup.u_rad is not None:
            # it served (a command was given): no 400 Hz deflections for the rest of the run
            # (destroyed from the timer, not from its own callback)
            self.forget_source(self.sub_fins)
            self.destroy_subscription(self.sub_fins)
            self.sub_fins = None
        now = time.monotonic_ns()
        self.stats.period("tick_timer", self.Ts_ns).record(now)
        if self.last_arrival_ns is not None and now - self.last_arrival_ns > 2 * self.Ts_ns:
            self.stats.count("watchdog_late")

"""The node both controllers are: Imu + reference in, fin command out, health out.

The command for sample k is computed when Imu sample k arrives (no timer period of
delay): ``on_imu`` -> ``msgs.imu_sample`` (message -> numbers) -> the core Supervisor
(telemetry validation, reference limits, the law, final clamp; docs/telemetry.md) ->
/fin/command. The law is any ``core.laws.ControlLaw`` built from the node's
configuration (``config.build.law_from_config``); run-time changes of its parameters go
to ``law.retune``. The period timer is the watchdog: in real time it publishes the safe
command when no valid Imu came for ``safety.watchdog_periods`` periods. Health goes to
/diagnostics every ``safety.diagnostics_period_s``.

- sim-time: the reference for sample k is the k-th reference message
  (``timing.lockstep.SamplePairing``); exactly one command is published per Imu sample
  (a refused sample gives the previous command), so the actuator's k-th command is u(k).
- real time: the latest reference received is used.
"""

from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import Imu
from std_msgs.msg import Float64

from ..config.build import law_from_config, law_params
from ..config.schema import FIN_LIMIT, SAFETY, TELEMETRY, NodeConfig
from ..core.supervisor import Supervisor
from ..timing.lockstep import SamplePairing
from .base import GraphNode, publisher_qos
from .msgs import diagnostic_array, imu_sample


class PitchControlNode(GraphNode):
    """A controller node: the law of its configuration inside the core Supervisor."""

    def __init__(self, kind: str, args: list[str]):
        super().__init__(kind, args)
        self.Ts_ns = self.timing.Ts_ns
        self.sup = Supervisor(law_from_config(self.config), self.config[FIN_LIMIT].limit_rad,
                              self.timing.Ts_s, self.config[SAFETY], self.config[TELEMETRY])
        self.pub = self.loop_publisher(Float64, "command")
        self.msg = Float64()
        self.sub_imu = self.loop_subscription(Imu, "imu", self.on_imu, sensor_data=True)
        self.sub_ref = self.loop_subscription(Float64, "reference", self.on_reference)
        self.pairing = SamplePairing(lambda stamp_ns: stamp_ns // self.Ts_ns)
        self.command_rad = 0.0
        self.last_stamp_ns = None
        self.last_arrival_ns = None
        self.sub_fins = None
        if not self.sim:                                  # a restart takes over from the fins
            self.sub_fins = self.loop_subscription(Float64, "deflection", self.on_deflection)
        if self.config[TELEMETRY].pitch_source == "topic":
            self.sub_pitch = self.create_subscription(Float64, "pitch/measured", self.on_pitch, 10)
        diag_s = self.config[SAFETY].diagnostics_period_s
        if diag_s > 0:
            # transient-local: a recorder that matches late still gets the first reports
            self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", publisher_qos(10))
            self.diag_name = f"{self.get_name()}: telemetry and failsafe"
            self.diag_timer = self.create_timer(diag_s, self.publish_diagnostics)
        self.timer = self.aligned_timer(self.Ts_ns, self.on_tick)

    @property
    def law(self):
        return self.sup.law

    # -- parameters ----------------------------------------------------------------------
    def apply_runtime(self, new: NodeConfig, changes: dict) -> None:
        """Run-time tuning: the law takes its new parameters, keeping its state."""
        self.law.retune(law_params(new))
        self.get_logger().info(f"retuned at run time: {', '.join(f'{k} = {v}' for k, v in changes.items())}")

    # -- inputs --------------------------------------------------------------------------
    def on_reference(self, msg: Float64) -> None:
        if self.sim:
            self.pairing.add_reference(msg.data)
            self.run_ready()
        else:
            self.sup.set_reference(msg.data)

    def on_deflection(self, msg: Float64) -> None:
        """Real time, until the first command: fins away from 0 mean another controller
        drove them; start from there without a jump (Supervisor.take_over)."""
        if self.sup.u_rad is None and msg.data != 0.0:    # (not destroyed in its own callback:
            self.sup.take_over(msg.data)                 # fragile with the EventsExecutor)

    def on_pitch(self, msg: Float64) -> None:
        self.sup.on_pitch(msg.data, self.now_ns())

    def on_imu(self, msg: Imu) -> None:
        tel = imu_sample(msg)
        t_ns = tel.stamp_ns
        if self.last_stamp_ns is not None and t_ns - self.last_stamp_ns > self.Ts_ns:
            self.stats.count("missed_samples", round((t_ns - self.last_stamp_ns) / self.Ts_ns) - 1)
        self.last_stamp_ns = t_ns
        if not self.sim:
            self.last_arrival_ns = time.monotonic_ns()
            self.compute(tel, msg)
            return
        if t_ns % self.Ts_ns:
            self.get_logger().warning(f"Imu stamp {t_ns} ns is not on the Ts grid",
                                      throttle_duration_sec=1.0)
        self.pairing.add_sample(t_ns, tel)
        self.run_ready()

    def run_ready(self) -> None:
        """sim-time: compute every sample whose reference is in, in order."""
        for tel, ref in self.pairing.ready():
            if ref is not None:
                self.sup.set_reference(ref)
            self.compute(tel, None)

    # -- the law -------------------------------------------------------------------------
    def compute(self, tel, msg: Imu | None) -> None:
        sup = self.sup
        self.command_rad = sup.on_imu(tel, self.now_ns())   # refused: the previous command
        if sup.last_reason is not None:
            self.stats.count("refused_samples")
            self.get_logger().warning(f"Imu sample refused: {sup.last_reason}", throttle_duration_sec=1.0)
        self.msg.data = self.command_rad
        self.pub.publish(self.msg)
        if msg is not None and sup.last_reason is None:    # real time: stamp -> command out
            self.stats.sample("sample_to_command").record(self.now_ns() - tel.stamp_ns)

    def publish_diagnostics(self) -> None:
        health = self.sup.health()
        self.diag_pub.publish(diagnostic_array(health, self.diag_name, self.sub_imu.topic_name,
                                               self.get_clock().now().to_msg()))

    def on_tick(self) -> None:
        """Period watchdog: in real time, count ticks with no Imu for more than 2 periods."""
        if self.sim:
            return
        safe = self.sup.on_timer(self.now_ns())          # watchdog (docs/telemetry.md)
        if safe is not None:
            self.command_rad = self.msg.data = safe
            self.pub.publish(self.msg)
        now = time.monotonic_ns()
        self.stats.period("tick_timer", self.Ts_ns).record(now)
        if self.last_arrival_ns is not None and now - self.last_arrival_ns > 2 * self.Ts_ns:
            self.stats.count("watchdog_late")

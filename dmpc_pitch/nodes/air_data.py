"""The flight condition on topics: the plant publishes the one it flies, a scheduled
controller takes it (docs/envelope.md, docs/topics.md).

    air_data/airspeed   std_msgs/Float64   true airspeed V = |(u, w)| [m/s] (air-relative
                                           speed of the body; no frame: a magnitude)
    air_data/density    std_msgs/Float64   ambient air density rho [kg/m^3] (ISA at the
                                           altitude flown)

Both names are relative (a namespace or ``-r air_data/airspeed:=/my/tas`` moves them). A
real stack has the airspeed from its air-data computer and the density from static
pressure and temperature (rho = p / (R T)); remap those topics onto these. Float64 has no
header, so the controller stamps each sample with its own clock at arrival (sim time:
/clock); the staleness, hold and fall-back rules of ``core.scheduling`` run on those
stamps. The plant publishes both at every law tick (t_k, before the pitch and rate, so
that in sim time they come before that tick's Imu) when it flies a profile; a controller
subscribes when its law is scheduled. The controller's /diagnostics array gets a second
status, "<node>: flight condition", with the monitor's state and counters.
"""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from std_msgs.msg import Float64

from ..core.scheduling import SCHEDULED

AIRSPEED_TOPIC = "air_data/airspeed"
DENSITY_TOPIC = "air_data/density"
TYPE = "std_msgs/msg/Float64"


class AirDataPublisher:
    """The plant's side: ``publish(t_ns)`` at each law tick of a body that flies a profile."""

    def __init__(self, node, body, Ts_ns: int, qos):
        self.body, self.Ts_ns = body, int(Ts_ns)
        self.pub_v = node.create_publisher(Float64, AIRSPEED_TOPIC, qos)
        self.pub_rho = node.create_publisher(Float64, DENSITY_TOPIC, qos)
        self.msg = Float64()

    @classmethod
    def for_plant(cls, node, body, Ts_ns: int, qos):
        """One if ``body`` has a flight condition (``core.trajectory.TrajectoryBody``), else None."""
        return cls(node, body, Ts_ns, qos) if hasattr(body, "flight_condition") else None

    def publish(self, t_ns: int) -> None:
        if (t_ns - self.body.start_ns) % self.Ts_ns:
            return
        V, rho = self.body.flight_condition()
        self.msg.data = V
        self.pub_v.publish(self.msg)
        self.msg.data = rho
        self.pub_rho.publish(self.msg)


class AirDataSubscriber:
    """The controller's side: samples to the law's ``FlightConditionMonitor``, stamped at arrival."""

    def __init__(self, node, monitor, qos):
        self.node, self.monitor = node, monitor
        self.sub_v = node.create_subscription(Float64, AIRSPEED_TOPIC, self.on_airspeed, qos)
        self.sub_rho = node.create_subscription(Float64, DENSITY_TOPIC, self.on_density, qos)

    @classmethod
    def for_law(cls, node, law, qos):
        """One if ``law`` is scheduled (has a flight-condition monitor), else None."""
        monitor = getattr(law, "flight", None)
        return cls(node, monitor, qos) if monitor is not None else None

    def on_airspeed(self, msg: Float64) -> None:
        self.monitor.airspeed(self.node.now_ns(), msg.data)

    def on_density(self, msg: Float64) -> None:
        self.monitor.density(self.node.now_ns(), msg.data)

    def status(self, name: str) -> DiagnosticStatus:
        """The monitor's state and counters; WARN unless scheduled on fresh data."""
        values = self.monitor.values()
        st = DiagnosticStatus()
        st.level = DiagnosticStatus.OK if values["state"] == SCHEDULED else DiagnosticStatus.WARN
        st.name = name
        st.hardware_id = self.sub_v.topic_name
        st.message = {"scheduled": "scheduled on the measured flight condition",
                      "holding": "flight condition stale: last valid point held",
                      "design": "no valid flight condition: design point",
                      "waiting": "no flight condition received yet: design point"}[values["state"]]
        st.values = [KeyValue(key=k, value=f"{v:.6g}" if isinstance(v, float) else str(v))
                     for k, v in values.items()]
        return st

"""The flight condition on topics: the plant publishes the one it flies, a scheduled
controller takes it (docs/envelope.md, docs/topics.md).

    air_data/airspeed   std_msgs/Float64   true airspeed V = |(u, w)| [m/s] (air-relative
                                           speed of the body; no frame: a magnitude)
    air_data/density    std_msgs/Float64   ambient air density rho [kg/m^3] (ISA at the
                                           altitude flown)

Both names are relative (a namespace or ``-r air_data/airspeed:=/my/tas`` moves them). A
real stack has the airspeed from its air-data computer and the density from static
pressure and temperature (rho = p / (R T)); remap those topics onto these. The plant
publishes both at every law tick t_k (before that tick's pitch and rate) when it flies a
profile; a controller subscribes when its law is scheduled. Float64 has no header, so:

- real time: the controller stamps each sample with its own clock at arrival; the
  staleness, hold and fall-back rules of ``core.flight_condition`` run on those stamps;
- sim time: the k-th sample is the condition of t_k (a counted stream,
  ``timing.lockstep``), stamped t_k and given to the law with tick k, which waits for it
  as for its reference; so the graph flies exactly the offline loop, however late a
  sample is delivered. With no publisher on the topics (a plant without a profile) the
  controller stops waiting (``AirDataWait``) and takes samples as in real time.
 The controller's /diagnostics array gets a second
status, "<node>: flight condition", with the monitor's state and counters.
"""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from std_msgs.msg import Float64

from ..core.flight_condition import SCHEDULED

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
    """The controller's side: samples to the law's ``FlightConditionMonitor``.

    Real time (``pairing`` None, or its ``air_data`` off): stamped at arrival. Sim time:
    counted into ``pairing`` (``timing.lockstep.SamplePairing``), ``then()`` runs the ticks
    that were waiting; the node gives tick k's pair to ``feed``.
    """

    def __init__(self, node, monitor, qos, pairing=None, then=None):
        self.node, self.monitor = node, monitor
        self.pairing, self.then = pairing, then
        self.sub_v = node.create_subscription(Float64, AIRSPEED_TOPIC, self.on_airspeed, qos)
        self.sub_rho = node.create_subscription(Float64, DENSITY_TOPIC, self.on_density, qos)

    @classmethod
    def for_law(cls, node, law, qos, pairing=None, then=None):
        """One if ``law`` is scheduled (has a flight-condition monitor), else None."""
        monitor = getattr(law, "flight", None)
        return cls(node, monitor, qos, pairing, then) if monitor is not None else None

    def on_airspeed(self, msg: Float64) -> None:
        if self.pairing is not None and self.pairing.air_data:
            self.pairing.add_airspeed(msg.data)
            self.then()
        else:
            self.monitor.airspeed(self.node.now_ns(), msg.data)

    def on_density(self, msg: Float64) -> None:
        if self.pairing is not None and self.pairing.air_data:
            self.pairing.add_density(msg.data)
            self.then()
        else:
            self.monitor.density(self.node.now_ns(), msg.data)

    def feed(self, t_ns: int, airspeed_m_s: float, density_kg_m3: float) -> None:
        """Sim time: tick ``t_ns``'s pair (the monitor's rules still refuse bad values)."""
        self.monitor.airspeed(t_ns, airspeed_m_s)
        self.monitor.density(t_ns, density_kg_m3)

    def publisher_count(self) -> int:
        """Publishers matched on both topics (the fewer)."""
        return min(self.sub_v.get_publisher_count(), self.sub_rho.get_publisher_count())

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


class AirDataWait:
    """Sim time: whether a scheduled controller still waits for the counted flight condition.

    It waits while a publisher of it is matched or may still be discovered: it gives up
    when none has matched ``wait_s`` after the start, or ``absent_s`` after the loop's
    clock publisher (the plant) was seen without one (a plant that flies no profile).
    ``poll(now_s, clock_seen, publishers, samples)`` -> 'wait', 'done' (samples come) or
    'give_up'.
    """

    def __init__(self, start_s: float, wait_s: float = 10.0, absent_s: float = 2.0):
        self.start_s, self.wait_s, self.absent_s = start_s, wait_s, absent_s
        self.clock_since = None

    def poll(self, now_s: float, clock_seen: bool, publishers: int, samples: int) -> str:
        if samples:
            return "done"
        if publishers:
            self.clock_since = None
            return "wait"
        if clock_seen and self.clock_since is None:
            self.clock_since = now_s
        if now_s - self.start_s >= self.wait_s:
            return "give_up"
        if self.clock_since is not None and now_s - self.clock_since >= self.absent_s:
            return "give_up"
        return "wait"

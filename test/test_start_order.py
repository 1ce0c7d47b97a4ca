"""How the loop starts when its endpoints match in any order (docs/architecture.md, "Starting").

Real time: the actuator publishes nothing before /fin/command has a publisher, the plant
nothing before the first deflection, the reference nothing before the first Imu. Each
test shows it by the first message it gets: its DDS sequence number is 1 (the node's
first: one that had published during discovery would have sent earlier ones, lost to a
subscriber not matched yet) and it was sent after the trigger. Sim time with a
recorder: the recorder subscribes the plant's start gate (/pitch/true) only once the
other topics' publishers have matched it.
"""

from __future__ import annotations

import time

import pytest
from checkout import ROOT
from ros_helpers import procs, ros_domain  # noqa: F401 (fixtures)

pytestmark = pytest.mark.ros


NOMINAL = str(ROOT / "config" / "dmpc_nominal.yaml")


class Peer:
    """A test node: publishers made on request, first-message send times per topic; spun
    in the test's thread (``wait``), so that entities can be made between spins."""

    def __init__(self, domain: int, topics: dict, name: str = "start_order_peer"):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node(name, context=self.ctx)
        self.qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.first: dict[str, tuple] = {}
        self.subs = {t: self.node.create_subscription(typ, t, self._cb(t), self.qos)
                     for t, typ in topics.items()}
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)

    def _cb(self, topic):
        def cb(msg, info):
            self.first.setdefault(topic, (info["source_timestamp"], info["publication_sequence_number"],
                                          msg))
        return cb

    def wait(self, pred, what: str, timeout: float = 120.0) -> None:
        """Spin until ``pred()`` (an upper bound on an event, never a delay)."""
        deadline = time.monotonic() + timeout
        while not pred():
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout} s waiting for {what}")
            self.executor.spin_once(timeout_sec=0.05)

    def publisher(self, typ, topic: str):
        return self.node.create_publisher(typ, topic, self.qos)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.ctx.try_shutdown()


@pytest.fixture
def peer_factory(ros_domain):  # noqa: F811
    made = []

    def make(topics, name: str = "start_order_peer"):
        made.append(Peer(ros_domain, topics, name))
        return made[-1]
    yield make
    for p in made:
        p.close()


def _matched(sub) -> bool:
    return sub.get_publisher_count() >= 1


def test_real_time_actuator_starts_once_a_command_publisher_is_there(procs, peer_factory):  # noqa: F811
    from std_msgs.msg import Float64

    peer = peer_factory({"/fin/deflection": Float64})
    procs.start("actuator", "actuator", "--ros-args", "--params-file", NOMINAL)
    procs.wait_line("actuator", r"Td = 15 ms")
    peer.wait(lambda: _matched(peer.subs["/fin/deflection"]), "the actuator's publisher")
    assert "/fin/deflection" not in peer.first
    t_pub = time.time_ns()
    cmd = peer.publisher(Float64, "/fin/command")
    peer.wait(lambda: "/fin/deflection" in peer.first, "a deflection")
    sent, seq, msg = peer.first["/fin/deflection"]
    assert seq == 1 and sent >= t_pub and msg.data == 0.0
    assert cmd.get_subscription_count() == 1
    # a second command publisher (another node) is said once, named, beside the first
    other = peer_factory({}, name="intruder")
    other.node.create_publisher(Float64, "/fin/command", other.qos)
    procs.wait_line("actuator", r"WARN.*a second publisher on /fin/command: /intruder, besides "
                                r"/start_order_peer")


def test_real_time_plant_flies_from_the_first_deflection(procs, peer_factory):  # noqa: F811
    from std_msgs.msg import Float64

    peer = peer_factory({"/pitch/true": Float64})
    procs.start("plant", "plant", "--ros-args", "--params-file", NOMINAL, "-p", "plant:wait_fins_s:=600.0")
    peer.wait(lambda: _matched(peer.subs["/pitch/true"]), "the plant's publisher")
    assert "/pitch/true" not in peer.first
    fins = peer.publisher(Float64, "/fin/deflection")
    peer.wait(lambda: fins.get_subscription_count() >= 1, "the plant's fin subscription")
    t_pub = time.time_ns()
    fins.publish(Float64(data=0.0))
    peer.wait(lambda: "/pitch/true" in peer.first, "the plant's first state")
    sent, seq, msg = peer.first["/pitch/true"]
    assert seq == 1 and sent >= t_pub and msg.data == 0.0
    assert "fins connected after" in procs.wait_line("plant", r"fins connected")


def test_real_time_plant_without_fins_starts_after_wait_fins_s_and_says_so(procs, peer_factory):  # noqa: F811
    from std_msgs.msg import Float64

    peer = peer_factory({"/pitch/true": Float64})
    procs.start("plant", "plant", "--ros-args", "--params-file", NOMINAL, "-p", "plant:wait_fins_s:=0.2")
    peer.wait(lambda: "/pitch/true" in peer.first, "the plant's first state")
    line = procs.wait_line("plant", r"no fin deflection after")
    assert "the flight starts with the fins at 0" in line


def test_real_time_reference_profile_starts_at_the_first_imu(procs, peer_factory):  # noqa: F811
    from sensor_msgs.msg import Imu
    from std_msgs.msg import Float64

    peer = peer_factory({"/pitch/reference": Float64})
    procs.start("reference", "reference", "--ros-args", "--params-file", NOMINAL,
                "-p", "reference:start_timeout_s:=600.0")
    peer.wait(lambda: _matched(peer.subs["/pitch/reference"]), "the reference's publisher")
    assert "/pitch/reference" not in peer.first
    imu = peer.publisher(Imu, "/imu")
    peer.wait(lambda: imu.get_subscription_count() >= 1, "the reference's start subscription")
    t_pub = time.time_ns()

    def streamed() -> bool:          # an Imu stream, as a driver sends: the start subscription
        imu.publish(Imu())           # is best effort, a single sample may be lost at the match
        return "/pitch/reference" in peer.first
    peer.wait(streamed, "the first reference")
    sent, seq, msg = peer.first["/pitch/reference"]
    assert seq == 1 and sent >= t_pub and msg.data == pytest.approx(0.1)      # w(0): the nominal step
    assert "profile starts: /imu after" in procs.wait_line("reference", r"profile starts")
    # it served: the reference no longer listens to the Imu
    peer.wait(lambda: imu.get_subscription_count() == 0, "the start subscription to go")


def _recorder(group, tmp_path, *params: str) -> None:
    group.start("recorder", "recorder", "--ros-args", "-p", f"output_dir:={tmp_path / 'rec'}",
                "-p", "use_sim_time:=true", "-p", "start_gate:=/pitch/true",
                "-p", "wait_publishers:=[/fin/command]", *params)
    group.wait_line("recorder", r"recording \d+ topics")


def test_sim_time_recorder_opens_the_start_gate_once_the_others_matched(procs, peer_factory, tmp_path):  # noqa: F811
    from std_msgs.msg import Float64

    peer = peer_factory({})
    gate = peer.publisher(Float64, "/pitch/true")
    other = peer.publisher(Float64, "/pitch/reference")
    _recorder(procs, tmp_path)
    peer.wait(lambda: other.get_subscription_count() >= 1, "the recorder's /pitch/reference")
    assert gate.get_subscription_count() == 0              # not before /fin/command has a publisher
    peer.publisher(Float64, "/fin/command")
    peer.wait(lambda: gate.get_subscription_count() >= 1, "the recorder's /pitch/true")
    assert "publishers matched on 1 topics" in procs.wait_line("recorder", r"subscribing /pitch/true")


def test_sim_time_recorder_gate_timeout_names_what_is_missing(procs, peer_factory, tmp_path):  # noqa: F811
    from std_msgs.msg import Float64

    peer = peer_factory({})
    gate = peer.publisher(Float64, "/pitch/true")
    _recorder(procs, tmp_path, "-p", "gate_timeout_s:=0.2")
    peer.wait(lambda: gate.get_subscription_count() >= 1, "the recorder's /pitch/true")
    line = procs.wait_line("recorder", r"subscribing /pitch/true")
    assert "without a publisher matched on /fin/command" in line


def test_source_rule_names_a_second_publisher_once_and_takes_a_hand_over():
    """nodes.sources.SourceRule: the first publisher is the source; another one is said once
    (again if it leaves and comes back); the source gone and a new node there: a hand-over."""
    from dmpc_pitch.nodes.sources import SourceRule

    r = SourceRule("/fin/command")
    assert r.update([]) == [] and r.source is None
    assert r.update(["/controller"]) == [] and r.source == "/controller"
    (lv, text), = r.update(["/controller", "/intruder"])
    assert lv == "warn" and "/intruder, besides /controller" in text and r.count == 1
    assert r.update(["/controller", "/intruder"]) == []             # once
    assert r.update(["/controller"]) == []
    assert [lv for lv, _ in r.update(["/controller", "/intruder"])] == ["warn"] and r.count == 2
    # a restart: the controller is gone, a new one publishes
    (lv, text), = r.update(["/controller2"])
    assert lv == "info" and "now published by /controller2 (/controller is gone" in text
    assert r.source == "/controller2" and r.count == 2
    # both in the graph (a dead participant not yet gone): the new one is a second source
    r = SourceRule("/fin/command")
    r.update(["/controller"])
    assert [lv for lv, _ in r.update(["/controller", "/controller2"])] == ["warn"]
    # two at the first look (they appeared between two looks): both named, once
    r = SourceRule("/fin/command")
    (lv, text), = r.update(["/b", "/a"])
    assert lv == "warn" and "2 publishers on /fin/command at once: /a, /b" in text and r.count == 1
    assert r.update(["/a", "/b"]) == []
    # the graph knows an endpoint (its GID) before its node's name: the source is the endpoint
    r = SourceRule("/fin/command")
    assert r.update([("g1", "/_NODE_NAMESPACE_UNKNOWN_/_NODE_NAME_UNKNOWN_")]) == [] and r.source == "g1"
    (lv, text), = r.update([("g2", "/intruder"), ("g1", "/controller")])
    assert lv == "warn" and "/intruder, besides /controller" in text
    # every warning the rule gives is one dmpc-pitch run's start check reads (an unnamed one too)
    from dmpc_pitch.nodes.sources import SECOND_SOURCE_LINE

    r = SourceRule("/fin/command")
    r.update([("g1", "/controller")])
    (_, unnamed), = r.update([("g1", "/controller"), ("g3", "/_NODE_NAMESPACE_UNKNOWN_/_NODE_NAME_UNKNOWN_")])
    (_, at_once), = SourceRule("/imu").update(["/a", "/b"])
    assert "does not name yet" in unnamed
    assert r.unnamed                                   # the node asks the graph again (check_sources)
    r.update([("g1", "/controller"), ("g3", "/intruder")])
    assert not r.unnamed
    assert all(SECOND_SOURCE_LINE.search(t) for t in (text, unnamed, at_once))

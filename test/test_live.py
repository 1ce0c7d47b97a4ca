"""The live node: the loop over the Foxglove WebSocket protocol, as a Foxglove app receives it.

A client from this suite (``dmpc_pitch.bench.foxglove_client``: websockets' protocol on a
plain socket) connects, reads the advertisements, subscribes and decodes the CDR payloads
with mcap_ros2's decoder from the schema the server sent; the parameters go through the
controller's own services; a stalled client neither stops the loop nor the other clients.
"""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from ros_helpers import free_domain, loop_files, procs, ros_domain, wait_for  # noqa: F401

from dmpc_pitch.bench.foxglove_client import FoxgloveClient, StalledClient
from dmpc_pitch.config.schema import validate
from dmpc_pitch.config.topics import LOOP_TOPICS
from dmpc_pitch.core.params import ParameterError
from dmpc_pitch.launcher import ros_param_value

PORT_LINE = r"serving \d+ of \d+ topics on ws://127\.0\.0\.1:(\d+) .*ready"


# --------------------------------------------------------------------------------------
# without ROS
# --------------------------------------------------------------------------------------
def test_schema_is_what_the_recorder_writes():
    """Every loop type's ros2msg schema equals the one in the sample recording (rosbag2's text)."""
    from mcap.reader import make_reader

    from dmpc_pitch.nodes.live_node import ros2msg_schema

    with open("bags/sample_dmpc.mcap", "rb") as f:
        recorded = {s.name: s.data for s in make_reader(f).get_summary().schemas.values()}
    for msgtype in set(LOOP_TOPICS.values()):
        assert ros2msg_schema(msgtype) == recorded[msgtype], msgtype
    imu = ros2msg_schema("sensor_msgs/msg/Imu").decode()
    assert "=" * 80 + "\nMSG: std_msgs/Header" in imu and "MSG: geometry_msgs/Quaternion" in imu
    with pytest.raises(KeyError):
        ros2msg_schema("no_pkg/msg/Nothing")


def test_clock_payload_is_decoded():
    import struct

    from dmpc_pitch.nodes.live_node import clock_ns

    assert clock_ns(b"\x00\x01\x00\x00" + struct.pack("<iI", 12, 345)) == 12_000_000_345
    assert clock_ns(b"\x00\x00\x00\x00" + struct.pack(">iI", 1, 2)) == 1_000_000_002
    assert clock_ns(b"\x00\x01") is None


@pytest.mark.parametrize("values, name", [({"port": 70000}, "port"), ({"port": -1}, "port"),
                                          ({"message_backlog": 0}, "message_backlog"),
                                          ({"poll_period_s": 0.0}, "poll_period_s"),
                                          ({"hots": "x"}, "hots")])
def test_bad_live_parameter_is_one_line_naming_it(values, name):
    with pytest.raises(ParameterError) as e:
        validate("live", values)
    assert name in str(e.value) and "\n" not in str(e.value)


def test_launcher_starts_the_live_node_first_with_the_remaps():
    """First: serving before the loop starts, so a client can see the run from its start
    (the launcher waits for its 'serving' line: test_launcher.py::test_run_to_the_end)."""
    import argparse

    from dmpc_pitch.launcher import add_arguments, plan

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    p = plan(parser.parse_args(["--live", "9001", "--remap", "imu:=/telemetry/imu", "--duration", "1"]))
    assert p.nodes[0] == "live" and p.nodes[-1] == "plant"
    cmd = p.commands["live"]
    assert "port:=9001" in cmd and "use_sim_time:=true" in cmd and cmd[-2:] == ["-r", "imu:=/telemetry/imu"]
    assert plan(parser.parse_args(["--live"])).commands["live"].count("port:=8765") == 1
    assert "live" not in plan(parser.parse_args([])).nodes


# --------------------------------------------------------------------------------------
# with the loop
# --------------------------------------------------------------------------------------
def start_loop(procs, controller: str, duration_s: float, params: dict | None = None) -> None:  # noqa: F811
    """The five loop nodes in sim time (not waited for)."""
    exe = {"dmpc": "controller", "compensator": "compensator"}[controller]
    params = {k: dict(v) for k, v in (params or {}).items()}
    params.setdefault("plant", {}).update(duration_s=float(duration_s))
    for node in ("actuator", "sensor", exe, "reference", "plant"):
        args = ["--ros-args"]
        for f in loop_files(controller):
            args += ["--params-file", f]
        args += ["-p", "use_sim_time:=true"]
        for k, v in params.get(node, {}).items():
            args += ["-p", f"{node}:{k}:={ros_param_value(v)}"]
        procs.start(node, node, *args)


def start_live(procs, *params: str) -> int:  # noqa: F811
    """The live node on a free port, sim time; its port once it is serving."""
    args = ["--ros-args", "-p", "port:=0", "-p", "use_sim_time:=true"]
    for p in params:
        args += ["-p", p]
    procs.start("live", "live", *args)
    import re

    return int(re.search(PORT_LINE, procs.wait_line("live", PORT_LINE, timeout=120)).group(1))


@pytest.mark.ros
def test_client_subscribes_and_decodes_imu_float64_and_diagnostics_and_sets_parameters(procs):  # noqa: F811
    port = start_live(procs)
    client = FoxgloveClient(port)
    try:
        assert client.server_info["capabilities"] == ["parameters", "parametersSubscribe", "time"]
        topics = ["/imu", "/fin/command", "/pitch/reference", "/pitch/true", "/diagnostics"]
        client.subscribe(topics)
        for t in topics:                                     # advertised as foxglove_bridge does
            c = client.channel(t)
            assert (c["encoding"], c["schemaEncoding"], c["schemaName"]) == ("cdr", "ros2msg", LOOP_TOPICS[t])
        start_loop(procs, "dmpc", duration_s=30.0, params={"controller": {"stats_path": str(
            procs.log_dir / "controller.json")}})
        got = client.rx.messages
        client.wait(lambda: len(got["/imu"]) >= 300 and len(got["/diagnostics"]) >= 1, 180.0,
                    "300 Imu samples and a diagnostics report")

        # parameters: the run-time ones of the running controller, through its own checks
        panel = client.get_parameters([])
        assert dict(name="/controller.Tr_s", type="float64", value=7.0) in panel
        assert dict(name="/controller.estimator", value="none") in panel        # a string: no type
        # every run-time parameter of the controller is in the panel, and only those
        from dmpc_pitch.config.schema import entries

        runtime = {f"/controller.{n}" for n, e in entries("controller").items() if e.runtime}
        assert {p["name"] for p in panel} == runtime
        refused = client.set_parameters([dict(name="/controller.Tr_s", value=-1.0, type="float64")])
        assert refused == [dict(name="/controller.Tr_s", type="float64", value=7.0)]
        status = client.wait_text("status")
        assert "Tr_s = -1.0 refused" in status["message"] and status["level"] == 1
        assert client.set_parameters([dict(name="/controller.Tr_s", value=3.0, type="float64")]) == [
            dict(name="/controller.Tr_s", type="float64", value=3.0)]
        procs.wait_line("controller", r"retuned at run time: Tr_s = 3\.0")
        client.wait(lambda: len(got["/imu"]) >= 600, 180.0, "600 Imu samples")
        assert client.rx.times_ns, "the server broadcasts the simulated time"
    finally:
        client.close()
    assert procs.wait_exit("plant", 300) == 0

    imu, cmd = client.decoder("/imu"), client.decoder("/fin/command")
    stamps, pitches = [], []
    for log_ns, data in got["/imu"]:
        m = imu(data)
        stamps.append(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec)
        pitches.append(-2.0 * math.atan2(m.orientation.y, m.orientation.w))     # REP-103 -> Theta
        assert m.header.frame_id == "imu_link" and m.linear_acceleration_covariance[0] == -1.0
        # log time: the simulated time on arrival (0 before the live node's first /clock:
        # its clock reader may match the plant seconds after the Imu reader on a busy machine)
        assert log_ns == 0 or log_ns >= stamps[-1] - 10**7
    assert any(log_ns for log_ns, _ in got["/imu"])      # the clock reached it (seen under load: 45 of 858)
    assert all(b > a for a, b in zip(stamps, stamps[1:], strict=False))
    assert all(s % 10_000_000 == 0 for s in stamps)               # on the 100 Hz grid
    assert 0.0 < max(pitches) < 0.12
    commands = [cmd(d).data for _, d in got["/fin/command"]]
    assert commands and all(abs(u) <= 0.05 for u in commands) and any(u != 0.0 for u in commands)
    assert {round(client.decoder("/pitch/reference")(d).data, 6) for _, d in got["/pitch/reference"]} >= {0.1}
    diag = client.decoder("/diagnostics")(got["/diagnostics"][0][1])
    assert diag.status and diag.status[0].name.startswith("controller")
    assert client.decoder("/pitch/true")(got["/pitch/true"][-1][1]).data > 0.05
    procs.stop("live")
    line = procs.wait_line("live", r"served \d+ messages")
    served = dict(re.findall(r"(/[\w/]+) (\d+)", line.split("; published before")[0]))
    assert int(served["/imu"]) >= len(got["/imu"])            # a client gets at most what was served
    assert "published before its reader matched: " in line
    assert "not received (sequence gaps of the best-effort readers): " in line


@pytest.mark.ros
def test_stalled_client_slows_neither_the_loop_nor_the_other_clients(procs):  # noqa: F811
    """A client that subscribes to everything and never reads: the lockstep loop still runs
    its whole duration, every sample computed, and a second client gets the run to its end.
    (What the stalled client loses once the kernel's socket buffers are full too, about
    4 MB here: ``dmpc-pitch bench --only live``.)"""
    duration = 25.0
    port = start_live(procs, "message_backlog:=64")
    stalled = StalledClient(port, list(LOOP_TOPICS))
    good = FoxgloveClient(port)
    stats = procs.log_dir / "controller.json"
    try:
        good.subscribe(["/imu", "/fin/command"])
        start_loop(procs, "dmpc", duration_s=duration, params={"controller": {"stats_path": str(stats)}})
        end_ns = int(duration * 1e9)
        imu = good.decoder("/imu")

        def last_stamp():
            msgs = good.rx.messages["/imu"]
            if not msgs:
                return -1
            m = imu(msgs[-1][1])
            return m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
        good.wait(lambda: last_stamp() >= end_ns - 10**9, 300.0, "Imu samples up to the end of the run")
        assert procs.wait_exit("plant", 120) == 0
        procs.stop("controller")
        counters = json.loads(stats.read_text())["counters"]
        assert counters.get("missed_samples", 0) == 0 and counters.get("refused_samples", 0) == 0
        # the live node's readers match the loop's publishers after discovery, and the lockstep
        # does not wait for them: on a quiet machine (6x real time) the first 11-13 s of the run
        # went by before they matched. From its first sample on, the good client is served to
        # the end: a server held up by the stalled client (whose socket fills after a few MB)
        # would leave a gap as long as the rest of the run. Best effort with a 64-message
        # backlog loses some (a 1.03 s gap was seen in a CI run): the bound is a quarter of it
        got_ns = sorted(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
                        for m in (imu(d) for _, d in good.rx.messages["/imu"]))
        assert got_ns[0] <= end_ns - 5 * 10**9, f"the good client's first Imu at {got_ns[0] * 1e-9:.2f} s"
        gaps_ns = np.diff(got_ns)
        assert gaps_ns.max() <= end_ns / 4, f"the good client's Imu has a gap of {gaps_ns.max() * 1e-9:.2f} s"
        # the stalled client's socket is full (the server could not send it more) and it has
        # still not read: the rest of its share waits on the server's side, not in the loop
        assert stalled.pending_bytes() > 0
    finally:
        stalled.close()
        good.close()
    procs.stop("live")
    assert procs.group.procs["live"].popen.returncode == 0

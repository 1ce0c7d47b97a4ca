"""The recorder node in real processes (isolated domain, loopback discovery).

A publisher process (this file run as a script) publishes every loop topic with known
content and saves what it published; the recorder process records; the file is read
back with the mcap library's reader and rosbags' AnyReader and compared message for
message. Signals, kill + finish-bag, an unwritable directory and a full disk.
"""

import json
import os
import pickle
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from checkout import ROOT

from dmpc_pitch.analysis.log import RECORDER_KEY

PY = sys.executable
EARLY = 150                 # ticks the 'early' publisher sends before anyone subscribes
pytestmark = pytest.mark.ros
DOMAIN = {}


@pytest.fixture(autouse=True, scope="module")
def own_domain():
    """A ROS domain no other cooperating test holds (test/ros_helpers.py), for this module."""
    from ros_helpers import free_domain

    with free_domain() as d:
        DOMAIN["id"] = d
        yield d


# --------------------------------------------------------------------------------------
# The publisher process
# --------------------------------------------------------------------------------------
def publish_main(argv):
    """publish TICKS RATE_HZ OUT [sim|early]: every loop topic once per tick; saves the CDR sent.

    ``early``: transient-local publishers (history of every tick) that send the first
    EARLY ticks before anyone subscribes, then touch OUT.early and wait for a subscriber.
    """
    import math

    import rclpy
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu
    from std_msgs.msg import Float64

    ticks, rate, out = int(argv[0]), float(argv[1]), argv[2]
    sim = len(argv) > 3 and argv[3] == "sim"
    early = EARLY if len(argv) > 3 and argv[3] == "early" else 0
    rclpy.init()
    node = Node("fake_loop")
    # a history of every tick: a reliable writer that has matched the recorder resends what the
    # recorder's side missed while it was still matching (a busy machine), as the loop's
    # publishers do with --record (queue_depth)
    qos = QoSProfile(depth=ticks, durability=DurabilityPolicy.TRANSIENT_LOCAL if early
                     else DurabilityPolicy.VOLATILE)
    topics = ["/pitch/true", "/pitch_rate/true", "/fin/deflection", "/pitch/reference", "/fin/command"]
    pubs = {t: node.create_publisher(Float64, t, qos) for t in topics}
    pubs["/imu"] = node.create_publisher(Imu, "/imu", qos)
    if sim:
        pubs["/clock"] = node.create_publisher(Clock, "/clock", qos)
    sent = {t: [] for t in pubs}
    t0 = time.perf_counter()
    for k in range(ticks):
        if k == early:
            if early:
                Path(out + ".early").touch()
            # the recorder's subscriptions matched; in sim time /clock has two readers there,
            # its TimeSource's (matched at once) and the recording one (which may come later)
            need = {t: 2 if t == "/clock" else 1 for t in pubs}
            while any(p.get_subscription_count() < need[t] for t, p in pubs.items()):
                rclpy.spin_once(node, timeout_sec=0.05)
            t0 = time.perf_counter() - k / rate if rate > 0 else 0.0
        t_ns = 5_000_000_000 + k * 10_000_000
        msgs = {}
        if sim:
            c = Clock()
            c.clock.sec, c.clock.nanosec = divmod(t_ns, 1_000_000_000)
            msgs["/clock"] = c
        for j, t in enumerate(topics):
            msgs[t] = Float64(data=math.sin(0.01 * k + j))
        m = Imu()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
        m.header.frame_id = "base_link"
        m.angular_velocity.y = -0.001 * k
        m.orientation.y, m.orientation.w = math.sin(-0.0005 * k), math.cos(-0.0005 * k)
        msgs["/imu"] = m
        for t, msg in msgs.items():
            pubs[t].publish(msg)
            sent[t].append(serialize_message(msg))
        if rate > 0 and k >= early:
            time.sleep(max(0.0, t0 + (k + 1) / rate - time.perf_counter()))
    with open(out, "wb") as f:
        pickle.dump(sent, f)
    from rclpy.duration import Duration

    for p in pubs.values():                  # every message delivered before the process ends
        p.wait_for_all_acked(Duration(seconds=60))
    node.destroy_node()
    rclpy.shutdown()


# --------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------
def env():
    e = dict(os.environ)
    e["PYTHONPATH"] = str(ROOT) + os.pathsep + e.get("PYTHONPATH", "")
    e["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if "id" in DOMAIN:
        e["ROS_DOMAIN_ID"] = str(DOMAIN["id"])
    return e


def start_recorder(out_dir, *params, preexec=None):
    cmd = [PY, "-m", "dmpc_pitch.bag.recorder_node", "--ros-args", "-p", f"output_dir:={out_dir}"]
    for p in params:
        cmd += ["-p", p]
    proc = subprocess.Popen(cmd, env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=preexec)  # noqa: PLW1509 - tests start no threads first
    return proc


def wait_recording(proc, timeout=30.0):
    """The path the recorder announced (its first log line)."""
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        line = proc.stderr.readline()
        if "recording" in line and " to " in line:
            return Path(line.split(" to ", 1)[1].split(" (", 1)[0])
        if not line and proc.poll() is not None:
            break
    proc.kill()
    raise AssertionError(f"recorder did not start: {proc.stderr.read()}")


def publish(ticks, rate, out, sim=False, early=False):
    mode = ["sim"] if sim else (["early"] if early else [])
    return subprocess.Popen([PY, __file__, "publish", str(ticks), str(rate), str(out), *mode], env=env())


def recorder_stats(meta):
    import yaml

    return json.loads(yaml.safe_load(meta["rosbag2"]["serialized_metadata"])["custom_data"]
                      [RECORDER_KEY])["topics"]


def stop(proc, sig=signal.SIGINT, timeout=30.0):
    proc.send_signal(sig)
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise AssertionError("recorder did not stop") from None
    return proc.returncode, err


def by_topic_mcap(path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out = {}
    with open(path, "rb") as f:
        r = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
        for _s, ch, m, dec in r.iter_decoded_messages():
            out.setdefault(ch.topic, []).append((m, dec))
        meta = {x.name: x.metadata for x in r.iter_metadata()}
    return out, meta


def by_topic_rosbags(path):
    from rosbags.highlevel import AnyReader

    out = {}
    with AnyReader([path]) as ar:
        for c, t, raw in ar.messages():
            out.setdefault(c.topic, []).append((t, raw, ar.deserialize(raw, c.msgtype)))
    return out


def decoded(topic, blobs):
    """CDR blobs as rclpy messages (compared field by field: the alignment padding after a
    string is not initialised by rclpy's serializer, so equal messages may differ in bytes)."""
    from rclpy.serialization import deserialize_message

    from dmpc_pitch.bag.recorder_node import message_class
    from dmpc_pitch.config.topics import LOOP_TOPICS

    cls = message_class(LOOP_TOPICS[topic])
    return [deserialize_message(bytes(b), cls) for b in blobs]


def check_recording(path, sent, exact=True):
    """Both readers give, per topic, the published messages in order (all, or a prefix)."""
    mc, meta = by_topic_mcap(path)
    rb = by_topic_rosbags(path)
    assert set(mc) == set(rb)
    for topic, msgs in sent.items():
        got = [bytes(m.data) for m, _ in mc.get(topic, [])]
        assert decoded(topic, got) == decoded(topic, msgs if exact else msgs[:len(got)]), topic
        assert [raw for _, raw, _ in rb.get(topic, [])] == got, topic
        seqs = [m.sequence for m, _ in mc.get(topic, [])]
        assert seqs == list(range(1, len(seqs) + 1)), topic      # publisher's sequence numbers
    imu_m = [d for _, d in mc.get("/imu", [])]
    imu_r = [d for _, _, d in rb.get("/imu", [])]
    assert [(a.angular_velocity.y, a.header.frame_id) for a in imu_m] == \
        [(b.angular_velocity.y, b.header.frame_id) for b in imu_r]
    return mc, meta


# --------------------------------------------------------------------------------------
# Tests
# --------------------------------------------------------------------------------------
def test_sigint_gives_a_complete_file_with_every_message(tmp_path):
    rec = start_recorder(tmp_path / "bags")
    path = wait_recording(rec)
    pub = publish(300, 200.0, tmp_path / "sent.pkl")
    assert pub.wait(timeout=60) == 0
    code, err = stop(rec, signal.SIGINT)
    assert code == 0, err
    sent = pickle.loads((tmp_path / "sent.pkl").read_bytes())
    mc, meta = check_recording(path, sent)
    for topic in sent:
        ms = [m for m, _ in mc[topic]]
        # system time: sent before received, both from the middleware
        assert all(0 < m.publish_time <= m.log_time for m in ms)
        assert all(b.log_time >= a.log_time for a, b in zip(ms, ms[1:], strict=False))
    stats = recorder_stats(meta)
    for topic in sent:
        assert stats[topic]["received"] == 300 and stats[topic]["dropped"] == 0
        assert stats[topic]["from_history"] == 0
    assert "dropped 0" in err and "complete" in err


def test_a_recorder_started_late_gets_the_history_and_marks_it(tmp_path):
    """What transient-local publishers sent before the recorder existed comes from their
    history, late: every message is in the file, and exactly those are counted as such."""
    out = tmp_path / "sent.pkl"
    pub = publish(400, 200.0, out, early=True)
    t_end = time.monotonic() + 60
    while not Path(str(out) + ".early").exists():
        assert pub.poll() is None and time.monotonic() < t_end, "publisher did not start"
        time.sleep(0.05)
    rec = start_recorder(tmp_path / "bags")
    path = wait_recording(rec)
    assert pub.wait(timeout=60) == 0
    code, err = stop(rec, signal.SIGINT)
    assert code == 0, err
    sent = pickle.loads(out.read_bytes())
    mc, meta = by_topic_mcap(path)
    stats = recorder_stats(meta)
    for topic, msgs in sent.items():
        rec_msgs = sorted((m for m, _ in mc[topic]), key=lambda m: m.sequence)
        assert decoded(topic, [m.data for m in rec_msgs]) == decoded(topic, msgs), topic  # from the first
        assert (stats[topic]["before_start"], stats[topic]["dropped"]) == (0, 0), topic
        assert stats[topic]["from_history"] == EARLY, topic
        assert stats[topic]["history_sent_until_ns"] == rec_msgs[EARLY - 1].publish_time, topic
        assert all(m.log_time > stats[topic]["history_sent_until_ns"] for m in rec_msgs[:EARLY])
    assert "complete" in err


def test_sigterm_sim_time_uses_the_simulated_clock(tmp_path):
    rec = start_recorder(tmp_path, "use_sim_time:=true", "chunk_bytes:=4096")
    path = wait_recording(rec)
    pub = publish(200, 1000.0, tmp_path / "sent.pkl", sim=True)
    assert pub.wait(timeout=60) == 0
    code, err = stop(rec, signal.SIGTERM)
    assert code == 0, err
    sent = pickle.loads((tmp_path / "sent.pkl").read_bytes())
    mc, _ = check_recording(path, sent)
    clock_ns = [d.clock.sec * 10**9 + d.clock.nanosec for _, d in mc["/clock"]]
    assert [m.publish_time for m, _ in mc["/clock"]] == clock_ns
    assert [m.publish_time for m, _ in mc["/imu"]] == \
        [d.header.stamp.sec * 10**9 + d.header.stamp.nanosec for _, d in mc["/imu"]]
    valid = set(clock_ns) | {0}
    for topic in sent:                      # receive times are simulated times seen on /clock
        assert {m.log_time for m, _ in mc[topic]} <= valid, topic


def test_sigkill_leaves_complete_chunks_and_finish_bag_completes_them(tmp_path):
    from dmpc_pitch.bag.repair import has_footer, scan

    rec = start_recorder(tmp_path, "chunk_period_s:=0.2")
    path = wait_recording(rec)
    pub = publish(1500, 200.0, tmp_path / "sent.pkl")
    t_end = time.monotonic() + 60
    while time.monotonic() < t_end and len(scan(path).messages) < 1000:
        time.sleep(0.1)
    rec.kill()
    t_kill = time.time_ns()
    rec.communicate(timeout=30)
    assert pub.wait(timeout=60) == 0
    assert not has_footer(path)
    salvage = scan(path)
    last_ns = max(m.log_time for m in salvage.messages)
    print(f"\nSIGKILL: {len(salvage.messages)} messages readable, the newest received "
          f"{(t_kill - last_ns) / 1e9:.2f} s before the kill (chunk_period_s 0.2, poll 0.1 s)")
    done = subprocess.run([PY, "-m", "dmpc_pitch.cli", "finish-bag", str(path)], env=env(), check=False,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert "complete" in done.stdout and has_footer(path)
    sent = pickle.loads((tmp_path / "sent.pkl").read_bytes())
    mc, _ = check_recording(path, sent, exact=False)
    assert sum(len(v) for v in mc.values()) == len(salvage.messages) >= 1000


def _mount_tmpfs(where: Path, opts: str) -> bool:
    if os.geteuid() != 0:
        return False
    where.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(where)], capture_output=True,
                       check=False)
    return r.returncode == 0


def _umount(where: Path) -> None:
    subprocess.run(["umount", str(where)], capture_output=True, check=False)


def test_unwritable_output_dir_is_one_clear_line(tmp_path):
    ro = tmp_path / "ro"
    mounted = _mount_tmpfs(ro, "ro,size=1m")
    try:
        if not mounted:
            if os.geteuid() == 0:
                pytest.skip("root without mount: a read-only directory cannot be made")
            ro.mkdir()
            ro.chmod(0o555)
        for out_dir in (ro, ro / "sub", tmp_path / "sent.pkl" / "x"):
            (tmp_path / "sent.pkl").write_text("a file, not a directory")
            rec = start_recorder(out_dir)
            _, err = rec.communicate(timeout=30)
            assert rec.returncode == 2
            lines = [x for x in err.splitlines() if x.strip()]
            assert len(lines) == 1 and lines[0].startswith("recorder: cannot start: output_dir"), err
            assert "not writable" in lines[0] or "cannot create" in lines[0]
    finally:
        if mounted:
            _umount(ro)


def test_full_disk_stops_with_a_clear_error_and_keeps_the_chunks(tmp_path):
    small = tmp_path / "small"
    mounted = _mount_tmpfs(small, "size=96k")
    preexec = None
    if not mounted:                     # not root: a file size limit gives EFBIG instead
        small.mkdir()
        import resource

        def preexec():
            resource.setrlimit(resource.RLIMIT_FSIZE, (96 * 1024, 96 * 1024))
    try:
        rec = start_recorder(small, "chunk_bytes:=16384", "compression:=none", preexec=preexec)
        path = wait_recording(rec)
        pub = publish(3000, 500.0, tmp_path / "sent.pkl")
        try:
            _, err = rec.communicate(timeout=60)       # it stops by itself: no signal sent
        finally:
            pub.kill()
            pub.wait()
        assert rec.returncode == 1
        msg = [x for x in err.splitlines() if x.startswith("recorder:")]
        assert len(msg) == 1 and ("No space left on device" in msg[0] or "File too large" in msg[0]), err
        fixed = tmp_path / "fixed.mcap"
        done = subprocess.run([PY, "-m", "dmpc_pitch.cli", "finish-bag", str(path), "-o", str(fixed)],
                              env=env(), capture_output=True, text=True, timeout=60, check=False)
        assert done.returncode == 0, done.stderr
        mc, _ = by_topic_mcap(fixed)
        assert sum(len(v) for v in mc.values()) > 100
        rb = by_topic_rosbags(fixed)
        assert {t: [bytes(m.data) for m, _ in v] for t, v in mc.items()} == \
            {t: [raw for _, raw, _ in v] for t, v in rb.items()}
    finally:
        if mounted:
            _umount(small)


def test_native_failures_are_counted_and_an_internal_error_still_closes_the_file(tmp_path, monkeypatch):
    """A native call that fails (the SystemError once seen) costs its messages, not the
    recorder; an unexpected exception in the loop stops it with one line and a complete file."""
    from rclpy.qos import QoSProfile

    from dmpc_pitch.bag import recorder_node
    from dmpc_pitch.bag.repair import has_footer

    monkeypatch.setenv("ROS_DOMAIN_ID", str(DOMAIN["id"]))

    class BadHandle:
        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def take_message(self, *args):
            raise SystemError("null argument to internal routine")

    class BadSub:
        handle, msg_type, qos_profile = BadHandle(), None, QoSProfile(depth=1)

    calls = []

    def step(self, now):
        calls.append(now)
        self.subs["/imu"] = BadSub()
        self.drain()
        self.wait_for_data(0.01)
        if len(calls) == 3:
            raise SystemError("null argument to internal routine")
        return 0

    monkeypatch.setattr(recorder_node.Recorder, "step", step)
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        code = recorder_node.main(["recorder", "--ros-args", "-p", f"output_dir:={tmp_path}"],
                                  exit_process=False)
    finally:
        for s, h in handlers.items():
            signal.signal(s, h)
    (path,) = tmp_path.glob("*.mcap")
    assert code == 1 and len(calls) == 3 and has_footer(path)
    _, meta = by_topic_mcap(path)
    assert recorder_stats(meta)["/imu"]["native_errors"] >= 3


if __name__ == "__main__" and len(sys.argv) > 1 and sys.argv[1] == "publish":
    publish_main(sys.argv[2:])

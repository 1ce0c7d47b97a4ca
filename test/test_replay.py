"""replay node in real processes: a recording is replayed into the recorder and compared.

The source recording is written here (ROS-free writer, known QoS per topic); the replay
publishes it; the recorder re-records it; both files are read with the mcap library.
"""

import signal
import subprocess
import time

import pytest
import yaml
from mcap.reader import make_reader
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from test_bag_recorder import PY, env, own_domain, start_recorder, stop, wait_recording  # noqa: F401

from dmpc_pitch.bag.synth import cdr_float64, write_sim_recording
from dmpc_pitch.bag.writer import BagWriter
from dmpc_pitch.config.scenario import LoopParams, Scenario
from dmpc_pitch.core.params import TimingParams
from dmpc_pitch.sim.closed_loop import simulate

pytestmark = pytest.mark.ros
INF = QosTime(9223372036, 854775807)


def qos(rel, dur):
    return Qos(QosHistory.KEEP_LAST, 0, rel, dur, INF, INF, QosLiveliness.AUTOMATIC, INF, False)


QOS = {"/pitch/reference": qos(QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL),
       "/imu": qos(QosReliability.BEST_EFFORT, QosDurability.VOLATILE)}


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    """A 4 s loop recording (synthetic from the offline loop), re-written with chosen QoS."""
    d = tmp_path_factory.mktemp("src")
    sc = Scenario(loop=LoopParams(controller="compensator"), timing=TimingParams(physics_rate_hz=400.0))
    r = simulate(sc, duration_s=4.0)
    write_sim_recording(d / "syn.mcap", r)
    out = d / "source.mcap"
    with open(d / "syn.mcap", "rb") as f, BagWriter(out) as w:
        rd = make_reader(f)
        summary = rd.get_summary()
        conns = {c.id: w.add_topic(c.topic, summary.schemas[c.schema_id].name, [QOS.get(
            c.topic, qos(QosReliability.RELIABLE, QosDurability.VOLATILE))])
            for c in summary.channels.values()}
        for _s, ch, m in rd.iter_messages(log_time_order=True):
            w.write(conns[ch.id], m.log_time, m.data, m.publish_time, m.sequence)
    return out


def messages(path):
    out, meta = {}, {}
    with open(path, "rb") as f:
        r = make_reader(f)
        for _s, ch, m in r.iter_messages(log_time_order=True):
            out.setdefault(ch.topic, []).append((m.log_time, bytes(m.data), m.publish_time))
        for c in r.get_summary().channels.values():
            meta[c.topic] = yaml.safe_load(c.metadata["offered_qos_profiles"])
    return out, meta


def replay(*params, timeout=60):
    cmd = [PY, "-m", "dmpc_pitch.bag.replay_node", "--ros-args"]
    for p in params:
        cmd += ["-p", p]
    return subprocess.run(cmd, env=env(), capture_output=True, text=True, timeout=timeout, check=False)


def is_subsequence(a, b):
    it = iter(b)
    return all(x in it for x in a)


def test_replay_keeps_messages_timing_and_qos(tmp_path, source):
    rec = start_recorder(tmp_path)
    path = wait_recording(rec)
    t0 = time.monotonic()
    done = replay(f"bag:={source}", "rate:=2.0", "wait_for_subscribers_s:=20.0")
    assert done.returncode == 0, done.stderr
    code, err = stop(rec, signal.SIGINT)
    assert code == 0, err
    assert time.monotonic() - t0 >= 2.0             # 4 s at rate 2 cannot take less
    orig, _ = messages(source)
    got, offered = messages(path)
    assert set(got) == set(orig)
    for topic, msgs in orig.items():
        data = [d for _, d, *_ in got[topic]]
        if topic == "/imu":                         # best effort: nothing added, order kept
            assert is_subsequence(data, [d for _, d, *_ in msgs]) and len(data) > 0.9 * len(msgs)
        else:
            assert data == [d for _, d, *_ in msgs], topic
    # the replay offered the recorded QoS (the recorder saw its publishers' profiles)
    assert offered["/pitch/reference"][0]["durability"] == "transient_local"
    assert offered["/pitch/reference"][0]["reliability"] == "reliable"
    assert offered["/imu"][0]["reliability"] == "best_effort"
    assert offered["/fin/command"][0]["reliability"] == "reliable"
    # the replay sent them no faster than the recorded spacing divided by the rate
    src = [t for t, *_ in orig["/fin/command"]]
    sent = [p for *_, p in got["/fin/command"]]          # send times (DDS source timestamps)
    # (each message is due at the replay's start plus its recorded offset / rate: a
    # first message sent late on a busy machine shortens the span by its lateness only)
    assert (sent[-1] - sent[0]) >= (src[-1] - src[0]) / 2.0 - 50_000_000


def test_replay_selects_remaps_offsets_and_drives_the_clock(tmp_path, source):
    rec = start_recorder(tmp_path, "topics:=['/imu2', '/pitch/reference', '/clock']",
                         "types:=['/imu2=sensor_msgs/msg/Imu']")
    path = wait_recording(rec)
    done = replay(f"bag:={source}", "rate:=4.0", "start_offset_s:=2.0",
                  "topics:=['/imu', '/pitch/reference', '/clock']", "remap:=['/imu=/imu2']",
                  "clock:=true", "wait_for_subscribers_s:=20.0")
    assert done.returncode == 0, done.stderr
    code, err = stop(rec, signal.SIGINT)
    assert code == 0, err
    orig, _ = messages(source)
    got, _ = messages(path)
    assert set(got) == {"/imu2", "/pitch/reference", "/clock"}
    t_start = orig["/clock"][0][0] + 2_000_000_000
    ref = [d for t, d, *_ in orig["/pitch/reference"] if t >= t_start]
    assert [d for _, d, *_ in got["/pitch/reference"]] == ref
    imu = [d for t, d, *_ in orig["/imu"] if t >= t_start]
    assert is_subsequence([d for _, d, *_ in got["/imu2"]], imu)
    # /clock is the playback time: from the offset to the end, never backwards
    from dmpc_pitch.analysis.log import read_log

    clock = read_log(path).series["/clock"].fields["stamp_ns"]
    assert clock[0] >= t_start and clock[-1] == max(t for t, *_ in orig["/fin/command"])
    assert (clock[1:] >= clock[:-1]).all()


def test_replay_bad_input_is_one_line(tmp_path):
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"garbage")
    for params, text in ((["bag:=" + str(bad)], "cannot read"), (["bag:=/nonexistent.mcap"], "cannot read"),
                         ([], "expected the path")):
        done = replay(*params)
        assert done.returncode == 2
        lines = [x for x in done.stderr.splitlines() if x.strip()]
        assert len(lines) == 1 and lines[0].startswith("replay:") and text in lines[0], done.stderr


def test_replay_in_send_order_undoes_late_history(tmp_path):
    """A recording whose first 20 messages came late (a publisher's history, received after
    50 newer ones): ``message_order:=sent`` replays them in the order they were sent,
    the default (received) in the order they arrived, as ``ros2 bag play`` does."""
    src = tmp_path / "late.mcap"
    t0, n, late = 1_000_000_000, 100, 20
    with BagWriter(src) as w:
        c = w.add_topic("/pitch/reference", "std_msgs/msg/Float64", [QOS["/pitch/reference"]])
        rows = [(t0 + k * 10_000_000 + 100_000, k) for k in range(late, n)]
        rows[50:50] = [(rows[49][0] + 1000 + k, k) for k in range(late)]      # the history, late
        for log_ns, k in rows:
            w.write(c, log_ns, cdr_float64(float(k)), t0 + k * 10_000_000, k + 1)
    for order, expect in (("sent", list(range(n))), ("received", [k for _, k in rows])):
        rec = start_recorder(tmp_path / order, "topics:=['/pitch/reference']")
        path = wait_recording(rec)
        done = replay(f"bag:={src}", "rate:=2.0", f"message_order:={order}", "wait_for_subscribers_s:=20.0")
        assert done.returncode == 0, done.stderr
        code, err = stop(rec, signal.SIGINT)
        assert code == 0, err
        got, _ = messages(path)
        assert [int(cdr_to_float(d)) for _, d, _ in got["/pitch/reference"]] == expect, order
    bad = replay(f"bag:={src}", "message_order:=stamp")
    assert bad.returncode == 2 and "message_order" in bad.stderr


def cdr_to_float(data: bytes) -> float:
    import struct

    return struct.unpack_from("<d", data, 4)[0]

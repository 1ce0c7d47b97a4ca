"""analysis.log: the fast numpy reader against rosbags' deserializer, and its errors."""

import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from checkout import ROOT
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from dmpc_pitch.analysis.log import LogError, read_log, read_raw, signal
from dmpc_pitch.bag.synth import ImuEncoder, cdr_float64
from dmpc_pitch.bag.writer import BagWriter

SAMPLES = [ROOT / "bags" / "sample_dmpc.mcap", ROOT / "bags" / "sample_compensator.mcap"]
TS = get_typestore(Stores.ROS2_JAZZY)


def reference_decode(path):
    """topic -> list of (log_time, deserialized message) through rosbags."""
    out = {}
    with AnyReader([path]) as ar:
        for c, t, raw in ar.messages():
            out.setdefault(c.topic, []).append((t, ar.deserialize(raw, c.msgtype)))
    return out


@pytest.mark.parametrize("path", SAMPLES, ids=lambda p: p.stem)
def test_fast_path_equals_rosbags_on_the_samples(path):
    log = read_log(path)
    ref = reference_decode(path)
    assert set(log.series) == set(ref)
    for topic, msgs in ref.items():
        s = log.series[topic]
        assert s.log_time_ns.tolist() == sorted(t for t, _ in msgs), topic
        msgs = sorted(msgs, key=lambda m: m[0])
        m0 = msgs[0][1]
        if hasattr(m0, "data"):
            assert np.array_equal(s.fields["data"], [m.data for _, m in msgs]), topic
        elif hasattr(m0, "angular_velocity"):
            for f, get in (("angular_velocity.y", lambda m: m.angular_velocity.y),
                           ("orientation.y", lambda m: m.orientation.y),
                           ("orientation.w", lambda m: m.orientation.w),
                           ("linear_acceleration.z", lambda m: m.linear_acceleration.z)):
                assert np.array_equal(s.fields[f], [get(m) for _, m in msgs]), f
            assert s.fields["stamp_ns"].tolist() == [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
                                                     for _, m in msgs]
        elif hasattr(m0, "clock"):
            assert s.fields["stamp_ns"].tolist() == [m.clock.sec * 10**9 + m.clock.nanosec for _, m in msgs]


def test_imu_offsets_for_every_frame_id_length(tmp_path):
    """The fields after the header move with the frame_id's length (8-byte alignment)."""
    path = tmp_path / "imu.mcap"
    frames = ["", "a", "ab", "abc", "abcd", "abcde", "abcdef", "abcdefg", "abcdefgh", "imu_link_9"]
    with BagWriter(path) as w:
        c = w.add_topic("/imu", "sensor_msgs/msg/Imu")
        for k in range(200):
            raw = ImuEncoder(frames[k % len(frames)]).encode(k * 10_000_000, 0.001 * k, -0.003 * k)
            w.write(c, k * 10_000_000 + 1, raw)
    s = read_log(path).series["/imu"]
    ref = [m for _, m in reference_decode(path)["/imu"]]
    assert np.array_equal(s.fields["angular_velocity.y"], [m.angular_velocity.y for m in ref])
    assert np.array_equal(s.fields["orientation.y"], [m.orientation.y for m in ref])
    t, q = signal(read_log(path), "/imu:rate")
    assert np.allclose(q, -0.003 * np.arange(200), rtol=0, atol=1e-15)      # Q = -angular_velocity.y
    t, th = signal(read_log(path), "/imu:pitch")
    assert np.allclose(th, 0.001 * np.arange(200), rtol=0, atol=1e-12)


def test_big_endian_cdr_goes_through_the_deserializer(tmp_path):
    path = tmp_path / "be.mcap"
    f64 = TS.types["std_msgs/msg/Float64"]
    with BagWriter(path) as w:
        c = w.add_topic("/x", "std_msgs/msg/Float64")
        for k in range(10):
            raw = TS.serialize_cdr(f64(data=k + 0.5), "std_msgs/msg/Float64", little_endian=False)
            w.write(c, k + 1, raw)
        c2 = w.add_topic("/y", "std_msgs/msg/Float64")
        w.write(c2, 20, cdr_float64(2.0))
    log = read_log(path, {"/x": ("data",), "/y": ()})
    assert log.series["/x"].fields["data"].tolist() == [k + 0.5 for k in range(10)]
    assert log.series["/y"].fields["data"].tolist() == [2.0]


def test_missing_topic_lists_what_the_recording_has():
    log = read_log(SAMPLES[0])
    with pytest.raises(LogError) as e:
        signal(log, "/nope:data")
    msg = str(e.value)
    assert "\n" not in msg and "/nope" in msg and "/imu (sensor_msgs/msg/Imu" in msg
    with pytest.raises(LogError, match="no field 'speed'.*fields: data"):
        signal(log, "/pitch/true:speed")


def test_bad_inputs_are_one_line_errors(tmp_path):
    cases = {}
    (tmp_path / "text.mcap").write_text("hello")
    cases["text.mcap"] = "not an MCAP file"
    cut = tmp_path / "cut.mcap"
    shutil.copy(SAMPLES[0], cut)
    os.truncate(cut, cut.stat().st_size // 2)
    cases["cut.mcap"] = "finish-bag"
    bad = tmp_path / "bad.mcap"
    data = bytearray(SAMPLES[0].read_bytes())
    data[len(data) // 3: len(data) // 3 + 64] = bytes(64)            # zeros inside a chunk
    bad.write_bytes(bytes(data))
    cases["bad.mcap"] = "damaged"
    cases["missing.mcap"] = "no such file or directory"
    for name, text in cases.items():
        with pytest.raises(LogError) as e:
            read_log(tmp_path / name)
        assert text in str(e.value) and "\n" not in str(e.value), (name, str(e.value))
        if name == "bad.mcap":
            assert "finish-bag" in str(e.value) and "keeps the intact chunks" in str(e.value)


def test_read_raw_orders_by_log_time_and_keeps_bytes():
    raw = read_raw(SAMPLES[1], ["/imu", "/fin/command"])
    assert np.all(np.diff(raw.log_time_ns) >= 0)
    ref = reference_decode(SAMPLES[1])
    n = len(ref["/imu"]) + len(ref["/fin/command"])
    assert len(raw.data) == n
    topics = {cid: ch.topic for cid, (ch, _) in raw.channels.items()}
    got = [bytes(d) for d, c in zip(raw.data, raw.channel_id.tolist(), strict=True) if topics[c] == "/imu"]
    assert [TS.deserialize_cdr(g, "sensor_msgs/msg/Imu").header.stamp.sec for g in got][:3] == [0, 0, 0]
    assert len(got) == len(ref["/imu"])
    with pytest.raises(LogError, match="no topic /x; it has"):
        read_raw(SAMPLES[1], ["/x"])


def _split_rosbag2_dir(src: Path, folder: Path, parts: int = 2) -> Path:
    """``src`` as a rosbag2 directory of ``parts`` .mcap files (as ``ros2 bag record`` with a
    split size writes them), with its metadata.yaml."""
    from dmpc_pitch.analysis.log import read_raw
    from dmpc_pitch.bag.writer import BagWriter

    raw = read_raw(src)
    n = len(raw.data)
    folder.mkdir()
    names = []
    for part, idx in enumerate(range(n * i // parts, n * (i + 1) // parts) for i in range(parts)):
        name = f"{folder.name}_{part}.mcap"
        names.append(name)
        with BagWriter(folder / name) as w:
            conns = {}
            for i in idx:
                cid = int(raw.channel_id[i])
                ch, msgtype = raw.channels[cid]
                if cid not in conns:
                    conns[cid] = w.add_topic(ch.topic, msgtype)
                w.write(conns[cid], int(raw.log_time_ns[i]), bytes(raw.data[i]), int(raw.publish_time_ns[i]))
    (folder / "metadata.yaml").write_text(
        "rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: mcap\n"
        "  relative_file_paths:\n" + "".join(f"  - {n}\n" for n in names))
    return folder


def test_a_rosbag2_directory_of_split_files_reads_like_the_file(tmp_path):
    from dmpc_pitch.analysis.log import read_log, read_raw

    src = ROOT / "bags" / "sample_dmpc.mcap"
    folder = _split_rosbag2_dir(src, tmp_path / "rosbag2_2026_12_15")
    a, b = read_log(src), read_log(folder)
    for topic in ("/imu", "/fin/command", "/pitch/true"):
        np.testing.assert_array_equal(a.series[topic].log_time_ns, b.series[topic].log_time_ns)
        for f in a.series[topic].fields:
            np.testing.assert_array_equal(a.series[topic].fields[f], b.series[topic].fields[f])
    assert read_raw(folder).log_time_ns.size == read_raw(src).log_time_ns.size


def test_analyze_and_rerun_take_a_rosbag2_directory(tmp_path):
    from dmpc_pitch.analysis.report import analyze
    from dmpc_pitch.analysis.rerun import rerun

    src = ROOT / "bags" / "sample_compensator.mcap"
    whole = _split_rosbag2_dir(src, tmp_path / "whole", parts=1)
    folder = _split_rosbag2_dir(src, tmp_path / "bagdir", parts=3)
    x, y = analyze(whole), analyze(folder)
    assert x["steps"] == y["steps"] and x["tracking"] == y["tracking"] and x["fin"] == y["fin"]
    assert x["steps"][0]["settling_time_s"] == analyze(src)["steps"][0]["settling_time_s"]
    assert rerun(folder, "compensator")[0]["paired"] == rerun(whole, "compensator")[0]["paired"] > 1000


def test_a_directory_without_recordings_and_an_empty_file_say_so(tmp_path):
    from dmpc_pitch.analysis.log import LogError, read_log
    from dmpc_pitch.bag.writer import BagWriter

    (tmp_path / "empty_dir").mkdir()
    with pytest.raises(LogError, match="no .mcap or .db3 files"):
        read_log(tmp_path / "empty_dir")
    with BagWriter(tmp_path / "nothing.mcap"):
        pass
    log = read_log(tmp_path / "nothing.mcap")
    with pytest.raises(LogError, match="it has no messages"):
        log.get("/imu")

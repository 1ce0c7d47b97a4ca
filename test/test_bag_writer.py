"""bag.writer / bag.repair without ROS: round trips through two readers we did not write.

Every file written here is read back with the mcap library (make_reader + mcap_ros2's
decoder, CRCs validated) and with rosbags' AnyReader, message for message.
"""

import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import NonSeekingReader, make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.typesys import Stores, get_typestore

from dmpc_pitch.bag.errors import BagError
from dmpc_pitch.bag.repair import finish, has_footer, scan
from dmpc_pitch.bag.synth import ImuEncoder, cdr_clock, cdr_float64
from dmpc_pitch.bag.writer import BagWriter, create_unique, embedded_stamp_ns
from dmpc_pitch.config.topics import LOOP_TOPICS

TS = get_typestore(Stores.ROS2_JAZZY)
INF = QosTime(9223372036, 854775807)
QOS = Qos(QosHistory.KEEP_LAST, 10, QosReliability.RELIABLE, QosDurability.VOLATILE, INF, INF,
          QosLiveliness.AUTOMATIC, INF, False)


def loop_messages(n: int):
    """(topic, log_ns, publish_ns, seq, cdr) of every loop topic for n ticks, in write order."""
    T = TS.types
    out = []
    for k in range(n):
        t = 1_000_000_000 + k * 10_000_000
        for j, topic in enumerate(LOOP_TOPICS):
            msgtype = LOOP_TOPICS[topic]
            if msgtype == "std_msgs/msg/Float64":
                raw = TS.serialize_cdr(T[msgtype](data=np.sin(0.1 * k + j)), msgtype)
            elif msgtype == "rosgraph_msgs/msg/Clock":
                raw = TS.serialize_cdr(T[msgtype](clock=T["builtin_interfaces/msg/Time"](
                    sec=t // 10**9, nanosec=t % 10**9)), msgtype)
            elif msgtype == "sensor_msgs/msg/Imu":
                raw = ImuEncoder(frame_id="imu_link" if k % 2 else "b").encode(t, 0.01 * k, -0.002 * k)
            else:                                      # DiagnosticArray, every 10th tick
                if k % 10:
                    continue
                st = T["diagnostic_msgs/msg/DiagnosticStatus"](
                    level=0, name="loop", message=f"tick {k}", hardware_id="sim",
                    values=[T["diagnostic_msgs/msg/KeyValue"](key="k", value=str(k))])
                hdr = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
                    sec=t // 10**9, nanosec=t % 10**9), frame_id="")
                raw = TS.serialize_cdr(T[msgtype](header=hdr, status=[st]), msgtype)
            out.append((topic, t + 1000 * j + 500, t + 1000 * j, k + 1, bytes(raw)))
    return out


def write(path, msgs, **kw):
    with BagWriter(path, **kw) as w:
        conns = {t: w.add_topic(t, m, [QOS]) for t, m in LOOP_TOPICS.items()}
        for topic, log, pub, seq, raw in msgs:
            w.write(conns[topic], log, raw, pub, seq)
    return path


def read_mcap(path):
    with open(path, "rb") as f:
        r = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
        return [(ch.topic, m.log_time, m.publish_time, m.sequence, bytes(m.data), dec)
                for _s, ch, m, dec in r.iter_decoded_messages(log_time_order=False)]


def read_rosbags(path):
    with AnyReader([path]) as ar:
        return [(c.topic, t, raw, ar.deserialize(raw, c.msgtype)) for c, t, raw in ar.messages()]


@pytest.fixture(scope="module")
def msgs():
    return loop_messages(120)


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_round_trip_both_readers(tmp_path, msgs, compression):
    path = write(tmp_path / "a.mcap", msgs, compression=compression, chunk_bytes=8192)
    got = read_mcap(path)
    assert [(t, lg, p, s, r) for t, lg, p, s, r, _ in got] == msgs
    for (topic, *_rest, raw), (_, _, _, _, _, dec) in zip(msgs, got, strict=True):
        ref = TS.deserialize_cdr(raw, LOOP_TOPICS[topic])
        if hasattr(ref, "data"):
            assert dec.data == ref.data
        elif hasattr(ref, "angular_velocity"):
            assert (dec.angular_velocity.y, dec.orientation.y, dec.header.frame_id) == (
                ref.angular_velocity.y, ref.orientation.y, ref.header.frame_id)
    rb = read_rosbags(path)
    by_time = sorted(msgs, key=lambda m: m[1])
    assert [(t, lg, r) for t, lg, r, _ in rb] == [(t, lg, r) for t, lg, _p, _s, r in by_time]
    assert all(TS.serialize_cdr(d, LOOP_TOPICS[t]) == r for t, _, r, d in rb)


def test_file_holds_what_rosbag2_writes(tmp_path, msgs):
    path = write(tmp_path / "a.mcap", msgs, chunk_bytes=8192)
    with open(path, "rb") as f:
        r = make_reader(f)
        header, summary = r.get_header(), r.get_summary()
        meta = {m.name: m.metadata for m in r.iter_metadata()}
    assert header.profile == "ros2"
    assert len(summary.chunk_indexes) > 3 and summary.statistics.chunk_count == len(summary.chunk_indexes)
    assert all(ci.compression == "zstd" and ci.message_index_offsets for ci in summary.chunk_indexes)
    counts = {t: sum(1 for m in msgs if m[0] == t) for t in LOOP_TOPICS}
    assert summary.statistics.message_count == len(msgs)
    by_id = {c.id: c for c in summary.channels.values()}
    assert {by_id[i].topic: n for i, n in summary.statistics.channel_message_counts.items()} == counts
    for ch in summary.channels.values():
        schema = summary.schemas[ch.schema_id]
        assert (schema.encoding, ch.message_encoding) == ("ros2msg", "cdr")
        assert schema.data.decode() == TS.generate_msgdef(schema.name, ros_version=2)[0]
        assert ch.metadata["topic_type_hash"] == TS.hash_rihs01(schema.name)
        (q,) = yaml.safe_load(ch.metadata["offered_qos_profiles"])
        assert (q["reliability"], q["durability"], q["depth"]) == ("reliable", "volatile", 10)
    imu = summary.schemas[next(c.schema_id for c in summary.channels.values() if c.topic == "/imu")]
    assert "MSG: std_msgs/Header" in imu.data.decode() and "MSG: geometry_msgs/Vector3" in imu.data.decode()
    info = yaml.safe_load(meta["rosbag2"]["serialized_metadata"])
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == ["a.mcap"] and info["message_count"] == len(msgs)
    assert {x["topic_metadata"]["name"]: x["message_count"]
            for x in info["topics_with_message_count"]} == counts
    assert not (tmp_path / "metadata.yaml").exists() and os.listdir(tmp_path) == ["a.mcap"]


def test_chunks_close_on_age(tmp_path):
    """A chunk older than chunk_period_s is written at the next poll, even if small."""
    path = tmp_path / "a.mcap"
    w = BagWriter(path, chunk_period_s=0.5)
    w.open()
    c = w.add_topic("/x", "std_msgs/msg/Float64")
    w.write(c, 1, cdr_float64(1.0))
    t0 = w.storage._chunk_opened_ns
    assert not w.poll(t0 + 400_000_000)
    size = path.stat().st_size
    assert w.poll(t0 + 500_000_000)
    assert path.stat().st_size > size                  # on disk without closing the file
    salvage = scan(path)                               # a reader sees it while recording
    assert [m.data for m in salvage.messages] == [cdr_float64(1.0)] and not salvage.complete
    w.close()


def test_never_overwrites(tmp_path):
    a = create_unique(tmp_path, "run")
    b = create_unique(tmp_path, "run")
    assert a.path != b.path and a.path.parent == b.path.parent == tmp_path
    a.close()
    b.close()
    with pytest.raises(BagError, match="exists already"):
        BagWriter(a.path).open()


def test_unwritable_directory_is_a_clear_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(BagError, match="output_dir .*cannot create"):
        create_unique(blocker / "bags")


def test_embedded_stamp():
    imu = ImuEncoder().encode(12_345_678_901, 0, 0)
    assert embedded_stamp_ns("sensor_msgs/msg/Imu", imu) == 12_345_678_901
    assert embedded_stamp_ns("rosgraph_msgs/msg/Clock", cdr_clock(7_000_000_123)) == 7_000_000_123
    assert embedded_stamp_ns("std_msgs/msg/Float64", cdr_float64(1.0)) is None


def test_encoders_equal_rosbags_serializer():
    T = TS.types
    f64 = "std_msgs/msg/Float64"
    assert cdr_float64(0.125) == TS.serialize_cdr(T[f64](data=0.125), f64)
    raw = ImuEncoder("imu").encode(3_000_000_007, 0.2, 0.3)
    m = TS.deserialize_cdr(raw, "sensor_msgs/msg/Imu")
    assert TS.serialize_cdr(m, "sensor_msgs/msg/Imu") == raw
    # REP-103 signs: angular_velocity.y = -Q, orientation = rotation of -Theta about +y
    assert m.angular_velocity.y == -0.3
    assert -2 * np.arctan2(m.orientation.y, m.orientation.w) == pytest.approx(0.2)


# --------------------------------------------------------------------------------------
# Truncation and finish-bag
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("where", ["after_chunk", "mid_chunk", "in_summary", "aborted"])
def test_finish_bag_recovers_every_complete_chunk(tmp_path, msgs, where):
    full = write(tmp_path / "full.mcap", msgs, chunk_bytes=8192)
    with open(full, "rb") as f:
        cis = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    path = tmp_path / "cut.mcap"
    if where == "aborted":              # writer stopped without summary (disk full, crash)
        w = BagWriter(path, chunk_bytes=8192)
        w.open()
        conns = {t: w.add_topic(t, m, [QOS]) for t, m in LOOP_TOPICS.items()}
        for topic, log, pub, seq, raw in msgs:
            w.write(conns[topic], log, raw, pub, seq)
        w.abort()                       # the open chunk is lost, the written ones stay
    else:
        cut = {"after_chunk": cis[3].chunk_start_offset,          # chunks 0..2 with indexes
               "mid_chunk": cis[3].chunk_start_offset + cis[3].chunk_length // 2,
               "in_summary": os.path.getsize(full) - 30}[where]
        shutil.copy(full, path)
        os.truncate(path, cut)
    assert not has_footer(path)
    with pytest.raises(Exception):                      # noqa: B017 - a normal reader refuses it
        with AnyReader([path]) as ar:
            list(ar.messages())
    # readable up to the last complete chunk with a plain streaming reader
    streamed = []
    with open(path, "rb") as f:
        try:
            for _s, ch, m in NonSeekingReader(f, validate_crcs=True).iter_messages():
                streamed.append((ch.topic, m.log_time, m.publish_time, m.sequence, bytes(m.data)))
        except Exception:               # noqa: S110 - it ends at the torn record
            pass
    r = finish(path)
    assert r["written"] == str(path) and has_footer(path)
    kept = [(t, lg, p, s, raw) for t, lg, p, s, raw, _ in read_mcap(path)]
    assert 0 < len(kept) and kept == msgs[:len(kept)]   # a prefix, in order, unchanged
    assert streamed[:len(kept)] == kept[:len(streamed)]
    n_chunks = {"after_chunk": 3, "mid_chunk": 3, "in_summary": len(cis)}.get(where)
    if n_chunks is not None:
        assert len(kept) == sum(_count_in_chunk(full, c) for c in cis[:n_chunks])
    else:
        assert len(kept) == sum(_count_in_chunk(full, c) for c in cis[:len(cis) - 1])
    rb = read_rosbags(path)
    assert sorted((t, lg, raw) for t, lg, raw, _ in rb) == sorted((t, lg, raw) for t, lg, _, _, raw in kept)
    with open(path, "rb") as f:
        ch = {c.topic: c.metadata for c in make_reader(f).get_summary().channels.values()}
    assert ch["/imu"]["topic_type_hash"] == TS.hash_rihs01("sensor_msgs/msg/Imu")
    assert yaml.safe_load(ch["/imu"]["offered_qos_profiles"])[0]["reliability"] == "reliable"
    assert finish(path)["written"] is None              # complete now: left alone


def _count_in_chunk(path, ci):
    from mcap.data_stream import ReadDataStream
    from mcap.records import Chunk, Message
    from mcap.stream_reader import breakup_chunk

    with open(path, "rb") as f:
        f.seek(ci.chunk_start_offset + 9)
        chunk = Chunk.read(ReadDataStream(f))
    return sum(isinstance(r, Message) for r in breakup_chunk(chunk))


def test_finish_bag_rejects_non_mcap(tmp_path):
    p = tmp_path / "x.mcap"
    p.write_bytes(b"not an mcap file at all")
    with pytest.raises(BagError, match="not an MCAP file"):
        finish(p)


@pytest.mark.parametrize("damage", ["flipped_bytes", "huge_length"])
@pytest.mark.parametrize("compression", ["none", "zstd"])
def test_finish_bag_skips_a_damaged_chunk_and_keeps_the_intact_ones_after_it(tmp_path, msgs, damage,
                                                                             compression):
    """Chunk 2 damaged (bytes flipped inside it, or its record length made huge), the file
    cut at chunk 6: chunks 0, 1 and 3-5 are kept (the scan resynchronises on the next
    intact chunk: opcode, a length that fits, a valid CRC), the skipped bytes are reported,
    and the finished file has exactly their messages."""
    full = write(tmp_path / "full.mcap", msgs, chunk_bytes=8192, compression=compression)
    with open(full, "rb") as f:
        cis = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(cis) >= 7
    data = bytearray(full.read_bytes()[:cis[6].chunk_start_offset])
    c2 = cis[2].chunk_start_offset
    if damage == "flipped_bytes":
        for k in range(10):
            data[c2 + cis[2].chunk_length - 200 + 7 * k] ^= 0xFF
    else:
        data[c2 + 1:c2 + 9] = (2 ** 40).to_bytes(8, "little")
    p = tmp_path / "bad.mcap"
    p.write_bytes(bytes(data))
    s = scan(p)
    kept = [0, 1, 3, 4, 5]
    assert len(s.messages) == sum(_count_in_chunk(full, cis[i]) for i in kept)
    (start, end, why), = s.skipped
    assert start == c2 and end == cis[3].chunk_start_offset
    assert ("damaged record" if damage == "flipped_bytes" else "needs 1099511627776 bytes") in why
    r = finish(p)
    assert r["skipped_bytes"] == end - start and "skipped" in r
    n = np.cumsum([0] + [_count_in_chunk(full, c) for c in cis[:6]])   # chunk i: msgs[n[i]:n[i+1]]
    want = msgs[:n[2]] + msgs[n[3]:n[6]]
    got = [(t, lg, pub, seq, raw) for t, lg, pub, seq, raw, _ in read_mcap(p)]
    assert got == want


def test_finish_bag_on_a_full_disk_leaves_nothing_half_written(tmp_path, msgs, monkeypatch):
    """The rewrite fails (ENOSPC): the temporary file goes, the recording is unchanged, one
    line says so; a temporary file left by an interrupted run is named, with what to do."""
    import errno

    from dmpc_pitch.bag import repair

    full = write(tmp_path / "full.mcap", msgs, chunk_bytes=8192)
    path = tmp_path / "cut.mcap"
    shutil.copy(full, path)
    os.truncate(path, os.path.getsize(full) // 2)
    before = path.read_bytes()

    def full_disk(salvage, dest, name):
        Path(dest).write_bytes(b"")                     # what a full disk leaves: an empty file
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(repair, "rewrite", full_disk)
    with pytest.raises(BagError, match=r"cut\.mcap\.finishing: cannot write it \(No space left on "
                                       r"device\); removed it, .*cut\.mcap is unchanged"):
        finish(path)
    assert not (tmp_path / "cut.mcap.finishing").exists() and path.read_bytes() == before
    (tmp_path / "cut.mcap.finishing").write_bytes(b"")     # a run killed while it wrote
    with pytest.raises(BagError, match=r"exists already \(left by an interrupted finish-bag\?\); "
                                       r".* delete cut\.mcap\.finishing and run again"):
        finish(path)

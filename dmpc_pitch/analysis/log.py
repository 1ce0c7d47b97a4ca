"""Read a recording once into numpy arrays (no ROS; the mcap library, rosbags, numpy).

What is read: an ``.mcap`` file or a rosbag2 directory of MCAP files (here, fast path
below), a rosbag2 directory in sqlite3 storage or a single ``.db3`` file (through rosbags:
``analysis.rosbag_storage``), a PX4 ULog ``.ulg`` (through pyulog: ``analysis.ulog``). All
give the same ``Log``.

Fast path: the summary gives the chunk indexes; each chunk is read and decompressed
once, its message indexes give every message's offset, and the few fields the analysis
needs are gathered for all of a chunk's messages of a channel at once from the raw CDR
with numpy (fixed offsets below, checked against rosbags' deserializer in the tests).
Other message types, and files without indexes, go through rosbags' deserializer.

CDR layouts (after the 4-byte encapsulation header; little endian, 8-byte alignment
counted from the end of that header):

- std_msgs/Float64: float64 data at 0;
- rosgraph_msgs/Clock, builtin_interfaces/Time: int32 sec at 0, uint32 nanosec at 4;
- sensor_msgs/Imu: ``core.imu_cdr`` (the stamp at 0 and 4, the frame_id's length L at 8,
  the float64 from q0 = align8(12 + L)).

Every read is bounded by the message's own length: a message too short for its layout
(cut, or a frame_id length that runs past its end) is skipped and counted per topic
(``Log.undecodable``), never read on into the next record.

Message record (MCAP): opcode u8, length u64, channel u16, sequence u32, log_time u64,
publish_time u64, data: so sequence, publish time and data sit at +11, +23, +31.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from ..core import imu_cdr

MCAP_MAGIC = b"\x89MCAP0\r\n"
FLOAT64 = "std_msgs/msg/Float64"
IMU = "sensor_msgs/msg/Imu"
CLOCK = "rosgraph_msgs/msg/Clock"
TIME = "builtin_interfaces/msg/Time"

#: the Imu fields read, by name: offset from q0 (``core.imu_cdr``)
IMU_FIELDS = {name: 8 * imu_cdr.INDEX[name] for name in (
    "orientation.x", "orientation.y", "orientation.z", "orientation.w",
    "angular_velocity.x", "angular_velocity.y", "angular_velocity.z",
    "linear_acceleration.x", "linear_acceleration.y", "linear_acceleration.z",
    "orientation_covariance.0", "angular_velocity_covariance.0",
)}
#: bytes of an Imu from q0 to its end (the linear-acceleration covariance ends there)
IMU_TAIL_BYTES = imu_cdr.BODY_BYTES
#: bytes from q0 that hold every field read
_IMU_READ_BYTES = max(IMU_FIELDS.values()) + 8
#: this package's recorder writes its facts under this custom_data key
RECORDER_KEY = "dmpc_pitch.recorder"


class LogError(Exception):
    """The recording cannot be read (not MCAP, truncated, damaged, lacks a topic)."""


@dataclass(frozen=True)
class RecorderInfo:
    """What this package's recorder wrote about a recording (``custom_data``).

    ``clock``: 'sim' (simulated time) or 'system'; ``topics``: topic -> the recorder's
    counts (received, dropped, history_sent_until_ns, ...)."""

    clock: str | None
    topics: dict

    @property
    def sim_time(self) -> bool:
        return self.clock == "sim"

    def topic(self, name: str) -> dict:
        return self.topics.get(name) or {}

    def total(self, key: str) -> int:
        return sum(int(v.get(key, 0) or 0) for v in self.topics.values() if isinstance(v, dict))


@dataclass
class Series:
    """One topic's messages as arrays (times in int64 ns)."""

    topic: str
    msgtype: str
    log_time_ns: np.ndarray
    publish_time_ns: np.ndarray
    sequence: np.ndarray
    fields: dict = field(default_factory=dict)     # name -> array (float64 or int64)

    def __len__(self) -> int:
        return int(self.log_time_ns.size)

    @property
    def stamp_ns(self) -> np.ndarray:
        """The time the message carries (Imu header, Clock), else its publish time.

        The recorder's publish time of an unstamped message is when it was sent (system
        time, or the simulated time then; docs/recording.md)."""
        return self.fields.get("stamp_ns", self.publish_time_ns)


@dataclass
class Log:
    """A recording read into arrays: ``series[topic]`` plus what the file holds."""

    path: Path
    series: dict
    available: dict                 # topic -> (msgtype, message count) of the whole file
    custom_data: dict
    start_ns: int
    undecodable: dict = field(default_factory=dict)   # topic -> messages skipped (did not decode)
    storage: str = "mcap"                             # mcap | sqlite3 | ulog

    @property
    def recorder(self) -> RecorderInfo | None:
        """The recorder's facts, if this package's recorder wrote the file."""
        rec = self.custom_data.get(RECORDER_KEY)
        if not isinstance(rec, dict):
            return None
        topics = rec.get("topics")
        return RecorderInfo(rec.get("clock"), topics if isinstance(topics, dict) else {})

    def topics_of_type(self, msgtype: str) -> list[str]:
        """The topics of ``msgtype`` that have messages, in name order."""
        return sorted(t for t, (m, n) in self.available.items() if m == msgtype and n)

    def get(self, topic: str) -> Series:
        if topic not in self.series:
            have = ", ".join(f"{t} ({m}, {n})" for t, (m, n) in sorted(self.available.items()) if n)
            raise LogError(f"{self.path.name}: no topic {topic!r}; "
                           + (f"it has {have}" if have else "it has no messages"))
        return self.series[topic]


# --------------------------------------------------------------------------------------
# Vectorized decoding
# --------------------------------------------------------------------------------------
def _block(buf: np.ndarray, pos: np.ndarray, width: int) -> np.ndarray:
    """The ``width`` bytes at each of the positions ``pos`` of ``buf``: an (n, width) array
    (rows of a sliding-window view of the buffer: one copy, no index array)."""
    if pos.size and (int(pos.max()) + width > buf.size or int(pos.min()) < 0):
        raise LogError("message data ends early (damaged chunk)")
    return sliding_window_view(buf, width)[pos]


def _col(block: np.ndarray, start: int, dtype: str) -> np.ndarray:
    """Column ``start`` of a byte block read as ``dtype`` (one value per row)."""
    dt = np.dtype(dtype)
    return np.ascontiguousarray(block[:, start:start + dt.itemsize]).view(dt).ravel()


def _gather(buf: np.ndarray, pos: np.ndarray, dtype: str) -> np.ndarray:
    """``dtype`` values at byte positions ``pos`` of ``buf`` (all at once)."""
    return _col(_block(buf, pos, np.dtype(dtype).itemsize), 0, dtype)


def _headers(buf: np.ndarray, off: np.ndarray, cid: int):
    """(data length, sequence, publish time) of the message records at ``off``; LogError if
    an offset does not point at a message record of channel ``cid``."""
    h = _block(buf, off, 31)
    if off.size and (np.any(h[:, 0] != 0x05) or np.any(_col(h, 9, "<u2") != cid)):
        raise LogError("damaged message index (an offset is not a message of its channel)")
    return (_col(h, 1, "<u8").astype(np.int64) - 22, _col(h, 11, "<u4"),
            _col(h, 23, "<u8").astype(np.int64))


def decode_fast(msgtype: str, buf: np.ndarray, data: np.ndarray,
                length: np.ndarray) -> tuple[dict, np.ndarray] | None:
    """``(fields, ok)`` of messages whose CDR starts at ``data`` (positions in ``buf``) and is
    ``length`` bytes long; ``ok`` marks the messages that decoded (the fields hold those
    only); a message too short for its layout is not read. None: not a fast type, or not
    little-endian CDR."""
    if msgtype in (FLOAT64, CLOCK, TIME):
        need = 12
    elif msgtype == IMU:
        need = imu_cdr.ENCAPSULATION_BYTES + imu_cdr.HEAD_BYTES
    else:
        return None
    data, length = np.asarray(data, dtype=np.int64), np.asarray(length, dtype=np.int64)
    ok = length >= need
    b = _block(buf, data[ok], need)
    if b.shape[0] and np.any(b[:, 1] != 1):          # not little-endian CDR
        return None
    if msgtype == FLOAT64:
        return {"data": _col(b, 4, "<f8")}, ok
    stamp = _col(b, 4, "<i4").astype(np.int64) * 1_000_000_000 + _col(b, 8, "<u4")
    if msgtype != IMU:
        return {"stamp_ns": stamp}, ok
    q_rel = imu_cdr.ENCAPSULATION_BYTES + imu_cdr.body_offset(_col(b, 12, "<u4").astype(np.int64))
    fits = q_rel + IMU_TAIL_BYTES <= length[ok]          # the whole message within its length
    if not fits.all():
        ok = ok.copy()
        ok[np.flatnonzero(ok)[~fits]] = False
        stamp, q_rel = stamp[fits], q_rel[fits]
    q = _block(buf, data[ok] + q_rel, _IMU_READ_BYTES)
    out = {"stamp_ns": stamp}
    for name, off in IMU_FIELDS.items():
        out[name] = _col(q, off, "<f8")
    return out, ok


def decode_slow(msgtype: str, blobs: list, typestore, wanted: tuple) -> tuple[dict, np.ndarray]:
    """``(fields, ok)``: fields ``wanted`` ('a.b.c' paths) of each message through rosbags'
    deserializer; a message that does not deserialize (or lacks a field) is left out
    (``ok`` False)."""
    out = {w: np.empty(len(blobs)) for w in wanted}
    stamps = np.zeros(len(blobs), dtype=np.int64)
    ok = np.ones(len(blobs), dtype=bool)
    has_stamp = True
    for i, raw in enumerate(blobs):
        try:
            msg = typestore.deserialize_cdr(raw, msgtype)
            for w in wanted:
                v = msg
                for part in w.split("."):
                    v = v[int(part)] if part.isdigit() else getattr(v, part)
                out[w][i] = float(v)
        except Exception:             # any damage: this message is not read (counted by the caller)
            ok[i] = False
            continue
        if has_stamp:
            st = getattr(getattr(msg, "header", None), "stamp", None)
            if st is None:
                has_stamp = False
            else:
                stamps[i] = st.sec * 1_000_000_000 + st.nanosec
    if has_stamp and blobs:
        out["stamp_ns"] = stamps
    return {k: v[ok] for k, v in out.items()}, ok


# --------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------
def _open_summary(path: Path, f):
    from mcap.exceptions import McapError
    from mcap.reader import SeekingReader

    head = f.read(8)
    if head != MCAP_MAGIC:
        raise LogError(f"{path}: not an MCAP file (no MCAP magic at the start)")
    f.seek(0)
    try:
        summary = SeekingReader(f).get_summary()
    except (McapError, struct.error, ValueError, EOFError, KeyError) as exc:
        summary = None
        reason = str(exc) or type(exc).__name__
    else:
        reason = "no summary section"
    if summary is None:
        raise LogError(f"{path}: incomplete MCAP file ({reason}); a recorder that was killed "
                       f"leaves such a file: run 'dmpc-pitch finish-bag {path}'")
    return summary


def _chunks(path: Path, f, summary, wanted: set):
    """``(buf, {channel id: (log_time, offset) rows})`` of each chunk holding a wanted channel."""
    from mcap.data_stream import ReadDataStream
    from mcap.records import Chunk
    from mcap.stream_reader import get_chunk_data_stream

    size = path.stat().st_size
    for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        cids = [c for c in ci.message_index_offsets if c in wanted]
        if not cids:
            continue
        if ci.chunk_start_offset + ci.chunk_length > size:
            raise LogError(f"{path}: truncated (a chunk ends past the end of the file)")
        f.seek(ci.chunk_start_offset + 9)
        try:
            chunk = Chunk.read(ReadDataStream(f))
            stream, n = get_chunk_data_stream(chunk, validate_crc=True)
            raw = stream.read(n)
        except Exception as exc:
            raise LogError(f"{path}: damaged chunk at byte {ci.chunk_start_offset}: {exc} "
                           f"({_finish_hint(path)})") from None
        buf = np.frombuffer(raw, dtype=np.uint8)
        idx = {cid: _message_index(f, ci.message_index_offsets[cid], path) for cid in cids}
        yield buf, idx


def _finish_hint(path) -> str:
    return f"'dmpc-pitch finish-bag {path} -o FIXED.mcap' keeps the intact chunks"


def _checked_headers(buf, off, cid, path):
    try:
        return _headers(buf, off, cid)
    except LogError as exc:
        raise LogError(f"{path}: {exc} ({_finish_hint(path)})") from None


def _open(path: Path):
    try:
        return path.open("rb")
    except OSError as exc:
        raise LogError(f"{path}: cannot open: {exc.strerror}") from None


def _channels(summary) -> dict:
    schemas = summary.schemas
    return {cid: (c.topic, schemas[c.schema_id].name if c.schema_id in schemas else "")
            for cid, c in summary.channels.items()}


ULOG_MAGIC = b"ULog\x01\x12\x35"
SQLITE_MAGIC = b"SQLite format 3\x00"
#: the storages read, and how each is recognised
STORAGES = ("mcap", "sqlite3", "ulog")


def _exists(path: Path) -> None:
    if path.is_symlink() and not path.exists():
        raise LogError(f"{path}: a symbolic link that leads nowhere (a loop, or its target is missing)")
    if not path.exists():
        raise LogError(f"{path}: no such file or directory")


def _metadata(path: Path) -> dict | None:
    """A rosbag2 directory's ``rosbag2_bagfile_information``, or None without metadata.yaml."""
    meta = path / "metadata.yaml"
    if not meta.is_file():
        return None
    import yaml

    try:
        info = (yaml.safe_load(meta.read_text()) or {}).get("rosbag2_bagfile_information") or {}
    except (yaml.YAMLError, UnicodeDecodeError, AttributeError) as exc:
        raise LogError(f"{meta}: not a rosbag2 metadata file ({str(exc).splitlines()[0]})") from None
    if not isinstance(info, dict):
        raise LogError(f"{meta}: not a rosbag2 metadata file (no rosbag2_bagfile_information)")
    return info


def storage_of(path: Path | str) -> str:
    """'mcap', 'sqlite3' or 'ulog': how the recording at ``path`` is stored (from its first
    bytes, or a rosbag2 directory's metadata.yaml); LogError for anything else."""
    path = Path(path)
    _exists(path)
    if path.is_file():
        try:
            with path.open("rb") as f:
                head = f.read(16)
        except OSError as exc:
            raise LogError(f"{path}: cannot open: {exc.strerror}") from None
        if head.startswith(ULOG_MAGIC) or (path.suffix == ".ulg" and not head.startswith(MCAP_MAGIC)):
            return "ulog"
        if head.startswith(SQLITE_MAGIC) or path.suffix == ".db3":
            return "sqlite3"
        return "mcap"
    info = _metadata(path)
    if info is not None:
        storage = info.get("storage_identifier", "mcap")
        if storage not in ("mcap", "sqlite3"):
            raise LogError(f"{path}: a rosbag2 directory with {storage!r} storage; expected mcap or "
                           "sqlite3 (ros2 bag convert)")
        return storage
    if not any(path.glob("*.mcap")) and any(path.glob("*.db3")):
        return "sqlite3"
    return "mcap"


def recording_files(path: Path | str) -> list[Path]:
    """The files of a recording: the file itself, or the files of a rosbag2 directory
    (``metadata.yaml``'s ``relative_file_paths`` in order: what ``ros2 bag record`` writes,
    split into several files or not), or a directory's ``*.mcap`` (else ``*.db3``) in name
    order."""
    path = Path(path)
    _exists(path)
    if path.is_file():
        return [path]
    info = _metadata(path)
    if info is not None:
        files = [path / f for f in info.get("relative_file_paths") or []]
        missing = [f.name for f in files if not f.is_file()]
        if missing:
            raise LogError(f"{path}: metadata.yaml names {', '.join(missing)}, which is not there")
        if files:
            return files
    files = sorted(path.glob("*.mcap")) or sorted(path.glob("*.db3"))
    if not files:
        raise LogError(f"{path}: a directory with no .mcap or .db3 files (expected a rosbag2 "
                       "directory: metadata.yaml and its storage files)")
    return files


def read_log(path: Path | str, topics: dict | None = None) -> Log:
    """Read a recording once (an .mcap file or a rosbag2 directory of split files).
    ``topics``: topic -> tuple of extra field paths (slow types); None reads every topic.
    Also a rosbag2 sqlite3 recording or a PX4 ULog (module doc). Raises LogError with a
    one-line reason."""
    storage = storage_of(path)
    if storage == "ulog":
        from .ulog import read_ulog_log

        return read_ulog_log(path)
    if storage == "sqlite3":
        from .rosbag_storage import read_log_rosbags

        return read_log_rosbags(path, topics)
    files = recording_files(path)
    logs = [_read_file(f, topics) for f in files]
    if len(logs) == 1:
        return logs[0]
    series: dict = {}
    available: dict = {}
    for lg in logs:
        for t, s in lg.series.items():
            series[t] = merge_series(series[t], s) if t in series else s
        for t, (m, n) in lg.available.items():
            available[t] = (m, available.get(t, (m, 0))[1] + n)
    custom = next((lg.custom_data for lg in reversed(logs) if lg.custom_data), {})
    start = min((int(s.log_time_ns[0]) for s in series.values() if len(s)), default=0)
    bad: dict = {}
    for lg in logs:
        for t, n in lg.undecodable.items():
            bad[t] = bad.get(t, 0) + n
    return Log(Path(path), series, available, custom, start, bad)


def _read_file(path: Path, topics: dict | None) -> Log:
    with _open(path) as f:
        summary = _open_summary(path, f)
        chan = _channels(summary)
        counts = summary.statistics.channel_message_counts if summary.statistics else {}
        available = {}
        for cid, (topic, msgtype) in chan.items():
            prev = available.get(topic, (msgtype, 0))
            available[topic] = (msgtype, prev[1] + int(counts.get(cid, 0)))
        wanted = {cid for cid, (t, _) in chan.items() if topics is None or t in topics}
        acc = {cid: dict(log=[], pub=[], seq=[], fields={}, slow=[], slow_rows=[]) for cid in wanted}
        for buf, idx in _chunks(path, f, summary, wanted):
            for cid, ent in idx.items():
                a = acc[cid]
                off = ent[:, 1].astype(np.int64)
                length, seq, pub = _checked_headers(buf, off, cid, path)
                rows = (ent[:, 0].astype(np.int64), pub, seq)
                dec = None if a["slow"] else decode_fast(chan[cid][1], buf, off + 31, length)
                if dec is None:
                    a["slow"].extend(bytes(buf[o + 31:o + 31 + n]) for o, n in zip(off, length, strict=True))
                    a["slow_rows"].append(rows)
                    continue
                dec, ok = dec
                for key, r in zip(("log", "pub", "seq"), rows, strict=True):
                    a[key].append(r[ok])
                a["bad"] = a.get("bad", 0) + int(ok.size - np.count_nonzero(ok))
                for k, v in dec.items():
                    a["fields"].setdefault(k, []).append(v)
        series, undecodable = {}, {}
        typestore = None
        for cid in wanted:
            topic, msgtype = chan[cid]
            a = acc[cid]
            if a["slow"]:
                if typestore is None:
                    typestore = _typestore(summary)
                slow, ok = decode_slow(msgtype, a["slow"], typestore,
                                       tuple((topics or {}).get(topic, ()) or ()) or default_fields(msgtype))
                for key, i in (("log", 0), ("pub", 1), ("seq", 2)):
                    a[key].append(np.concatenate([r[i] for r in a["slow_rows"]])[ok])
                for k, v in slow.items():
                    a["fields"].setdefault(k, []).append(v)
                a["bad"] = a.get("bad", 0) + int(ok.size - np.count_nonzero(ok))
            if a.get("bad"):
                undecodable[topic] = undecodable.get(topic, 0) + a["bad"]
            s = series_from_parts(topic, msgtype, a)
            if topic in series:                   # two channels on one topic: merge
                s = merge_series(series[topic], s)
            series[topic] = s
        custom = _custom_data(f, summary)
    start = min((int(s.log_time_ns[0]) for s in series.values() if len(s)), default=0)
    return Log(path, series, available, custom, start, undecodable)


def default_fields(msgtype: str) -> tuple:
    """The fields the slow path reads of a message type when none are asked for: those the
    fast path gives (Imu, Float64), else none (times only)."""
    if msgtype == IMU:
        return tuple(IMU_FIELDS)
    if msgtype == FLOAT64:
        return ("data",)
    return ()


def series_from_parts(topic: str, msgtype: str, a: dict) -> Series:
    """A Series in log-time order from accumulated parts (``log``, ``pub``, ``seq`` lists of
    arrays, ``fields``: name -> list of arrays)."""
    cat = {k: np.concatenate(v) for k, v in a["fields"].items()}
    s = Series(topic, msgtype,
               np.concatenate(a["log"]) if a["log"] else np.zeros(0, np.int64),
               np.concatenate(a["pub"]) if a["pub"] else np.zeros(0, np.int64),
               np.concatenate(a["seq"]) if a["seq"] else np.zeros(0, np.uint32), cat)
    order = np.argsort(s.log_time_ns, kind="stable")
    if np.any(order != np.arange(order.size)):
        s = _reorder(s, order)
    return s


@dataclass
class RawMessages:
    """Every message of the chosen topics, in log-time order, as raw CDR."""

    channels: dict               # channel id -> mcap Channel (topic, metadata) and its schema name
    log_time_ns: np.ndarray
    publish_time_ns: np.ndarray
    channel_id: np.ndarray
    data: list                   # bytes per message
    start_ns: int
    end_ns: int


def read_raw(path: Path | str, topics: list[str] | None = None) -> RawMessages:
    """Raw messages for replaying (read once, sorted by log time), from an .mcap file or a
    rosbag2 directory (MCAP or sqlite3); LogError on bad input. Channel ids are made unique
    across files."""
    storage = storage_of(path)
    if storage == "ulog":
        raise LogError(f"{path}: a PX4 ULog; to replay it, write it as a rosbag2 recording first: "
                       f"dmpc-pitch import-ulog {path} -o DIR")
    if storage == "sqlite3":
        from .rosbag_storage import read_raw_rosbags

        return read_raw_rosbags(path, topics)
    parts = [_read_raw_file(f, topics, i) for i, f in enumerate(recording_files(path))]
    if len(parts) == 1:
        return parts[0]
    log = np.concatenate([p.log_time_ns for p in parts])
    order = np.argsort(log, kind="stable")
    data = [d for p in parts for d in p.data]
    return RawMessages({k: v for p in parts for k, v in p.channels.items()}, log[order],
                       np.concatenate([p.publish_time_ns for p in parts])[order],
                       np.concatenate([p.channel_id for p in parts])[order],
                       [data[i] for i in order.tolist()],
                       min(p.start_ns for p in parts), max(p.end_ns for p in parts))


#: channel ids of the i-th file of a split recording are offset by i * CHANNEL_STRIDE
CHANNEL_STRIDE = 1 << 16


def _read_raw_file(path: Path, topics: list[str] | None, index: int) -> RawMessages:
    with _open(path) as f:
        summary = _open_summary(path, f)
        chan = _channels(summary)
        have = {t for t, _ in chan.values()}
        missing = sorted(set(topics or ()) - have)
        if missing and index == 0:
            raise LogError(f"{path.name}: no topic {', '.join(missing)}; "
                           + (f"it has {', '.join(sorted(have))}" if have else "it has no messages"))
        wanted = {cid for cid, (t, _) in chan.items() if topics is None or t in topics}
        logs, pubs, cids, data = [], [], [], []
        for buf, idx in _chunks(path, f, summary, wanted):
            raw = memoryview(buf)
            for cid, ent in idx.items():
                off = ent[:, 1].astype(np.int64)
                length, _seq, pub = _checked_headers(buf, off, cid, path)
                logs.append(ent[:, 0].astype(np.int64))
                pubs.append(pub)
                cids.append(np.full(off.size, cid + index * CHANNEL_STRIDE, dtype=np.int64))
                ends = (off + 31 + length).tolist()
                data.extend(raw[o:e] for o, e in zip((off + 31).tolist(), ends, strict=True))
    st = summary.statistics
    log = np.concatenate(logs) if logs else np.zeros(0, np.int64)
    order = np.argsort(log, kind="stable")
    channels = {cid + index * CHANNEL_STRIDE: (summary.channels[cid], chan[cid][1]) for cid in wanted}
    return RawMessages(channels, log[order],
                       (np.concatenate(pubs) if pubs else np.zeros(0, np.int64))[order],
                       (np.concatenate(cids) if cids else np.zeros(0, np.int64))[order],
                       [data[i] for i in order.tolist()],
                       int(st.message_start_time) if st else 0, int(st.message_end_time) if st else 0)


def _message_index(f, offset: int, path: Path) -> np.ndarray:
    """(log_time, offset) rows of the MessageIndex record at ``offset`` (uint64)."""
    f.seek(offset)
    head = f.read(9 + 6)
    if len(head) < 15 or head[0] != 0x07:
        raise LogError(f"{path}: damaged message index at byte {offset} ({_finish_hint(path)})")
    length, nbytes = struct.unpack_from("<Q", head, 1)[0], struct.unpack_from("<I", head, 11)[0]
    if nbytes % 16 or nbytes + 6 > length:
        raise LogError(f"{path}: damaged message index at byte {offset} ({_finish_hint(path)})")
    body = f.read(nbytes)
    if len(body) < nbytes:
        raise LogError(f"{path}: truncated (a message index ends past the end of the file)")
    return np.frombuffer(body, dtype="<u8").reshape(-1, 2)


def _reorder(s: Series, order: np.ndarray) -> Series:
    return Series(s.topic, s.msgtype, s.log_time_ns[order], s.publish_time_ns[order], s.sequence[order],
                  {k: v[order] for k, v in s.fields.items()})


def merge_series(a: Series, b: Series) -> Series:
    keys = a.fields.keys() & b.fields.keys()
    s = Series(a.topic, a.msgtype, np.concatenate([a.log_time_ns, b.log_time_ns]),
               np.concatenate([a.publish_time_ns, b.publish_time_ns]),
               np.concatenate([a.sequence, b.sequence]),
               {k: np.concatenate([a.fields[k], b.fields[k]]) for k in keys})
    return _reorder(s, np.argsort(s.log_time_ns, kind="stable"))


def _typestore(summary):
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    for sc in summary.schemas.values():
        if sc.name not in store.fielddefs and sc.encoding == "ros2msg":
            try:
                store.register(get_types_from_msg(sc.data.decode(), sc.name))
            except Exception as exc:
                raise LogError(f"schema {sc.name!r}: cannot parse its definition: {exc}") from None
    return store


def _custom_data(f, summary) -> dict:
    """The rosbag2 metadata record's custom_data (JSON values decoded where they are JSON)."""
    from mcap.data_stream import ReadDataStream
    from mcap.records import Metadata

    for mi in summary.metadata_indexes:
        if mi.name != "rosbag2":
            continue
        f.seek(mi.offset + 9)
        try:
            md = Metadata.read(ReadDataStream(f))
            import yaml

            info = yaml.safe_load(md.metadata.get("serialized_metadata", "")) or {}
        except Exception:
            return {}
        out = {}
        for k, v in (info.get("custom_data") or {}).items():
            try:
                out[k] = json.loads(v)
            except (TypeError, ValueError):
                out[k] = v
        return out
    return {}


# --------------------------------------------------------------------------------------
# Signals: "topic:field" specs
# --------------------------------------------------------------------------------------
def parse_spec(spec: str) -> tuple[str, str, float]:
    """'/topic:field' -> (topic, field, sign); a leading '-' on the field negates it.

    Fields: 'data' (Float64), an Imu field ('angular_velocity.y', ...), or the Imu
    pseudo-fields 'pitch' (the paper's Theta from the orientation, as the controller reads
    it: ``core.telemetry.theta_from_quaternions``; NaN for a sample without orientation,
    orientation_covariance[0] = -1) and 'rate' (Q).
    """
    topic, _, fld = spec.partition(":")
    fld = fld or "data"
    sign = 1.0
    if fld.startswith("-"):
        sign, fld = -1.0, fld[1:]
    if not topic.startswith("/"):
        raise LogError(f"signal {spec!r}: expected '/topic[:field]'")
    return topic, fld, sign


def signal(log: Log, spec: str, time: str = "stamp") -> tuple[np.ndarray, np.ndarray]:
    """``(t_ns, values)`` of a 'topic:field' spec; ``time``: 'stamp' (carried, else publish
    time), 'publish' or 'log' (receive)."""
    topic, fld, sign = parse_spec(spec)
    s = log.get(topic)
    if fld == "pitch" and "orientation.w" in s.fields:
        # the controller's Theta (core.telemetry, pitch_axis '-y'): minus the ZYX pitch angle
        from ..core.telemetry import theta_from_quaternions

        f = s.fields
        vals = theta_from_quaternions(f["orientation.x"], f["orientation.y"], f["orientation.z"],
                                      f["orientation.w"])
        if "orientation_covariance.0" in f:        # Imu.msg: -1 = no orientation in this sample
            vals = np.where(f["orientation_covariance.0"] == -1.0, np.nan, vals)
    elif fld == "rate" and "angular_velocity.y" in s.fields:
        vals = -s.fields["angular_velocity.y"]
    elif fld in s.fields:
        vals = s.fields[fld]
    else:
        have = ", ".join(k for k in s.fields if k != "stamp_ns") or "none decoded"
        raise LogError(f"{log.path.name}: topic {topic!r} ({s.msgtype}) has no field {fld!r}; "
                       f"fields: {have}")
    t = s.stamp_ns if time == "stamp" else (s.publish_time_ns if time == "publish" else s.log_time_ns)
    return t, sign * np.asarray(vals, dtype=float)

"""ROS-free MCAP writer: rosbags' rosbag2 writer (version 9, MCAP storage) in one file.

What the file holds is what rosbag2 writes (rosbags does most of it): profile ``ros2``,
``ros2msg`` schemas with the nested definitions (``Stores.ROS2_JAZZY`` typestore), ``cdr``
messages, channel metadata ``offered_qos_profiles`` (rosbag2 v9 YAML) and
``topic_type_hash`` (RIHS01), the ``rosbag2`` metadata record, statistics, chunk and
message indexes and the summary offsets.

What this module changes in rosbags' MCAP storage (``McapStorage``):

- one ``.mcap`` file at the given path (exclusive create: never overwrites), no
  directory and no ``metadata.yaml`` (the same YAML is inside the file);
- messages keep two times: ``log_time`` (receive) and ``publish_time``, and a
  ``sequence`` (the publisher's sequence number where known);
- a chunk is closed when it holds ``chunk_bytes`` of records OR its first record is
  ``chunk_period_s`` old (wall clock), compressed (zstd, lz4 or none) with its CRC-32,
  and handed to the OS at once (``flush``; ``fsync=True`` also forces it to the disk).
  So a killed process loses at most the last open chunk: ``chunk_period_s`` of data or
  ``chunk_bytes`` of records, whichever is less (docs/recording.md).
"""

from __future__ import annotations

import json
import os
import struct
import tempfile
import time
import zlib
from collections import defaultdict
from collections.abc import Iterable
from io import BytesIO
from pathlib import Path

from rosbags.interfaces import Connection, Qos
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionMode
from rosbags.rosbag2.storage_mcap import McapWriter, PendingChunk, write_string
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from ..config.schema import COMPRESSIONS, RecorderParams
from .errors import BagError
from .topics import HEADER_FIRST, TIME_FIRST

MCAP_MAGIC = b"\x89MCAP0\r\n"
#: name of the Metadata record the recorder writes first: its clock and topics, so that a
#: file cut short (and repaired by finish-bag) still says how it was recorded
START_RECORD = "dmpc_pitch.recorder.start"
#: defaults (docs/recording.md): rosbag2's MCAP chunk is 768 KiB; a shorter period bounds
#: the loss after a kill by time as well as by size
CHUNK_BYTES = RecorderParams().chunk_bytes
CHUNK_PERIOD_S = RecorderParams().chunk_period_s

_MSG_HEAD = struct.Struct("<BQHIQQ")     # opcode, record length, channel, sequence, log, publish
_TIME = struct.Struct("<iI")             # builtin_interfaces/Time: int32 sec, uint32 nanosec


def _compressor(name: str):
    if name == "zstd":
        try:
            from compression import zstd  # Python >= 3.14
        except ImportError:
            from backports import zstd
        return lambda data: zstd.compress(data, level=3)
    if name == "lz4":
        import lz4.frame

        return lz4.frame.compress
    if name == "none":
        return None
    raise BagError(f"compression = {name!r}: expected one of {', '.join(COMPRESSIONS)}")


def embedded_stamp_ns(msgtype: str, data: bytes | memoryview) -> int | None:
    """The time a message carries (header stamp, or the Clock's time) [ns], or None.

    Reads the CDR bytes directly: 4-byte encapsulation header, then int32 sec and uint32
    nanosec (little endian when the second header byte is 1, as rmw writes it here).
    """
    if msgtype not in HEADER_FIRST and msgtype not in TIME_FIRST:
        return None
    if len(data) < 12:
        return None
    sec, nsec = (_TIME.unpack_from(data, 4) if data[1] == 1
                 else struct.unpack_from(">iI", data, 4))
    return sec * 1_000_000_000 + nsec


# --------------------------------------------------------------------------------------
# Types
# --------------------------------------------------------------------------------------
def _share_dirs() -> list[Path]:
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    import sys

    prefixes.append(sys.prefix)
    return [Path(p) / "share" for p in prefixes]


def typestore_for(msgtypes: Iterable[str], typestore=None):
    """The Jazzy typestore, with any of ``msgtypes`` it lacks read from installed ``.msg`` files.

    Raises BagError naming a type that is neither in the store nor installed.
    """
    store = typestore or get_typestore(Stores.ROS2_JAZZY)
    missing = [t for t in msgtypes if t not in store.fielddefs]
    while missing:
        add = {}
        for t in missing:
            pkg, _, name = t.split("/")
            found = next((d / pkg / "msg" / f"{name}.msg" for d in _share_dirs()
                          if (d / pkg / "msg" / f"{name}.msg").is_file()), None)
            if found is None:
                raise BagError(f"message type {t!r}: not in the ROS 2 Jazzy typestore and no "
                               f"{pkg}/msg/{name}.msg installed")
            add.update(get_types_from_msg(found.read_text(), t))
        store.register(add)
        # nested types that the new definitions use
        missing = sorted({ft for t in add for ft in _field_types(add[t]) if ft not in store.fielddefs})
    return store


def _field_types(fielddef) -> list[str]:
    out = []
    for _name, (kind, spec) in fielddef[1]:
        inner = spec[0] if kind in (3, 4) else spec        # array / sequence of ...
        if isinstance(inner, tuple) and inner and inner[0] == 2:     # NAME node
            out.append(inner[1])
        elif kind == 2:
            out.append(spec)
    return [t for t in out if isinstance(t, str) and "/" in t]


# --------------------------------------------------------------------------------------
# Storage: rosbags' McapWriter with two times, bounded chunks, CRC, flush
# --------------------------------------------------------------------------------------
class McapStorage(McapWriter):
    """rosbags' MCAP storage plugin writing one file at ``path`` (see module doc)."""

    def __init__(self, path: Path, compression: str = "zstd", chunk_bytes: int = CHUNK_BYTES,
                 chunk_period_s: float = CHUNK_PERIOD_S, fsync: bool = False, library: str = ""):
        self._compress = _compressor(compression)
        if not chunk_bytes > 0 or not chunk_period_s > 0:
            raise BagError(f"chunk_bytes = {chunk_bytes!r}, chunk_period_s = {chunk_period_s!r}: "
                           "expected values > 0")
        self.path = Path(path)
        self.bio = self.path.open("xb")                  # exclusive: never overwrite
        self.bio.write(MCAP_MAGIC)
        rec = BytesIO()
        write_string(rec, "ros2")
        write_string(rec, library)
        self.bio.write(b"\x01" + len(rec.getvalue()).to_bytes(8, "little") + rec.getvalue())
        self.schemas, self.channels, self.chunks = [], [], []
        self.chunk = PendingChunk(2**63 - 1, 0, BytesIO(), defaultdict(list))
        self.compression = "" if self._compress is None else compression
        self.compressor = self._compress or (lambda x: x)
        self.message_start_time, self.message_end_time = 2**63 - 1, 0
        self.channel_stats: dict[int, int] = {}
        self.chunk_bytes = int(chunk_bytes)
        self.chunk_period_ns = int(chunk_period_s * 1e9)
        self.fsync = fsync
        self._chunk_opened_ns: int | None = None
        self.bio.flush()

    def add_connection(self, connection: Connection, offered_qos_profiles: str) -> None:
        """Channel with ``offered_qos_profiles`` and ``topic_type_hash`` (as rosbag2 Jazzy)."""
        from rosbags.rosbag2.storage_mcap import Channel, write_channel

        meta = BytesIO()
        for key, value in (("offered_qos_profiles", offered_qos_profiles),
                           ("topic_type_hash", connection.digest)):
            write_string(meta, key)
            write_string(meta, value)
        self.channels.append(Channel(connection.id, connection.msgtype, connection.topic,
                                     connection.ext.serialization_format, meta.getvalue()))
        self.channel_stats[connection.id] = 0
        write_channel(self.chunk.bio, self.channels[-1], self.schemas)

    def write(self, connection: Connection, timestamp: int, data, publish_time: int | None = None,
              sequence: int = 0) -> None:
        chunk = self.chunk
        cid = connection.id
        self.message_start_time = min(self.message_start_time, timestamp)
        self.message_end_time = max(self.message_end_time, timestamp)
        chunk.message_start_time = min(chunk.message_start_time, timestamp)
        chunk.message_end_time = max(chunk.message_end_time, timestamp)
        self.channel_stats[cid] += 1
        bio = chunk.bio
        chunk.msgs[cid].append((timestamp, bio.tell()))
        bio.write(_MSG_HEAD.pack(5, 22 + len(data), cid, sequence & 0xFFFFFFFF, timestamp,
                                 timestamp if publish_time is None else publish_time))
        bio.write(data)
        if self._chunk_opened_ns is None:
            self._chunk_opened_ns = time.monotonic_ns()
        if bio.tell() >= self.chunk_bytes:
            self.close_chunk()

    def poll(self, now_ns: int | None = None) -> bool:
        """Close the open chunk if it is ``chunk_period_s`` old; True if one was written."""
        if self._chunk_opened_ns is None:
            return False
        now_ns = time.monotonic_ns() if now_ns is None else now_ns
        if now_ns - self._chunk_opened_ns >= self.chunk_period_ns:
            self.close_chunk()
            return True
        return False

    def close_chunk(self) -> None:
        """Chunk (CRC-32 of the records, compressed), its message indexes, then flush."""
        chunk = self.chunk
        raw = chunk.bio.getvalue()
        if not raw:
            return
        if chunk.message_start_time > chunk.message_end_time:       # schemas/channels only
            chunk.message_start_time = chunk.message_end_time = 0
        data = self.compressor(raw)
        comp = self.compression.encode()
        body = (struct.pack("<QQQI", chunk.message_start_time, chunk.message_end_time, len(raw),
                            zlib.crc32(raw))
                + len(comp).to_bytes(4, "little") + comp + len(data).to_bytes(8, "little"))
        out = BytesIO()
        chunk_start = self.bio.tell()
        out.write(b"\x06" + (len(body) + len(data)).to_bytes(8, "little"))
        out.write(body)
        out.write(data)
        chunk_end = chunk_start + out.tell()
        offsets = []
        for cid, msgs in chunk.msgs.items():
            offsets.append((cid, chunk_start + out.tell()))
            entries = b"".join(struct.pack("<QQ", ts, off) for ts, off in msgs)
            rec = struct.pack("<HI", cid, len(entries)) + entries
            out.write(b"\x07" + len(rec).to_bytes(8, "little") + rec)
        index_len = chunk_start + out.tell() - chunk_end
        self.bio.write(out.getbuffer())
        self.bio.flush()                                # to the OS: survives a killed process
        if self.fsync:
            os.fsync(self.bio.fileno())
        rec = BytesIO()
        rec.write(struct.pack("<QQQQ", chunk.message_start_time, chunk.message_end_time,
                              chunk_start, chunk_end - chunk_start))
        rec.write(struct.pack("<I", len(offsets) * 10))
        for cid, off in offsets:
            rec.write(struct.pack("<HQ", cid, off))
        rec.write(struct.pack("<Q", index_len))
        write_string(rec, self.compression)
        rec.write(struct.pack("<QQ", len(data), len(raw)))
        self.chunks.append(rec)
        self.chunk = PendingChunk(2**63 - 1, 0, BytesIO(), defaultdict(list))
        self._chunk_opened_ns = None

    def write_metadata(self, name: str, values: dict[str, str]) -> None:
        """A Metadata record in the data section, now (outside any chunk), flushed."""
        rec = BytesIO()
        write_string(rec, name)
        body = BytesIO()
        for k, v in values.items():
            write_string(body, k)
            write_string(body, v)
        rec.write(len(body.getvalue()).to_bytes(4, "little") + body.getvalue())
        self.bio.write(b"\x0c" + len(rec.getvalue()).to_bytes(8, "little") + rec.getvalue())
        self.bio.flush()

    def close(self, version: int, metadata: str) -> None:
        super().close(version, metadata)

    def abort(self) -> None:
        """Close the file as it is: complete chunks stay readable (``dmpc-pitch finish-bag``)."""
        try:
            self.bio.close()
        except OSError:
            pass


# --------------------------------------------------------------------------------------
# Writer
# --------------------------------------------------------------------------------------
class BagWriter(Writer):
    """rosbags' rosbag2 ``Writer`` (version 9, MCAP) writing the single file ``path``.

    ``add_topic`` registers a topic (schema from the typestore); ``write`` takes raw CDR
    with its receive time (``log_time_ns``) and publish time; ``poll`` closes a chunk
    that has become ``chunk_period_s`` old. Use as a context manager, or ``open``/``close``.
    """

    def __init__(self, path: Path | str, *, compression: str = "zstd",
                 chunk_bytes: int = CHUNK_BYTES, chunk_period_s: float = CHUNK_PERIOD_S,
                 fsync: bool = False, typestore=None, library: str = "dmpc_pitch"):
        path = Path(path)
        try:
            super().__init__(path, version=9, storage_plugin=StoragePlugin.MCAP)
        except Exception as exc:
            raise BagError(f"{path}: {exc}") from None
        _compressor(compression)
        self.compression = compression
        self.chunk_bytes, self.chunk_period_s, self.fsync = chunk_bytes, chunk_period_s, fsync
        self.typestore = typestore or get_typestore(Stores.ROS2_JAZZY)
        self.library = library
        self.by_topic: dict[str, Connection] = {}

    def open(self) -> None:
        from importlib.metadata import version

        lib = f"{self.library} (rosbags {version('rosbags')})"
        try:
            self.storage = McapStorage(self.path, self.compression, self.chunk_bytes,
                                       self.chunk_period_s, self.fsync, lib)
        except FileExistsError:
            raise BagError(f"{self.path}: exists already, not overwriting") from None
        except OSError as exc:
            raise BagError(f"{self.path}: cannot create the recording: {exc.strerror}") from None
        if self.compression != "none":
            self.compression_mode = CompressionMode.STORAGE
            self.compression_format = self.compression

    def add_topic(self, topic: str, msgtype: str, qos: Iterable[Qos] = ()) -> Connection:
        """Register ``topic`` of ``msgtype`` with its publishers' offered QoS profiles."""
        if topic in self.by_topic:
            return self.by_topic[topic]
        self.typestore = typestore_for([msgtype], self.typestore)
        conn = self.add_connection(topic, msgtype, typestore=self.typestore,
                                   offered_qos_profiles=list(qos))
        self.by_topic[topic] = conn
        return conn

    def write(self, connection: Connection, timestamp: int, data, publish_time: int | None = None,
              sequence: int = 0) -> None:
        """Raw CDR ``data`` received at ``timestamp`` [ns], published at ``publish_time`` [ns]."""
        self.storage.write(connection, timestamp, data, publish_time, sequence)
        self.counts[connection.id] += 1
        self.min_timestamp = min(self.min_timestamp, timestamp)
        self.max_timestamp = max(self.max_timestamp, timestamp)

    def poll(self, now_ns: int | None = None) -> bool:
        return self.storage.poll(now_ns) if self.storage else False

    def write_start_record(self, values: dict) -> None:
        """The recorder's start facts (JSON) as the ``START_RECORD`` metadata record."""
        self.storage.write_metadata(START_RECORD, {"json": json.dumps(values)})

    def close(self) -> None:
        """Last chunk, ``rosbag2`` metadata record, summary, footer."""
        with tempfile.TemporaryDirectory() as tmp:       # rosbags also writes a metadata.yaml
            self.metapath = Path(tmp) / "metadata.yaml"
            super().close()

    def message_count(self) -> int:
        return sum(self.counts.values())


def unique_path(directory: Path | str, prefix: str = "run", now: float | None = None) -> Path:
    """``<dir>/<prefix>_<YYYYmmdd-HHMMSS>.mcap``, or ``..._<n>.mcap`` if that exists."""
    directory = Path(directory)
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(time.time() if now is None else now))
    path = directory / f"{prefix}_{stamp}.mcap"
    n = 1
    while path.exists():
        path = directory / f"{prefix}_{stamp}_{n}.mcap"
        n += 1
    return path


def create_unique(directory: Path | str, prefix: str = "run", **kwargs) -> BagWriter:
    """An opened BagWriter on a new file in ``directory`` (made if missing); never overwrites."""
    directory = Path(directory)
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BagError(f"output_dir {str(directory)!r}: cannot create it: {exc.strerror}") from None
    if not os.access(directory, os.W_OK | os.X_OK):
        raise BagError(f"output_dir {str(directory)!r}: not writable")
    for _ in range(1000):
        writer = BagWriter(unique_path(directory, prefix), **kwargs)
        try:
            writer.open()
            return writer
        except BagError as exc:
            if "exists already" not in str(exc):
                raise
    raise BagError(f"output_dir {str(directory)!r}: no free file name for {prefix!r}")

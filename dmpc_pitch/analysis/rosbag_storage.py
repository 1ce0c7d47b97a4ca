"""rosbag2 recordings in sqlite3 storage (a directory, or a single ``.db3``) through rosbags.

sqlite3 was rosbag2's default storage before Iron; rosbags reads it (and split bags: a
directory's files in metadata.yaml order) through the same ``AnyReader`` as MCAP. The
messages are the same CDR, so they are decoded by the same bounded decoders as an MCAP
chunk (``analysis.log.decode_fast``, else rosbags' deserializer): one coding of each
message layout. sqlite3 storage keeps one time per message (the receive time); the
publish time is taken equal to it and there are no sequence numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .log import (
    Log,
    LogError,
    RawMessages,
    decode_fast,
    decode_slow,
    default_fields,
    merge_series,
    series_from_parts,
)


@dataclass(frozen=True)
class StoredChannel:
    """A topic of a sqlite3 recording as the replay reads a channel: topic and metadata."""

    topic: str
    metadata: dict = field(default_factory=dict)


def _open(path: Path):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    try:
        reader = AnyReader([Path(path)], default_typestore=get_typestore(Stores.ROS2_JAZZY))
        reader.open()
    except Exception as exc:            # rosbags' ReaderError, sqlite3.DatabaseError, ...
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise LogError(f"{path}: cannot read it as a rosbag2 sqlite3 recording: {text}") from None
    return reader


def _messages(path: Path, topics) -> tuple[object, dict, list]:
    """(typestore, {connection id: (topic, msgtype, connection)}, [(cid, log_time, bytes), ...])."""
    reader = _open(path)
    try:
        conns = {c.id: (c.topic, c.msgtype, c) for c in reader.connections}
        typestore = reader.typestore
        chosen = [c for c in reader.connections if topics is None or c.topic in topics]
        rows = [(c.id, int(t), bytes(raw)) for c, t, raw in reader.messages(connections=chosen)] \
            if chosen else []
    except Exception as exc:
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise LogError(f"{path}: damaged sqlite3 recording: {text}") from None
    finally:
        reader.close()
    return typestore, conns, rows


def read_log_rosbags(path: Path | str, topics: dict | None = None) -> Log:
    """A sqlite3 recording read into a ``Log`` (see ``analysis.log.read_log``)."""
    path = Path(path)
    typestore, conns, rows = _messages(path, topics)
    available: dict = {}
    for _topic, _msgtype, c in conns.values():
        prev = available.get(c.topic, (c.msgtype, 0))
        available[c.topic] = (c.msgtype, prev[1] + int(c.msgcount or 0))
    by_cid: dict = {}
    for cid, t, raw in rows:
        by_cid.setdefault(cid, []).append((t, raw))
    series, undecodable = {}, {}
    for cid, items in by_cid.items():
        topic, msgtype, _c = conns[cid]
        log_t = np.fromiter((t for t, _ in items), dtype=np.int64, count=len(items))
        blobs = [raw for _, raw in items]
        lengths = np.fromiter((len(b) for b in blobs), dtype=np.int64, count=len(blobs))
        starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
        buf = np.frombuffer(b"".join(blobs) + b"\0" * 8, dtype=np.uint8)
        dec = decode_fast(msgtype, buf, starts, lengths)
        if dec is None:
            dec = decode_slow(msgtype, blobs, typestore,
                              tuple((topics or {}).get(topic, ()) or ()) or default_fields(msgtype))
        fields, ok = dec
        bad = int(ok.size - np.count_nonzero(ok))
        if bad:
            undecodable[topic] = undecodable.get(topic, 0) + bad
        parts = dict(log=[log_t[ok]], pub=[log_t[ok]], seq=[np.zeros(int(np.count_nonzero(ok)), np.uint32)],
                     fields={k: [v] for k, v in fields.items()})
        s = series_from_parts(topic, msgtype, parts)
        if topic in series:
            s = merge_series(series[topic], s)
        series[topic] = s
    for cid, (topic, msgtype, _c) in conns.items():      # wanted topics without messages
        if (topics is None or topic in topics) and topic not in series and cid not in by_cid:
            z = np.zeros(0, np.int64)
            series[topic] = series_from_parts(topic, msgtype, dict(log=[z], pub=[z],
                                                                   seq=[np.zeros(0, np.uint32)], fields={}))
    start = min((int(s.log_time_ns[0]) for s in series.values() if len(s)), default=0)
    return Log(path, series, available, {}, start, undecodable, storage="sqlite3")


def read_raw_rosbags(path: Path | str, topics: list[str] | None = None) -> RawMessages:
    """Raw messages of a sqlite3 recording for replaying (``analysis.log.read_raw``)."""
    from rosbags.rosbag2.metadata import dump_qos_v9

    path = Path(path)
    _typestore, conns, rows = _messages(path, set(topics) if topics else None)
    have = {t for t, _m, _c in conns.values()}
    missing = sorted(set(topics or ()) - have)
    if missing:
        raise LogError(f"{path.name}: no topic {', '.join(missing)}; "
                       + (f"it has {', '.join(sorted(have))}" if have else "it has no messages"))
    channels = {}
    for cid, (topic, msgtype, c) in conns.items():
        if topics is not None and topic not in topics:
            continue
        qos = getattr(c.ext, "offered_qos_profiles", None) or []
        try:
            text = dump_qos_v9(qos) if qos else ""
        except Exception:
            text = ""
        channels[cid] = (StoredChannel(topic, {"offered_qos_profiles": text}), msgtype)
    log = np.fromiter((t for _c, t, _r in rows), dtype=np.int64, count=len(rows))
    order = np.argsort(log, kind="stable")
    cids = np.fromiter((c for c, _t, _r in rows), dtype=np.int64, count=len(rows))
    data = [rows[i][2] for i in order.tolist()]
    start = int(log.min()) if log.size else 0
    end = int(log.max()) if log.size else 0
    return RawMessages(channels, log[order], np.zeros(log.size, np.int64), cids[order], data, start, end)

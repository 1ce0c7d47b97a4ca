"""``dmpc-pitch finish-bag FILE``: make a truncated MCAP recording complete again.

A recorder that was killed (SIGKILL, power loss) leaves a file without summary and
footer: the header, then complete chunks (each with its message indexes), and possibly
a torn last record. This tool scans the data section leniently (record by record; the
mcap library parses each record and checks each chunk's CRC), keeps every complete,
intact chunk, skips a damaged record to the next intact chunk (a damaged chunk in the
middle costs that chunk only), stops at the end of the data, and rewrites what it kept
through ``bag.writer`` into a complete file: schemas, channels (their QoS and type hash),
every message with its log time, publish time and sequence, indexes, statistics and the
``rosbag2`` metadata record. A complete file is left alone.
"""

from __future__ import annotations

import argparse
import json
import os
import struct
import sys
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path

from ..analysis.log import RECORDER_KEY
from .errors import BagError
from .writer import MCAP_MAGIC, START_RECORD, BagWriter

OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_METADATA, OP_DATA_END = 0x0C, 0x0F


@dataclass
class Salvage:
    """What a lenient scan of a (possibly truncated) MCAP file found."""

    schemas: dict = field(default_factory=dict)        # id -> mcap Schema
    channels: dict = field(default_factory=dict)       # id -> mcap Channel
    messages: list = field(default_factory=list)       # mcap Message, file order
    metadata: dict = field(default_factory=dict)       # name -> {key: value} of Metadata records
    complete: bool = False                             # footer reached
    good_bytes: int = 0                                # end of the last intact record
    file_bytes: int = 0
    stopped_because: str = ""
    skipped: list = field(default_factory=list)        # (from byte, to byte, why) passed over


def _records_in(body_parser, data: bytes):
    from mcap.data_stream import ReadDataStream

    return body_parser(ReadDataStream(BytesIO(data)))


def scan(path: Path | str) -> Salvage:
    """Every intact record (BagError if not MCAP). A damaged record, or one whose length
    runs past the end of the file, is skipped to the next chunk that is intact (its opcode,
    a length that fits and a valid CRC); the scan stops where no such chunk follows."""
    import mmap

    path = Path(path)
    try:
        f = path.open("rb")
    except OSError as exc:
        raise BagError(f"{path}: cannot open: {exc.strerror}") from None
    out = Salvage()
    with f:
        size = out.file_bytes = os.fstat(f.fileno()).st_size
        if f.read(8) != MCAP_MAGIC:
            raise BagError(f"{path}: not an MCAP file (no MCAP magic at the start)")
        data = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        try:
            _scan_records(data, size, out)
        finally:
            data.close()
    return out


def _scan_records(data, size: int, out: Salvage) -> None:
    pos = 8
    while True:
        head = data[pos:pos + 9]
        if len(head) < 9:
            out.stopped_because = "end of file inside a record header" if head else "end of file"
            return
        op, length = struct.unpack("<BQ", head)
        problem = None
        if pos + 9 + length > size:
            problem = (f"record at byte {pos} (opcode 0x{op:02x}) needs {length} bytes, "
                       f"file ends after {size - pos - 9}")
        else:
            try:
                records = _records_of(op, data[pos + 9:pos + 9 + length], length)
                _check_channels(out, records)
            except Exception as exc:           # damaged record
                problem = f"damaged record at byte {pos} (opcode 0x{op:02x}): {exc}"
        if problem is not None:
            nxt = _next_intact_chunk(data, pos + 1, size, out)
            if nxt is None:
                out.stopped_because = problem
                return
            out.skipped.append((pos, nxt[0], problem))
            pos, op, length, records = nxt
        for rec in records:
            _keep(out, rec)
        pos += 9 + length
        out.good_bytes = pos
        if op == OP_FOOTER:
            out.complete = data[pos:pos + 8] == MCAP_MAGIC
            out.stopped_because = "footer" if out.complete else "footer without end magic"
            return


def _records_of(op: int, body: bytes, length: int) -> list:
    """The records of one record's body: a chunk's (CRC checked), or the record itself."""
    from mcap.records import Channel, Chunk, Message, Metadata, Schema
    from mcap.stream_reader import breakup_chunk

    if op == OP_CHUNK:
        return list(breakup_chunk(_records_in(Chunk.read, body), validate_crc=True))
    reader = {OP_SCHEMA: Schema.read, OP_CHANNEL: Channel.read, OP_METADATA: Metadata.read,
              OP_MESSAGE: lambda s, n=length: Message.read(s, n)}.get(op)
    return [] if reader is None else [_records_in(reader, body)]


def _check_channels(out: Salvage, records: list) -> None:
    """Every message's channel is known (from before, or defined in the same records)."""
    from mcap.records import Channel, Message

    known = set(out.channels) | {r.id for r in records if isinstance(r, Channel)}
    for r in records:
        if isinstance(r, Message) and r.channel_id not in known:
            raise ValueError(f"message on unknown channel {r.channel_id}")


def _next_intact_chunk(data, start: int, size: int, out: Salvage):
    """(pos, op, length, records) of the first intact chunk at or after ``start``, else None."""
    p = start
    while True:
        p = data.find(b"\x06", p)
        if p < 0 or p + 9 > size:
            return None
        length = int.from_bytes(data[p + 1:p + 9], "little")
        if 40 <= length <= size - p - 9:       # a chunk record is at least 40 bytes long
            try:
                records = _records_of(OP_CHUNK, data[p + 9:p + 9 + length], length)
                _check_channels(out, records)
                return p, OP_CHUNK, length, records
            except Exception:                  # noqa: BLE001, S112 - not a chunk: look further
                pass
        p += 1


def _keep(out: Salvage, rec) -> None:
    from mcap.records import Channel, Message, Metadata, Schema

    if isinstance(rec, Metadata):
        out.metadata[rec.name] = dict(rec.metadata)
    elif isinstance(rec, Schema):
        out.schemas[rec.id] = rec
    elif isinstance(rec, Channel):
        out.channels[rec.id] = rec
    elif isinstance(rec, Message):
        if rec.channel_id not in out.channels:
            raise ValueError(f"message on unknown channel {rec.channel_id}")
        out.messages.append(rec)


def rewrite(salvage: Salvage, dest: Path, source_name: str = "") -> int:
    """Write the salvaged records as a complete recording at ``dest``; returns the message count."""
    from rosbags.rosbag2.metadata import parse_qos

    writer = BagWriter(dest, library="dmpc_pitch finish-bag")
    writer.open()
    conns = {}
    try:
        for cid, ch in salvage.channels.items():
            schema = salvage.schemas.get(ch.schema_id)
            if schema is None:
                raise BagError(f"channel {ch.topic!r}: its schema {ch.schema_id} is missing")
            msgdef = schema.data.decode()
            rihs01 = ch.metadata.get("topic_type_hash", "")
            if not rihs01 and schema.name in writer.typestore.fielddefs:
                rihs01 = writer.typestore.hash_rihs01(schema.name)
            conns[cid] = writer.add_connection(
                ch.topic, schema.name, msgdef=msgdef, rihs01=rihs01 or "RIHS01_" + "0" * 64,
                serialization_format=ch.message_encoding,
                offered_qos_profiles=parse_qos(ch.metadata.get("offered_qos_profiles", "")))
        for m in salvage.messages:
            writer.write(conns[m.channel_id], m.log_time, m.data, m.publish_time, m.sequence)
        start = salvage.metadata.get(START_RECORD)
        if start is not None:                  # what the recorder said at the start: clock, topics
            writer.set_custom_data(RECORDER_KEY, json.dumps({**json.loads(start["json"]),
                                                                      "repaired": True}))
        writer.set_custom_data("dmpc_pitch.finish_bag", json.dumps(dict(
            source=source_name, recovered_messages=len(salvage.messages),
            dropped_tail_bytes=salvage.file_bytes - salvage.good_bytes,
            stopped_because=salvage.stopped_because,
            skipped=[dict(from_byte=a, to_byte=b, why=w) for a, b, w in salvage.skipped])))
        writer.close()
    except BaseException:
        writer.abort()
        dest.unlink(missing_ok=True)
        raise
    return len(salvage.messages)


def has_footer(path: Path) -> bool:
    """The file ends with a footer record and the MCAP magic (it was closed)."""
    try:
        with path.open("rb") as f:
            if f.read(8) != MCAP_MAGIC:
                return False
            f.seek(0, os.SEEK_END)
            if f.tell() < 8 + 9 + 20 + 8:
                return False
            f.seek(-(9 + 20 + 8), os.SEEK_END)
            tail = f.read()
    except OSError:
        return False
    return tail[:9] == b"\x02" + (20).to_bytes(8, "little") and tail[-8:] == MCAP_MAGIC


def finish(path: Path | str, output: Path | str | None = None, force: bool = False) -> dict:
    """Make ``path`` complete (in place, or into ``output``); returns what was done."""
    path = Path(path)
    if output is None and not force and has_footer(path):
        return dict(path=str(path), complete=True, messages=None, dropped_tail_bytes=0,
                    stopped_because="footer", written=None)
    salvage = scan(path)
    result = dict(path=str(path), complete=salvage.complete, messages=len(salvage.messages),
                  dropped_tail_bytes=salvage.file_bytes - salvage.good_bytes,
                  stopped_because=salvage.stopped_because, written=None,
                  skipped=[dict(from_byte=a, to_byte=b, why=w) for a, b, w in salvage.skipped],
                  skipped_bytes=sum(b - a for a, b, _ in salvage.skipped))
    if salvage.complete and not force and output is None:
        return result
    dest = Path(output) if output is not None else path.with_name(path.name + ".finishing")
    if dest.exists():
        if output is None:
            raise BagError(f"{dest}: exists already (left by an interrupted finish-bag?); {path} is "
                           f"unchanged: delete {dest.name} and run again")
        raise BagError(f"{dest}: exists already, not overwriting")
    try:
        rewrite(salvage, dest, path.name)
    except (OSError, BagError) as exc:            # e.g. the disk is full: nothing half-written stays
        dest.unlink(missing_ok=True)
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise BagError(f"{dest}: cannot write it ({why}); removed it, {path} is unchanged") from None
    if output is None:
        os.replace(dest, path)
        dest = path
    result["written"] = str(dest)
    return result


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", help="MCAP recording (e.g. left by a killed recorder)")
    parser.add_argument("-o", "--output", help="write the complete file here (default: in place)")
    parser.add_argument("--force", action="store_true", help="rewrite even a complete file")


def run(args: argparse.Namespace) -> int:
    try:
        r = finish(args.file, args.output, args.force)
    except BagError as exc:
        print(f"finish-bag: {exc}", file=sys.stderr)
        return 1
    if r["written"] is None:
        print(f"{r['path']}: complete already (it has its summary and footer); nothing to do")
        return 0
    print(f"{r['written']}: complete, {r['messages']} messages kept; {r['dropped_tail_bytes']} bytes "
          f"after the last intact record dropped ({r['stopped_because']})")
    for sk in r["skipped"]:
        print(f"  skipped bytes {sk['from_byte']}-{sk['to_byte']} ({sk['to_byte'] - sk['from_byte']} "
              f"bytes) to the next intact chunk: {sk['why']}")
    return 0

"""A minimal Foxglove WebSocket client (subprotocol ``foxglove.sdk.v1``): the live benchmark and
the tests use it to check what a Foxglove app would receive from the ``live`` node.

``FoxgloveClient`` runs on a plain socket with websockets' sans-I/O protocol, so the caller
decides when (and whether) it reads: ``StalledClient`` is one that subscribes and then never
reads again. Messages are decoded from the schema the server sent (mcap_ros2's ``ros2msg``
decoder), as a Foxglove app does.

Protocol (binary frames): 0x01 message data = op u8, subscription id u32, log time u64 [ns],
payload; 0x02 time = op u8, timestamp u64 [ns]. Text frames are JSON with an ``op``.
"""

from __future__ import annotations

import json
import socket
import struct
import time
from collections import defaultdict
from dataclasses import dataclass, field

SUBPROTOCOL = "foxglove.sdk.v1"


@dataclass
class Received:
    """What a client has received, per topic (sorted by arrival)."""

    channels: dict = field(default_factory=dict)            # channel id -> advertised channel (dict)
    messages: dict = field(default_factory=lambda: defaultdict(list))   # topic -> [(log_time_ns, payload)]
    texts: list = field(default_factory=list)                # JSON messages other than advertise
    times_ns: list = field(default_factory=list)             # server time broadcasts
    bytes: int = 0


class FoxgloveClient:
    """Connects, reads the advertisements, subscribes; ``poll`` reads what has arrived."""

    def __init__(self, port: int, host: str = "127.0.0.1", rcvbuf: int | None = None,
                 timeout_s: float = 30.0):
        from websockets.client import ClientProtocol
        from websockets.typing import Subprotocol
        from websockets.uri import parse_uri

        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        if rcvbuf is not None:                    # before connect: the window is negotiated then
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        self.sock.settimeout(timeout_s)
        self.sock.connect((host, port))
        self.proto = ClientProtocol(parse_uri(f"ws://{host}:{port}/"),
                                    subprotocols=[Subprotocol(SUBPROTOCOL)], max_size=None)
        self.proto.send_request(self.proto.connect())
        self._flush()
        self.rx = Received()
        self.subs: dict[int, int] = {}            # subscription id -> channel id
        self.server_info = self.wait_text("serverInfo", timeout_s)

    # -- I/O ---------------------------------------------------------------------------------
    def _flush(self) -> None:
        data = b"".join(self.proto.data_to_send())
        if data:
            self.sock.sendall(data)

    def send(self, obj: dict) -> None:
        self.proto.send_text(json.dumps(obj).encode())
        self._flush()

    def poll(self, timeout_s: float = 0.2) -> int:
        """Read and handle whatever arrives within ``timeout_s``; the number of frames."""
        self.sock.settimeout(timeout_s)
        try:
            data = self.sock.recv(1 << 20)
        except TimeoutError:
            return 0
        if not data:
            raise ConnectionError("the server closed the connection")
        self.rx.bytes += len(data)
        self.proto.receive_data(data)
        n = 0
        for ev in self.proto.events_received():
            n += 1
            self._handle(ev)
        self._flush()
        return n

    def _handle(self, frame) -> None:
        from websockets.frames import Opcode

        if not hasattr(frame, "opcode"):          # the handshake's response
            if getattr(frame, "status_code", 101) != 101:
                raise ConnectionError(f"handshake refused: HTTP {frame.status_code}")
            return
        if frame.opcode == Opcode.TEXT:
            msg = json.loads(frame.data)
            if msg.get("op") == "advertise":
                for c in msg["channels"]:
                    self.rx.channels[c["id"]] = c
            else:
                self.rx.texts.append(msg)
        elif frame.opcode == Opcode.BINARY:
            b = frame.data
            if b[0] == 1:
                sid, t = struct.unpack_from("<IQ", b, 1)
                ch = self.rx.channels.get(self.subs.get(sid, -1))
                if ch is not None:
                    self.rx.messages[ch["topic"]].append((t, bytes(b[13:])))
            elif b[0] == 2:
                self.rx.times_ns.append(struct.unpack_from("<Q", b, 1)[0])

    def wait(self, pred, timeout_s: float, what: str):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if pred():
                return
            self.poll(0.1)
        raise TimeoutError(f"no {what} within {timeout_s:g} s")

    def wait_text(self, op: str, timeout_s: float = 10.0, **match) -> dict:
        def found():
            return next((m for m in self.rx.texts if m.get("op") == op
                         and all(m.get(k) == v for k, v in match.items())), None)
        self.wait(lambda: found() is not None, timeout_s, f"{op!r} message")
        msg = found()
        self.rx.texts.remove(msg)
        return msg

    # -- protocol ----------------------------------------------------------------------------
    def channel(self, topic: str) -> dict | None:
        return next((c for c in self.rx.channels.values() if c["topic"] == topic), None)

    def subscribe(self, topics: list[str], timeout_s: float = 10.0) -> None:
        """Subscribe these topics (waiting for their advertisements first)."""
        self.wait(lambda: all(self.channel(t) for t in topics), timeout_s, f"advertisement of {topics}")
        subs = []
        for t in topics:
            sid = len(self.subs) + 1
            self.subs[sid] = self.channel(t)["id"]
            subs.append(dict(id=sid, channelId=self.subs[sid]))
        self.send(dict(op="subscribe", subscriptions=subs))

    def get_parameters(self, names: list[str], timeout_s: float = 10.0) -> list[dict]:
        rid = f"get{time.monotonic_ns()}"
        self.send(dict(op="getParameters", parameterNames=names, id=rid))
        return self.wait_text("parameterValues", timeout_s, id=rid)["parameters"]

    def set_parameters(self, params: list[dict], timeout_s: float = 10.0) -> list[dict]:
        rid = f"set{time.monotonic_ns()}"
        self.send(dict(op="setParameters", parameters=params, id=rid))
        return self.wait_text("parameterValues", timeout_s, id=rid)["parameters"]

    def decoder(self, topic: str):
        """A function payload -> message object, from the channel's advertised schema."""
        from mcap.records import Schema
        from mcap_ros2.decoder import DecoderFactory

        c = self.channel(topic)
        schema = Schema(id=c["id"], name=c["schemaName"], encoding=c["schemaEncoding"],
                        data=c["schema"].encode())
        return DecoderFactory().decoder_for(c["encoding"], schema)

    def pending_bytes(self) -> int:
        """Bytes waiting in this socket's receive queue (not read yet)."""
        import fcntl
        import termios

        return struct.unpack("i", fcntl.ioctl(self.sock, termios.FIONREAD, b"\0\0\0\0"))[0]

    def close(self) -> None:
        from websockets.exceptions import InvalidState

        try:
            self.proto.send_close()
            self._flush()
        except (OSError, InvalidState):
            pass
        self.sock.close()


class StalledClient(FoxgloveClient):
    """Connects with a tiny receive buffer, subscribes, then never reads (until ``close``)."""

    def __init__(self, port: int, topics: list[str], host: str = "127.0.0.1"):
        super().__init__(port, host, rcvbuf=4096)
        self.subscribe(topics)

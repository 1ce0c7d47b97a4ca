"""``recorder`` node: the loop's topics as raw CDR into one MCAP file (``bag.writer``).

    recorder --ros-args [-p output_dir:=recordings] [-p use_sim_time:=true] [-p topics:="['/imu']"]

Parameters: ``config.schema.RecorderParams`` (docs/parameters.md); the default output
directory is ``recordings/`` in the working directory.

Times (docs/recording.md): in real-time mode ``log_time`` is the middleware's receive
time and ``publish_time`` the publisher's send time (DDS source timestamp), both on the
system clock, as rosbag2 does. With ``use_sim_time`` both are simulated times
(``bag.simclock``): ``log_time`` the value of the last /clock message that arrived before
the message did, ``publish_time`` the time the message carries (Imu header stamp, the
Clock's own time) or else the value of the last /clock message sent before it was sent.
``sequence`` is the publisher's sequence number; gaps in it are counted as dropped.

SIGINT / SIGTERM: drain what has arrived, close the file (summary, footer), exit 0.
A write error (disk full, ...) closes what is on disk and exits 1; a bad output path or
parameter exits 2; each with one line on stderr.
"""

from __future__ import annotations

import json
import sys
import time
from collections import deque

from ..analysis.log import RECORDER_KEY
from ..config.schema import RecorderParams
from ..config.topics import LOOP_TOPICS, TOPICS
from ..nodes.base import DescribedNode, run
from ..nodes.msgs import message_class
from ..nodes.spin import NATIVE_ERRORS, SubscriptionPoller
from .errors import BagError
from .qos import adapted, to_rosbags
from .sequence import SequenceTracker
from .simclock import SimClockMap
from .writer import create_unique, embedded_stamp_ns

CLOCK_TYPE = TOPICS["clock"].msgtype
SWITCH_S = 2.0           # old and new subscription side by side when the QoS is changed
WAIT_S = 0.1             # longest sleep without data (chunk age, sim-time placing, graph)


class Recorder(DescribedNode):
    """Subscribes (raw) to ``topics``, writes every message with both times and its sequence."""

    def __init__(self, args: list[str]):
        super().__init__("recorder", args)
        p: RecorderParams = self.config[RecorderParams]
        self.output_dir = p.output_dir
        topics = list(p.topics)
        extra = list(p.types)                                # "topic=pkg/msg/Type" entries
        self.depth = p.queue_depth                           # >= every publisher's history
        self.poll_s = p.poll_period_s
        self.expect_tl = p.expect_transient_local
        # sim time: the gate topic (the plant's start) is subscribed once the others have matched
        self.gate = p.start_gate if p.start_gate and bool(self.get_parameter("use_sim_time").value) else ""
        self.gate_for = [t for t in p.wait_publishers if t != self.gate]
        self.gate_timeout_s = p.gate_timeout_s
        if self.gate and self.gate not in topics:
            raise BagError(f"start_gate {self.gate!r}: expected one of the recorded topics")
        self.types = {t: LOOP_TOPICS[t] for t in topics if t in LOOP_TOPICS}
        for entry in filter(None, extra):
            topic, sep, msgtype = entry.partition("=")
            if not sep:
                raise BagError(f"types entry {entry!r}: expected 'topic=pkg/msg/Type'")
            self.types[topic] = msgtype
        self.sim_time = bool(self.get_parameter("use_sim_time").value)
        # sim time comes from our own /clock subscription; not written unless wanted
        clock = TOPICS["clock"].name
        self.time_only = {clock} if self.sim_time and clock not in topics else set()
        self.wanted = topics + sorted(self.time_only)
        if self.time_only:
            self.types[clock] = CLOCK_TYPE
        self.failed: str | None = None
        self.conns = {}
        self.subs = {}
        self.trackers = {t: SequenceTracker() for t in self.wanted}
        self.sim_clock = SimClockMap()
        self.pending: deque = deque()        # sim time: messages waiting for their /clock
        self.retiring: list = []             # (deadline, topic, old subscription)
        self.sub_last: dict[int, int] = {}   # id(sub) -> highest sequence number it gave
        self.sub_made: dict[int, int] = {}   # id(sub) -> wall time [ns] it was created
        self.history: dict[str, list] = {}   # topic -> [count, last send time] from publishers' history
        self.n_publishers: dict[str, int] = {}  # most publishers seen per topic
        self.queue_full: dict[str, int] = {}    # drains that found a subscription's queue full
        self.native_errors: dict[str, int] = {}  # where -> native call failures (NATIVE_ERRORS)
        self.seen: dict[str, set] = {}       # while switching: sequence numbers written
        self.recent = {t: deque(maxlen=self.depth) for t in self.wanted}
        self._next_graph = 0.0
        self._started = time.monotonic()
        self.poller = SubscriptionPoller(self.context)
        self._check_graph()
        self.writer = create_unique(self.output_dir, p.prefix, compression=p.compression,   # last
                                    chunk_bytes=p.chunk_bytes, chunk_period_s=p.chunk_period_s,
                                    fsync=p.fsync)
        self.path = self.writer.path
        self.writer.write_start_record(dict(clock="sim" if self.sim_time else "system", wanted=topics))
        # the launcher starts the loop after this line: every topic of known type is subscribed
        self.get_logger().info(
            f"recording {len(topics)} topics to {self.path} ({p.compression}, chunks <= "
            f"{p.chunk_bytes // 1024} KiB or {p.chunk_period_s:g} s, "
            f"{'sim' if self.sim_time else 'system'} time); ready, {len(self.subs)} subscribed")

    # ---- subscriptions --------------------------------------------------------------
    def _check_graph(self) -> None:
        """Subscribe to every wanted topic, with a QoS that matches all its publishers.

        A topic of known type is subscribed at once: reliable, and for the loop's topics
        transient-local (``expect_transient_local``: this package's nodes publish them so,
        and the history then arrives with the match: nothing is lost, no second
        subscription is needed); when publishers are seen whose QoS the subscription does
        not match (best effort, volatile), a matching one is made as rosbag2 does.
        The old one keeps running for ``SWITCH_S``; sequence numbers seen on either
        are written once.
        """
        if self.failed:
            return
        known = None
        for topic in self.wanted:
            if topic == self.gate:
                continue
            msgtype = self.types.get(topic)
            if msgtype is None:
                if known is None:
                    known = dict(self.get_topic_names_and_types())
                if topic not in known:
                    continue
                msgtype = self.types[topic] = known[topic][0]
            offered = [i.qos_profile for i in self.get_publishers_info_by_topic(topic)]
            self.n_publishers[topic] = max(self.n_publishers.get(topic, 0), len(offered))
            sub = self.subs.get(topic)
            if sub is not None and not offered:
                continue
            qos = adapted(offered, self.depth, self.expect_tl and topic in LOOP_TOPICS)
            if sub is not None and (sub.qos_profile.reliability, sub.qos_profile.durability) == (
                    qos.reliability, qos.durability):
                continue
            new = self.create_subscription(message_class(msgtype), topic, _unused, qos, raw=True)
            self.sub_made[id(new)] = time.time_ns()
            if sub is not None:
                self.get_logger().debug(f"{topic}: publishers offer {qos.reliability.name.lower()} "
                                        f"{qos.durability.name.lower()}; subscribed again")
                self.retiring.append((time.monotonic() + SWITCH_S, topic, sub))
                self.seen[topic] = set(self.recent[topic])
            self.subs[topic] = new                    # taken by drain(), never spun

    def wait_for_data(self, timeout_s: float) -> None:
        """Block until a subscription has a message, or ``timeout_s``.

        Only a way to sleep: ``drain`` takes from every subscription anyway, so if the
        wait set fails the recorder sleeps ``timeout_s`` instead (counted, logged).
        """
        try:
            self.poller.wait([*self.subs.values(), *(s for _, _, s in self.retiring)], timeout_s)
        except Exception as exc:                  # only the sleep is lost (NATIVE_ERRORS, ...)
            self._native_error("wait set", exc)
            time.sleep(timeout_s)

    def _native_error(self, where: str, exc: BaseException) -> None:
        n = self.native_errors[where] = self.native_errors.get(where, 0) + 1
        if n == 1 or n % 100 == 0:
            self.get_logger().warning(f"{where}: {type(exc).__name__}: {exc} ({n} so far); recording goes on")

    def _retire(self, now: float) -> None:
        """Destroy an old subscription once its switch time is over and the new one has
        caught up with it (delivered a sequence number as high); take what it holds first."""
        last = self.sub_last
        due = [r for r in self.retiring if now >= r[0] and (
            now >= r[0] + 60.0 or last.get(id(self.subs[r[1]]), 0) >= last.get(id(r[2]), 0))]
        if not due:
            return
        self.drain()
        self.poller.reset()
        for r in due:
            self.retiring.remove(r)
            last.pop(id(r[2]), None)
            self.sub_made.pop(id(r[2]), None)
            self.destroy_subscription(r[2])
            if not any(t == r[1] for _, t, _ in self.retiring):
                self.seen.pop(r[1], None)

    def drain(self, force: bool = False) -> int:
        """Take every queued message of every topic and write them in receive order.

        No executor: the DDS readers queue the messages (``queue_depth`` each) and this
        takes them directly every ``poll_period_s``, which costs a few microseconds per
        message instead of a callback dispatch each. In real time the times are the
        middleware's; in sim time they are mapped to simulated time (``SimClockMap``), so
        a message waits here until the /clock messages after it have arrived (``force``:
        place everything now, at the end).
        """
        got = []
        last = self.sub_last
        for topic, sub in [*self.subs.items(), *((t, s) for _, t, s in self.retiring)]:
            take, mt, made = sub.handle.take_message, sub.msg_type, self.sub_made.get(id(sub), 0)
            n = top = 0
            try:
                with sub.handle:
                    while True:
                        taken = take(mt, True)
                        if taken is None:
                            break
                        n += 1
                        info = taken[1]
                        # sent before this reader existed: delivered from the publisher's history
                        old = (info.get("source_timestamp") or made) < made
                        got.append((info.get("received_timestamp") or 0, topic, taken[0], info, old))
                        top = max(top, info.get("publication_sequence_number") or 0)
            except NATIVE_ERRORS as exc:      # what it still held is lost (and counted as dropped)
                self._native_error(f"take {topic}", exc)
            if n:
                last[id(sub)] = max(last.get(id(sub), 0), top)
            if n >= self.depth:               # its queue was full: the reader may have lost some
                self.queue_full[topic] = self.queue_full.get(topic, 0) + 1
        got.sort(key=lambda g: g[0])
        kept = []
        for item in got:
            recv_ns, topic, data, info, old = item
            seq = info.get("publication_sequence_number")
            key = (seq, hash(data))
            seen = self.seen.get(topic)
            if seen is not None:
                if key in seen:
                    self.trackers[topic].add(seq, duplicate=True)     # counted, written once
                    continue
                seen.add(key)
            self.recent[topic].append(key)
            self.trackers[topic].add(seq)
            kept.append(item)
            if old:
                h = self.history.setdefault(topic, [0, 0])
                h[0] += 1
                h[1] = max(h[1], info.get("source_timestamp") or 0)
        if not self.sim_time:
            writer = self.writer
            for recv_ns, topic, data, info, _old in kept:
                if topic in self.time_only:
                    continue
                log = recv_ns or time.time_ns()
                conn = self.conns.get(topic) or self._channel(topic, self.types[topic])
                writer.write(conn, log, data, info.get("source_timestamp") or log,
                             info.get("publication_sequence_number") or 0)
            return len(got)
        clock = self.sim_clock
        for item in kept:
            recv_ns, topic, data, info, _old = item
            if self.types[topic] == CLOCK_TYPE:
                value = embedded_stamp_ns(CLOCK_TYPE, data)
                if value is not None:
                    clock.add_clock(info.get("source_timestamp") or recv_ns, recv_ns, value)
            self.pending.append(item)
        self._place(force)
        return len(got)

    def _place(self, force: bool) -> None:
        """Write the pending messages (sim time) whose simulated times are known."""
        clock, pending, writer = self.sim_clock, self.pending, self.writer
        now = time.time_ns()
        while pending:
            recv_ns, topic, data, info, _old = pending[0]
            src_ns = info.get("source_timestamp") or recv_ns
            if not force and not clock.ready(src_ns, recv_ns, now):
                break
            pending.popleft()
            if topic in self.time_only:
                continue
            msgtype = self.types[topic]
            stamp = embedded_stamp_ns(msgtype, data)
            log = clock.at_receive(recv_ns)
            pub = clock.at_send(src_ns) if stamp is None else stamp
            conn = self.conns.get(topic) or self._channel(topic, msgtype)
            writer.write(conn, log, data, pub, info.get("publication_sequence_number") or 0)
        if pending:
            clock.trim(min(pending[0][0], pending[0][3].get("source_timestamp") or pending[0][0]))
        elif clock.src:
            clock.trim(clock.src[-1])

    def step(self, now: float) -> int:
        """One pass of the loop: drain, close an old chunk, look at the graph every 0.5 s."""
        try:
            n = self.drain()
            self.writer.poll()
        except OSError as exc:
            self._fail(exc)
            return 0
        if self.gate:
            self._try_gate(now)
        if now >= self._next_graph:          # often in the first seconds (discovery), then 1 Hz
            self._next_graph = now + (0.1 if now - self._started < 10.0 else 1.0)
            self._check_graph()
        if self.retiring:
            self._retire(now)
        return n

    def _try_gate(self, now: float) -> None:
        """Subscribe ``start_gate`` once every ``wait_publishers`` topic has a matched
        publisher (or after ``gate_timeout_s``, with a warning naming the missing ones).

        In sim time nothing is sent before the plant's first /clock, and the plant holds
        it until /pitch/true has a subscriber: gating that subscription on the other
        matches makes every message arrive when it is sent, so the file is in time order
        (a cut file is a prefix of the run) instead of holding a late match's history at
        its end."""
        missing = [t for t in self.gate_for if t not in self.subs or self.subs[t].get_publisher_count() < 1]
        waited = now - self._started
        if missing and waited < self.gate_timeout_s:
            return
        gate, self.gate = self.gate, ""
        if missing:
            self.get_logger().warning(f"subscribing {gate} after {waited:.1f} s without a publisher "
                                      f"matched on {', '.join(missing)}")
        else:
            self.get_logger().info(f"publishers matched on {len(self.gate_for)} topics after "
                                   f"{waited:.2f} s; subscribing {gate}")
        self._check_graph()

    def _channel(self, topic: str, msgtype: str):
        offered = [to_rosbags(i.qos_profile) for i in self.get_publishers_info_by_topic(topic)]
        try:
            conn = self.conns[topic] = self.writer.add_topic(topic, msgtype, offered)
        except OSError as exc:
            self._fail(exc)
            raise
        return conn

    # ---- file -----------------------------------------------------------------------
    def _fail(self, exc: OSError) -> None:
        self.failed = f"cannot write {self.path}: {exc.strerror or exc}"

    def stats(self) -> dict:
        """Per topic: received, dropped, before_start, duplicates (``SequenceTracker``), full
        reader queues, and what came from the publishers' history (``from_history``: count;
        ``history_sent_until_ns``: the latest send time among them, system clock)."""
        out = {}
        for t, tr in self.trackers.items():
            if t in self.time_only:
                continue
            n, until = self.history.get(t, (0, 0))
            out[t] = dict(tr.as_dict(self.n_publishers.get(t, 1)), queue_full=self.queue_full.get(t, 0),
                          from_history=n, history_sent_until_ns=until,
                          native_errors=self.native_errors.get(f"take {t}", 0))
        return out

    def work(self, stop) -> int:
        """The recorder's loop until ``stop`` (SIGINT / SIGTERM) or a write failure; then
        what has already arrived (bounded), and the file is closed. Exit status."""
        internal = None
        try:
            while not stop and not self.failed:
                self.wait_for_data(WAIT_S)          # sleeps while nothing arrives
                t = time.monotonic()
                self.step(t)
                time.sleep(max(0.0, t + self.poll_s - time.monotonic()))   # then batch
            start = time.monotonic()
            while not self.failed and time.monotonic() - start < 2.0:
                time.sleep(0.05)
                if self.step(time.monotonic()) == 0:
                    break
        except Exception as exc:                # a bug or a native failure: still close the file
            internal = f"{type(exc).__name__}: {exc}"
        if not self.failed:
            try:
                self.drain(force=True)
            except OSError as exc:
                self._fail(exc)
            except Exception as exc:
                internal = internal or f"{type(exc).__name__}: {exc}"
        code = self.close_file()
        if internal:
            print(f"recorder: stopped by an internal error ({internal}); {self.path} is closed "
                  "and holds what was recorded until then", file=sys.stderr)
            code = code or 1
        return code

    def close_file(self) -> int:
        """Close the file; 0 if complete, 1 if writing failed (what is on disk is kept)."""
        stats = self.stats()
        dropped = sum(s["dropped"] for s in stats.values())
        written = self.writer.message_count()
        if self.failed:
            self.writer.abort()
            print(f"recorder: {self.failed}; recording stopped, complete chunks kept "
                  f"(dmpc-pitch finish-bag {self.path})", file=sys.stderr)
            return 1
        self.writer.set_custom_data(RECORDER_KEY, json.dumps(dict(
            clock="sim" if self.sim_time else "system", topics=stats,
            written=written, log_time="receive time",
            publish_time="stamp carried, else send time (sim: the /clock value then)")))
        try:
            self.writer.close()
        except OSError as exc:
            self.writer.abort()
            print(f"recorder: cannot finish {self.path}: {exc.strerror or exc}", file=sys.stderr)
            return 1
        before = sum(s["before_start"] for s in stats.values())
        lost = {t: (s["dropped"], s["before_start"]) for t, s in stats.items()
                if s["dropped"] or s["before_start"]}
        line = (f"wrote {self.path}: {written} messages, dropped {dropped} (sequence gaps), {before} "
                "published before the recorder matched")
        if self.native_errors:
            line += "; native call failures (counted, recording went on): " + ", ".join(
                f"{w} {n}" for w, n in self.native_errors.items())
        if lost or self.native_errors:  # the launcher shows warnings: an incomplete file is not silent
            self.get_logger().warning(line + "; incomplete: " + ", ".join(
                f"{t} {d} dropped, {b} before" for t, (d, b) in lost.items()))
        else:
            self.get_logger().info(line + "; complete")
        return 0


def _unused(_msg, _info) -> None:        # subscriptions need a callback; drain() takes instead
    raise AssertionError("the recorder's subscriptions are not spun")


def main(args: list[str] | None = None, exit_process: bool = True) -> int:
    return run(Recorder, "recorder", args, exit_process=exit_process)


if __name__ == "__main__":
    sys.exit(main())

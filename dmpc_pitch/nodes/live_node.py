"""``live`` node: the running loop in Foxglove, over the Foxglove WebSocket protocol (foxglove-sdk).

    live --ros-args [-p port:=8765] [-p host:=127.0.0.1] [-p use_sim_time:=true]
    dmpc-pitch run --live [PORT]

What a client gets is what foxglove_bridge (3.x, itself built on foxglove-sdk) serves:
subprotocol ``foxglove.sdk.v1``; one channel per topic with the ``ros2msg`` schema (the
definition with every nested one concatenated, the text rosbag2 and this package's recorder
write into MCAP files: rosbags' Jazzy typestore), message encoding ``cdr``, and as payload
the raw CDR bytes the middleware delivered (nothing is deserialized). Parameters:
``config.schema.LiveParams`` (docs/parameters.md); docs/foxglove.md has the rest.

What it costs the loop (docs/foxglove.md has the measurements):

- A topic is subscribed only while a client subscribes its channel (as foxglove_bridge):
  with no client the node has no reader in the loop's graph.
- Best effort by default: the loop's writers never retransmit to the viewer or wait for
  its acknowledgements (``reliable:=true`` for every sample). /diagnostics is reliable
  transient-local, so a client sees the latest reports at once.
- Its own process, at a lower scheduling priority (``nice``, default +10): when the two
  cores are short, the loop's nodes run first and the viewer waits.
- No executor (as the recorder): the main thread sleeps on a wait set of its
  subscriptions, takes every queued message directly and hands it to its channel
  (``Channel.log`` copies it into the server's per-client queues; the server's own
  threads send). A client that stalls fills only its own queue (``message_backlog``
  messages, the oldest dropped first); nothing here waits for a client.
- Times: receive time (system clock) in real time; with ``use_sim_time`` the simulated
  time of the last /clock received before the message, and the server broadcasts that
  time to the clients (Time capability), as foxglove_bridge does.

Parameters panel: the run-time parameters (``runtime=True`` specs) of the nodes in
``parameter_nodes`` that are running, as ``/<node>.<name>``. A change goes to that node's
own ``set_parameters`` service, so it passes the same checks as ``ros2 param set``; a
refused change leaves the value as it was and the reason goes to the clients as a status
message.
"""

from __future__ import annotations

import os
import struct
import sys
import threading
import time

from foxglove.websocket import ServerListener
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..config.kinds import NODE_KINDS
from ..config.schema import LiveParams, entries
from ..config.topics import LOOP_TOPICS, TOPICS
from .base import DescribedNode, run
from .msgs import message_class
from .spin import NATIVE_ERRORS, SubscriptionPoller

CLOCK = TOPICS["clock"].absolute
DIAGNOSTICS = TOPICS["diagnostics"].absolute
WAIT_S = 0.1                  # longest sleep of the main loop (subscription changes, graph)
GRAPH_S = 1.0                 # how often topics of unknown type are looked up in the graph
PARAM_TIMEOUT_S = 2.0         # a parameter service call from the panel


def ros2msg_schema(msgtype: str, typestore=None) -> bytes:
    """The ``ros2msg`` schema of a type: its definition and every nested one, separated by a
    line of 80 '=' and ``MSG: pkg/msg/Type`` (rosbags' Jazzy typestore: the text the
    recorder writes, as rosbag2 does). KeyError if the typestore does not know the type."""
    if typestore is None:
        from rosbags.typesys import Stores, get_typestore

        typestore = get_typestore(Stores.ROS2_JAZZY)
    if msgtype not in typestore.fielddefs:
        raise KeyError(msgtype)
    return typestore.generate_msgdef(msgtype, ros_version=2)[0].encode()


def clock_ns(data) -> int | None:
    """The time a rosgraph_msgs/Clock carries [ns] (CDR: int32 sec, uint32 nanosec at 4)."""
    if len(data) < 12:
        return None
    sec, nsec = struct.unpack_from("<iI" if data[1] == 1 else ">iI", data, 4)
    return sec * 1_000_000_000 + nsec


def renice(inc: int) -> None:
    """Add ``inc`` to the niceness of every thread of this process (Linux keeps it per thread:
    the middleware's threads exist already; threads made later inherit it)."""
    tasks = os.listdir("/proc/self/task") if os.path.isdir("/proc/self/task") else [str(os.getpid())]
    for tid in map(int, tasks):
        try:
            os.setpriority(os.PRIO_PROCESS, tid, min(19, os.getpriority(os.PRIO_PROCESS, tid) + inc))
        except OSError:                    # a thread that ended meanwhile
            pass


class LiveNode(DescribedNode):
    """Serves the loop's topics to Foxglove clients (module doc)."""

    def __init__(self, args: list[str]):
        super().__init__("live", args)
        import foxglove
        from foxglove.websocket import Capability

        p: LiveParams = self.config[LiveParams]
        self.p = p
        if p.nice:
            renice(p.nice)                 # the loop's processes first when the CPU is short
        self.sim_time = bool(self.get_parameter("use_sim_time").value)
        self.topics = {self.resolve_topic_name(t): LOOP_TOPICS.get(t) for t in p.topics}
        self.clock_topic = self.resolve_topic_name(CLOCK)
        self.fg = foxglove.Context()
        self.channels: dict[str, object] = {}      # topic -> foxglove Channel
        self.subs: dict[str, object] = {}          # topic -> raw subscription (while subscribed)
        self.counts: dict[str, int] = {}           # topic -> messages served
        self.gaps: dict[str, int] = {}             # topic -> lost before this node took them
        self.before: dict[str, int] = {}           # topic -> published before its reader matched
        self._last_seq: dict[str, int] = {}        # topic -> last publication sequence number
        self.clock_sub = None
        self.sim_now_ns = 0
        self.native_errors = 0
        self.poller = SubscriptionPoller(self.context)
        self._next_graph = 0.0
        self.params = ParameterBridge(self, p.parameter_nodes)
        caps = [Capability.Parameters] if self.params.names else []
        if self.sim_time:
            caps.append(Capability.Time)
        try:
            self.server = foxglove.start_server(
                name=f"dmpc_pitch {self.get_fully_qualified_name()}", host=p.host, port=p.port,
                capabilities=caps, server_listener=self.params, supported_encodings=["cdr"],
                context=self.fg, message_backlog_size=p.message_backlog)
        except (RuntimeError, ValueError) as exc:
            self.params.close()
            raise OSError(f"cannot serve on {p.host}:{p.port}: {exc}") from None
        self.params.server = self.server
        self._advertise()
        self.get_logger().info(
            f"serving {len(self.channels)} of {len(self.topics)} topics on ws://{p.host}:{self.server.port} "
            f"(Foxglove WebSocket, subprotocol foxglove.sdk.v1, ros2msg + cdr; "
            f"{'sim' if self.sim_time else 'system'} time; parameters: "
            f"{', '.join(self.params.names) or 'none'}); ready")

    # ---- channels and subscriptions --------------------------------------------------
    def _advertise(self) -> None:
        """A channel for every topic whose type is known (the loop's table, else the graph)."""
        from foxglove import Channel, Schema

        missing = [t for t in self.topics if t not in self.channels]
        if not missing:
            return
        if any(self.topics[t] is None for t in missing):
            known = dict(self.get_topic_names_and_types())
            for t in missing:
                if self.topics[t] is None and t in known:
                    self.topics[t] = known[t][0]
        for t in missing:
            msgtype = self.topics[t]
            if not msgtype:                           # not seen yet, or no definition here
                continue
            try:
                schema = ros2msg_schema(msgtype)
            except KeyError:
                self.get_logger().warning(f"{t}: type {msgtype} has no definition here; not served")
                self.topics[t] = ""
                continue
            self.channels[t] = Channel(t, schema=Schema(name=msgtype, encoding="ros2msg", data=schema),
                                       message_encoding="cdr", context=self.fg)
            self.counts[t] = 0

    def _qos(self, topic: str) -> QoSProfile:
        if topic == self.resolve_topic_name(DIAGNOSTICS):
            return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                              reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.TRANSIENT_LOCAL)
        rel = ReliabilityPolicy.RELIABLE if self.p.reliable else ReliabilityPolicy.BEST_EFFORT
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self.p.queue_depth, reliability=rel,
                          durability=DurabilityPolicy.VOLATILE)

    def update_subscriptions(self) -> None:
        """Subscribe the topics some client subscribed to; drop the others (after taking
        what they hold). In sim time /clock is subscribed while anything is."""
        for topic, ch in self.channels.items():
            want = ch.has_sinks()
            sub = self.subs.get(topic)
            if want and sub is None:
                self.subs[topic] = self.create_subscription(
                    message_class(self.topics[topic]), topic, _unused, self._qos(topic), raw=True)
                self.poller.reset()
            elif not want and sub is not None:
                self.drain()
                self.destroy_subscription(self.subs.pop(topic))
                self.poller.reset()
        if self.sim_time:
            need = bool(self.subs)
            if need and self.clock_sub is None and self.clock_topic not in self.subs:
                from rosgraph_msgs.msg import Clock

                self.clock_sub = self.create_subscription(Clock, self.clock_topic, _unused,
                                                          self._qos(self.clock_topic), raw=True)
                self.poller.reset()
            elif not need and self.clock_sub is not None:
                self.destroy_subscription(self.clock_sub)
                self.clock_sub = None
                self.poller.reset()

    def _all_subs(self) -> list:
        return [*self.subs.values(), *([self.clock_sub] if self.clock_sub is not None else [])]

    def wait_for_data(self, timeout_s: float) -> None:
        """Sleep until a subscription holds a message, or ``timeout_s`` (only a way to sleep)."""
        try:
            self.poller.wait(self._all_subs(), timeout_s)
        except NATIVE_ERRORS:
            self.native_errors += 1
            time.sleep(timeout_s)

    def _count_gap(self, topic: str, seq: int | None) -> None:
        """Messages the best-effort reader never got (a reader queue that overflowed while the
        niced node was late, or lost in transport) and those published before it matched,
        from the publisher's sequence numbers (exact with one publisher per topic, the loop's)."""
        if not seq or seq <= 0:
            return
        last = self._last_seq.get(topic)
        if last is None:
            self.before[topic] = self.before.get(topic, 0) + seq - 1
        elif seq > last + 1:
            self.gaps[topic] = self.gaps.get(topic, 0) + seq - last - 1
        self._last_seq[topic] = seq

    def drain(self) -> int:
        """Take every queued message and log it on its channel, in receive order."""
        got = []
        for topic, sub in [*self.subs.items(), *([(self.clock_topic, self.clock_sub)] if self.clock_sub
                                                 is not None else [])]:
            take, mt = sub.handle.take_message, sub.msg_type
            try:
                with sub.handle:
                    while True:
                        taken = take(mt, True)
                        if taken is None:
                            break
                        self._count_gap(topic, taken[1].get("publication_sequence_number"))
                        got.append((taken[1].get("received_timestamp") or time.time_ns(), topic, taken[0]))
            except NATIVE_ERRORS:
                self.native_errors += 1
        if not got:
            return 0
        got.sort(key=lambda g: g[0])
        clock_changed = False
        for recv_ns, topic, data in got:
            if self.sim_time and topic == self.clock_topic:
                t = clock_ns(data)
                if t is not None and t != self.sim_now_ns:
                    self.sim_now_ns, clock_changed = t, True
            ch = self.channels.get(topic)
            if ch is None or topic not in self.subs:
                continue
            ch.log(data, log_time=self.sim_now_ns if self.sim_time else recv_ns)
            self.counts[topic] += 1
        if clock_changed:
            self.server.broadcast_time(self.sim_now_ns)
        return len(got)

    # ---- the loop ------------------------------------------------------------------------
    def work(self, stop) -> int:
        """Until SIGINT / SIGTERM: sleep on the wait set, take everything, batch."""
        poll = self.p.poll_period_s
        try:
            while not stop:
                self.wait_for_data(WAIT_S)
                t = time.monotonic()
                self.drain()
                if t >= self._next_graph:
                    self._next_graph = t + GRAPH_S
                    self._advertise()
                self.update_subscriptions()
                time.sleep(max(0.0, t + poll - time.monotonic()))
        finally:
            self.server.stop()
            self.params.close()
        served = ", ".join(f"{t} {n}" for t, n in self.counts.items() if n)
        lost = ", ".join(f"{t} {n}" for t, n in self.gaps.items() if n and t != self.clock_topic)
        early = ", ".join(f"{t} {n}" for t, n in self.before.items() if n and t != self.clock_topic)
        self.get_logger().info(f"served {sum(self.counts.values())} messages ({served or 'none'}); "
                               f"published before its reader matched: {early or 'none'}; "
                               f"not received (sequence gaps of the best-effort readers): {lost or 'none'}; "
                               f"native call failures {self.native_errors}")
        return 0


# --------------------------------------------------------------------------------------
# Parameters panel -> the controllers' own parameter services
# --------------------------------------------------------------------------------------
class ParameterBridge(ServerListener):
    """Foxglove's parameter requests (a ``ServerListener``: called on the server's threads)
    answered by the nodes' parameter services, through a node and executor of its own
    that the calling thread spins (the live node's main thread never spins)."""

    def __init__(self, owner: DescribedNode, node_names: tuple):
        self.server = None
        self.lock = threading.Lock()
        self.names: list[str] = []
        self.table: dict[str, tuple[str, str, type]] = {}     # '/ns/node.param' -> (node, param, type)
        for n in node_names:
            if n not in NODE_KINDS:
                continue
            fq = owner.get_namespace().rstrip("/") + "/" + n
            for name, e in entries(n).items():
                if e.runtime:
                    key = f"{fq}.{name}"
                    self.table[key] = (n, name, type(e.field.default))
                    self.names.append(key)
        self.node = self.executor = None
        if not self.table:
            return
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter_client import AsyncParameterClient

        self.node = rclpy.create_node(owner.get_name() + "_parameters", namespace=owner.get_namespace(),
                                      context=owner.context, start_parameter_services=False)
        self.clients = {n: AsyncParameterClient(self.node, n) for n, _, _ in self.table.values()}
        self.executor = SingleThreadedExecutor(context=owner.context)
        self.executor.add_node(self.node)

    def close(self) -> None:
        if self.executor is not None:
            with self.lock:
                self.executor.shutdown()
                self.node.destroy_node()
                self.executor = None

    def _call(self, future):
        """Spin the parameter node until the answer (under ``lock``: one call at a time; no
        thread spins while nobody asks, so an idle panel costs nothing)."""
        self.executor.spin_until_future_complete(future, timeout_sec=PARAM_TIMEOUT_S)
        return future.result() if future.done() else None

    def _get(self, keys: list[str]) -> list:
        """Current values of ``keys`` from their nodes (nodes not running are left out)."""
        from foxglove import Parameter, ParameterType
        from rclpy.parameter import parameter_value_to_python

        out = []
        by_node: dict[str, list[str]] = {}
        for k in keys:
            if k in self.table:
                by_node.setdefault(self.table[k][0], []).append(k)
        for node, ks in by_node.items():
            client = self.clients[node]
            if not client.services_are_ready():
                continue
            resp = self._call(client.get_parameters([self.table[k][1] for k in ks]))
            if resp is None:
                continue
            for k, v in zip(ks, resp.values, strict=False):
                value = parameter_value_to_python(v)
                if value is None:
                    continue
                kind = ParameterType.Float64 if self.table[k][2] is float else None
                out.append(Parameter(k, value=float(value) if kind else value, type=kind))
        return out

    # -- ServerListener --------------------------------------------------------------------
    def on_get_parameters(self, client, param_names: list[str], request_id: str | None = None) -> list:
        if self.executor is None:
            return []
        with self.lock:
            return self._get(list(param_names) or self.names)

    def on_set_parameters(self, client, parameters: list, request_id: str | None = None) -> list:
        from foxglove import StatusLevel
        from rclpy.parameter import Parameter as RosParameter

        if self.executor is None:
            return []
        with self.lock:
            keys = []
            for p in parameters:
                if p.name not in self.table:
                    self._status(f"{p.name}: not a run-time parameter served here "
                                 f"({', '.join(self.names)})", StatusLevel.Warning)
                    continue
                node, name, typ = self.table[p.name]
                keys.append(p.name)
                value = p.get_value()
                try:
                    value = typ(value)
                except (TypeError, ValueError):
                    self._status(f"{p.name} = {value!r}: expected a {typ.__name__}", StatusLevel.Warning)
                    continue
                client = self.clients[node]
                if not client.services_are_ready():
                    self._status(f"{p.name}: node {node} is not running", StatusLevel.Warning)
                    continue
                resp = self._call(client.set_parameters([RosParameter(name, value=value)]))
                if resp is None:
                    self._status(f"{p.name}: no answer from {node} within {PARAM_TIMEOUT_S:g} s",
                                 StatusLevel.Error)
                elif not resp.results[0].successful:
                    self._status(f"{p.name} = {value!r} refused: {resp.results[0].reason}",
                                 StatusLevel.Warning)
            return self._get(keys)

    def _status(self, text: str, level) -> None:
        if self.server is not None:
            self.server.publish_status(text, level)


def _unused(_msg, _info=None) -> None:      # subscriptions need a callback; drain() takes instead
    raise AssertionError("the live node's subscriptions are not spun")


def main(args: list[str] | None = None, exit_process: bool = True) -> int:
    return run(LiveNode, "live", args, exit_process=exit_process)


if __name__ == "__main__":
    sys.exit(main())

"""What every node shares: parameters from the specs, the loop's QoS and timers, the run loop.

Modes (docs/architecture.md, "One controller tick"):
- sim-time (``use_sim_time:=true``): deterministic lockstep. Float64 samples carry no
  stamp, so a sample is identified by its place in the stream (``timing.lockstep``).
  Loop topics are reliable and transient-local (a node that starts late gets what it
  missed), so no message is lost and none is guessed.
- real time: wall-clock timers aligned to multiples of their period (so every node's
  grid is the same), a sample's time is its grid time (``timing.realtime``).
"""

from __future__ import annotations

import faulthandler
import sys
import threading
import time
from collections.abc import Callable

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from rclpy.time import Time
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Float64

from ..config.kinds import COMPOSED, NODE_KINDS
from ..config.schema import NodeConfig, entries
from ..config.sources import ParamSources
from ..config.topics import TOPICS
from ..core.params import ParameterError
from ..timing.realtime import grid_time
from ..timing.stats import NodeStats
from . import ros_params
from .msgs import clock_ns, float64_value
from .sources import SourceRule
from .spin import RCLError, make_spinner, spin_for
from .stop import stop_request


def publisher_qos(depth: int) -> QoSProfile:
    """Loop publishers: reliable, transient-local, keep-last(depth) in both modes.

    Transient-local lets a late subscriber of the lockstep get the samples it missed;
    it is compatible with volatile and best-effort subscribers (recorders, tools).
    """
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def subscriber_qos(sim: bool, depth: int, sensor_data: bool = False) -> QoSProfile:
    """Loop subscribers: sim-time as the publishers (nothing lost); real time volatile,
    and best-effort for the Imu (matches any driver, SensorDataQoS included)."""
    if sim:
        return publisher_qos(depth)
    rel = ReliabilityPolicy.BEST_EFFORT if sensor_data else ReliabilityPolicy.RELIABLE
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=min(depth, 10), reliability=rel,
                      durability=DurabilityPolicy.VOLATILE)


#: what rclpy's TimeSource reads /clock with (a node that reads it itself: keep_own_clock)
TIME_SOURCE_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
#: /clock: reliable and transient-local with depth 1, so a node that subscribes late (or a
#: reader that missed samples) still gets the latest time; rclpy's TimeSource subscribes
#: best-effort volatile, which matches it
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)


class DescribedNode(Node):
    """A node whose parameters are those of its kind's table (``config.schema.NODES``).

    ``self.config`` holds them validated; run-time changes go through ``apply_runtime``.
    """

    def __init__(self, kind: str, args: list[str]):
        super().__init__(kind, automatically_declare_parameters_from_overrides=False)
        self.kind = kind
        self.config: NodeConfig = ros_params.configure(self, kind, args)
        ros_params.declare(self, kind, self.config)
        self.finished = False
        self.exit_code = 0
        #: completed by ``finish``: the spinner of ``run_nodes`` returns at once (``spin.spin_for``)
        self.finished_future = None
        self.add_pre_set_parameters_callback(ros_params.integers_as_doubles(kind))
        self.add_on_set_parameters_callback(
            ros_params.runtime_callback(kind, lambda: self.config, self._apply_runtime))

    def _apply_runtime(self, new: NodeConfig, changes: dict) -> None:
        self.apply_runtime(new, changes)
        self.config = new

    def apply_runtime(self, new: NodeConfig, changes: dict) -> None:
        """Take a validated run-time change; raise ParameterError to refuse it."""
        raise ParameterError(f"{', '.join(changes)}: no run-time parameters on this node")

    def finish(self, code: int = 0) -> None:
        self.exit_code = code
        self.finished = True
        if self.finished_future is not None and not self.finished_future.done():
            self.finished_future.set_result(code)

    def close(self) -> None:
        """Before the node is destroyed (statistics, files)."""


class GraphNode(DescribedNode):
    """A node of the loop: validated parameters, mode, timing, stats, loop topics."""

    def __init__(self, kind: str, args: list[str]):
        super().__init__(kind, args)
        self.timing = self.config.timing
        self.runtime = self.config.runtime
        self.sim = bool(self.get_parameter("use_sim_time").value)
        self.stats = NodeStats(self.get_name(), "sim" if self.sim else "real")
        self.wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.sources: dict[str, SourceRule] = {}     # input topic -> who publishes it (nodes.sources)
        self.source_subs: dict = {}                  # input topic -> its subscription
        self.source_counts: dict[str, int] | None = None  # matched per topic, last full look
        self.own_clock_ns: int | None = None     # the node's clock when it keeps its own (sim time)
        self.sources_timer = None

    # -- topics --------------------------------------------------------------------------
    def loop_publisher(self, msg_type, key: str):
        return self.create_publisher(msg_type, TOPICS[key].name, publisher_qos(self.runtime.queue_depth))

    def loop_subscription(self, msg_type, key: str, callback, sensor_data: bool = False, raw: bool = False):
        """``raw``: the callback gets the serialized bytes (the node decodes them itself).
        Its publishers are watched: a second one is said once (``nodes.sources``)."""
        sub = self.create_subscription(msg_type, TOPICS[key].name, callback,
                                       subscriber_qos(self.sim, self.runtime.queue_depth, sensor_data),
                                       raw=raw)
        self.sources.setdefault(sub.topic_name, SourceRule(sub.topic_name))
        self.source_subs[sub.topic_name] = sub
        if self.sources_timer is None:               # made here, in the constructor (EventsExecutor)
            self.sources_timer = self.create_timer(SOURCES_PERIOD_S, self.check_sources, clock=self.wall)
        return sub

    def forget_source(self, sub) -> None:
        """``sub`` (a loop subscription) is about to go: its publishers are no longer watched."""
        self.sources.pop(sub.topic_name, None)
        self.source_subs.pop(sub.topic_name, None)

    def float64_subscription(self, key: str, callback: Callable[[float], None]):
        """A std_msgs/Float64 input taken serialized: ``callback(value)`` (``msgs.float64_value``;
        reading the bytes costs less than rclpy's message object: docs/latency.md)."""
        return self.loop_subscription(Float64, key, lambda data: callback(float64_value(data)), raw=True)

    def check_sources(self, force: bool = False) -> None:
        """Once a second: the number of publishers matched to each input's subscription (the
        ones whose messages reach the node; a number the subscription keeps); when one
        changed, a publisher's node is not named yet, or ``force``: who publishes on the
        topic (a query of the ROS graph by node, as slow as the graph's own count in a
        running loop; in a composition every node's look comes in the same moment, in the
        thread of the physics timers)."""
        counts = {topic: self.source_subs[topic].get_publisher_count() for topic in self.sources}
        if (not force and counts == self.source_counts
                and not any(rule.unnamed for rule in self.sources.values())):
            return
        self.source_counts = counts
        log = self.get_logger()
        for topic, rule in self.sources.items():
            names = [(bytes(i.endpoint_gid).hex(), f"{i.node_namespace.rstrip('/')}/{i.node_name}")
                     for i in self.get_publishers_info_by_topic(topic)]
            before = rule.count
            for level, text in rule.update(names):
                if level == "warn":
                    log.warning(text)
                else:
                    log.info(text)
            if rule.count > before:
                self.stats.count("second_sources", rule.count - before)

    # -- time ----------------------------------------------------------------------------
    def now_ns(self) -> int:
        """The node's ROS time [ns]: the kept sim clock (``keep_own_clock``); in real time the
        system clock, which is what the ROS clock reads then (CLOCK_REALTIME; without the
        two rclpy Time objects per call)."""
        if self.own_clock_ns is not None:
            return self.own_clock_ns
        if not self.sim:
            return time.time_ns()
        return self.get_clock().now().nanoseconds

    def keep_own_clock(self, clock_qos: QoSProfile | None = None) -> None:
        """Sim time: this node's ROS clock is set by the node (``set_clock_ns``), not by
        rclpy's TimeSource. ``use_sim_time`` stays true: the clock is still sim time.

        Without ``clock_qos``: from the time the node has stepped to; it does not read /clock.
        For the simulator side: the plant makes /clock, the actuator and sensor step on
        counted messages (``timing.lockstep``); a /clock reader in each of them cost a
        callback per tick for a clock none of them reads (docs/latency.md).
        With ``clock_qos``: from /clock, read serialized on a reader of that QoS (the
        TimeSource's reader deserializes every message into three objects); the node's
        clock follows /clock as under the TimeSource."""
        self._time_source.detach_node()      # rclpy's own /clock subscription of this node
        self.own_clock_ns = 0
        if clock_qos is not None:
            self.clock_sub = self.create_subscription(ClockMsg, TOPICS["clock"].name, self._on_clock,
                                                      clock_qos, raw=True)

    def _on_clock(self, data: bytes) -> None:
        t = clock_ns(data)
        if t is not None:
            self.set_clock_ns(t)
            self.on_clock_ns(t)

    def on_clock_ns(self, t_ns: int) -> None:
        """Called for each /clock message of ``keep_own_clock(clock_qos)``, after the clock is set."""

    def set_clock_ns(self, t_ns: int) -> None:
        self.own_clock_ns = t_ns
        self.get_clock().set_ros_time_override(Time(nanoseconds=t_ns, clock_type=ClockType.ROS_TIME))

    def aligned_timer(self, period_ns: int, callback: Callable[[], None]):
        """A timer on the node's clock; in real time started on a multiple of its period.

        rcl timers keep their phase (next call = previous + period), so every node's
        timer of the same period fires on the same grid of the system clock.
        """
        if not self.sim:
            wait_ns = (-time.time_ns()) % period_ns
            time.sleep(wait_ns * 1e-9)
        return self.create_timer(period_ns * 1e-9, callback)

    def grid_time(self, period_ns: int) -> int:
        """The current real time rounded down to the period's grid (the sample time)."""
        return grid_time(self.now_ns(), period_ns)

    def close(self) -> None:
        """Write the statistics (if asked) before the node is destroyed."""
        path = self.runtime.stats_path
        if path:
            try:
                self.stats.write(path)
            except OSError as exc:
                print(f"{self.get_name()}: cannot write stats_path {path}: {exc}", file=sys.stderr)


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0]


#: teardown longer than this [s] dumps every thread's traceback to stderr and exits 1
#: (below the launcher's 5 s between SIGINT and SIGTERM, so a hang is reported, not killed)
TEARDOWN_LIMIT_S = 4.0
#: the middleware's part of the teardown is waited for this long [s] (``_teardown``)
MIDDLEWARE_TEARDOWN_S = 3.0
#: ... and at least this long [s], whatever this package's part took
MIDDLEWARE_MIN_S = 0.5
#: how that line starts (tests look for it)
MIDDLEWARE_TEARDOWN_LINE = "teardown: the middleware did not destroy the node within"
#: how often a node looks at who publishes its inputs [s] (nodes.sources)
SOURCES_PERIOD_S = 1.0
#: longest the spinner runs before the loop looks at a stop request again [s] (a signal's
#: handler runs at the next callback; the loop sees it within this long)
SPIN_TIMEOUT_S = 0.1
#: a composition whose node finished: at most this long [s] for the others to take what it
#: sent them (``run_nodes``' ``drained``)
DRAIN_S = 5.0


def help_text(kind: str) -> str:
    """``<node> --help``: what it is, how to give it parameters, its parameters."""
    if kind in COMPOSED:
        c = COMPOSED[kind]
        return "\n".join([f"usage: ros2 run dmpc_pitch {kind} [--ros-args --params-file FILE "
                          f"-p NODE:NAME:=VALUE -r FROM:=TO ...]", "", f"{kind}: {c.doc}", "",
                          f"its nodes: {', '.join(c.nodes)}; each takes its own parameters (by node "
                          f"name in the params files, or -p NODE:NAME:=VALUE): "
                          + ", ".join(f"ros2 run dmpc_pitch {n} --help" for n in c.nodes)])
    k = NODE_KINDS[kind]
    lines = [f"usage: ros2 run dmpc_pitch {kind} [--ros-args --params-file FILE -p NAME:=VALUE "
             f"-r FROM:=TO ...]", "", f"{kind}: {k.doc}", "",
             "parameters (docs/parameters.md has units, ranges and sources):"]
    for name, e in entries(kind).items():
        m = e.field.metadata
        default = e.field.default
        shown = repr(list(default) if isinstance(default, tuple) else default)
        if len(shown) > 40:
            shown = shown[:37] + "..."
        lines.append(f"  {name:34s} {shown:18s} {m['doc'][:70]}")
    return "\n".join(lines)


def wants_help(args: list[str]) -> bool:
    """-h / --help among the arguments before any --ros-args."""
    for a in args[1:]:
        if a == "--ros-args":
            return False
        if a in ("-h", "--help"):
            return True
    return False


def run(factory: Callable[[list[str]], DescribedNode], kind: str, args: list[str] | None = None,
        exit_process: bool = True) -> int:
    """Entry point body of every node (``run_nodes`` with one node)."""
    return run_nodes([(kind, factory)], kind, args, exit_process)


def run_nodes(factories: list[tuple[str, Callable[[list[str]], DescribedNode]]], name: str,
              args: list[str] | None = None, exit_process: bool = True,
              drained: Callable[[list], bool] | None = None) -> int:
    """Entry point body of every node: start, run until stopped or finished, tear down.

    ``-h`` / ``--help`` prints the node's usage and parameters and exits 0 (nothing
    starts). A bad parameter (or argument) ends the node before it runs, with ONE line on
    stderr naming it and status 2; SIGINT / SIGTERM end it with status 0 (``nodes.stop``).
    A node with a ``work(stop)`` method runs it (recorder, replay); the others are
    spun (``spin.make_spinner``, the ``executor`` parameter) until ``finished``.
    Teardown order: stop spinning, ``close()`` (statistics, files), the spinner's
    ``shutdown()``, ``destroy_node()`` (its DDS entities are gone from the graph at
    once), then the context. After that the process ends at once with the status
    (``exit_process``; ``_exit``): nothing of the interpreter's own finalization (about
    0.2 s of CPU, seconds under load) is needed any more.

    Several nodes (a composition, ``config.kinds.COMPOSED``): made in order, spun on one
    executor (``events``, or ``single`` if the first node asks for it: the wait-set loop
    runs one node), until a stop or until one of them finishes; then, if ``drained`` is
    given, spun on until ``drained(nodes)`` (the others have taken what the finished one
    sent them) for at most DRAIN_S. The status is the first non-zero one of the nodes.
    """
    from rclpy.exceptions import NameValidationException, ParameterException
    from rclpy.signals import SignalHandlerOptions

    args = list(sys.argv if args is None else args)
    if wants_help(args):
        print(help_text(name))
        return 0
    stop = stop_request()
    try:                     # the params files first: one line of ours instead of rcl's two
        ParamSources.from_ros_args(args)
    except ParameterError as exc:
        print(f"{name}: bad parameter: {_one_line(exc)}", file=sys.stderr)
        return 2
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # noqa: BLE001 - rcl argument / params-file errors
        print(f"{name}: cannot start: {_one_line(exc)}", file=sys.stderr)
        return 2
    nodes: list[DescribedNode] = []
    spinner = None
    code = None
    try:
        for kind, factory in factories:
            try:
                nodes.append(factory(args))
            except (ParameterError, ParameterException) as exc:
                print(f"{kind}: bad parameter: {_one_line(exc)}", file=sys.stderr)
                return 2
            except (ValueError, NameValidationException, RCLError, OSError) as exc:
                print(f"{kind}: cannot start: {_one_line(exc)}", file=sys.stderr)
                return 2
        work = getattr(nodes[0], "work", None) if len(nodes) == 1 else None
        if work is not None:
            code = work(stop)
        else:
            executor = nodes[0].runtime.executor
            if len(nodes) > 1 and executor == "waitset":
                executor = "events"
            spinner = make_spinner(executor, nodes[0])
            for n in nodes[1:]:
                spinner.add_node(n)
            finished = Future()
            for n in nodes:
                n.finished_future = finished
            try:
                while not stop.requested and not finished.done() and rclpy.ok():
                    spin_for(spinner, finished, SPIN_TIMEOUT_S)
                end = time.monotonic() + DRAIN_S
                while (drained is not None and not stop.requested and not drained(nodes)
                       and rclpy.ok() and time.monotonic() < end):
                    spinner.spin_once(timeout_sec=SPIN_TIMEOUT_S)
            except ExternalShutdownException:
                pass
            code = next((n.exit_code for n in nodes if n.exit_code), 0)
    finally:
        stop.release()
        clean = _teardown(nodes, spinner, name)
    if exit_process:
        _exit(code, c_streams=clean)
    return code


def _teardown(nodes: list[DescribedNode], spinner, kind: str = "node") -> bool:
    """In order. This package's part (``close``, the spinner's ``shutdown``) is bounded by
    TEARDOWN_LIMIT_S: past it, a traceback of every thread and status 1. The middleware's
    part (``destroy_node``, the context) runs in a thread of its own, waited for up to
    MIDDLEWARE_TEARDOWN_S and what remains of TEARDOWN_LIMIT_S (at least MIDDLEWARE_MIN_S):
    past it the node says so in one line and ends with its status
    (the wait was seen inside rcl's node finalization, once in many runs, when every node of
    a loop left at once; the node's endpoints then leave the graph when their lease ends)."""
    t0 = time.monotonic()
    faulthandler.dump_traceback_later(TEARDOWN_LIMIT_S, exit=True)
    try:
        for node in nodes:
            node.close()
        if spinner is not None:
            spinner.shutdown()
    finally:
        faulthandler.cancel_dump_traceback_later()
    done = threading.Event()
    # one budget for both parts: the whole teardown ends within the launcher's SIGINT wait
    wait_s = max(MIDDLEWARE_MIN_S, min(MIDDLEWARE_TEARDOWN_S, TEARDOWN_LIMIT_S - (time.monotonic() - t0)))

    def middleware() -> None:
        try:
            for node in nodes:
                node.destroy_node()
            rclpy.try_shutdown()
        finally:
            done.set()

    threading.Thread(target=middleware, name="teardown", daemon=True).start()
    if not done.wait(wait_s):
        print(f"[WARN] [{kind}]: {MIDDLEWARE_TEARDOWN_LINE} {wait_s:.2g} s "
              "(rcl node finalization); ending without it: its endpoints leave the graph when "
              "their DDS lease ends", file=sys.stderr, flush=True)
        return False
    return True


def _exit(code: int, c_streams: bool = True) -> None:
    """End the process now: flush Python's and C's output buffers, then ``os._exit``.
    ``c_streams=False`` leaves C's alone (a thread stuck in the middleware may hold a stdio
    lock that fflush would wait for)."""
    import ctypes
    import os

    for f in (sys.stdout, sys.stderr):
        try:
            f.flush()
        except (OSError, ValueError):
            pass
    if c_streams:
        ctypes.CDLL(None).fflush(None)
    os._exit(code)

"""Which described parameters each node has, and their validation.

One table (``NODES``) says, for every node kind, which ``Params`` classes it exposes and
under which ROS names (``Group``: a class, a name prefix, which fields). That table drives
the ROS declaration (``nodes.ros_params``), the validation (the classes themselves, so
the error text is theirs, with the ROS name), the YAML files in ``config/`` and the
tables of docs/parameters.md (``generate``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from ..core.body_nonlinear import NonlinearBodyParams
from ..core.delay import check_delay_grid
from ..core.flight_condition import ScheduleParams
from ..core.params import (
    ActuatorParams,
    CompensatorParams,
    DMPCParams,
    ParameterError,
    Params,
    RocketParams,
    SensorParams,
    TimingParams,
    spec,
)
from ..core.reference import ReferenceParams
from ..core.supervisor import SupervisorParams
from ..core.telemetry import TelemetryParams
from ..core.trajectory import FlightProfileParams
from .kinds import NODE_KINDS
from .scenario import LoopParams
from .topics import LOOP_TOPICS

EXECUTORS = ("waitset", "events", "single")


# --------------------------------------------------------------------------------------
# Parameters that exist only in the node graph
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class NodeRuntimeParams(Params):
    """How a loop node runs (shared by every loop node: put them under ``/**``)."""

    queue_depth: int = spec(100, "samples", "docs/topics.md",
                            "history depth of the loop topics; sim-time needs (Ts + Td)/dt + 2",
                            lo=1, hi=100000)
    executor: str = spec("events", "", "docs/latency.md",
                         "how the node waits for work: 'waitset' (one rcl wait set, messages taken "
                         "directly), 'events' (rclpy EventsExecutor), 'single' "
                         "(SingleThreadedExecutor)", choices=EXECUTORS)
    stats_path: str = spec("", "", "docs/latency.md",
                           "write timing statistics (JSON) here at shutdown ('': off)")


@dataclass(frozen=True)
class PlantRunParams(Params):
    """How the plant runs (the physics is in RocketParams / NonlinearBodyParams)."""

    duration_s: float = spec(0.0, "s", "docs/parameters.md", "stop after this much clock time and "
                             "exit 0 (0: run until stopped)", lo=0.0)
    wait_subscribers: int = spec(0, "", "docs/topics.md", "sim-time: hold t = 0 until /pitch/true has "
                                 "this many subscribers (recorders, observers)", lo=0, hi=1000)
    wait_timeout_s: float = spec(10.0, "s", "docs/topics.md", "wall time to wait for them, then start "
                                 "anyway with a warning", lo=0.0)
    wait_fins_s: float = spec(10.0, "s", "docs/architecture.md", "real time: publish nothing until "
                              "the first fin deflection arrives (the loop is closed; the flight starts "
                              "then), at most this long, then start with the fins at 0 and a warning "
                              "(0: start at once)", lo=0.0)
    clock_every_step: bool = spec(False, "", "docs/architecture.md", "sim-time: publish /clock at every "
                                  "physics step (true) or at controller ticks only (false: half the "
                                  "CPU, docs/latency.md)")
    progress_s: float = spec(1.0, "s", "docs/parameters.md", "log a progress line every this much "
                             "clock time (0: never)", lo=0.0)
    coast_s: float = spec(0.0, "s", "docs/parameters.md", "real time: after duration_s, fly on "
                          "(the controllers keep their telemetry while whoever started the run stops "
                          "them) for at most this long, then exit 0 (0: exit at once)", lo=0.0)


@dataclass(frozen=True)
class ReferenceRunParams(Params):
    """When the reference node's profile starts (real time; in sim time it is clock time)."""

    start_on: str = spec("imu", "", "docs/architecture.md",
                         "real time: the profile's t = 0 is the first message on this topic (the "
                         "first Imu: the simulated plant flies only once the loop is closed, real "
                         "telemetry starts the profile with the data); one of the loop's topics, or '': "
                         "the node's first tick")
    start_timeout_s: float = spec(10.0, "s", "docs/architecture.md",
                                  "real time: start anyway after this long without it, with a warning",
                                  lo=0.0)


@dataclass(frozen=True)
class ImuParams(Params):
    """The sensor node's Imu stream: its rate and what it writes besides the measurement."""

    imu_rate_hz: float = spec(100.0, "Hz", "docs/telemetry.md", "Imu sample rate (the law runs at "
                              "rate_hz whatever this is); its period must be a multiple of the "
                              "physics step, and in sim time a multiple or a divisor of Ts",
                              lo=0.0, lo_open=True, hi=10000.0)
    frame_id: str = spec("imu_link", "", "REP-103, Imu.msg", "header.frame_id (body FLU frame)")
    angular_velocity_variance: float = spec(3.0e-6, "rad^2/s^2", "Imu.msg",
                                            "diagonal of angular_velocity_covariance (0.1 deg/s rms)",
                                            lo=0.0)
    orientation_variance: float = spec(1.0e-6, "rad^2", "Imu.msg",
                                       "diagonal of orientation_covariance (1 mrad rms)", lo=0.0)


@dataclass(frozen=True)
class ExplicitGainsParams(Params):
    """Gains of eq. (20) given instead of computed (the internal models stay computed)."""

    explicit_gains: bool = spec(False, "", "eq. (20)", "use Kd and Kxm1 below instead of the design's")
    Kd: float = spec(0.0, "rad/rad", "eq. (20)", "explicit Kd")
    Kxm1: tuple = spec((), "rad", "eq. (20)", "explicit Kxm1 (one per state of Gmp, companion form)")


COMPRESSIONS = ("zstd", "lz4", "none")


@dataclass(frozen=True)
class RecorderParams(Params):
    """The recorder node (docs/recording.md)."""

    output_dir: str = spec("recordings", "", "docs/recording.md",
                           "directory for the recordings (relative to the working directory)")
    prefix: str = spec("run", "", "docs/recording.md", "file name prefix: <prefix>_<time>.mcap")
    topics: tuple = spec(tuple(LOOP_TOPICS), "", "docs/recording.md", "topics to record",
                         items=str)
    types: tuple = spec((), "", "docs/recording.md", "types of topics not in the loop's table, "
                        "as 'topic=pkg/msg/Type' (others are found from their publishers)", items=str)
    compression: str = spec("zstd", "", "docs/recording.md", "chunk compression", choices=COMPRESSIONS)
    chunk_bytes: int = spec(768 * 1024, "bytes", "docs/recording.md",
                            "close a chunk at this many bytes", lo=1024, hi=1 << 30)
    chunk_period_s: float = spec(1.0, "s", "docs/recording.md",
                                 "close a chunk after this long (the loss bound on a crash)",
                                 lo=0.0, lo_open=True, hi=3600.0)
    queue_depth: int = spec(10000, "messages", "docs/recording.md",
                            "reader history per topic (at least every publisher's history)", lo=1,
                            hi=1000000)
    fsync: bool = spec(False, "", "docs/recording.md", "fsync every closed chunk")
    expect_transient_local: bool = spec(True, "", "docs/recording.md",
                                        "subscribe the loop's topics transient-local before their "
                                        "publishers are seen (this package's nodes publish them so: "
                                        "nothing sent before the match is lost); false when "
                                        "recording only other publishers")
    poll_period_s: float = spec(0.005, "s", "docs/recording.md",
                                "batching period of the reader loop", lo=0.0, lo_open=True, hi=0.1)
    start_gate: str = spec("", "", "docs/recording.md",
                           "sim time: a topic subscribed only once every wait_publishers topic has a "
                           "matched publisher (the plant holds t = 0 until /pitch/true has a "
                           "subscriber: the file is then in time order from the first message)")
    wait_publishers: tuple = spec((), "", "docs/recording.md",
                                  "topics whose publishers must be matched before start_gate is "
                                  "subscribed", items=str)
    gate_timeout_s: float = spec(30.0, "s", "docs/recording.md",
                                 "wall time to wait for them, then subscribe start_gate anyway with "
                                 "a warning", lo=0.0)


MESSAGE_ORDERS = ("sent", "received")


@dataclass(frozen=True)
class ReplayParams(Params):
    """The replay node (docs/recording.md)."""

    bag: str = spec("", "", "docs/recording.md", "the recording: an .mcap file or a rosbag2 directory")
    rate: float = spec(1.0, "1", "docs/recording.md", "playback speed factor", lo=0.0, lo_open=True,
                       hi=1000.0)
    start_offset_s: float = spec(0.0, "s", "docs/recording.md", "skip this much of the recording",
                                 lo=0.0)
    topics: tuple = spec((), "", "docs/recording.md", "topics to replay (empty: all)", items=str)
    remap: tuple = spec((), "", "docs/recording.md", "renames as 'from=to'", items=str)
    clock: bool = spec(False, "", "docs/recording.md", "publish /clock with the playback time")
    clock_rate_hz: float = spec(100.0, "Hz", "docs/recording.md", "rate of that /clock",
                                lo=0.0, lo_open=True, hi=10000.0)
    wait_for_subscribers_s: float = spec(0.0, "s", "docs/recording.md",
                                         "wait this long for a subscriber on every topic first",
                                         lo=0.0)
    message_order: str = spec("sent", "", "docs/recording.md",
                              "'sent': by publish time (what a controller needs from a real-time "
                              "recording); 'received': by receive time, as ros2 bag play",
                              choices=MESSAGE_ORDERS)

    def _check_relations(self) -> None:
        for r in self.remap:
            a, sep, b = r.partition("=")
            if not sep or not a or not b:
                raise ParameterError(f"ReplayParams.remap entry {r!r}: expected 'from=to'")


@dataclass(frozen=True)
class LiveParams(Params):
    """The live node: the loop in Foxglove (docs/foxglove.md)."""

    host: str = spec("127.0.0.1", "", "docs/foxglove.md",
                     "address the WebSocket server binds to (0.0.0.0: every interface)")
    port: int = spec(8765, "", "docs/foxglove.md", "TCP port of the WebSocket server (0: any free port, "
                     "logged)", lo=0, hi=65535)
    topics: tuple = spec(tuple(LOOP_TOPICS), "", "docs/foxglove.md", "topics served (others than the "
                         "loop's: type from the graph)", items=str)
    parameter_nodes: tuple = spec(("controller", "compensator"), "", "docs/foxglove.md",
                                  "nodes whose run-time parameters the parameter panel shows", items=str)
    reliable: bool = spec(False, "", "docs/foxglove.md", "subscribe reliable (every sample; the loop's "
                          "writers then retransmit to the viewer) instead of best effort")
    queue_depth: int = spec(100, "messages", "docs/foxglove.md", "reader history per topic", lo=1,
                            hi=100000)
    message_backlog: int = spec(1024, "messages", "docs/foxglove.md", "queue per client; a client that "
                                "does not keep up loses the oldest", lo=1, hi=1000000)
    poll_period_s: float = spec(0.01, "s", "docs/foxglove.md", "batching period of the reader loop",
                                lo=0.0, lo_open=True, hi=0.1)
    nice: int = spec(10, "", "docs/foxglove.md", "scheduling niceness added to the process (the loop's "
                     "nodes run at 0: under CPU contention the viewer yields to them)", lo=0, hi=19)


# --------------------------------------------------------------------------------------
# The table: node -> groups of described fields
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Group:
    """Fields of one Params class under ROS names ``prefix + field``."""

    cls: type
    prefix: str = ""
    include: tuple = ()
    exclude: tuple = ()

    def fields(self) -> list[dataclasses.Field]:
        out = []
        for f in dataclasses.fields(self.cls):
            if "unit" not in f.metadata or f.name in self.exclude:
                continue
            if self.include and f.name not in self.include:
                continue
            out.append(f)
        return out

    def build(self, values: dict[str, Any]) -> Params:
        """The object from field values (others default); errors name the ROS parameter."""
        try:
            return self.cls(**values)
        except ParameterError as exc:
            raise ParameterError(self.rename(str(exc))) from None

    def rename(self, text: str) -> str:
        """Error text with ``Class.field`` replaced by the ROS name."""
        return text.replace(f"{self.cls.__name__}.", self.prefix)


TIMING = Group(TimingParams)
RUNTIME = Group(NodeRuntimeParams)
#: the parameters every loop node shares (the ``/**`` section of the files)
SHARED = (TIMING, RUNTIME)
FIN_LIMIT = Group(ActuatorParams, include=("limit_rad",))
TELEMETRY = Group(TelemetryParams, prefix="telemetry.")
SAFETY = Group(SupervisorParams, prefix="safety.")
DESIGN_MODEL = Group(RocketParams, prefix="model.")
NONLINEAR = Group(NonlinearBodyParams, prefix="nonlinear.")
PROFILE = Group(FlightProfileParams, prefix="profile.")
SCHEDULE = Group(ScheduleParams, prefix="schedule.")

NODES: dict[str, tuple[Group, ...]] = {
    "plant": (*SHARED, Group(LoopParams, include=("body",)), Group(PlantRunParams), Group(RocketParams),
              NONLINEAR, PROFILE),
    "actuator": (*SHARED, Group(ActuatorParams)),
    "sensor": (*SHARED, Group(SensorParams), Group(ImuParams)),
    "controller": (*SHARED, FIN_LIMIT, Group(DMPCParams), DESIGN_MODEL, Group(ExplicitGainsParams),
                   TELEMETRY, SAFETY, SCHEDULE),
    "compensator": (*SHARED, FIN_LIMIT, Group(CompensatorParams), TELEMETRY, SAFETY, SCHEDULE),
    "reference": (*SHARED, Group(ReferenceParams), Group(ReferenceRunParams)),
    "recorder": (Group(RecorderParams),),
    "replay": (Group(ReplayParams),),
    "live": (Group(LiveParams),),
}
assert set(NODES) == set(NODE_KINDS), "every node kind has its parameter groups"


@dataclass(frozen=True)
class ParamEntry:
    ros_name: str
    group: Group
    field: dataclasses.Field

    @property
    def runtime(self) -> bool:
        return bool(self.field.metadata["runtime"])


def entries(node: str) -> dict[str, ParamEntry]:
    """ROS name -> entry for every parameter of ``node``."""
    if node not in NODES:
        raise ValueError(f"node = {node!r}: expected one of {', '.join(NODES)}")
    out: dict[str, ParamEntry] = {}
    for g in NODES[node]:
        for f in g.fields():
            out[g.prefix + f.name] = ParamEntry(g.prefix + f.name, g, f)
    return out


def shared_names() -> set[str]:
    """ROS names every loop node has (the ``/**`` section)."""
    return {f.name for g in SHARED for f in g.fields()}


class NodeConfig:
    """The validated parameters of one node: ``cfg[cls]`` (or ``cfg.group(cls, prefix)``)."""

    def __init__(self, node: str, objects: dict[Group, Params]):
        self.node = node
        self.objects = objects

    def __getitem__(self, key) -> Params:
        if isinstance(key, Group):
            return self.objects[key]
        hits = [o for g, o in self.objects.items() if g.cls is key and not g.prefix]
        if len(hits) != 1:
            raise KeyError(key)
        return hits[0]

    def group(self, cls, prefix: str = "") -> Params:
        for g, o in self.objects.items():
            if g.cls is cls and g.prefix == prefix:
                return o
        raise KeyError((cls, prefix))

    @property
    def timing(self) -> TimingParams:
        return self.objects[TIMING]

    @property
    def runtime(self) -> NodeRuntimeParams:
        return self.objects[RUNTIME]

    def values(self) -> dict[str, Any]:
        """ROS name -> value (validated, converted)."""
        return {g.prefix + f.name: getattr(o, f.name) for g, o in self.objects.items()
                for f in g.fields()}

    def replaced(self, changes: dict[str, Any]) -> NodeConfig:
        """A copy with ROS-named changes, validated (raises ParameterError)."""
        table = entries(self.node)
        per_group: dict[Group, dict[str, Any]] = {}
        for name, value in changes.items():
            e = table[name]
            per_group.setdefault(e.group, {})[e.field.name] = _plain(value)
        objects = dict(self.objects)
        for g, vals in per_group.items():
            try:
                objects[g] = self.objects[g].replace(**vals)
            except ParameterError as exc:
                raise ParameterError(g.rename(str(exc))) from None
        cfg = NodeConfig(self.node, objects)
        check_relations(cfg)
        return cfg


def validate(node: str, values: dict[str, Any]) -> NodeConfig:
    """Check ROS-named ``values`` for ``node``; raises ParameterError (one line).

    Unknown names are refused (a misspelt parameter must not be silently ignored).
    """
    table = entries(node)
    unknown = sorted(set(values) - set(table))
    if unknown:
        raise ParameterError(f"unknown parameter {', '.join(unknown)} (this node has: "
                             f"{', '.join(sorted(table))})")
    per_group: dict[Group, dict[str, Any]] = {g: {} for g in NODES[node]}
    for name, value in values.items():
        e = table[name]
        per_group[e.group][e.field.name] = _plain(value)
    cfg = NodeConfig(node, {g: g.build(v) for g, v in per_group.items()})
    check_relations(cfg)
    return cfg


def _plain(value):
    """ROS array values (array.array, list) as tuples; everything else unchanged."""
    if isinstance(value, (list, tuple)) or type(value).__name__ == "array":
        return tuple(value)
    return value


def check_relations(cfg: NodeConfig) -> None:
    """Relations between groups of one node (the physics step and the delay, the queue)."""
    if cfg.node == "actuator":
        t, a = cfg.timing, cfg[ActuatorParams]
        try:
            check_delay_grid(a.delay_s, t.dt_s)
        except ParameterError as exc:
            raise ParameterError(str(exc).replace("physics step", "physics_rate_hz -> step")) from None
        ahead = lookahead_steps(t, a.delay_s)
        if ahead + 2 > cfg.runtime.queue_depth:
            raise ParameterError(f"queue_depth = {cfg.runtime.queue_depth}: expected at least "
                                 f"{ahead + 2} ((Ts + delay_s) / physics step + 2) for this delay and rate")
    if cfg.node == "sensor":
        t, rate = cfg.timing, cfg[ImuParams].imu_rate_hz
        period = 1e9 / rate
        if abs(period - round(period)) > 1e-3 or round(period) % t.dt_ns:
            raise ParameterError(f"imu_rate_hz = {rate!r}: expected a rate whose period is a multiple of "
                                 f"the physics step {t.dt_ns * 1e-6:g} ms (physics_rate_hz = "
                                 f"{t.physics_rate_hz:g}; raise it for a faster Imu)")
    if cfg.node in ("controller", "compensator"):
        safe, limit = cfg[SAFETY].safe_command_rad, cfg[ActuatorParams].limit_rad
        if abs(safe) > limit:
            raise ParameterError(f"safety.safe_command_rad = {safe!r}: expected a value within the "
                                 f"fin limit +-{limit!r} rad (limit_rad)")
    if cfg.node == "controller":
        eg = cfg[ExplicitGainsParams]
        if eg.explicit_gains and not eg.Kxm1:
            raise ParameterError("Kxm1 = []: expected the explicit gains (one per model state) "
                                 "when explicit_gains is true")


def lookahead_steps(t: TimingParams, delay_s: float) -> int:
    """Physics steps the actuator can publish ahead of the plant in sim-time."""
    return int(math.ceil((t.Ts_ns + int(round(delay_s * 1e9))) / t.dt_ns))


def defaults(node: str) -> dict[str, Any]:
    return {name: e.field.default for name, e in entries(node).items()}

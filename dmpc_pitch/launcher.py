"""``dmpc-pitch run`` / ``launch_loop``: start the node graph, each node its own OS process.

    dmpc-pitch run [--controller dmpc|compensator] [--config FILE ...] [--sim-time|--real-time]
                   [--duration S] [--physics-rate HZ] [--param NODE:NAME:=VALUE ...]
                   [--remap FROM:=TO ...] [--record DIR] [--log-dir DIR]
                   [--rt-priority P] [--cpus LIST]

The executables are the ``ros2 run`` ones (``<prefix>/lib/dmpc_pitch/<node>``, found with
ament_index_python), or ``python -m <module>`` without an install (``config.kinds``).
The configuration is checked here first (``config.loading``, the rule the nodes apply),
so a bad value fails before anything starts. The run ends when the plant reaches the duration
(default: the reference profile's length) and exits; then every other process is stopped
(SIGINT, then SIGTERM, then SIGKILL after timeouts). Ctrl-C stops everything the same
way. Exit status: 0 run complete, 1 a node failed or the run timed out, 2 bad arguments,
130 interrupted. Each node's output goes to ``<log-dir>/<node>.log``.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from .config.kinds import COMPOSED, CONTROLLER_NODE, DEFAULT_CONFIG, NODE_KINDS, loop_nodes
from .config.paths import executable
from .config.schema import EXECUTORS, SAFETY
from .config.topics import LOOP_TOPICS, TOPICS
from .nodes.sources import SECOND_SOURCE_LINE
from .timing.placement import Placement, PlacementError, parse_cpus
from .timing.proc import ThreadStat
from .timing.proc import threads as proc_threads

RECORD_QUEUE_DEPTH = 2000       # --record: samples each loop publisher keeps (5 s at 400 Hz)
RECORDER_READY_S = 30.0         # --record: longest wait for the recorder before the loop starts
GATE_TIMEOUT_S = 30.0           # --record --sim-time: longest wait for the loop's publishers
SIM_GATE = "/pitch/true"        # ... before the recorder subscribes this (the plant then starts)
#: the plant's line at duration_s
END_OF_RUN = "end of run at t = "
#: real time: how long the plant flies on after its duration while the run stops the loop [s]
COAST_S = 5.0
PROGRESS = re.compile(r"progress t = ([0-9.]+) s\s+pitch = (-?[0-9.e+-]+) rad"
                      r".*?(?:\(([0-9.]+)x real time\))?$")
CLEAN_STOP = (0, -signal.SIGINT, -signal.SIGTERM)
#: how long a node has after SIGINT before it gets SIGTERM, and after that before SIGKILL [s]
SIGINT_WAIT_S, SIGTERM_WAIT_S = 5.0, 3.0


# --------------------------------------------------------------------------------------
# Processes
# --------------------------------------------------------------------------------------
def _die_with_parent(cmd: list[str]) -> list[str]:
    """Prefix ``cmd`` so the child gets SIGTERM if the launcher dies (PR_SET_PDEATHSIG).

    util-linux ``setpriv`` sets it and execs the command (same pid); without it the
    launcher's own clean-up is the only guard.
    """
    setpriv = shutil.which("setpriv")
    return [setpriv, "--pdeathsig", "TERM", "--", *cmd] if setpriv else cmd


def thread_report(before: dict[int, ThreadStat], after: dict[int, ThreadStat], wait_s: float,
                  most: int = 4) -> str:
    """One line: the threads that used the most CPU between two ``timing.proc.threads``
    snapshots ``wait_s`` apart (a thread that kept a CPU busy while the stop requests waited
    is the likely reason a process did not end), with their state."""
    if not after:
        return "its threads could not be read"
    used = sorted(((t.cpu_s - before.get(tid, t).cpu_s, tid, t) for tid, t in after.items()),
                  reverse=True)[:most]
    parts = [f"{t.name} {t.state} {d:.2f} s CPU {t.cpu}" for d, _, t in used]
    return (f"{len(after)} threads; most CPU in the last {wait_s:g} s (name, state, CPU time, CPU): "
            + "; ".join(parts))


@dataclass
class Managed:
    name: str
    popen: subprocess.Popen
    log_path: Path
    lines: list[str] = field(default_factory=list)   # last lines, for error reports
    reader: threading.Thread | None = None


class ProcessGroup:
    """Child processes in their own sessions, output to log files, stopped in order."""

    def __init__(self, log_dir: Path, on_line=None):
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.on_line = on_line
        self.procs: dict[str, Managed] = {}

    def start(self, name: str, cmd: list[str], env: dict, placement: Placement | None = None) -> Managed:
        """Start ``cmd``; ``placement`` (priority, CPUs) is set in the child before it runs."""
        log_path = self.log_dir / f"{name}.log"
        if placement is not None and placement.active:
            cmd = placement.command_prefix() + cmd          # checked in plan()
        popen = subprocess.Popen(_die_with_parent(cmd), stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                 stderr=subprocess.STDOUT, env=env, start_new_session=True)
        m = Managed(name, popen, log_path)
        m.reader = threading.Thread(target=self._pump, args=(m,), daemon=True)
        m.reader.start()
        self.procs[name] = m
        return m

    def _pump(self, m: Managed) -> None:
        with open(m.log_path, "w", buffering=1) as log:
            for raw in m.popen.stdout:
                line = raw.decode(errors="replace").rstrip("\n")
                log.write(line + "\n")
                m.lines.append(line)
                del m.lines[:-20]
                if self.on_line is not None:
                    self.on_line(m.name, line)

    def exited(self) -> dict[str, int]:
        return {n: m.popen.returncode for n, m in self.procs.items() if m.popen.poll() is not None}

    def alive(self) -> list[str]:
        return [n for n, m in self.procs.items() if m.popen.poll() is None]

    def stop(self, names: list[str], t_int: float = SIGINT_WAIT_S, t_term: float = SIGTERM_WAIT_S) -> None:
        """SIGINT, then SIGTERM after ``t_int`` s, then SIGKILL after ``t_term`` s (a process
        still there for SIGKILL first has its threads reported: ``thread_report``)."""
        at_term: dict[str, dict] = {}
        for sig, wait_s in ((signal.SIGINT, t_int), (signal.SIGTERM, t_term), (signal.SIGKILL, 5.0)):
            running = [self.procs[n] for n in names if self.procs[n].popen.poll() is None]
            if not running:
                break
            for m in running:
                if sig == signal.SIGTERM:
                    at_term[m.name] = proc_threads(m.popen.pid)
                elif sig == signal.SIGKILL:
                    print(f"[run] {m.name} (pid {m.popen.pid}) did not end on SIGINT or SIGTERM; "
                          f"{thread_report(at_term.get(m.name, {}), proc_threads(m.popen.pid), t_term)}",
                          file=sys.stderr, flush=True)
            for m in running:
                try:
                    os.killpg(m.popen.pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + wait_s
            for m in running:
                try:
                    m.popen.wait(max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass
        for n in names:
            r = self.procs[n].reader
            if r is not None:
                r.join(timeout=2.0)

    def stop_all(self, last: tuple[str, ...] = ("recorder",)) -> None:
        """The controllers first, while their telemetry still flows (a plant or sensor that
        stopped first would trip their watchdog: a false ERROR at every stop; the actuator
        holds the last command meanwhile), then the other nodes, the recorder last."""
        controllers = [n for n in self.procs if n in CONTROLLER_NODE.values()]
        self.stop(controllers)
        self.stop([n for n in self.procs if n not in last and n not in controllers])
        self.stop([n for n in self.procs if n in last], t_int=15.0)


# --------------------------------------------------------------------------------------
# The run
# --------------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--controller", choices=sorted(CONTROLLER_NODE), default=None,
                        help="which controller closes the loop (default: the one the --config files "
                             "configure, else dmpc)")
    parser.add_argument("--config", action="append", default=[], metavar="FILE",
                        help="params file(s) layered on <controller>_nominal.yaml, later ones win; "
                             "a bare name is looked up in the package's config/ (e.g. "
                             "corner_a0.6_d1.4.yaml)")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--sim-time", dest="sim_time", action="store_true", default=True,
                      help="simulated time, the plant drives /clock, lockstep (default)")
    mode.add_argument("--real-time", dest="sim_time", action="store_false",
                      help="wall-clock timers")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="seconds of (simulated) time; default: the reference profile's length")
    parser.add_argument("--physics-rate", type=float, default=None, metavar="HZ",
                        help="physics exchange rate for every node (default from the config, 400)")
    parser.add_argument("--executor", choices=EXECUTORS, default=None,
                        help="how every node waits for work (default from the config)")
    parser.add_argument("--param", action="append", default=[], metavar="NODE:NAME:=VALUE",
                        help="override one node's parameter (repeatable)")
    parser.add_argument("--remap", action="append", default=[], metavar="FROM:=TO",
                        help="topic remap given to every node, e.g. imu:=/telemetry/imu")
    parser.add_argument("--record", metavar="DIR", default=None,
                        help="also run the recorder, writing an MCAP recording into DIR")
    parser.add_argument("--live", nargs="?", type=int, const=8765, default=None, metavar="PORT",
                        help="also run the live node: the loop in Foxglove on ws://127.0.0.1:PORT "
                             "(default 8765; docs/foxglove.md)")
    parser.add_argument("--log-dir", metavar="DIR", default=None,
                        help="where each node's output goes (default: a new temporary directory)")
    parser.add_argument("--stats-dir", metavar="DIR", default=None,
                        help="each node writes its timing statistics (JSON) here at the end")
    parser.add_argument("--timeout", type=float, default=None, metavar="S",
                        help="wall-clock limit of the run (default: generous, from the duration)")
    parser.add_argument("--rt-priority", type=int, default=None, metavar="P",
                        help="run the loop's nodes (not the recorder or live view) with the SCHED_RR "
                             "real-time policy at priority P (1-99; needs permission)")
    parser.add_argument("--cpus", default=None, metavar="LIST",
                        help="pin the loop's nodes to these CPUs (e.g. 1, 0,1, 0-1)")
    parser.add_argument("--quiet", action="store_true", help="no progress lines, no node warnings")
    parser.add_argument("--namespace", default=None, metavar="NS",
                        help="the whole loop in ROS namespace NS: its nodes /NS/<node>, its topics "
                             "/NS/<topic> (/clock and /diagnostics too); the recorder and the live "
                             "view follow it (the recording keeps the loop's own topic names)")
    parser.add_argument("--sim-process", action="store_true",
                        help="run the simulator side (actuator, sensor, plant nodes) in one process on "
                             "one executor (the 'simulator' executable; each stays its own node), the "
                             "controller and the reference in their own")
    parser.add_argument("--shared-domain", action="store_true",
                        help="run even where the loop's nodes see a second publisher on their inputs "
                             "at the start (by default that stops the run: another loop on this ROS "
                             "domain; docs/security.md)")


@dataclass
class Plan:
    nodes: list[str]
    commands: dict[str, list[str]]
    duration_s: float | None
    env: dict
    law: str = "dmpc"
    files: list = field(default_factory=list)
    placement: Placement = field(default_factory=Placement)
    placed: tuple = ()               # the nodes ``placement`` applies to
    temp_dir: Path | None = None     # --namespace: the params files made for the run (removed after)
    plant: str = "plant"             # the process the plant runs in (--sim-process: 'simulator')


class UsageError(Exception):
    """Bad arguments or configuration: one line, exit 2."""


#: a ROS namespace (rcl's rule): '/'-separated tokens of letters, digits and '_', none
#: empty or starting with a digit
NAMESPACE = re.compile(r"(/[A-Za-z_][A-Za-z0-9_]*)+")


def namespace_of(text: str | None) -> str:
    """``--namespace`` as an absolute ROS namespace ('' for none); UsageError if it is not one."""
    if not text:
        return ""
    ns = "/" + text.strip("/")
    if not NAMESPACE.fullmatch(ns):
        raise UsageError(f"--namespace {text!r}: not a ROS namespace (expected names of letters, digits "
                         f"and '_' separated by '/', none starting with a digit)")
    return ns


def _write_yaml(path: Path, sections: dict) -> Path:
    import yaml

    path.write_text(yaml.safe_dump({k: {"ros__parameters": v} for k, v in sections.items()},
                                   sort_keys=False))
    return path


def namespaced_params_file(path, ns: str, out: Path) -> Path:
    """A copy of a params file for nodes in namespace ``ns``: a section of a node by name
    (``controller:``, ``/controller:``) becomes ``/ns/controller:``; wildcard sections
    (``/**``, ``/**/x``) are kept. rcl and this package match a section against the node's
    fully qualified name, so ``controller:`` names only the root namespace's controller."""
    import yaml

    doc = yaml.safe_load(Path(path).read_text()) or {}
    moved = {(k if "*" in k else f"{ns}/{k.lstrip('/')}"): v for k, v in doc.items()}
    out.write_text(yaml.safe_dump(moved, sort_keys=False))
    return out


def plan(args) -> Plan:
    """Commands, duration and environment of a run; checks the configuration."""
    from .config.loading import check_lockstep_imu, choose_law, loop_configs, parse_param_option
    from .config.paths import resolve_config
    from .config.schema import ImuParams
    from .core.params import ParameterError
    from .core.reference import ReferenceParams

    try:
        user_files = [resolve_config(n) for n in args.config]
    except FileNotFoundError as exc:
        raise UsageError(str(exc)) from None
    try:
        law = choose_law(user_files, args.controller)
    except ParameterError as exc:
        raise UsageError(str(exc)) from None
    nominal = resolve_config(DEFAULT_CONFIG[law])
    files = [nominal] + [f for f in user_files if f != nominal]
    nodes = loop_nodes(law)
    overrides: dict[str, dict] = {}
    for text in args.param:
        try:
            node, name, value = parse_param_option(text)
        except ParameterError as exc:
            raise UsageError(str(exc)) from None
        if node not in nodes:
            where = ("is not in this run" if node in NODE_KINDS else "is not a node of the package")
            raise UsageError(f"--param {text!r}: node {node!r} {where} (the {law} loop runs: "
                             f"{', '.join(nodes)})")
        overrides.setdefault(node, {})[name] = value
    shared = {}
    if args.physics_rate is not None:
        shared["physics_rate_hz"] = float(args.physics_rate)
    if args.executor is not None:
        shared["executor"] = args.executor
    if args.record:
        # transient-local history the recorder gets when it matches late (real time: what
        # was sent during discovery) or falls behind (sim time: it is outside the lockstep)
        # (docs/recording.md, "Complete from the first message")
        shared["queue_depth"] = RECORD_QUEUE_DEPTH
    try:
        configs = loop_configs(files, law, overrides, shared)
        if args.sim_time:
            check_lockstep_imu(configs["sensor"][ImuParams].imu_rate_hz, configs["plant"].timing.Ts_ns)
    except ParameterError as exc:
        raise UsageError(f"bad parameter: {exc}") from None
    duration = args.duration
    if duration is None:
        ref = configs["reference"][ReferenceParams].duration_s
        duration = ref if ref > 0 else None
    elif not duration > 0:
        raise UsageError(f"--duration {duration}: expected > 0 s")
    if args.stats_dir:
        Path(args.stats_dir).mkdir(parents=True, exist_ok=True)
    for r in args.remap:
        if ":=" not in r:
            raise UsageError(f"--remap {r!r}: expected FROM:=TO, e.g. imu:=/telemetry/imu")
    ns = namespace_of(getattr(args, "namespace", None))
    # the loop's nodes: their namespace (relative topic names follow it) and the two absolute
    # topics; the recorder and the live view name the loop's topics absolutely: each remapped
    absolute = (TOPICS["clock"].name, TOPICS["diagnostics"].name)
    loop_remaps = [f"__ns:={ns}"] + [f"{t}:={ns}{t}" for t in absolute] if ns else []
    tool_remaps = [f"{t}:={ns}{t}" for t in LOOP_TOPICS] if ns else []
    commands = {}
    ns_dir = Path(tempfile.mkdtemp(prefix="dmpc_pitch_ns_")) if ns else None
    node_files = [namespaced_params_file(f, ns, ns_dir / f"{i}_{Path(f).name}")
                  for i, f in enumerate(files)] if ns else files
    common = []                                        # every loop node's: files, mode, shared values
    for f in node_files:
        common += ["--params-file", str(f)]
    common += ["-p", f"use_sim_time:={'true' if args.sim_time else 'false'}"]
    for name, value in shared.items():
        common += ["-p", f"{name}:={ros_param_value(value)}"]
    remaps = [x for r in [*loop_remaps, *args.remap] for x in ("-r", r)]
    own_args: dict[str, list[str]] = {}
    for node in nodes:
        cmd = []
        own = dict(overrides.get(node, {}))          # this node's own values, over its files'
        if node == "plant":
            if duration is not None:
                own["duration_s"] = float(duration)
                if not args.sim_time:     # flies on past the end until stop_all has stopped the controllers
                    own["coast_s"] = COAST_S
            if args.record and args.sim_time:     # the recorder's gate (below), then t = 0
                own.update(wait_subscribers=1, wait_timeout_s=RECORDER_READY_S + GATE_TIMEOUT_S)
        if args.stats_dir:
            own["stats_path"] = str(Path(args.stats_dir).resolve() / (node + ".json"))
        if ns:      # '-p node:name:=' names a node of the root namespace (rcl takes no '/' there)
            cmd += ["--params-file", str(_write_yaml(ns_dir / f"{node}.yaml", {f"{ns}/{node}": own}))]
        else:
            for name, value in own.items():
                cmd += ["-p", f"{node}:{name}:={ros_param_value(value)}"]
        own_args[node] = cmd
    sim = COMPOSED["simulator"] if getattr(args, "sim_process", False) else None
    composed = sim.nodes if sim else ()
    for node in nodes:
        if node not in composed:
            commands[node] = executable(node) + ["--ros-args", *common, *own_args[node], *remaps]
    if sim:            # one process where the plant was (last): the others' nodes first
        commands[sim.name] = executable(sim.name) + [
            "--ros-args", *common, *(a for n in composed for a in own_args[n]), *remaps]
        nodes = [n for n in nodes if n not in composed] + [sim.name]
    placed = tuple(nodes)
    if args.record:
        Path(args.record).mkdir(parents=True, exist_ok=True)
        commands["recorder"] = executable("recorder") + [
            "--ros-args", "-p", f"output_dir:={Path(args.record).resolve()}",
            "-p", f"use_sim_time:={'true' if args.sim_time else 'false'}"] + \
            [x for r in [*tool_remaps, *args.remap] for x in ("-r", r)]
        if args.sim_time:
            # /pitch/true (the plant's start) is subscribed once every other publisher of the
            # loop has matched: nothing arrives late, the file is in time order
            diag = configs[CONTROLLER_NODE[law]][SAFETY].diagnostics_period_s > 0
            waited = [t for t in LOOP_TOPICS if t != SIM_GATE and (diag or t != TOPICS["diagnostics"].name)]
            commands["recorder"] += ["-p", f"start_gate:={SIM_GATE}",
                                     "-p", f"wait_publishers:={ros_param_value(waited)}",
                                     "-p", f"gate_timeout_s:={GATE_TIMEOUT_S!r}"]
        nodes = ["recorder"] + nodes
    if args.live is not None:           # first: serving before the loop starts (a client can connect)
        commands["live"] = executable("live") + [
            "--ros-args", "-p", f"port:={args.live}",
            "-p", f"use_sim_time:={'true' if args.sim_time else 'false'}"] + \
            [x for r in [*tool_remaps, *args.remap] for x in ("-r", r)]
        nodes = ["live"] + nodes
    try:
        placement = Placement(getattr(args, "rt_priority", None),
                              parse_cpus(args.cpus) if getattr(args, "cpus", None) else None)
        placement.check()
    except PlacementError as exc:
        raise UsageError(str(exc)) from None
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
    return Plan(nodes=nodes, commands=commands, duration_s=duration, env=env, law=law, files=files,
                placement=placement, placed=placed, temp_dir=ns_dir,
                plant=sim.name if sim else "plant")


def ros_param_value(v) -> str:
    """A Python value as a ``-p name:=value`` string (bools lower case, lists bracketed)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(ros_param_value(x) for x in v) + "]"
    return str(v)


def started_pids(line: str) -> dict[str, int]:
    """node -> pid from a line of ``run``'s output: ``[run] started NODE (pid N)``, or with
    ``--quiet`` every node in one ``[run] started A (pid N), B (pid M), ...`` line."""
    if not line.startswith("[run] started "):
        return {}
    return {m.group(1): int(m.group(2)) for m in re.finditer(r"(\w+) \(pid (\d+)\)", line)}


#: how long after the plant (the last loop node started) is up a second publisher stops the
#: run (``--shared-domain``): every node has looked at the graph at least twice by then
SHARED_CHECK_S = 4.0
#: a line of the plant node's logger (rcl names it <namespace, dots for slashes>.plant)
PLANT_LOGGER = re.compile(r"\] \[(?:[\w.]+\.)?plant\]: ")
#: the plant's line at the end of its start-up
PLANT_READY = re.compile(r"\]: plant \(.*CLalpha x")


class _Progress:
    def __init__(self, duration_s: float | None, quiet: bool, sim: bool, shared_domain: bool = False,
                 plant: str = "plant"):
        self.duration_s, self.quiet, self.sim = duration_s, quiet, sim
        self.plant = plant                     # the process the plant runs in
        self.t0 = time.monotonic()
        self.last_print = 0.0
        self.sim_t = 0.0
        self.lock = threading.Lock()
        self.ended = threading.Event()         # real time: the plant said "end of run"
        self.shared_domain = shared_domain
        self.check_until = math.inf            # the start: until SHARED_CHECK_S after the plant is up
        self.second_source: str | None = None  # what a node saw there

    def on_line(self, name: str, line: str) -> None:
        # the plant's own lines (in a composition, those its logger names: plant, or NS.plant)
        is_plant = name == self.plant and (name == "plant" or PLANT_LOGGER.search(line) is not None)
        if not self.shared_domain and self.second_source is None and time.monotonic() < self.check_until:
            m = SECOND_SOURCE_LINE.search(line)
            if m:
                self.second_source = f"{name}: {m.group(0)}"
            elif is_plant and self.check_until == math.inf and PLANT_READY.search(line):
                self.check_until = time.monotonic() + SHARED_CHECK_S
        if is_plant and not self.sim and END_OF_RUN in line:
            self.ended.set()
            return
        m = PROGRESS.search(line) if is_plant else None
        if m:
            with self.lock:
                self.sim_t = float(m.group(1))
                now = time.monotonic()
                if not self.quiet and now - self.last_print >= 2.0:
                    self.last_print = now
                    total = f" / {self.duration_s:g}" if self.duration_s else ""
                    speed = f"  {float(m.group(3)):.1f}x real time" if m.group(3) else ""
                    print(f"[run] t = {self.sim_t:.1f}{total} s  pitch = {float(m.group(2)):+.4f} rad"
                          f"{speed}", flush=True)
            return
        if ("[WARN]" in line or "[ERROR]" in line or "[FATAL]" in line) and not self.quiet:
            print(f"[{name}] {line}", flush=True)


def _recorder_ready(ln: str) -> bool:
    return ln.startswith("[INFO]") and "recording " in ln and " to " in ln


LIVE_READY = re.compile(r"serving \d+ of \d+ topics on (ws://\S+) .*ready")


def _wait_ready(m: Managed, timeout_s: float, stop, ready=_recorder_ready) -> str | None:
    """Until a line of ``m`` is ``ready`` (the recorder: its 'recording ... to FILE' line),
    ``m`` has exited (the run loop reports it), ``stop()`` or ``timeout_s``; the line."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and m.popen.poll() is None and not stop():
        line = next((ln for ln in list(m.lines) if ready(ln)), None)
        if line is not None:
            return line
        time.sleep(0.05)
    return None


#: ``run``'s exit status when the loop flew to its end in real time but its recorder ended
#: before (disk full, killed): the flight is not stopped for its logger, the status says it
RECORDING_LOST_STATUS = 3


def run(args) -> int:
    try:
        p = plan(args)
    except UsageError as exc:
        print(f"dmpc-pitch run: {exc}", file=sys.stderr)
        return 2
    temp_logs = not args.log_dir            # a folder of our own: removed after a clean run
    log_dir = Path(args.log_dir) if args.log_dir else Path(tempfile.mkdtemp(prefix="dmpc_pitch_run_"))
    progress = _Progress(p.duration_s, args.quiet, args.sim_time, getattr(args, "shared_domain", False),
                         p.plant)
    group = ProcessGroup(log_dir, on_line=progress.on_line)
    timeout = args.timeout
    if timeout is None:
        d = p.duration_s or 0.0
        timeout = (60.0 + 5.0 * d) if args.sim_time else (30.0 + 1.5 * d)
    if p.duration_s is None:
        timeout = float("inf")
    interrupted = []

    def on_signal(signum, frame):
        interrupted.append(signum)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    mode = "sim-time" if args.sim_time else "real time"
    extra = "".join(f"; --config {Path(f).name}" for f in p.files[1:]) + \
        "".join(f"; --param {t}" for t in args.param)
    if p.placement.active:
        extra += f"; {', '.join(p.placed)} at {p.placement.describe()}"
    print(f"[run] {p.law} loop, {mode}, "
          f"{'until stopped' if p.duration_s is None else f'{p.duration_s:g} s'}{extra}; logs in {log_dir}",
          flush=True)
    status, why = 0, "run complete"
    recording_lost: str | None = None      # real time: the recorder ended, the flight went on
    try:
        for node in p.nodes:
            m = group.start(node, p.commands[node], p.env, p.placement if node in p.placed else None)
            if not args.quiet:
                print(f"[run] started {node} (pid {m.popen.pid})", flush=True)
            if node == "recorder":      # subscribed before any loop node publishes
                _wait_ready(m, RECORDER_READY_S, lambda: bool(interrupted))
            if node == "live":          # serving before the loop starts: a client sees the start
                line = _wait_ready(m, RECORDER_READY_S, lambda: bool(interrupted), LIVE_READY.search)
                if line is not None and not args.quiet:
                    print(f"[run] live view on {LIVE_READY.search(line).group(1)} (Foxglove: open "
                          "connection, Foxglove WebSocket); the loop starts now", flush=True)
        if args.quiet:                  # one line (the tools that watch the processes read it)
            print("[run] started " + ", ".join(f"{n} (pid {m.popen.pid})" for n, m in group.procs.items()),
                  flush=True)
        start = time.monotonic()
        while True:
            if interrupted:
                status, why = 130, "interrupted"
                break
            if progress.second_source is not None:
                status, why = 1, (f"stopped at the start: another loop on ROS domain "
                                  f"{p.env.get('ROS_DOMAIN_ID', '0')}? {progress.second_source} "
                                  "(or the nodes of a killed run, not yet gone from the graph); "
                                  "--shared-domain runs anyway")
                break
            done = group.exited()
            if (p.plant in done and done[p.plant] == 0) or (progress.ended.is_set() and p.plant not in done):
                break             # real time: the plant flies on (coast_s) while stop_all stops the loop
            if ("recorder" in done and recording_lost is None and not args.sim_time
                    and len(done) == 1):
                recording_lost = _recording_lost(group.procs["recorder"], progress.sim_t)
                print(f"[run] RECORDING STOPPED: {recording_lost}; the loop flies on to its end "
                      f"(exit status {RECORDING_LOST_STATUS})", file=sys.stderr, flush=True)
            failed = {n: rc for n, rc in done.items() if not (n == "recorder" and recording_lost)}
            if failed:
                n, rc = next(iter(failed.items()))
                status, why = 1, f"{n} exited with status {rc}"
                break
            if time.monotonic() - start > timeout:
                status, why = 1, f"the run did not finish within {timeout:g} s"
                break
            progress.ended.wait(0.1)
        if status == 0 and args.sim_time:
            time.sleep(0.5)      # let the last samples reach the controller and the recorder
    finally:
        group.stop_all()
        for s, h in old.items():
            signal.signal(s, h)
        if p.temp_dir is not None:
            shutil.rmtree(p.temp_dir, ignore_errors=True)
    bad = {n: m.popen.returncode for n, m in group.procs.items()
           if m.popen.returncode not in CLEAN_STOP and not why.startswith(n + " ")
           and not (n == "recorder" and recording_lost)}
    if bad and status in (0, 130):
        status, why = 1, ", ".join(f"{n} ended with status {rc}" for n, rc in bad.items())
    if status == 1:
        for n, m in group.procs.items():
            if m.popen.returncode not in CLEAN_STOP:
                tail = next((ln for ln in reversed(m.lines) if ln.strip()), "")
                print(f"[run] {n}: status {m.popen.returncode}; last line: {tail}", file=sys.stderr)
    left = group.alive()
    if left:
        status, why = 1, f"{why}; still running: {', '.join(left)}"
    if recording_lost and status == 0:
        status, why = RECORDING_LOST_STATUS, f"run complete, but the recording stopped: {recording_lost}"
    if "recorder" in group.procs:
        _report_recording(group.procs["recorder"])
    where = f"logs in {log_dir}"
    if temp_logs and status == 0:
        shutil.rmtree(log_dir, ignore_errors=True)
        where = "node logs removed (--log-dir DIR keeps them)"
    print(f"[run] {why} (t = {progress.sim_t:g} s); {where}",
          file=sys.stderr if status else sys.stdout, flush=True)
    return status


def _recording_lost(m: Managed, t_s: float) -> str:
    """What the run says once when its recorder ended before it: when, status, last line."""
    tail = next((ln for ln in reversed(m.lines) if ln.strip()), "")
    return f"recorder exited with status {m.popen.returncode} at t = {t_s:g} s (last line: {tail.strip()})"


def _report_recording(m: Managed) -> None:
    """The recording's path and the recorder's own summary line (complete, or what is missing)."""
    text = m.log_path.read_text(errors="replace") if m.log_path.exists() else ""
    summary = [ln for ln in text.splitlines() if "wrote " in ln and "messages" in ln]
    started = re.search(r"recording \d+ topics to (\S+)", text)
    if summary:
        print(f"[run] recorder: {summary[-1].split('] ', 2)[-1].split(': ', 1)[-1]}", flush=True)
    elif started:
        print(f"[run] recording {started.group(1)} (the recorder wrote no summary: "
              f"dmpc-pitch finish-bag {started.group(1)})", flush=True)


def main(argv: list[str] | None = None) -> int:
    from .cli import verb_main

    return verb_main("dmpc_pitch.launcher", argv)


if __name__ == "__main__":
    sys.exit(main())

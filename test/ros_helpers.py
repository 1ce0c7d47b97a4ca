"""Shared helpers for tests that start ROS 2 node processes (reuse them in your tests).

- ``ros_domain`` fixture / ``free_domain()``: a ROS_DOMAIN_ID (150-229) no other test on
  this machine holds (an flock'ed file per domain in /tmp), loopback discovery only.
- ``procs`` fixture: a ``Procs`` group; ``procs.start(name, exe, *ros_args)`` runs an
  executable of the ros2-run layout (``launcher.executable``) in that domain with its
  output in ``tmp_path/<name>.log``; at the end every process is stopped (SIGINT, SIGTERM,
  SIGKILL) and the test fails if one is left.
- ``Observer``: an rclpy node of the test process, in its own context on the test's
  domain, that collects messages (reliable, transient-local, keep-all: nothing is lost).
- ``run_loop(...)``: the whole loop in sim-time for a few seconds, observed (the simulator side
  in one process unless ``sim_process=False``).

Example::

    from ros_helpers import procs, ros_domain, run_loop   # noqa: F401 (fixtures)

    def test_x(procs):
        data = run_loop(procs, "dmpc", duration_s=2.0)
        assert data.commands.size == 201
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import random
import re
import signal
import subprocess
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from checkout import ROOT

from dmpc_pitch.config.kinds import COMPOSED, CONTROLLER_NODE, DEFAULT_CONFIG
from dmpc_pitch.launcher import ros_param_value

PREFIX = ROOT / "install" / "dmpc_pitch"
DOMAINS = range(150, 230)
LOCK_DIR = Path(tempfile.gettempdir()) / "dmpc_pitch_domains"


def alive(pid: int) -> bool:
    """Whether process ``pid`` runs (a zombie, exited but not yet reaped, does not)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def ensure_ament_prefix() -> None:
    """Make ament_index_python find this repo's install (``make install``) and the venv."""
    parts = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    for p in (str(ROOT / ".venv"), str(PREFIX)):
        if Path(p).is_dir() and p not in parts:
            parts.insert(0, p)
    os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join(parts)


ensure_ament_prefix()


@contextlib.contextmanager
def free_domain():
    """Hold a ROS_DOMAIN_ID no other cooperating test process holds."""
    LOCK_DIR.mkdir(exist_ok=True)
    ids = list(DOMAINS)
    random.shuffle(ids)
    for d in ids:
        f = open(LOCK_DIR / f"{d}.lock", "w")   # noqa: SIM115 - held until release
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        try:
            yield d
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)
            f.close()
        return
    raise RuntimeError(f"no free ROS domain in {DOMAINS.start}-{DOMAINS.stop - 1}")


@pytest.fixture
def ros_domain():
    with free_domain() as d:
        yield d


def ros_env(domain: int, log_dir: Path | None = None) -> dict:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               OPENBLAS_NUM_THREADS="1", PYTHONUNBUFFERED="1", RCUTILS_COLORIZED_OUTPUT="0")
    if log_dir is not None:
        env["ROS_LOG_DIR"] = str(log_dir / "ros_log")
    return env


class Procs:
    """Node processes of one test (see module doc)."""

    def __init__(self, domain: int, log_dir: Path):
        from dmpc_pitch.launcher import ProcessGroup

        self.domain = domain
        self.log_dir = Path(log_dir)
        self.group = ProcessGroup(self.log_dir)
        self.env = ros_env(domain, self.log_dir)

    def start(self, name: str, exe: str, *ros_args: str):
        from dmpc_pitch.launcher import executable

        return self.group.start(name, executable(exe) + list(ros_args), self.env)

    def wait_line(self, name: str, pattern: str, timeout: float = 60.0) -> str:
        """Wait until the output of ``name`` has a line matching ``pattern``."""
        m = self.group.procs[name]
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            exited = m.popen.poll() is not None
            # the whole output (the log file), not the last lines: a busy node may have
            # printed many lines after the one looked for before this thread looks
            text = m.log_path.read_text(errors="replace") if m.log_path.exists() else ""
            for line in text.splitlines():
                if rx.search(line):
                    return line
            if exited:
                break
            time.sleep(0.05)
        raise AssertionError(f"{name}: no line matching {pattern!r}; output:\n{self.output(name)}")

    def wait_exit(self, name: str, timeout: float) -> int:
        popen = self.group.procs[name].popen
        try:
            return popen.wait(timeout)
        except subprocess.TimeoutExpired:
            # where it is: the node prints every thread's stack on SIGUSR1 (nodes/entry.py)
            try:
                os.kill(popen.pid, signal.SIGUSR1)
                self.wait_line(name, r"most recent call first", timeout=10.0)
            except (OSError, AssertionError):
                pass
            raise AssertionError(f"{name} still running after {timeout} s; output:\n"
                                 f"{self.output(name)}") from None

    def output(self, name: str) -> str:
        m = self.group.procs[name]
        if m.reader is not None:
            m.reader.join(timeout=2.0)
        return m.log_path.read_text() if m.log_path.exists() else ""

    def stop(self, *names: str) -> dict[str, int]:
        names = names or tuple(self.group.procs)
        self.group.stop(list(names))
        return {n: self.group.procs[n].popen.returncode for n in names}

    def close(self) -> list[str]:
        self.group.stop_all()
        return self.group.alive()


@pytest.fixture
def procs(ros_domain, tmp_path):
    p = Procs(ros_domain, tmp_path)
    yield p
    left = p.close()
    assert not left, f"processes left running: {left}"


# --------------------------------------------------------------------------------------
# Observer
# --------------------------------------------------------------------------------------
class Observer:
    """Collects messages on a domain from the test process (own rclpy context)."""

    def __init__(self, domain: int, topics: dict[str, type], name: str = "test_observer"):
        import rclpy
        from rclpy.experimental import EventsExecutor
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node(name, context=self.ctx)
        qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.types = topics
        self.data: dict[str, list] = {t: [] for t in topics}
        self.subs = [self.node.create_subscription(typ, topic, self._cb(topic), qos, raw=True)
                     for topic, typ in topics.items()]
        self.executor = EventsExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _cb(self, topic):
        store = self.data[topic]
        return store.append

    def _spin(self):
        while not self._stop.is_set() and self.ctx.ok():
            self.executor.spin_once(timeout_sec=0.05)

    def messages(self, topic: str) -> list:
        from rclpy.serialization import deserialize_message

        return [deserialize_message(b, self.types[topic]) for b in list(self.data[topic])]

    def count(self, topic: str) -> int:
        return len(self.data[topic])

    def close(self):
        self._stop.set()
        self.thread.join(timeout=5.0)
        self.executor.shutdown()
        self.node.destroy_node()
        self.ctx.try_shutdown()


def wait_for(pred, timeout: float, what: str, interval: float = 0.05):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


# --------------------------------------------------------------------------------------
# The loop in sim-time, observed
# --------------------------------------------------------------------------------------
@dataclass
class LoopData:
    """Per controller tick k (t_k = k Ts), as the offline SimResult."""

    t_s: np.ndarray
    pitch_rad: np.ndarray          # /pitch/true at t_k
    pitch_meas_rad: np.ndarray     # Imu k, paper signs
    rate_meas_rad_s: np.ndarray
    command_rad: np.ndarray        # k-th /fin/command
    imu_stamps_ns: np.ndarray
    n_true: int                    # /pitch/true messages the observer has (a prefix of the stream)
    n_steps: int                   # states the plant published (its own count, stats "steps")
    wall_s: float                  # plant start -> exit

    @property
    def n_pitch_ticks(self) -> int:
        """How many ticks of ``pitch_rad`` the observer has (all, unless it fell behind)."""
        return self.pitch_rad.size


CONTROLLER_EXE = CONTROLLER_NODE
#: history depth of the loop topics in ``run_loop`` (every sample of a run of ~20 s)
QUEUE_DEPTH = 10000


def loop_files(controller: str, config: list[str] | None = None) -> list[str]:
    from dmpc_pitch.config.paths import resolve_config

    return [str(resolve_config(c)) for c in (config or [DEFAULT_CONFIG[controller]])]


def loop_configs(controller: str, config: list[str] | None = None, params: dict | None = None):
    """node -> NodeConfig the nodes of ``run_loop`` get (same files, same overrides)."""
    from dmpc_pitch.config.loading import loop_configs as configs

    return configs(loop_files(controller, config), controller, params)


def offline_supervised(controller: str, duration_s: float, config: list[str] | None = None,
                       params: dict | None = None):
    """sim.supervised.simulate_supervised (the node's path, the sensor's Imu rate) for the
    same configuration as ``run_loop``."""
    from dmpc_pitch.config.build import scenario_from_configs
    from dmpc_pitch.config.schema import SAFETY, TELEMETRY, ImuParams
    from dmpc_pitch.sim.supervised import simulate_supervised

    cfgs = loop_configs(controller, config, params)
    ctl = cfgs[CONTROLLER_EXE[controller]]
    sc = scenario_from_configs(cfgs, CONTROLLER_EXE[controller])
    res, _ = simulate_supervised(sc, cfgs["sensor"][ImuParams].imu_rate_hz, duration_s,
                                 supervisor=ctl[SAFETY], telemetry=ctl[TELEMETRY])
    return res


def offline(controller: str, duration_s: float, config: list[str] | None = None,
            params: dict | None = None):
    """sim.closed_loop.simulate for the same configuration as ``run_loop``."""
    from dmpc_pitch.config.build import scenario_from_configs
    from dmpc_pitch.sim.closed_loop import simulate

    sc = scenario_from_configs(loop_configs(controller, config, params), CONTROLLER_EXE[controller])
    return simulate(sc, duration_s=duration_s)


def run_loop(procs: Procs, controller: str, duration_s: float, config: list[str] | None = None,
             params: dict[str, dict] | None = None, remaps: list[str] = (),
             imu_topic: str = "/imu", timeout: float = 120.0, sim_process: bool = True,
             graph: dict | None = None) -> LoopData:
    """Start the five nodes in sim-time, run ``duration_s``, return the observed ticks.

    ``sim_process`` (default): the actuator, sensor and plant nodes in one process (the
    ``simulator`` executable, ``dmpc-pitch run --sim-process``), the controller and the
    reference in theirs: the same loop to the bit (test_graph.py::test_two_runs_are_identical)
    for two process start-ups less per run; False: five processes, as ``dmpc-pitch run``.

    The 100 Hz topics come from processes that are still running when the plant has
    exited (composed: the simulator process ends once every reader has acknowledged the
    sensor's last Imu), so the observer waits for all of them. /pitch/true comes from the plant,
    whose writer goes away with it: an observer that fell behind on a loaded machine
    may keep only a prefix of that stream (reliable delivery is in order), so
    ``pitch_rad`` holds the ticks it has, and the plant's own count of published states
    is ``n_steps``.

    ``graph`` (a dict): filled with ``clock_readers``, the nodes that read /clock, taken once
    the graph shows the simulator side's inputs and the controller's and reference's clock.
    """
    import json

    from sensor_msgs.msg import Imu
    from std_msgs.msg import Float64

    from dmpc_pitch.core.telemetry import TelemetryFilter, TelemetryParams
    from dmpc_pitch.nodes.msgs import imu_sample, stamp_ns

    exe = CONTROLLER_EXE[controller]
    files = loop_files(controller, config)
    params = {k: dict(v) for k, v in (params or {}).items()}
    params.setdefault("plant", {}).update(duration_s=float(duration_s), wait_subscribers=1)
    # the observer is not in the lockstep: a writer keeps this many samples for it, so a
    # test process that falls behind on a loaded machine still gets every one
    for node in ("plant", "actuator", "sensor", exe, "reference"):
        params.setdefault(node, {}).setdefault("queue_depth", QUEUE_DEPTH)
    from dmpc_pitch.config.schema import ImuParams

    cfgs = loop_configs(controller, config, params)
    timing = cfgs["plant"].timing
    n = int(round(duration_s * 1e9 / timing.Ts_ns)) + 1
    n_imu = int(round(duration_s * cfgs["sensor"][ImuParams].imu_rate_hz)) + 1
    n_true = (n - 1) * timing.steps_per_tick + 1
    stats = procs.log_dir / "plant_stats.json"
    params["plant"]["stats_path"] = str(stats)
    obs = Observer(procs.domain, {"/pitch/true": Float64, imu_topic: Imu, "/fin/command": Float64})
    try:
        composed = COMPOSED["simulator"].nodes if sim_process else ()
        plant = "simulator" if sim_process else "plant"
        processes = [(n, (n,)) for n in ("actuator", "sensor", exe, "reference", "plant")
                     if n not in composed]
        if sim_process:
            processes.append(("simulator", composed))
        for name, nodes in processes:
            args = ["--ros-args"]
            for f in files:
                args += ["--params-file", f]
            args += ["-p", "use_sim_time:=true"]
            for node in nodes:
                for k, v in params.get(node, {}).items():
                    args += ["-p", f"{node}:{k}:={ros_param_value(v)}"]
            for r in remaps:
                args += ["-r", r]
            procs.start(name, name, *args)
        if graph is not None:
            def readers(topic: str) -> set[str]:
                return {i.node_name for i in obs.node.get_subscriptions_info_by_topic(topic)}

            wait_for(lambda: ("actuator" in readers("/fin/command")
                              and "sensor" in readers("/pitch_rate/true")
                              and "plant" in readers("/fin/deflection")
                              and {exe, "reference"} <= readers("/clock")), 60.0, "the loop's readers")
            graph["clock_readers"] = readers("/clock")
        t0 = time.monotonic()
        rc = procs.wait_exit(plant, timeout)
        wall = time.monotonic() - t0
        assert rc == 0, f"{plant} exited with {rc}:\n{procs.output(plant)}"
        try:
            wait_for(lambda: obs.count("/fin/command") >= n and obs.count(imu_topic) >= n_imu, 60.0,
                     f"{n} commands and {n_imu} Imu samples")
        except AssertionError as exc:                # what arrived says which link lost the tail
            raise AssertionError(f"{exc}: got {obs.count('/fin/command')} commands, "
                                 f"{obs.count(imu_topic)} Imu samples") from None
        # the plant waits (up to plant_node.ACK_WAIT_S) until every reader acknowledged its
        # last state; a reader slower still gets a prefix (asserted by the callers)
        with contextlib.suppress(AssertionError):
            wait_for(lambda: obs.count("/pitch/true") >= n_true, 120.0, "the true pitch")
        true = np.array([m.data for m in obs.messages("/pitch/true")])
        imus = obs.messages(imu_topic)
        cmds = np.array([m.data for m in obs.messages("/fin/command")])
    finally:
        obs.close()
    reader = TelemetryFilter(TelemetryParams(pitch_source="imu"))   # REP-103 -> paper signs
    tel = [reader.imu(imu_sample(m), stamp_ns(m.header.stamp)).sample for m in imus]
    assert all(t is not None for t in tel), "every Imu sample of the loop is valid"
    stamps = np.array([stamp_ns(m.header.stamp) for m in imus])
    return LoopData(t_s=stamps * 1e-9, pitch_rad=true[::timing.steps_per_tick][:len(imus)],
                    pitch_meas_rad=np.array([t.pitch_rad for t in tel]),
                    rate_meas_rad_s=np.array([t.rate_rad_s for t in tel]),
                    command_rad=cmds, imu_stamps_ns=stamps, n_true=true.size,
                    n_steps=int(json.loads(stats.read_text())["counters"]["steps"]), wall_s=wall)

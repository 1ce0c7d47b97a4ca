"""Fault injection and process handling for the fault tests and the soak benchmark.

``Processes``: node processes started with their logs in a folder and ended by PID.

``observe OUT.npz TOPIC...``: Float64 topics and their receive times into an npz.

The relay: an Imu relay between the sensor and a controller that drops, delays, cuts:

    python -m dmpc_pitch.bench.fault_tools --in imu_raw --out imu [--drop 0.1] [--delay-ms 20]
        [--cut-at-s 3 --cut-s 0.5] [--seed 1] [--stats relay.json] [--ros-args ...]

The sensor publishes on ``--in`` (remap its ``imu`` there), the controller listens on
``--out``. Messages are forwarded as raw CDR (not decoded). ``--drop`` drops each message
with that probability (seeded), ``--delay-ms`` holds each one that long (a 1 ms steady
timer), ``--cut-at-s``/``--cut-s`` drops everything in a window measured from the first
message, or from the moment the relay gets SIGUSR1 (``--cut-s`` long). The counts, and
the system times of the last message forwarded before the cut and the first after it,
go to ``--stats`` (JSON) at exit (SIGINT / SIGTERM).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import time
from collections import deque
from pathlib import Path

from ..config.paths import SOURCE_ROOT as ROOT

CONFIG = ROOT / "config" / "dmpc_nominal.yaml"


class Processes:
    """Processes of one experiment: logs in ``folder``, ended by PID (SIGINT, then SIGKILL)."""

    def __init__(self, folder: Path, env: dict | None = None):
        self.folder = Path(folder)
        self.env = {**os.environ, **(env or {})}
        self.env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        self.procs: dict[str, subprocess.Popen] = {}
        self._logs: dict[str, object] = {}

    def start(self, name: str, argv: list[str], prefix: list[str] = (), env: dict | None = None):
        if name in self._logs:
            self._logs[name].close()
        log = open(self.folder / f"{name}.log", "a")  # noqa: SIM115 - closed in stop/close
        p = subprocess.Popen([*prefix, *argv], stdout=log, stderr=subprocess.STDOUT, cwd=ROOT,
                             env={**self.env, **(env or {})}, start_new_session=True)
        self.procs[name], self._logs[name] = p, log
        return p

    def node(self, name: str, kind: str, *ros_args: str, params: list = (), **kw):
        """Node ``kind`` (config.kinds) as ``python -m <its module> --ros-args --params-file
        CONFIG [--params-file p ...] ros_args``."""
        from ..config.kinds import NODE_KINDS

        files = [a for f in (CONFIG, *params) for a in ("--params-file", str(f))]
        module = NODE_KINDS[kind].module
        return self.start(name, [sys.executable, "-m", module, "--ros-args", *files, *ros_args], **kw)

    def alive(self, name: str) -> bool:
        return self.procs[name].poll() is None

    def pid(self, name: str) -> int:
        return self.procs[name].pid

    def log(self, name: str) -> str:
        if not self._logs[name].closed:
            self._logs[name].flush()
        return (self.folder / f"{name}.log").read_text()

    def stop(self, name: str, sig=signal.SIGINT, timeout: float = 10.0) -> int | None:
        p = self.procs[name]
        if p.poll() is None:
            p.send_signal(sig)
            try:
                p.wait(timeout)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)
        return p.returncode

    def close(self, timeout: float = 10.0) -> None:
        """SIGINT to every live process, SIGKILL to those still there after ``timeout``."""
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        deadline = time.monotonic() + timeout
        for p in self.procs.values():
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)
        for log in self._logs.values():
            log.close()


def rss_kib(pid: int) -> int | None:
    """Resident set size of a process from /proc [KiB] (None if it is gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def write_params(path: Path, sections: dict) -> Path:
    """A params file with ``node -> {param: value}`` (given after CONFIG, it wins)."""
    import yaml

    Path(path).write_text(yaml.safe_dump({n: {"ros__parameters": v} for n, v in sections.items()}))
    return Path(path)


def observe(argv: list[str]) -> int:
    """``observe OUT.npz TOPIC...``: Float64 topics with their receive times (system clock,
    ns) into an npz at exit (SIGINT / SIGTERM); independent of the MCAP recorder. The
    first message of a topic creates ``OUT.npz.seen_<topic>``."""
    import numpy as np
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.qos import QoSProfile
    from std_msgs.msg import Float64

    ros_args = argv[argv.index("--ros-args"):] if "--ros-args" in argv else []
    out, *topics = argv[:len(argv) - len(ros_args)]
    rclpy.init(args=[sys.argv[0], *ros_args])
    node = rclpy.create_node("fault_observer")
    data = {t: ([], []) for t in topics}

    def callback(topic: str):
        times, values = data[topic]
        marker = Path(f"{out}.seen_{topic.strip('/').replace('/', '_')}")

        def on_message(m) -> None:
            if not times:
                marker.touch()                      # the first message: others may wait for it
            times.append(time.time_ns())
            values.append(m.data)

        return on_message

    for t in topics:
        node.create_subscription(Float64, t, callback(t), QoSProfile(depth=1000))
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.25)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        arrays = {}
        for t, (times, values) in data.items():
            key = t.strip("/").replace("/", "_")
            arrays[key + "_t_ns"] = np.array(times, dtype=np.int64)
            arrays[key] = np.array(values, dtype=float)
        np.savez(out, **arrays)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def parse(argv: list[str]) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="fault_tools", description=__doc__.splitlines()[0])
    ap.add_argument("--in", dest="inp", default="imu_raw")
    ap.add_argument("--out", default="imu")
    ap.add_argument("--drop", type=float, default=0.0)
    ap.add_argument("--delay-ms", type=float, default=0.0)
    ap.add_argument("--cut-at-s", type=float, default=-1.0)
    ap.add_argument("--cut-s", type=float, default=0.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--stats", default="")
    args = ap.parse_args(argv)
    if not 0.0 <= args.drop <= 1.0:
        ap.error(f"--drop {args.drop}: expected a probability in [0, 1]")
    if args.delay_ms < 0.0 or args.cut_s < 0.0:
        ap.error("--delay-ms / --cut-s: expected values >= 0")
    return args


def main(argv: list[str] | None = None) -> int:
    import rclpy
    from rclpy.clock import Clock, ClockType
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Imu

    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["observe"]:
        return observe(argv[1:])
    ros_args = argv[argv.index("--ros-args"):] if "--ros-args" in argv else []
    args = parse(argv[:len(argv) - len(ros_args)])
    rclpy.init(args=[sys.argv[0], *ros_args])
    node = Node("imu_relay")
    rng = random.Random(args.seed)
    stats = dict(received=0, forwarded=0, dropped=0, cut=0, last_before_cut_ns=None,
                 first_after_cut_ns=None, cut_start_ns=None, cut_end_ns=None)
    pub = node.create_publisher(Imu, args.out, QoSProfile(depth=10))
    pending: deque = deque()
    delay_ns = int(args.delay_ms * 1e6)
    t_first = [None]

    def forward(data: bytes) -> None:
        pub.publish(data)
        stats["forwarded"] += 1
        now = time.time_ns()
        if stats["cut_end_ns"] is not None and stats["first_after_cut_ns"] is None:
            stats["first_after_cut_ns"] = now
        elif stats["cut_start_ns"] is None:
            stats["last_before_cut_ns"] = now

    cut_from = [None]               # monotonic start of a SIGUSR1 cut

    def on_usr1(_signum, _frame) -> None:
        cut_from[0] = time.monotonic_ns()

    signal.signal(signal.SIGUSR1, on_usr1)

    def in_cut(now: int) -> bool:
        if cut_from[0] is not None:
            return now - cut_from[0] < args.cut_s * 1e9
        age_s = (now - t_first[0]) * 1e-9
        return args.cut_at_s >= 0.0 and args.cut_at_s <= age_s < args.cut_at_s + args.cut_s

    def on_imu(data: bytes) -> None:
        now = time.monotonic_ns()
        stats["received"] += 1
        if t_first[0] is None:
            t_first[0] = now
        if in_cut(now):
            stats["cut"] += 1
            if stats["cut_start_ns"] is None:
                stats["cut_start_ns"] = time.time_ns()
            return
        if stats["cut_start_ns"] is not None and stats["cut_end_ns"] is None:
            stats["cut_end_ns"] = time.time_ns()
        if args.drop > 0.0 and rng.random() < args.drop:
            stats["dropped"] += 1
            return
        if delay_ns:
            pending.append((now + delay_ns, data))
        else:
            forward(data)

    def flush() -> None:
        now = time.monotonic_ns()
        while pending and pending[0][0] <= now:
            forward(pending.popleft()[1])

    node.create_subscription(Imu, args.inp, on_imu,
                             QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT), raw=True)
    if delay_ns:
        node.create_timer(0.001, flush, clock=Clock(clock_type=ClockType.STEADY_TIME))
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.001 if delay_ns else 0.25)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if args.stats:
            with open(args.stats, "w") as f:
                json.dump(stats, f)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())

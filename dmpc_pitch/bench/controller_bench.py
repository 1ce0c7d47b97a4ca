"""``dmpc-pitch bench --only controller``: the controller as it flies, alone, against a minimal
rclpy relay fed the same stream in the same run.

Per case (Imu at 100, 250 and 1000 Hz; idle, then beside ``--load`` busy processes, then
with ``--rt-priority`` on both processes where the OS allows it): one controller process
(the nominal params file, real time) and one relay process (``bench/relay_node.py``: rclpy's
default executor, the Imu deserialized, one Float64 out per sample) subscribe the Imu this
process publishes (level attitude, stamped at publication), with a fin position at 100 Hz.
Figures, over the feeding window:

- CPU of each process, and the controller's as a ratio to the relay's (the baseline);
- in-node latency, callback entry -> output published, from timestamps taken in each
  node (the events executor gives the controller no receive timestamp: the callback's
  entry is the earliest time the node has), p50 / p99 / max;
- end-to-end, Imu stamp (its publication) -> output received here, p50 / p99, for the
  relay (every output carries its sample's stamp) and, at 100 Hz Imu (each sample a law
  tick), the controller (its command matched to the last sample published before it).

With ``--flight FILE`` (an MCAP or rosbag2 recording, a rosbag2 sqlite3 directory or a
PX4 ULog: what ``dmpc-pitch analyze`` reads) one more case per condition feeds the flight's
own Imu stream instead: its attitudes and rates, at its own sample intervals (restamped
at publication, so the stamps are the bench's clock), for ``--duration`` seconds or the
flight's length, whichever is shorter.

Aims (the deployed controller): CPU <= 1.15x the relay, in-node p99 <= 0.3 ms idle,
end-to-end p99 within 0.2 ms of the relay's.
"""

from __future__ import annotations

import bisect
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from ..config.paths import executable, resolve_config
from ..timing.placement import Placement, PlacementError
from ..timing.proc import cpu_s
from ..timing.stats import percentile
from .load import BusyLoad, load_average

RATES_HZ = (100.0, 250.0, 1000.0)


class Flight:
    """A recorded Imu stream to feed: offsets from its first sample [s], attitudes, rates."""

    def __init__(self, path: str):
        import numpy as np

        from ..analysis.log import LogError, read_log

        try:
            log = read_log(path)
        except LogError as exc:
            raise RuntimeError(f"--flight {path}: cannot read it: {exc}") from None
        topics = log.topics_of_type("sensor_msgs/msg/Imu")
        if not topics:
            raise RuntimeError(f"--flight {path}: expected a recording with a sensor_msgs/msg/Imu "
                               f"topic; it has {', '.join(sorted(log.available)) or 'no topics'}")
        s = log.get(topics[0])
        stamp = np.asarray(s.stamp_ns, dtype=np.int64)
        order = np.argsort(stamp, kind="stable")
        stamp = stamp[order]
        fields = {k: np.asarray(v)[order] for k, v in s.fields.items()}
        keep = np.concatenate(([True], np.diff(stamp) > 0))        # one sample per stamp
        if keep.sum() < 2:
            raise RuntimeError(f"--flight {path}: {topics[0]} has fewer than two samples")
        self.name = f"{Path(path).name} {topics[0]}"
        self.offset_s = ((stamp[keep] - stamp[keep][0]) * 1e-9).tolist()
        zero = np.zeros(stamp.size)
        self.values = list(zip(*(np.asarray(fields.get(k, zero), dtype=float)[keep].tolist() for k in (
            "orientation.x", "orientation.y", "orientation.z", "orientation.w",
            "angular_velocity.x", "angular_velocity.y", "angular_velocity.z")), strict=True))
        self.rate_hz = 1.0 / float(np.median(np.diff(self.offset_s)))

    def set(self, m, i: int) -> None:
        """Sample ``i``'s attitude and rates into Imu message ``m``."""
        o, w = m.orientation, m.angular_velocity
        o.x, o.y, o.z, o.w, w.x, w.y, w.z = self.values[i]


def start_controller(stats: Path, log, env: dict, prefix: list[str] = ()) -> subprocess.Popen:
    """The controller process on the nominal params file, real time, writing ``stats``."""
    return subprocess.Popen([*prefix, *executable("controller"), "--ros-args", "--params-file",
                             str(resolve_config("dmpc_nominal.yaml")), "-p", f"stats_path:={stats}"],
                            stdout=log, stderr=subprocess.STDOUT, env=env)


def wait_readers(pub, n: int, procs: list[subprocess.Popen], timeout_s: float = 90.0) -> None:
    """Until ``pub`` has ``n`` matched readers; RuntimeError if a process ends or time runs out."""
    deadline = time.monotonic() + timeout_s
    while pub.get_subscription_count() < n:
        if any(p.poll() is not None for p in procs) or time.monotonic() > deadline:
            raise RuntimeError(f"{n} readers of {pub.topic_name} expected, {pub.get_subscription_count()} "
                               f"matched (process status {[p.poll() for p in procs]})")
        time.sleep(0.02)


def stop(p: subprocess.Popen) -> None:
    if p.poll() is None:
        p.send_signal(signal.SIGINT)
    try:
        p.wait(30)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait()


def _ms(values_ns) -> tuple[float, float, float]:
    v = list(values_ns)
    if not v:
        return (float("nan"),) * 3
    return percentile(v, 50) * 1e-6, percentile(v, 99) * 1e-6, max(v) * 1e-6


def _case(rate_hz: float, duration_s: float, work: Path, env: dict, prefix: list[str],
          flight: Flight | None = None) -> dict:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import Imu
    from std_msgs.msg import Float64

    tag = f"{int(rate_hz)}" + ("_flight" if flight else "")
    stats, relay_stats = work / f"controller_{tag}.json", work / f"relay_{tag}.json"
    logs = [open(work / f"{n}_{tag}.log", "w") for n in ("controller", "relay")]  # noqa: SIM115
    ctl = start_controller(stats, logs[0], env, prefix)
    relay = subprocess.Popen(prefix + [sys.executable, "-m", "dmpc_pitch.bench.relay_node", str(relay_stats)],
                             stdout=logs[1], stderr=subprocess.STDOUT, env=env)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(env["ROS_DOMAIN_ID"]))
    src = rclpy.create_node("controller_bench_source", context=ctx)
    rx = rclpy.create_node("controller_bench_receiver", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(rx)
    got_cmd: list[int] = []
    got_relay: list[tuple[int, float]] = []
    rx.create_subscription(Float64, "fin/command", lambda m: got_cmd.append(time.time_ns()),
                           QoSProfile(depth=1000))
    rx.create_subscription(Float64, "relay/out", lambda m: got_relay.append((time.time_ns(), m.data)),
                           QoSProfile(depth=1000))
    spinning = threading.Event()
    spinning.set()

    def spin():
        while spinning.is_set():
            executor.spin_once(timeout_sec=0.05)
    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    try:
        pub = src.create_publisher(Imu, "imu", QoSProfile(depth=10))
        fins = src.create_publisher(Float64, "fin/deflection", QoSProfile(depth=10))
        wait_readers(pub, 2, [ctl, relay])             # the controller's and the relay's
        m = Imu()
        m.orientation.w = 1.0
        m.header.frame_id = "imu_link"
        if flight is not None:
            flight.set(m, 0)                           # the warm-up holds the flight's first sample
        f = Float64()
        period = 1.0 / rate_hz
        every = max(1, int(round(rate_hz / 100.0)))
        warm = time.monotonic() + 1.0                  # the controller's start (take-over wait)
        while time.monotonic() < warm:
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(time.time_ns(), 1_000_000_000)
            pub.publish(m)
            fins.publish(f)
            time.sleep(period)
        got_cmd.clear()
        got_relay.clear()
        sent_ns: list[int] = []
        c0, r0 = cpu_s(ctl.pid) or 0.0, cpu_s(relay.pid) or 0.0
        t0 = time.monotonic()
        k = 0
        n_flight = len(flight.offset_s) if flight is not None else 0
        while (now := time.monotonic()) - t0 < duration_s:
            if flight is not None:
                if k >= n_flight:
                    break
                target = t0 + flight.offset_s[k]
                flight.set(m, k)
            else:
                target = t0 + k * period
            if now < target:
                time.sleep(target - now)
            ns = time.time_ns()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(ns, 1_000_000_000)
            pub.publish(m)
            sent_ns.append(ns)
            if k % every == 0:
                fins.publish(f)
            k += 1
        wall = time.monotonic() - t0
        end_ns = time.time_ns() + 20_000_000         # later outputs answer no sample (the watchdog's)
        c_cpu = (cpu_s(ctl.pid) or c0) - c0
        r_cpu = (cpu_s(relay.pid) or r0) - r0
        time.sleep(0.2)                                # the last outputs arrive
    finally:
        spinning.clear()
        thread.join(5)
        executor.shutdown()
        ctx.try_shutdown()
        stop(ctl)
        stop(relay)
        for lg in logs:
            lg.close()
    if not stats.exists() or not relay_stats.exists():
        raise RuntimeError(f"no statistics from the controller ({ctl.returncode}) or the relay "
                           f"({relay.returncode}); logs in {work}")
    c_stats = json.loads(stats.read_text())
    raw = c_stats["raw"]["samples"].get("arrival_to_command", {"values": [], "times": []})
    in_window = sum(1 for r in got_cmd if r <= end_ns)                 # commands of the feeding window
    in_ctl = raw["values"][-in_window:] if in_window else []
    in_relay = json.loads(relay_stats.read_text())["arrival_to_out_ns"][-len(sent_ns):]
    e2e_relay = [r - int(round(s * 1e9)) for r, s in got_relay if r <= end_ns]
    e2e_ctl = []
    if every == 1:
        for r in (r for r in got_cmd if r <= end_ns):
            i = bisect.bisect_right(sent_ns, r) - 1
            if i >= 0:
                e2e_ctl.append(r - sent_ns[i])
    return dict(sent=len(sent_ns), wall=wall, ctl_cpu=100 * c_cpu / wall, relay_cpu=100 * r_cpu / wall,
                in_ctl=_ms(in_ctl), in_relay=_ms(in_relay), e2e_ctl=_ms(e2e_ctl), e2e_relay=_ms(e2e_relay),
                commands=len(got_cmd), outputs=len(got_relay))


def run(args) -> int:
    duration = args.duration or (3.0 if args.quick else 10.0)
    load_n = getattr(args, "load", 4)
    rt = getattr(args, "rt_priority", None)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", OPENBLAS_NUM_THREADS="1",
               PYTHONUNBUFFERED="1")
    env.setdefault("ROS_DOMAIN_ID", "42")
    env["ROS_DOMAIN_ID"] = str((int(env["ROS_DOMAIN_ID"]) + 83) % 230)   # beside a loop on 42
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    conditions = [("idle", 0, [])]
    if not args.quick and load_n:
        conditions.append((f"beside {load_n} busy", load_n, []))
    if not args.quick and rt is not None:
        try:
            prefix = Placement(rt_priority=rt).command_prefix()
        except PlacementError as exc:
            prefix = None
            print(f"  --rt-priority {rt}: {exc}", flush=True)
        if prefix is not None and os.access("/proc/self", os.R_OK):
            conditions.append((f"beside {load_n} busy, rt {rt}", load_n, prefix))
    rates = RATES_HZ[:1] if args.quick else RATES_HZ
    flight = None
    if getattr(args, "flight", None):
        try:
            flight = Flight(args.flight)
        except RuntimeError as exc:
            print(f"  {exc}", file=sys.stderr, flush=True)
            return 2
        print(f"  flight: {flight.name}, {len(flight.offset_s)} samples over "
              f"{flight.offset_s[-1]:.1f} s, median rate {flight.rate_hz:.1f} Hz", flush=True)
    print(f"  {duration:g} s per case; load average {load_average()} at the start; "
          f"ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}", flush=True)
    print(f"  {'condition':<30} {'Imu':>6} | {'CPU ctl':>7} {'relay':>6} {'ratio':>5} | "
          f"{'in-node ctl p50/p99/max ms':>27} | {'relay p50/p99/max ms':>21} | "
          f"{'e2e ctl p50/p99':>15} | {'relay p50/p99':>13}", flush=True)
    status = 0
    with tempfile.TemporaryDirectory(prefix="dmpc_pitch_controller_bench_") as work:
        for name, n, prefix in conditions:
            with BusyLoad(n):
                cases = [(rate, None) for rate in rates] + ([(flight.rate_hz, flight)] if flight else [])
                for rate, fl in cases:
                    label = f"{name}{', flight' if fl else ''}"
                    try:
                        r = _case(rate, duration, Path(work), env, prefix, fl)
                    except (RuntimeError, OSError) as exc:
                        print(f"  {label:<30} {rate:>6.0f} failed: {exc}", flush=True)
                        status = 1
                        continue
                    ratio = r["ctl_cpu"] / r["relay_cpu"] if r["relay_cpu"] > 0 else float("nan")
                    ic, ir, ec, er = r["in_ctl"], r["in_relay"], r["e2e_ctl"], r["e2e_relay"]
                    e2e_c = f"{ec[0]:.3f}/{ec[1]:.3f}" if ec[0] == ec[0] else "-"
                    print(f"  {label:<30} {rate:>6.0f} | {r['ctl_cpu']:>6.1f}% {r['relay_cpu']:>5.1f}% "
                          f"{ratio:>5.2f} | {ic[0]:>8.3f} {ic[1]:>8.3f} {ic[2]:>8.3f} | "
                          f"{ir[0]:>6.3f} {ir[1]:>6.3f} {ir[2]:>6.3f} | {e2e_c:>15} | "
                          f"{er[0]:.3f}/{er[1]:.3f}", flush=True)
    print(f"  load average {load_average()} at the end", flush=True)
    return status

"""``dmpc-pitch bench --only flood``: the controller alone under a stream of valid Imu far
faster than its law, and under oversized samples.

One controller process (the nominal params file, real time) per case, fed by this process:
valid Imu (level attitude, stamped now) at 100 Hz (the baseline), 1300 Hz and 3000 Hz, then
100 Hz samples with a 1 MB frame_id; a fin position at a quarter of the Imu rate (the
take-over wait ends at once). Per case: what was sent, what the controller accepted (its
own statistics), law ticks, samples between ticks, watchdog and too-slow trips, fail-safe
ticks, and its CPU against the baseline case of the same run. The samples sent before the
controller's reader matched are not counted by it (a few at the start).
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from pathlib import Path

from ..timing.proc import cpu_s
from .controller_bench import start_controller, stop, wait_readers

#: (name, Imu rate [Hz], frame_id length [bytes])
CASES = (("100 Hz", 100.0, 8), ("1300 Hz", 1300.0, 8), ("3000 Hz", 3000.0, 8),
         ("100 Hz, 1 MB frame_id", 100.0, 1_000_000))


def _case(rate_hz: float, frame_len: int, duration_s: float, work: Path, env: dict) -> dict:
    import rclpy
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import Imu
    from std_msgs.msg import Float64

    stats = work / f"controller_{int(rate_hz)}_{frame_len}.json"
    log = open(work / f"controller_{int(rate_hz)}_{frame_len}.log", "w")  # noqa: SIM115 - the child's
    ctl = start_controller(stats, log, env)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(env["ROS_DOMAIN_ID"]))
    node = rclpy.create_node("flood_source", context=ctx)
    try:
        pub = node.create_publisher(Imu, "imu", QoSProfile(depth=10))
        fins = node.create_publisher(Float64, "fin/deflection", QoSProfile(depth=10))
        wait_readers(pub, 1, [ctl])                      # the controller's
        m = Imu()
        m.orientation.w = 1.0
        m.header.frame_id = "x" * frame_len
        f = Float64()
        period = 1.0 / rate_hz
        cpu0 = cpu_s(ctl.pid) or 0.0
        t0 = time.monotonic()
        k = sent = 0
        while (now := time.monotonic()) - t0 < duration_s:
            target = t0 + k * period
            if now < target:
                time.sleep(target - now)
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(time.time_ns(), 1_000_000_000)
            pub.publish(m)
            sent += 1
            if k % 4 == 0:
                fins.publish(f)
            k += 1
        wall = time.monotonic() - t0
        cpu = (cpu_s(ctl.pid) or cpu0) - cpu0
    finally:
        node.destroy_node()
        ctx.try_shutdown()
        stop(ctl)
        log.close()
    if not stats.exists():
        raise RuntimeError(f"the controller wrote no statistics (status {ctl.returncode}); "
                           f"log: {log.name}")
    c = json.loads(stats.read_text())["counters"]
    return dict(sent=sent, rate=sent / wall, cpu_pct=100.0 * cpu / wall,
                accepted=c.get("supervisor_accepted", 0), law=c.get("supervisor_law_ticks", 0),
                between=c.get("supervisor_between_ticks", 0),
                watchdog=c.get("supervisor_watchdog_trips", 0),
                slow=c.get("supervisor_rate_low_trips", 0), failsafe=c.get("supervisor_failsafe_ticks", 0))


def run(args) -> int:
    duration = args.duration or (3.0 if args.quick else 10.0)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", OPENBLAS_NUM_THREADS="1",
               PYTHONUNBUFFERED="1")
    env.setdefault("ROS_DOMAIN_ID", "42")
    env["ROS_DOMAIN_ID"] = str((int(env["ROS_DOMAIN_ID"]) + 89) % 230)   # beside a loop on 42
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"            # this process's source too
    print(f"  {duration:g} s per case; load average {os.getloadavg()[0]:.2f} at the start; "
          f"ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}", flush=True)
    print(f"  {'case':<22} {'sent':>7} {'rate':>6} {'accepted':>9} {'law ticks':>9} {'between':>8} "
          f"{'watchdog':>8} {'too slow':>8} {'fail-safe':>9} {'CPU %':>6} {'x base':>6}", flush=True)
    base = None
    with tempfile.TemporaryDirectory(prefix="dmpc_pitch_flood_") as work:
        for name, rate, frame in CASES:
            try:
                r = _case(rate, frame, duration, Path(work), env)
            except RuntimeError as exc:
                print(f"  {name:<22} failed: {exc}", flush=True)
                return 1
            base = base or r["cpu_pct"]
            print(f"  {name:<22} {r['sent']:>7} {r['rate']:>6.0f} {r['accepted']:>9} {r['law']:>9} "
                  f"{r['between']:>8} {r['watchdog']:>8} {r['slow']:>8} {r['failsafe']:>9} "
                  f"{r['cpu_pct']:>6.1f} {r['cpu_pct'] / base:>6.2f}", flush=True)
    print(f"  load average {os.getloadavg()[0]:.2f} at the end", flush=True)
    return 0

"""Where the deployed controller's CPU goes: the controller process fed Imu, sampled by py-spy.

    python -m dmpc_pitch.bench.controller_profile --py-spy PATH [--rate-hz 1000] [--duration-s 15]

One controller process (the nominal params file, real time, as ``bench --only controller``
starts it) is fed level Imu at ``--rate-hz`` (and a fin position at 100 Hz) from this
process; after a second of warm-up py-spy records it for ``--duration-s`` without stopping it
(``--nonblocking``, Python frames only: the C++ of the executor and the middleware shows as
the Python line that called it). The samples are summed per line (self) and per frame on the
stack (inclusive) and printed; ``--raw FILE`` keeps py-spy's raw output. py-spy is not a
dependency of the package: ``pip install py-spy`` and give its path.
"""

from __future__ import annotations

import argparse
import collections
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .controller_bench import start_controller, stop, wait_readers


def aggregate(raw_text: str) -> tuple[int, collections.Counter, collections.Counter]:
    """(samples, self counts, inclusive counts) of py-spy's raw (collapsed-stack) output;
    frames read 'function (file:line)' with the file's directories dropped below the package."""
    total, self_c, incl = 0, collections.Counter(), collections.Counter()
    for line in raw_text.splitlines():
        line = line.rstrip()
        if not line or " " not in line:
            continue
        stack, n = line.rsplit(" ", 1)
        n = int(n)
        total += n
        frames = [re.sub(r" \((?:/[^)]*/)?((?:dmpc_pitch|rclpy)/[^)]*|[^/)]+)\)", r" (\1)", fr)
                  for fr in stack.split(";")]
        self_c[frames[-1]] += n
        for fr in set(frames):
            incl[fr] += n
    return total, self_c, incl


def feed_and_record(py_spy: str, rate_hz: float, duration_s: float, raw: Path, work: Path) -> int:
    import rclpy
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import Imu
    from std_msgs.msg import Float64

    env = dict(os.environ)
    with open(work / "controller.log", "w") as log:
        ctl = start_controller(work / "controller.json", log, env)
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=int(env.get("ROS_DOMAIN_ID", "0")))
        try:
            src = rclpy.create_node("controller_profile_source", context=ctx)
            pub = src.create_publisher(Imu, "imu", QoSProfile(depth=10))
            fins = src.create_publisher(Float64, "fin/deflection", QoSProfile(depth=10))
            wait_readers(pub, 1, [ctl])
            m, f = Imu(), Float64()
            m.orientation.w = 1.0
            m.header.frame_id = "imu_link"
            period, every = 1.0 / rate_hz, max(1, int(round(rate_hz / 100.0)))
            spy, k, t0 = None, 0, time.monotonic()
            while (now := time.monotonic()) - t0 < duration_s + 2.0:
                if spy is None and now - t0 >= 1.0:            # after the warm-up (take-over wait)
                    spy = subprocess.Popen([py_spy, "record", "--pid", str(ctl.pid), "--rate", "2000",
                                            "--nonblocking", "--format", "raw", "-o", str(raw),
                                            "--duration", str(int(round(duration_s)))],
                                           stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
                target = t0 + k * period
                if now < target:
                    time.sleep(target - now)
                m.header.stamp.sec, m.header.stamp.nanosec = divmod(time.time_ns(), 1_000_000_000)
                pub.publish(m)
                if k % every == 0:
                    fins.publish(f)
                k += 1
            if spy is not None:
                spy.wait(60)
        finally:
            ctx.try_shutdown()
            stop(ctl)
    return k


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dmpc_pitch.bench.controller_profile",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--py-spy", required=True, metavar="PATH", help="the py-spy executable")
    ap.add_argument("--rate-hz", type=float, default=1000.0, help="Imu rate (default 1000)")
    ap.add_argument("--duration-s", type=float, default=15.0, help="recording length (default 15)")
    ap.add_argument("--raw", default=None, metavar="FILE", help="keep py-spy's raw output here")
    ap.add_argument("--top", type=int, default=15, help="lines per table (default 15)")
    args = ap.parse_args(argv)
    if not Path(args.py_spy).exists():
        print(f"controller_profile: --py-spy {args.py_spy}: no such file (pip install py-spy)",
              file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="dmpc_pitch_profile_") as tmp:
        work = Path(tmp)
        raw = Path(args.raw) if args.raw else work / "raw.txt"
        sent = feed_and_record(args.py_spy, args.rate_hz, args.duration_s, raw, work)
        if not raw.exists():
            print("controller_profile: py-spy wrote nothing (may it attach to a process here? "
                  "ptrace permissions)", file=sys.stderr)
            return 1
        total, self_c, incl = aggregate(raw.read_text())
    print(f"controller at {args.rate_hz:g} Hz Imu, {sent} samples sent; py-spy: {total} samples on CPU "
          f"in {args.duration_s:g} s (2000 Hz sampling, idle time not sampled)")
    for title, counts in (("self (the line running)", self_c), ("inclusive (on the stack)", incl)):
        print(f"-- {title}")
        for frame, n in counts.most_common(args.top):
            print(f"  {100.0 * n / max(total, 1):5.1f} %  {frame}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Soak benchmark: the whole loop for a long time, in lockstep and in real time.

    dmpc-pitch bench --only soak [--quick] [--duration SIM_S]

- lockstep (sim-time): ``--duration`` simulated seconds (default 3600; ``--quick`` 60);
- real time: a sixth of that in wall seconds (600; ``--quick`` 10).

In ``dmpc-pitch bench`` without ``--only soak`` it runs as ``--quick``.

Figures per node: resident memory (VmRSS from /proc) after a warm-up (10 % of the run
from the first command, at least 5 s) and at the end, and the growth between them;
missed ticks (timer periods, from the nodes' stats JSON); the controller's counters from
/diagnostics (accepted, rejected, catch-up steps = missed samples, watchdog trips).
Ratios: simulated time per wall time (lockstep), growth per start size. The DMPC
controller on config/dmpc_nominal.yaml, the reference a square wave so the loop keeps moving.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path

from .fault_tools import Processes, rss_kib, write_params

NODES = ("plant", "actuator", "sensor", "controller", "reference")
TS_S = 0.01


class Watch:
    """The controller's /diagnostics from this process (own rclpy context)."""

    def __init__(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile
        from std_msgs.msg import Float64

        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("soak_watch", context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.last: dict = {}
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, QoSProfile(depth=10))
        # the plant holds t = 0 until this subscriber is there (wait_subscribers = 1)
        self.node.create_subscription(Float64, "/pitch/true", lambda m: None, QoSProfile(depth=1))

    def _on_diag(self, msg) -> None:
        for s in msg.status:
            if "telemetry" in s.name:
                self.last = {kv.key: kv.value for kv in s.values}

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.ctx.try_shutdown()


def _missed(stats: dict) -> int:
    return int(sum(p.get("missed", 0) for p in stats.get("periods", {}).values()))


def soak(mode: str, seconds: float, folder: Path) -> dict:
    """One soak run; ``seconds`` simulated (lockstep) or wall (real time)."""
    sim = mode == "lockstep"
    folder.mkdir(parents=True, exist_ok=True)
    params = write_params(folder / "soak.yaml", {
        "plant": {"duration_s": float(seconds) if sim else 0.0, "wait_subscribers": 1 if sim else 0,
                  "progress_s": 0.0},
        "reference": {"kind": "square", "amplitude_rad": 0.1, "period_s": 20.0, "duration_s": 0.0},
        "controller": {"safety.diagnostics_period_s": 0.2},
    })
    procs = Processes(folder)
    watch = Watch()
    rss: dict[str, list[tuple[float, int]]] = {n: [] for n in NODES}
    t0 = time.monotonic()
    try:
        for n in NODES:
            procs.node(n, n, "-p", f"use_sim_time:={'true' if sim else 'false'}",
                       "-p", f"stats_path:={folder / (n + '.json')}", params=[params])
        next_print = 0.0
        t_run = None                       # the loop runs: the first command counted
        while True:
            watch.spin_for(1.0)
            now = time.monotonic() - t0
            if t_run is None and int(watch.last.get("commands", 0)) > 0:
                t_run = now
            for n in NODES:
                r = rss_kib(procs.pid(n))
                if r is not None:
                    rss[n].append((now, r))
            dead = [n for n in NODES if not procs.alive(n) and not (sim and n == "plant")]
            if dead:
                raise RuntimeError(f"{', '.join(dead)} died: " + procs.log(dead[0])[-500:])
            done = not procs.alive("plant") if sim else now >= seconds
            if now >= next_print or done:
                n_cmd = int(watch.last.get("commands", 0))
                print(f"  {mode}: {now:6.0f} s wall, {n_cmd * TS_S:7.0f} s of samples", flush=True)
                next_print = now + max(10.0, seconds / 20.0 if not sim else 30.0)
            if done:
                break
        wall = time.monotonic() - t0
        watch.spin_for(1.5)
        diag = dict(watch.last)
    finally:
        watch.close()
        procs.close(timeout=20.0)
    stats = {}
    for n in NODES:
        p = folder / f"{n}.json"
        stats[n] = json.loads(p.read_text()) if p.exists() else {}
    out = dict(mode=mode, seconds=seconds, wall_s=wall, diag=diag, nodes={})
    t_run = t_run if t_run is not None else 0.0
    t_warm = t_run + max(5.0, 0.1 * (wall - t_run))
    for n in NODES:
        series = rss[n]
        if not series:
            continue
        warm = [r for t, r in series if t >= t_warm] or [series[-1][1]]
        out["nodes"][n] = dict(rss_start_mb=warm[0] / 1024, rss_end_mb=series[-1][1] / 1024,
                               growth_mb=(series[-1][1] - warm[0]) / 1024, missed_ticks=_missed(stats[n]),
                               counters=stats[n].get("counters", {}))
    return out


def report(r: dict) -> None:
    d = r["diag"]
    sim_s = int(d.get("commands", 0)) * TS_S
    speed = f", {sim_s / r['wall_s']:.2f} x real time" if r["mode"] == "lockstep" else ""
    print(f"\nsoak {r['mode']}: {r['seconds']:g} s {'simulated' if r['mode'] == 'lockstep' else 'wall'}, "
          f"run took {r['wall_s']:.0f} s of wall time{speed}")
    print("| node | RSS after warm-up MB | RSS at end MB | growth MB | growth % | missed ticks |")
    print("| --- | --- | --- | --- | --- | --- |")
    for n, v in r["nodes"].items():
        pct = 100.0 * v["growth_mb"] / v["rss_start_mb"] if v["rss_start_mb"] else float("nan")
        print(f"| {n} | {v['rss_start_mb']:.1f} | {v['rss_end_mb']:.1f} | {v['growth_mb']:+.2f} | {pct:+.1f} "
              f"| {v['missed_ticks']} |")
    keys = ("accepted", "rejected", "held_ticks", "watchdog_trips", "law_faults", "state")
    print("controller /diagnostics: " + ", ".join(f"{k} {d.get(k, '?')}" for k in keys))
    c = r["nodes"].get("controller", {}).get("counters", {})
    if c:
        print("controller counters: " + ", ".join(f"{k} {v:g}" for k, v in sorted(c.items())))


def run(args) -> int:
    # an hour and ten minutes: the full soak only when asked for by name (--only soak)
    quick = bool(getattr(args, "quick", False)) or "soak" not in (getattr(args, "only", None) or [])
    duration = getattr(args, "duration", None)
    sim_s = float(duration) if duration else (60.0 if quick else 3600.0)
    real_s = 10.0 if quick and not duration else sim_s / 6.0
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", "42")
    folder = Path(tempfile.mkdtemp(prefix="dmpc_soak_"))
    print(f"soak: lockstep {sim_s:g} s simulated, then real time {real_s:g} s; logs in {folder}")
    status = 0
    for mode, seconds in (("lockstep", sim_s), ("real time", real_s)):
        try:
            r = soak("lockstep" if mode == "lockstep" else "real", seconds, folder / mode.replace(" ", "_"))
        except RuntimeError as exc:
            print(f"soak {mode}: {exc}", file=sys.stderr)
            status = 1
            continue
        report(r)
        expected = int(round(sim_s / TS_S)) + 1
        if r["mode"] == "lockstep" and int(r["diag"].get("accepted", 0)) < expected - 100:
            print(f"soak lockstep: the controller accepted {r['diag'].get('accepted')} of about "
                  f"{expected} samples", file=sys.stderr)
    return status

"""``dmpc-pitch bench --only live``: what the live node (Foxglove) costs the real-time loop.

    dmpc-pitch bench --only live [--duration 30]     (or: python -m dmpc_pitch.bench.live_bench)

Four real-time DMPC runs (``dmpc-pitch run --real-time --stats-dir``), ``--duration`` s each
(default 30): without the live node; with it and no client; with one client subscribed to
every topic and reading; with a client that subscribes to every topic and never reads
(stalled) beside a reading one. Per run, from the controller's own statistics after a
3 s warm-up: Imu stamp -> command published latency (p50 / p99 / max), period-timer jitter
(p99) and missed ticks, late watchdog ticks; CPU of the controller and of the live node
(/proc, from 10 s after the plant started to the end: start-ups left out); what the reading client
received, and what the stalled one had when it finally read.

The machine is shared (2 cores): compare the runs of one invocation, not absolute figures.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from ..launcher import started_pids
from ..timing.proc import cpu_s

WARMUP_S = 3.0
STEADY_AFTER_S = 10.0       # CPU is measured from this long after the plant started (start-ups done)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Reader(threading.Thread):
    """A client that reads everything it is sent until stopped."""

    def __init__(self, client):
        super().__init__(daemon=True)
        self.client, self.stop = client, threading.Event()

    def run(self):
        while not self.stop.is_set():
            try:
                self.client.poll(0.1)
            except (ConnectionError, OSError):
                return


def one_run(case: str, duration_s: float, work: Path) -> dict:
    """One real-time run of ``case`` ('none', 'idle', 'client', 'stalled')."""
    from .foxglove_client import FoxgloveClient, StalledClient

    stats = work / case
    cmd = [sys.executable, "-m", "dmpc_pitch.cli", "run", "--real-time", "--duration", f"{duration_s:g}",
           "--stats-dir", str(stats), "--log-dir", str(work / f"{case}_logs"), "--quiet"]
    port = _free_port()
    if case != "none":
        cmd += ["--live", str(port)]
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.setdefault("ROS_DOMAIN_ID", "42")
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    pids: dict[str, int] = {}
    lines: list[str] = []

    def pump():
        for ln in proc.stdout:
            lines.append(ln)
            pids.update(started_pids(ln))
    reader = threading.Thread(target=pump, daemon=True)
    reader.start()
    clients, threads = [], []
    cpu: dict[str, list] = {}                  # node -> [(monotonic s, CPU s)]
    try:
        if case in ("client", "stalled"):
            deadline = time.monotonic() + 120.0
            while True:                        # the live node serves once it has started
                try:
                    if case == "stalled":
                        clients.append(StalledClient(port, _all_topics()))
                    good = FoxgloveClient(port)
                    break
                except (ConnectionError, OSError):
                    if time.monotonic() > deadline or proc.poll() is not None:
                        raise
                    time.sleep(0.2)
            good.subscribe(_all_topics())
            clients.append(good)
            threads.append(_Reader(good))
            threads[-1].start()
        while proc.poll() is None:
            now = time.monotonic()
            for n, pid in list(pids.items()):
                c = cpu_s(pid)
                if c is not None:
                    cpu.setdefault(n, []).append((now, c))
            time.sleep(0.2)
    finally:
        for t in threads:
            t.stop.set()
            t.join(5.0)
    reader.join(5.0)
    t_loop = min((v[0][0] for n, v in cpu.items() if n == "plant"), default=0.0) + STEADY_AFTER_S
    out = dict(case=case, status=proc.returncode, cpu_pct={n: _steady_pct(v, t_loop) for n, v in cpu.items()})
    if proc.returncode != 0:
        out["error"] = "".join(lines[-3:]).strip()
    out.update(_controller_figures(stats / "controller.json"))
    if clients:
        good = clients[-1]
        out["client_messages"] = sum(len(v) for v in good.rx.messages.values())
    if case == "stalled":
        stalled = clients[0]
        try:
            while stalled.poll(0.5):
                pass
        except (ConnectionError, OSError):
            pass
        out["stalled_messages"] = sum(len(v) for v in stalled.rx.messages.values())
    for c in clients:
        c.close()
    return out


def _steady_pct(samples: list, t0: float) -> float:
    """CPU % of a core from ``t0`` (monotonic s) to the last sample."""
    steady = [s for s in samples if s[0] >= t0]
    if len(steady) < 2:
        return float("nan")
    (ta, ca), (tb, cb) = steady[0], steady[-1]
    return 100.0 * (cb - ca) / (tb - ta)


def _all_topics() -> list[str]:
    from ..config.topics import LOOP_TOPICS

    return list(LOOP_TOPICS)


def _controller_figures(path: Path) -> dict:
    from ..timing.stats import from_json

    if not path.is_file():
        return {}
    st = from_json(json.loads(path.read_text()))
    lat = st.samples.get("sample_to_command")
    t0 = min(lat.times) if lat is not None and len(lat.times) else 0
    s = st.summary(since_ns=t0 + int(WARMUP_S * 1e9))
    out = dict(counters=s["counters"])
    if "sample_to_command" in s["samples"]:
        out["latency"] = s["samples"]["sample_to_command"]
    if "tick_timer" in s["periods"]:
        out["timer"] = s["periods"]["tick_timer"]
    return out


CASES = (("none", "no live node"), ("idle", "live node, no client"),
         ("client", "live node, 1 client on every topic"),
         ("stalled", "live node, 1 stalled + 1 reading client on every topic"))


def run(args) -> int:
    duration = float(getattr(args, "duration", None) or (10.0 if getattr(args, "quick", False) else 30.0))
    work = Path(tempfile.mkdtemp(prefix="dmpc_pitch_livebench_"))
    print(f"live benchmark: {len(CASES)} real-time DMPC runs of {duration:g} s (figures after a "
          f"{WARMUP_S:g} s warm-up); logs in {work}", flush=True)
    status = 0
    for case, what in CASES:
        r = one_run(case, duration, work)
        if r.get("status"):
            print(f"RESULT live {what}: run failed: {r.get('error')}")
            status = 1
            continue
        lat, tim, cnt = r.get("latency", {}), r.get("timer", {}), r.get("counters", {})
        cpu = r["cpu_pct"]
        extra = ""
        if "client_messages" in r:
            extra += f", reading client got {r['client_messages']} messages"
        if "stalled_messages" in r:
            extra += f", stalled client had {r['stalled_messages']} when it read at the end"
        print(f"RESULT live {what}: Imu stamp -> command p50 {lat.get('p50_ms', float('nan')):.3f} / p99 "
              f"{lat.get('p99_ms', float('nan')):.3f} / max {lat.get('max_ms', float('nan')):.3f} ms, "
              f"timer jitter p99 {tim.get('jitter_p99_ms', float('nan')):.3f} ms, missed ticks "
              f"{tim.get('missed', '-')}, watchdog_late {int(cnt.get('watchdog_late', 0))}; CPU controller "
              f"{cpu.get('controller', float('nan')):.1f} %, live {cpu.get('live', 0.0):.1f} %{extra}",
              flush=True)
    return status


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="live_bench", description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=None, help="seconds of each run (30)")
    parser.add_argument("--quick", action="store_true", help="10 s runs")
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())

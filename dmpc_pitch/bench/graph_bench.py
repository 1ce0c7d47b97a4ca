"""``dmpc-pitch bench --only graph``: the node graph's speed, timing and fidelity.

1. Fidelity of the physics step (offline, no ROS): both controllers' nominal step metrics
   for physics steps of 5, 2.5, 1 ms against a 0.5 ms run (and the compensator with the
   zoh discretization of Gf, the sensitive variant) (the graph equals the
   offline loop at the same step to rounding, test_graph.py, so these are the graph's).
2. Sim-time speed of the whole graph (``dmpc-pitch run``, five processes) for physics
   rates 200, 400, 1000 Hz, EventsExecutor and SingleThreadedExecutor, against the
   offline simulator at the same step timed in this run (the ratio is the graph's cost);
   CPU per node from /proc, per simulated second, after a 1 s warm-up.
3. Real time over ``--rt-duration`` s (default 60) per executor: timer period jitter,
   sample -> fin-command latency (at the actuator; and at the controller's publish),
   loop delay sample -> fin movement, missed ticks / late commands, CPU per node (%% of
   a core from /proc over the steady window: start-up + 2 s cut).

Figures depend on the machine's load (2 cores shared here): read the ratios and the
aims' verdicts, not the absolute numbers, and rerun to compare.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

CLK_TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
AIMS = dict(sim_speed=2.0, latency_p99_ms=2.0, missed=0, cpu_pct=5.0)


# --------------------------------------------------------------------------------------
# 1. fidelity of the physics step (offline)
# --------------------------------------------------------------------------------------
def fidelity(duration_s: float = 20.0) -> list[dict]:
    from ..analysis.metrics import step_metrics
    from ..config.scenario import LoopParams, Scenario
    from ..core.params import CompensatorParams, TimingParams
    from ..sim.closed_loop import simulate

    rows = []
    for label in ("compensator", "compensator-zoh", "dmpc"):
        controller = label.split("-")[0]
        comp = CompensatorParams(discretization="zoh") if label.endswith("zoh") else CompensatorParams()
        runs = {}
        for dt in (0.0005, 0.001, 0.0025, 0.005):
            sc = Scenario(compensator=comp, loop=LoopParams(controller=controller),
                          timing=TimingParams(physics_rate_hz=1.0 / dt))
            r = simulate(sc, duration_s=duration_s if controller == "compensator" else 50.0)
            runs[dt] = step_metrics(r.t_s, r.pitch_rad, 0.1)
        ref = runs[0.0005]
        for dt, m in runs.items():
            rows.append(dict(controller=label, physics_dt_ms=dt * 1e3, overshoot_pct=m["overshoot_pct"],
                             settling_s=m["settling_time_s"], rise_s=m["rise_time_s"],
                             d_overshoot_pct_pts=m["overshoot_pct"] - ref["overshoot_pct"],
                             d_settling_pct=100.0 * (m["settling_time_s"] / ref["settling_time_s"] - 1.0)))
    return rows


# --------------------------------------------------------------------------------------
# the graph through the launcher, with /proc CPU sampling
# --------------------------------------------------------------------------------------
def _cpu_s(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / CLK_TCK          # utime + stime
    except (OSError, IndexError, ValueError):
        return None


class _Sampler(threading.Thread):
    """CPU time of each node process every 0.2 s: (monotonic_ns, {node: cpu_s})."""

    def __init__(self):
        super().__init__(daemon=True)
        self.pids: dict[str, int] = {}
        self.samples: list[tuple[int, dict]] = []
        self.stop = threading.Event()

    def run(self):
        while not self.stop.is_set():
            now = time.monotonic_ns()
            cpu = {n: c for n, pid in list(self.pids.items()) if (c := _cpu_s(pid)) is not None}
            self.samples.append((now, cpu))
            self.stop.wait(0.2)

    def cpu_between(self, t0_ns: int, t1_ns: int) -> dict[str, float]:
        """CPU seconds each node used between two monotonic times (nearest samples)."""
        def at(t):
            best = min(self.samples, key=lambda s: abs(s[0] - t))
            return best
        (a_t, a), (b_t, b) = at(t0_ns), at(t1_ns)
        dt = (b_t - a_t) * 1e-9
        return {n: (b[n] - a[n], dt) for n in b if n in a}


def run_graph(args_list: list[str], log_dir: Path, timeout_s: float) -> tuple[int, str, _Sampler]:
    cmd = [sys.executable, "-m", "dmpc_pitch.launcher", "--log-dir", str(log_dir), *args_list]
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    sampler = _Sampler()
    sampler.start()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    out = []
    deadline = time.monotonic() + timeout_s
    for line in proc.stdout:
        out.append(line)
        m = re.search(r"started (\w+) \(pid (\d+)\)", line)
        if m:
            sampler.pids[m.group(1)] = int(m.group(2))
        if time.monotonic() > deadline:
            proc.terminate()
    rc = proc.wait()
    sampler.stop.set()
    sampler.join()
    return rc, "".join(out), sampler


def _stats(stats_dir: Path) -> dict[str, dict]:
    return {p.stem: json.loads(p.read_text()) for p in Path(stats_dir).glob("*.json")}


def sim_speed(rate_hz: float, executor: str, duration_s: float, work: Path, clock_every_step: bool = False):
    from ..timing.stats import from_json

    tag = f"sim_{rate_hz:g}_{executor}{'_clockstep' if clock_every_step else ''}"
    stats_dir = work / tag / "stats"
    extra = ["--param", f"plant:clock_every_step:={'true' if clock_every_step else 'false'}"]
    rc, out, sampler = run_graph(["--sim-time", "--quiet", "--duration", str(duration_s),
                                  "--physics-rate", str(rate_hz), "--executor", executor,
                                  "--stats-dir", str(stats_dir), *extra],
                                 work / tag / "logs", timeout_s=600)
    if rc != 0:
        raise RuntimeError(f"graph run {tag} failed ({rc}):\n{out[-2000:]}")
    st = _stats(stats_dir)
    plant = from_json(st["plant"]).counters
    cpu = sampler.cpu_between(int(plant["warm_mono_ns"]), int(plant["end_mono_ns"]))
    sim_window = plant["sim_s"] - plant["warm_sim_s"]
    return dict(rate_hz=rate_hz, executor=executor, clock_every_step=clock_every_step,
                speed=plant["steady_speed"],
                cpu_ms_per_sim_s={n: 1e3 * c / sim_window for n, (c, _) in cpu.items()})


def offline_speed(rate_hz: float, duration_s: float) -> float:
    from ..config.scenario import LoopParams, Scenario
    from ..core.params import TimingParams
    from ..sim.closed_loop import simulate

    sc = Scenario(loop=LoopParams(controller="dmpc"), timing=TimingParams(physics_rate_hz=rate_hz))
    t0 = time.perf_counter()
    simulate(sc, duration_s=duration_s)
    return duration_s / (time.perf_counter() - t0)


def real_time(executor: str, duration_s: float, work: Path, controller: str = "dmpc") -> dict:
    from ..timing.stats import from_json

    tag = f"rt_{executor}_{controller}"
    stats_dir = work / tag / "stats"
    rc, out, sampler = run_graph(["--real-time", "--quiet", "--controller", controller, "--duration",
                                  str(duration_s), "--executor", executor, "--stats-dir", str(stats_dir)],
                                 work / tag / "logs", timeout_s=duration_s + 120)
    if rc != 0:
        raise RuntimeError(f"real-time run {tag} failed ({rc}):\n{out[-2000:]}")
    nodes = {n: from_json(d) for n, d in _stats(stats_dir).items()}
    firsts = [p.times[0] for s in nodes.values() for p in s.periods.values() if len(p.times)]
    lasts = [p.times[-1] for s in nodes.values() for p in s.periods.values() if len(p.times)]
    cut = max(firsts) + 2_000_000_000          # every node up, plus 2 s
    end = min(lasts)
    res = dict(executor=executor, controller=controller, window_s=(end - cut) * 1e-9, nodes={})
    cpu = sampler.cpu_between(cut, end)
    for n, s in nodes.items():
        summ = s.summary(since_ns=cut)
        c, dt = cpu.get(n, (math.nan, math.nan))
        res["nodes"][n] = dict(periods=summ["periods"], samples=summ["samples"], counters=summ["counters"],
                               cpu_pct=100.0 * c / dt if dt else math.nan)
    return res


# --------------------------------------------------------------------------------------
# report
# --------------------------------------------------------------------------------------
def _ok(flag: bool) -> str:
    return "meets aim" if flag else "MISSES aim"


def print_fidelity(rows):
    print("  physics step -> nominal step metrics (offline = graph at that step), vs 0.5 ms:")
    print("    controller       step    overshoot   settling   d overshoot  d settling")
    for r in rows:
        print(f"    {r['controller']:<15} {r['physics_dt_ms']:>5.1f} ms {r['overshoot_pct']:>8.2f} % "
              f"{r['settling_s']:>8.3f} s {r['d_overshoot_pct_pts']:>+9.2f} pt "
              f"{r['d_settling_pct']:>+9.2f} %")
    print("    (a 10 ms exchange is refused: its grid cannot represent Td = 15 ms)")


def print_sim(rows, offline: dict):
    print("  sim-time speed after 1 s warm-up (x real time), CPU per simulated second [ms]:")
    for r in rows:
        cpu = ", ".join(f"{n} {v:.0f}" for n, v in sorted(r["cpu_ms_per_sim_s"].items()))
        total = sum(r["cpu_ms_per_sim_s"].values())
        clock = ", /clock every step" if r["clock_every_step"] else ""
        print(f"    {r['rate_hz']:>6g} Hz {r['executor']:<6}{clock}: {r['speed']:6.2f}x   "
              f"(offline at this step {offline[r['rate_hz']]:.0f}x: graph/offline = "
              f"{r['speed'] / offline[r['rate_hz']]:.4f})  CPU {total:.0f} ms/sim s: {cpu}")


def print_rt(res: dict):
    print(f"  real time, {res['controller']}, {res['executor']} executor, steady window "
          f"{res['window_s']:.1f} s:")
    lat_p99 = []
    missed = 0
    for n, d in sorted(res["nodes"].items()):
        parts = []
        for k, p in d["periods"].items():
            parts.append(f"{k} jitter p50/p99/max {p['jitter_p50_ms']:.3f}/{p['jitter_p99_ms']:.3f}/"
                         f"{p['jitter_max_ms']:.3f} ms, missed {p['missed']}")
            missed += p["missed"]
        for k, s in d["samples"].items():
            parts.append(f"{k} p50/p99/max {s['p50_ms']:.3f}/{s['p99_ms']:.3f}/{s['max_ms']:.3f} ms")
            if k == "command_latency":
                lat_p99.append(s["p99_ms"])
        for k in ("late_commands", "missed_samples", "watchdog_late", "late_steps"):
            if d["counters"].get(k):
                parts.append(f"{k} {d['counters'][k]:g}")
        print(f"    {n:<11} CPU {d['cpu_pct']:5.1f} %  " + "; ".join(parts))
    if lat_p99:
        print(f"    sample -> fin command at the actuator p99 {lat_p99[0]:.3f} ms: "
              f"{_ok(lat_p99[0] < AIMS['latency_p99_ms'])} (< {AIMS['latency_p99_ms']} ms); "
              f"missed timer periods {missed}: {_ok(missed == 0)}; "
              "100 Hz nodes CPU: " + ", ".join(
                  f"{n} {d['cpu_pct']:.1f} % {_ok(d['cpu_pct'] < AIMS['cpu_pct'])}"
                  for n, d in sorted(res["nodes"].items())
                  if n in ("controller", "compensator", "reference")))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true", help="short runs")
    parser.add_argument("--duration", type=float, default=None, help="simulated seconds per sim-time run")
    parser.add_argument("--rt-duration", type=float, default=None, help="seconds per real-time run (60)")
    parser.add_argument("--json", default=None, help="also write the figures here")
    parser.add_argument("--skip", action="append", default=[], choices=("fidelity", "sim", "rt"))


def run(args) -> int:
    quick = bool(getattr(args, "quick", False))
    sim_d = getattr(args, "duration", None) or (5.0 if quick else 20.0)
    rt_d = getattr(args, "rt_duration", None) or (10.0 if quick else 60.0)
    skip = set(getattr(args, "skip", []) or [])
    work = Path(tempfile.mkdtemp(prefix="dmpc_pitch_graph_bench_"))
    print(f"  (logs and stats in {work}; ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')})", flush=True)
    out: dict = {}
    try:
        if "fidelity" not in skip:
            print("  fidelity of the physics step (offline) ...", flush=True)
            out["fidelity"] = fidelity(10.0 if quick else 20.0)
            print_fidelity(out["fidelity"])
        if "sim" not in skip:
            combos = [(400.0, "events", False), (400.0, "single", False)]
            if not quick:
                combos += [(200.0, "events", False), (1000.0, "events", False), (400.0, "events", True)]
            offline = {}
            for rate in sorted({c[0] for c in combos}):
                offline[rate] = offline_speed(rate, sim_d)
            rows = []
            for rate, ex, clk in combos:
                print(f"  sim-time run: {rate:g} Hz, {ex}{', /clock every step' if clk else ''}, "
                      f"{sim_d:g} s ...", flush=True)
                rows.append(sim_speed(rate, ex, sim_d, work, clk))
            out["sim"], out["offline_speed"] = rows, offline
            print_sim(rows, offline)
            default = next(r for r in rows if r["rate_hz"] == 400.0 and r["executor"] == "events"
                           and not r["clock_every_step"])
            print(f"    default (400 Hz, events): {default['speed']:.2f}x: "
                  f"{_ok(default['speed'] >= AIMS['sim_speed'])} (>= {AIMS['sim_speed']}x)")
        if "rt" not in skip:
            out["rt"] = []
            for ex in ("events", "single"):
                print(f"  real-time run: {ex} executor, {rt_d:g} s ...", flush=True)
                res = real_time(ex, rt_d, work)
                out["rt"].append(res)
                print_rt(res)
    except RuntimeError as exc:
        print(f"  graph bench failed: {exc}", file=sys.stderr)
        return 1
    path = getattr(args, "json", None)
    if path:
        Path(path).write_text(json.dumps(out, indent=1, default=float))
    return 0

"""``dmpc-pitch bench --only graph``: the node graph's speed, timing and fidelity.

0. What one Imu costs to read (controller) and write (sensor), rclpy vs the direct CDR.
1. Fidelity of the physics step (offline, no ROS): both controllers' nominal step metrics
   for physics steps of 5, 2.5, 1 ms against a 0.5 ms run (and the compensator with the
   zoh discretization of Gf, the sensitive variant) (the graph equals the
   offline loop at the same step to rounding, test_graph.py, so these are the graph's).
2. Sim-time speed of the whole graph (``dmpc-pitch run``, five processes) for physics
   rates 200, 400, 1000 Hz, the waitset loop, EventsExecutor and SingleThreadedExecutor,
   against the offline simulator at the same step timed in this run (the ratio is the graph's cost);
   CPU per node from /proc, per simulated second, after a 1 s warm-up.
3. Real time over ``--rt-duration`` s (default 60), idle and beside ``--load`` busy
   processes, per executor, and loaded with ``--rt-priority``: timer period jitter,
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
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from ..config.kinds import COMPOSED
from ..launcher import started_pids
from ..timing.proc import cpu_s, steal_s

AIMS = dict(sim_speed=2.0, latency_p99_ms=2.0, published_p99_ms=1.0, missed=0, cpu_pct=4.0)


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
# 0. what one Imu costs the controller to read
# --------------------------------------------------------------------------------------
def decode_cost(n: int = 20000) -> dict:
    """Per Imu [us]: the controller's reading (rclpy deserialization + fields vs the direct
    CDR reading) and the sensor's writing (rclpy serialization vs the packed bytes); per
    Float64 [us] the same for the loop's scalar topics (``core.scalar_cdr``)."""
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import Imu
    from std_msgs.msg import Float64

    from ..core.scalar_cdr import float64_cdr
    from ..nodes.msgs import ImuWriter, float64_value, imu_sample, imu_sample_from_cdr

    w = ImuWriter("imu_link", 1e-6, 1e-6)
    data = serialize_message(w.message(123_456_789, 0.1, 0.05))
    f64 = float64_cdr(0.25)
    cases = dict(read_rclpy_us=lambda: imu_sample(deserialize_message(data, Imu)),
                 read_direct_us=lambda: imu_sample_from_cdr(data),
                 write_rclpy_us=lambda: serialize_message(w.message(123_456_789, 0.1, 0.05)),
                 write_direct_us=lambda: w.cdr(123_456_789, 0.1, 0.05),
                 f64_read_rclpy_us=lambda: deserialize_message(f64, Float64).data,
                 f64_read_direct_us=lambda: float64_value(f64),
                 f64_write_rclpy_us=lambda: serialize_message(Float64(data=0.25)),
                 f64_write_direct_us=lambda: float64_cdr(0.25))
    best = dict.fromkeys(cases, math.inf)
    for _ in range(3):                                   # best of three: the machine is shared
        for k, f in cases.items():
            t0 = time.perf_counter()
            for _ in range(n):
                f()
            best[k] = min(best[k], (time.perf_counter() - t0) / n * 1e6)
    return best


def print_decode(d: dict) -> None:
    for what, who in (("read", "controller"), ("write", "sensor")):
        a, b = d[f"{what}_rclpy_us"], d[f"{what}_direct_us"]
        print(f"  one Imu, {what} by the {who}: rclpy {a:.1f} us, direct CDR {b:.1f} us (ratio {a / b:.1f}); "
              f"at 100 Hz {a * 1e-2:.2f} % vs {b * 1e-2:.2f} % of a core")
    for what in ("read", "write"):
        a, b = d[f"f64_{what}_rclpy_us"], d[f"f64_{what}_direct_us"]
        print(f"  one Float64, {what}: rclpy {a:.2f} us, direct CDR {b:.2f} us (ratio {a / b:.1f})")


# --------------------------------------------------------------------------------------
# the graph through the launcher, with /proc CPU sampling
# --------------------------------------------------------------------------------------
class _Sampler(threading.Thread):
    """CPU time of each node process every 0.2 s: (monotonic_ns, {node: cpu_s}); and the
    machine's steal time (``timing.proc.steal_s``): (monotonic_ns, s)."""

    def __init__(self):
        super().__init__(daemon=True)
        self.pids: dict[str, int] = {}
        self.samples: list[tuple[int, dict]] = []
        self.steal: list[tuple[int, float]] = []
        self.stop = threading.Event()

    def run(self):
        while not self.stop.is_set():
            now = time.monotonic_ns()
            cpu = {n: c for n, pid in list(self.pids.items()) if (c := cpu_s(pid)) is not None}
            self.samples.append((now, cpu))
            if (s := steal_s()) is not None:
                self.steal.append((now, s))
            self.stop.wait(0.2)

    def steal_between(self, t0_ns: int, t1_ns: int) -> float:
        """Steal time [s] between the samples nearest to two monotonic times (nan: none)."""
        if not self.steal:
            return math.nan
        a, b = (min(self.steal, key=lambda s, t=t: abs(s[0] - t))[1] for t in (t0_ns, t1_ns))
        return b - a

    def cpu_between(self, t0_ns: int, t1_ns: int) -> dict[str, tuple[float, float]]:
        """(CPU seconds, seconds) of each node process between two monotonic times, from its
        own samples nearest to each (a process that ended just before ``t1_ns``, the first
        one stopped, has no sample at the nearest time of all)."""
        out = {}
        for n in {n for _, cpu in self.samples for n in cpu}:
            have = [(t, cpu[n]) for t, cpu in self.samples if n in cpu]
            (a_t, a), (b_t, b) = (min(have, key=lambda s, t=t: abs(s[0] - t)) for t in (t0_ns, t1_ns))
            if b_t > a_t:
                out[n] = (b - a, (b_t - a_t) * 1e-9)
        return out


def late_calls(nodes: dict, t0_ns: int, t1_ns: int) -> list[tuple[int, str]]:
    """(time, node) of every timer call at least half a period late on the one before (the
    calls after which ``Periods.summary`` counts one missed period or more) between two
    monotonic times, in time order."""
    out = []
    for n, s in nodes.items():
        for p in s.periods.values():
            t = [x for x in p.times if t0_ns <= x <= t1_ns]
            out += [(b, n) for a, b in zip(t, t[1:], strict=False) if 2 * (b - a) >= 3 * p.nominal_ns]
    return sorted(out)


def shared_late_calls(calls: list[tuple[int, str]], process_of, within_ns: int = 2_000_000) -> int:
    """How many of ``calls`` have a late call of another process within ``within_ns``: a
    stall of the machine, not of one process (``process_of``: node -> its process)."""
    return sum(1 for t, n in calls
               if any(abs(u - t) <= within_ns and process_of(m) != process_of(n) for u, m in calls))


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
        sampler.pids.update(started_pids(line))
        if time.monotonic() > deadline:
            proc.terminate()
    rc = proc.wait()
    sampler.stop.set()
    sampler.join()
    return rc, "".join(out), sampler


def _stats(stats_dir: Path) -> dict[str, dict]:
    return {p.stem: json.loads(p.read_text()) for p in Path(stats_dir).glob("*.json")}


def sim_speed(rate_hz: float, executor: str, duration_s: float, work: Path, clock_every_step: bool = False,
              sim_process: bool = False):
    """One sim-time run through the launcher; ``sim_process``: ``--sim-process`` (the simulator
    side in one process)."""
    from ..timing.stats import from_json

    tag = (f"sim_{rate_hz:g}_{executor}{'_clockstep' if clock_every_step else ''}"
           f"{'_simprocess' if sim_process else ''}")
    stats_dir = work / tag / "stats"
    extra = ["--param", f"plant:clock_every_step:={'true' if clock_every_step else 'false'}"]
    if sim_process:
        extra.append("--sim-process")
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
                sim_process=sim_process, speed=plant["steady_speed"],
                cpu_ms_per_sim_s={n: 1e3 * c / sim_window for n, (c, _) in cpu.items()})


def repeated_400(n: int, duration_s: float, work: Path, five: dict, composed: dict,
                 offline_x: float) -> dict:
    """The default lockstep (400 Hz, events) and the composed one, ``n`` runs each with the
    first pair: the pairs alternate, and the offline loop is timed again with each pair; one
    run's speed moves by a third between runs on a shared machine, so medians."""
    import statistics

    speeds = {"five": [five["speed"]], "composed": [composed["speed"]]}
    offline = [offline_x]
    for i in range(1, n):
        print(f"  sim-time pair {i + 1} of {n}: 400 Hz, events, five processes and --sim-process ...",
              flush=True)
        try:
            speeds["five"].append(sim_speed(400.0, "events", duration_s, work / f"pair{i}")["speed"])
            speeds["composed"].append(sim_speed(400.0, "events", duration_s, work / f"pair{i}",
                                                sim_process=True)["speed"])
        except RuntimeError as exc:
            print(f"    FAILED: {str(exc).splitlines()[0]}; see {work}", flush=True)
            break
        offline.append(offline_speed(400.0, duration_s))
    med = {k: statistics.median(v) for k, v in speeds.items()}
    off = statistics.median(offline)
    print(f"    400 Hz, events, {len(speeds['composed'])} runs each: five processes "
          f"{' '.join(f'{s:.2f}' for s in speeds['five'])} (median {med['five']:.2f}x), --sim-process "
          f"{' '.join(f'{s:.2f}' for s in speeds['composed'])} (median {med['composed']:.2f}x): "
          f"{med['composed'] / med['five']:.2f}x; offline median {off:.0f}x: graph/offline "
          f"{med['composed'] / off:.4f} composed, {med['five'] / off:.4f} five processes")
    return dict(speeds=speeds, offline=offline, median=med, offline_median=off)


def offline_speed(rate_hz: float, duration_s: float) -> float:
    from ..config.scenario import LoopParams, Scenario
    from ..core.params import TimingParams
    from ..sim.closed_loop import simulate

    sc = Scenario(loop=LoopParams(controller="dmpc"), timing=TimingParams(physics_rate_hz=rate_hz))
    simulate(sc, duration_s=1.0)                 # imports and caches out of the timing
    t0 = time.perf_counter()
    simulate(sc, duration_s=duration_s)
    return duration_s / (time.perf_counter() - t0)


@dataclass(frozen=True)
class RtVariant:
    """One real-time run of the bench: executor, busy processes beside it, placement."""

    executor: str
    load: int = 0
    rt_priority: int | None = None
    cpus: str | None = None
    sim_process: bool = False        # --sim-process: the simulator side in one process

    @property
    def tag(self) -> str:
        t = f"{self.executor}_load{self.load}" + ("_simprocess" if self.sim_process else "")
        if self.rt_priority is not None:
            t += f"_rt{self.rt_priority}"
        if self.cpus is not None:
            t += f"_cpus{self.cpus.replace(',', '+')}"
        return t

    def label(self) -> str:
        extra = "".join([f", --rt-priority {self.rt_priority}" if self.rt_priority is not None else "",
                         f", --cpus {self.cpus}" if self.cpus is not None else "",
                         ", --sim-process" if self.sim_process else ""])
        return f"{self.executor}, {'idle' if not self.load else f'{self.load} busy'}{extra}"


def _recording_losses(rec_dir: Path) -> dict[str, dict]:
    """Per topic of the recording: messages, sequence gaps (lost between publisher and file)."""
    from ..analysis.flight import before_first, sequence_gaps
    from ..analysis.log import read_log

    log = read_log(rec_dir)
    return {t: dict(count=len(s), gaps=int(sequence_gaps(s.sequence)),
                    before_first=int(before_first(s.sequence))) for t, s in log.series.items()}


def real_time(v: RtVariant, duration_s: float, work: Path, controller: str = "dmpc",
              record: bool = True) -> dict:
    """One real-time run of ``v`` (recorded, so the loss per topic is measured too)."""
    from ..core.params import ActuatorParams, TimingParams
    from ..timing.stats import from_json
    from .load import BusyLoad

    tag = f"rt_{controller}_{v.tag}"
    stats_dir = work / tag / "stats"
    args = ["--real-time", "--quiet", "--controller", controller, "--duration", str(duration_s),
            "--executor", v.executor, "--stats-dir", str(stats_dir)]
    if v.rt_priority is not None:
        args += ["--rt-priority", str(v.rt_priority)]
    if v.cpus is not None:
        args += ["--cpus", v.cpus]
    if v.sim_process:
        args.append("--sim-process")
    rec_dir = work / tag / "recording"
    if record:
        args += ["--record", str(rec_dir)]
    with BusyLoad(v.load, max_s=duration_s + 300):
        rc, out, sampler = run_graph(args, work / tag / "logs", timeout_s=duration_s + 120)
        load_avg = os.getloadavg()[0]
    if rc != 0:
        raise RuntimeError(f"real-time run {tag} failed ({rc}):\n{out[-2000:]}")
    nodes = {n: from_json(d) for n, d in _stats(stats_dir).items()}
    firsts = [p.times[0] for s in nodes.values() for p in s.periods.values() if len(p.times)]
    lasts = [p.times[-1] for s in nodes.values() for p in s.periods.values() if len(p.times)]
    cut = max(firsts) + 2_000_000_000          # every node up, plus 2 s
    end = min(lasts)
    res = dict(variant=v.label(), executor=v.executor, load=v.load, rt_priority=v.rt_priority, cpus=v.cpus,
               controller=controller, window_s=(end - cut) * 1e-9, load_avg_1min=load_avg, nodes={})
    cpu = sampler.cpu_between(cut, end)
    res["steal_ms"] = 1e3 * sampler.steal_between(cut, end)
    composed = set(COMPOSED["simulator"].nodes) if v.sim_process else set()
    calls = late_calls(nodes, cut, end)
    res["late_calls"] = len(calls)
    res["late_calls_shared"] = shared_late_calls(calls, lambda n: "simulator" if n in composed else n)
    for n, s in nodes.items():
        summ = s.summary(since_ns=cut)
        c, dt = cpu.get(n, (math.nan, math.nan))
        res["nodes"][n] = dict(periods=summ["periods"], samples=summ["samples"], counters=summ["counters"],
                               cpu_pct=100.0 * c / dt if dt else math.nan)
    # per process (a composition's nodes share one: --sim-process)
    res["process_cpu_pct"] = {n: 100.0 * c / dt if dt else math.nan for n, (c, dt) in cpu.items()}
    # loop delay sample -> fin movement is Td unless the command was published a period or
    # more after its sample (the actuator gives it to a later tick: Td + n Ts) or reached the
    # actuator after t_k + Td - dt (applied at the next physics step)
    td_ns, ts_ns = int(round(ActuatorParams().delay_s * 1e9)), TimingParams().Ts_ns

    def after_cut(node, name):
        smp = nodes[node].samples.get(name) if node in nodes else None
        return [] if smp is None else [x for x, t in zip(smp.values, smp.times, strict=True) if t >= cut]

    ctl_name = "controller" if controller == "dmpc" else controller
    published = after_cut(ctl_name, "sample_to_command")
    applied = after_cut("actuator", "loop_delay")
    res["loop_delay"] = dict(n=len(published), late_publish=sum(1 for x in published if x >= ts_ns),
                             late_at_actuator=sum(1 for x in applied if x > td_ns), td_ms=td_ns * 1e-6)
    res["loop_delay"]["over_td"] = res["loop_delay"]["late_publish"] + res["loop_delay"]["late_at_actuator"]
    ctl = nodes.get(controller if controller != "dmpc" else "controller")
    if ctl is not None:
        c = ctl.counters
        trips = ctl.samples.get("watchdog_trip")
        in_window = sum(1 for t in trips.times if cut <= t <= end) if trips is not None else 0
        res["supervisor"] = dict(watchdog_trips=in_window, watchdog_trips_whole_run=int(
                                     c.get("supervisor_watchdog_trips", 0)),
                                 held_ticks=int(c.get("supervisor_held_ticks", 0)),
                                 refused=int(c.get("supervisor_rejected", 0)),
                                 accepted=int(c.get("supervisor_accepted", 0)))
    if record:
        try:
            res["recording"] = _recording_losses(rec_dir)
        except Exception as exc:                 # a bench reports, it does not stop
            res["recording_error"] = str(exc)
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
        clock += ", --sim-process" if r.get("sim_process") else ""
        print(f"    {r['rate_hz']:>6g} Hz {r['executor']:<6}{clock}: {r['speed']:6.2f}x   "
              f"(offline at this step {offline[r['rate_hz']]:.0f}x: graph/offline = "
              f"{r['speed'] / offline[r['rate_hz']]:.4f})  CPU {total:.0f} ms/sim s: {cpu}")


def print_rt(res: dict):
    print(f"  real time, {res['controller']}, {res['variant']}, steady window {res['window_s']:.1f} s, "
          f"load average {res['load_avg_1min']:.2f}, steal {res.get('steal_ms', math.nan):.0f} ms:")
    for n, d in sorted(res["nodes"].items()):
        parts = []
        for k, p in d["periods"].items():
            parts.append(f"{k} jitter p50/p99/max {p['jitter_p50_ms']:.3f}/{p['jitter_p99_ms']:.3f}/"
                         f"{p['jitter_max_ms']:.3f} ms, missed {p['missed']}")
        for k, s in d["samples"].items():
            parts.append(f"{k} p50/p99/max {s['p50_ms']:.3f}/{s['p99_ms']:.3f}/{s['max_ms']:.3f} ms")
        for k in ("late_commands", "watchdog_late", "late_steps"):
            if d["counters"].get(k):
                parts.append(f"{k} {d['counters'][k]:g}")
        cpu = "(in a composition)" if math.isnan(d["cpu_pct"]) else f"CPU {d['cpu_pct']:5.1f} %"
        print(f"    {n:<11} {cpu}  " + "; ".join(parts))
    for n, c in sorted(res.get("process_cpu_pct", {}).items()):
        if n not in res["nodes"]:
            print(f"    process {n}: CPU {c:5.1f} % (its nodes together)")
    if "recording" in res:
        lost = ", ".join(f"{t} {r['gaps']}" for t, r in sorted(res["recording"].items()))
        print(f"    recording: messages lost per topic (sequence gaps): {lost}")
    elif "recording_error" in res:
        print(f"    recording: unreadable: {res['recording_error']}")


def _sample(res: dict, node: str, name: str) -> dict:
    return res["nodes"].get(node, {}).get("samples", {}).get(name) or {}


def summary_row(res: dict) -> dict:
    """The figures of one run that the comparison table shows."""
    ctl = "controller" if res["controller"] == "dmpc" else res["controller"]
    pub, act = _sample(res, ctl, "sample_to_command"), _sample(res, "actuator", "command_latency")
    missed = {n: sum(p["missed"] for p in d["periods"].values()) for n, d in res["nodes"].items()}
    skipped = {n: int(d["counters"].get("late_steps", 0)) for n, d in res["nodes"].items()
               if "physics_timer" in d["periods"]}
    ld = res.get("loop_delay", {})
    rec = res.get("recording", {})
    return dict(variant=res["variant"], load_avg=res["load_avg_1min"],
                pub=(pub.get("p50_ms", math.nan), pub.get("p99_ms", math.nan), pub.get("max_ms", math.nan)),
                act=(act.get("p50_ms", math.nan), act.get("p99_ms", math.nan), act.get("max_ms", math.nan)),
                over_td=ld.get("over_td", 0), n_delay=ld.get("n", 0),
                missed=missed, skipped=skipped, steal_ms=res.get("steal_ms", math.nan),
                cpu={**{n: d["cpu_pct"] for n, d in res["nodes"].items()
                        if not math.isnan(d["cpu_pct"])},
                     **{n: c for n, c in res.get("process_cpu_pct", {}).items()
                        if n not in res["nodes"]}},
                lost=sum(r["gaps"] for r in rec.values()) if rec else None,
                lost_by_topic={t: r["gaps"] for t, r in rec.items() if r["gaps"]},
                trips=res.get("supervisor", {}).get("watchdog_trips", 0),
                held=res.get("supervisor", {}).get("held_ticks", 0))


def print_comparison(results: list[dict]) -> None:
    """Idle and loaded side by side: one line per run, then the verdicts against the aims."""
    print("  real time, side by side (steady window; latencies p50/p99/max in ms):")
    for res in results:
        r = summary_row(res)
        ctl = "controller" if res["controller"] == "dmpc" else res["controller"]
        share = 100.0 * (1 - r["over_td"] / r["n_delay"]) if r["n_delay"] else math.nan
        missed = ", ".join(f"{n} {m}" for n, m in sorted(r["missed"].items()))
        cpu = ", ".join(f"{n} {c:.1f}" for n, c in sorted(r["cpu"].items()))
        lost = "not recorded" if r["lost"] is None else (
            f"{r['lost']}" + (f" ({', '.join(f'{t} {g}' for t, g in r['lost_by_topic'].items())})"
                              if r["lost_by_topic"] else ""))
        print(f"    [{r['variant']}] load avg {r['load_avg']:.2f}")
        print(f"      sample -> command published {'/'.join(f'{x:.2f}' for x in r['pub'])}, "
              f"at the actuator {'/'.join(f'{x:.2f}' for x in r['act'])}; loop delay = Td for "
              f"{share:.3f} % of {r['n_delay']} samples ({r['over_td']} later)")
        skipped = ", ".join(f"{n} {m}" for n, m in sorted(r["skipped"].items()))
        print(f"      missed periods (a call >= half a period late): {missed}; physics periods "
              f"skipped (no step at that grid time, whole run): {skipped}; steal {r['steal_ms']:.0f} ms")
        print(f"      late calls {res.get('late_calls', 0)}, of them at the same moment as one of another "
              f"process (within 2 ms: the machine's stall) {res.get('late_calls_shared', 0)}")
        print(f"      CPU % of a core: {cpu}")
        print(f"      messages lost (recording, all topics): {lost}; controller: watchdog trips "
              f"{r['trips']}, Imu samples missed {r['held']}")
        if res["load"] == 0:
            c, a = r["cpu"].get(ctl, math.nan), AIMS
            print(f"      aims (idle): controller CPU {c:.1f} % {_ok(c <= a['cpu_pct'])} "
                  f"(<= {a['cpu_pct']:g} %); published p99 {_ok(r['pub'][1] < a['published_p99_ms'])} "
                  f"(< {a['published_p99_ms']:g} ms); at the actuator p99 "
                  f"{_ok(r['act'][1] < a['latency_p99_ms'])} (< {a['latency_p99_ms']:g} ms); "
                  f"missed 100 Hz periods {r['missed'].get(ctl, 0)} {_ok(r['missed'].get(ctl, 0) == 0)}")
        else:
            print(f"      aims (loaded): loop delay = Td for >= 99.9 %: {_ok(share >= 99.9)}; no spurious "
                  f"failsafe: {_ok(r['trips'] == 0)}; nothing lost on a reliable topic: "
                  f"{_ok(r['lost'] == 0)}")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true", help="short runs")
    parser.add_argument("--duration", type=float, default=None, help="simulated seconds per sim-time run")
    add_suite_arguments(parser)


def add_suite_arguments(parser) -> None:
    """The graph suite's own options (``dmpc-pitch bench`` shows them in their group)."""
    parser.add_argument("--rt-duration", type=float, default=None, help="seconds per real-time run (60)")
    parser.add_argument("--json", default=None, help="also write the figures here")
    parser.add_argument("--sim-repeat", type=int, default=None, metavar="N",
                        help="runs of each 400 Hz events lockstep (five processes, --sim-process), "
                             "alternating, medians printed (default 5; 1 with --quick)")
    parser.add_argument("--skip", action="append", default=[], choices=("decode", "fidelity", "sim", "rt"))
    parser.add_argument("--load", type=int, default=4, metavar="N",
                        help="busy processes beside the loaded real-time runs (default 4: two per core "
                             "on two cores; 0: idle runs only)")
    parser.add_argument("--executors", default="events,waitset", metavar="LIST",
                        help="executors of the idle and loaded runs; the first also runs with "
                             "--rt-priority (default events,waitset)")
    parser.add_argument("--rt-priority", type=int, default=50, metavar="P",
                        help="SCHED_RR priority of the runs with it: the composed simulator side idle, "
                             "and the loaded run (default 50; 0: no such runs)")


def rt_variants(args) -> list[RtVariant]:
    """Idle per executor, the composed simulator side idle, and with ``--rt-priority``; under
    ``--load`` per executor, then the first executor with ``--rt-priority`` (the priority runs
    skipped, with the OS's reason, where the OS refuses it)."""
    from ..config.schema import EXECUTORS
    from ..timing.placement import Placement, PlacementError

    executors = [e.strip() for e in str(getattr(args, "executors", "events,waitset")).split(",") if e.strip()]
    bad = [e for e in executors if e not in EXECUTORS]
    if bad or not executors:
        raise RuntimeError(f"--executors {getattr(args, 'executors', '')!r}: expected some of "
                           f"{', '.join(EXECUTORS)}")
    load = int(getattr(args, "load", 4) or 0)
    prio = int(getattr(args, "rt_priority", 50) or 0)
    if prio:
        try:
            Placement(prio).check()
        except PlacementError as exc:
            print(f"  (no run with --rt-priority {prio}: {exc})", flush=True)
            prio = 0
    out = [RtVariant(e) for e in executors] + [RtVariant(executors[0], sim_process=True)]
    if prio:          # the simulator side as a test bench would run it: one process, real-time priority
        out.append(RtVariant(executors[0], sim_process=True, rt_priority=prio))
    if load > 0:
        out += [RtVariant(e, load) for e in executors]
        if prio:
            out.append(RtVariant(executors[0], load, rt_priority=prio))
    return out


def run(args) -> int:
    quick = bool(getattr(args, "quick", False))
    sim_d = getattr(args, "duration", None) or (5.0 if quick else 20.0)
    rt_d = getattr(args, "rt_duration", None) or (10.0 if quick else 60.0)
    skip = set(getattr(args, "skip", []) or [])
    work = Path(tempfile.mkdtemp(prefix="dmpc_pitch_graph_bench_"))
    print(f"  (logs and stats in {work}; ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')})", flush=True)
    out: dict = {}
    try:
        if "decode" not in skip:
            out["decode"] = decode_cost()
            print_decode(out["decode"])
        if "fidelity" not in skip:
            print("  fidelity of the physics step (offline) ...", flush=True)
            out["fidelity"] = fidelity(10.0 if quick else 20.0)
            print_fidelity(out["fidelity"])
        if "sim" not in skip:
            # (physics rate, executor, /clock every step, the simulator side in one process)
            combos = [(400.0, "events", False, False), (400.0, "events", False, True),
                      (400.0, "waitset", False, False)]
            if not quick:
                combos += [(400.0, "single", False, False), (200.0, "events", False, False),
                           (1000.0, "events", False, False), (1000.0, "events", False, True),
                           (400.0, "events", True, False)]
            offline = {}
            for rate in sorted({c[0] for c in combos}):
                offline[rate] = offline_speed(rate, sim_d)
            rows = []
            for rate, ex, clk, composed in combos:
                print(f"  sim-time run: {rate:g} Hz, {ex}{', /clock every step' if clk else ''}"
                      f"{', --sim-process' if composed else ''}, {sim_d:g} s ...", flush=True)
                try:
                    rows.append(sim_speed(rate, ex, sim_d, work, clk, composed))
                except RuntimeError as exc:        # reported, and the other runs still made
                    print(f"    FAILED: {str(exc).splitlines()[0]}; see {work}", flush=True)
            out["sim"], out["offline_speed"] = rows, offline
            print_sim(rows, offline)
            default = next((r for r in rows if r["rate_hz"] == 400.0 and r["executor"] == "events"
                            and not r["clock_every_step"] and not r["sim_process"]), None)
            if default is not None:
                print(f"    default (400 Hz, events): {default['speed']:.2f}x: "
                      f"{_ok(default['speed'] >= AIMS['sim_speed'])} (>= {AIMS['sim_speed']}x)")
            composed = next((r for r in rows if r["rate_hz"] == 400.0 and r["executor"] == "events"
                             and r["sim_process"]), None)
            if default is not None and composed is not None:
                ratio = composed["speed"] / default["speed"]
                print(f"    --sim-process (400 Hz, events): {composed['speed']:.2f}x, {ratio:.2f}x the "
                      f"separate processes' speed in this run (graph/offline "
                      f"{composed['speed'] / offline[400.0]:.4f} against "
                      f"{default['speed'] / offline[400.0]:.4f})")
                repeat = int(getattr(args, "sim_repeat", None) or (1 if quick else 5))
                if repeat > 1:
                    out["sim_repeat"] = repeated_400(repeat, sim_d, work, default, composed, offline[400.0])
        if "rt" not in skip:
            out["rt"] = []
            for v in rt_variants(args):
                print(f"  real-time run: {v.label()}, {rt_d:g} s ...", flush=True)
                res = real_time(v, rt_d, work)
                out["rt"].append(res)
                print_rt(res)
            print_comparison(out["rt"])
    except RuntimeError as exc:
        print(f"  graph bench failed: {exc}", file=sys.stderr)
        return 1
    path = getattr(args, "json", None)
    if path:
        Path(path).write_text(json.dumps(out, indent=1, default=float))
    return 0

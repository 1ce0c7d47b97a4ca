"""Analysis speed: ``analyze()`` on a 1-hour, 100 Hz whole-loop recording vs rosbags.

    dmpc-pitch bench --only analysis          (or: python -m dmpc_pitch.bench.analysis_bench)

The recording is SYNTHESIZED, not recorded: a 1-hour offline closed loop
(``sim.batch.simulate_batch``, DMPC, square-wave reference of 0.1 rad and 20 s period,
physics step 2.5 ms) written by ``bag.synth.write_sim_recording`` with every loop topic
at 100 Hz (/clock, /pitch/true, /pitch_rate/true, /fin/deflection, /imu,
/pitch/reference, /fin/command: 7 x 360 001 = 2.52 million messages), zstd chunks as the
recorder writes them. It is cached in ``out/bench/`` and reused.

Timed in the same run, both with the file in the page cache: (1)
``analysis.report.analyze`` (read once + every number; best of two), (2)
the same plus the report's plots, then ``--html`` (file size, and the time headless
Chromium takes to draw the page), (3) the baseline: a plain rosbags ``AnyReader`` loop
that deserializes every message. Prints the times and the ratio (aim: (1) < 15 s and
at least 5x faster than (3)).

Then the recorder in real graph runs (``dmpc-pitch run --record``, ``--duration`` s
each, default 30): real time and sim time (the launcher gives the loop's publishers
2000-sample transient-local histories with --record) and, for comparison, both with
100-sample queues: messages written, messages lost per topic (sequence gaps, the
recorder's own count), messages sent before the recorder matched, and the recorder's CPU
time from /proc.
``--quick``: a 2-minute recording and 10 s runs.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from ..launcher import started_pids
from ..timing.proc import cpu_s

CACHE = Path("out/bench")


def make_recording(path: Path, duration_s: float) -> int:
    from ..bag.synth import write_sim_recording
    from ..config.scenario import LoopParams, Scenario
    from ..core.params import TimingParams
    from ..core.reference import ReferenceParams
    from ..sim.batch import simulate_batch

    sc = Scenario(loop=LoopParams(controller="dmpc"), timing=TimingParams(physics_rate_hz=400.0),
                  reference=ReferenceParams(kind="square", amplitude_rad=0.1, period_s=20.0,
                                            duration_s=duration_s))
    t = time.perf_counter()
    print(f"  simulating {duration_s:.0f} s of the closed loop (offline, physics 2.5 ms) ...", flush=True)
    res = simulate_batch(sc, [1.0], [1.0]).run(0)
    print(f"  simulated in {time.perf_counter() - t:.1f} s; writing {path} ...", flush=True)
    tmp = path.with_name(path.name + ".part")
    tmp.unlink(missing_ok=True)
    t = time.perf_counter()
    n = write_sim_recording(tmp, res, progress=lambda k, n: print(
        f"    {100 * k / n:3.0f} %", flush=True) if k and k % (36000 * 10) == 0 else None)
    tmp.replace(path)
    print(f"  wrote {n} messages ({path.stat().st_size / 1e6:.1f} MB) in {time.perf_counter() - t:.1f} s")
    return n


def baseline(path: Path) -> tuple[float, int]:
    """Plain rosbags: AnyReader over every message, deserialize each one."""
    from rosbags.highlevel import AnyReader

    t = time.perf_counter()
    n = 0
    with AnyReader([path]) as reader:
        deserialize = reader.deserialize
        for conn, _t, raw in reader.messages():
            deserialize(raw, conn.msgtype)
            n += 1
    return time.perf_counter() - t, n


def graph_run(mode: str, duration_s: float, work: Path, shallow: bool = False) -> dict:
    """One recorded graph run; messages, drops per topic, recorder CPU seconds.
    ``shallow``: the loop's queues at 100 samples (the launcher gives 2000 with --record)."""
    import os
    import subprocess
    import threading

    from ..analysis.log import read_log
    name = mode + ("_shallow" if shallow else "")
    rec = work / name
    cmd = [sys.executable, "-m", "dmpc_pitch.cli", "run", "--controller", "dmpc", f"--{mode}",
           "--duration", f"{duration_s:g}", "--record", str(rec), "--log-dir", str(work / f"{name}_logs"),
           "--quiet"]
    if shallow:
        for node in ("plant", "actuator", "sensor", "controller", "reference"):
            cmd += ["--param", f"{node}:queue_depth:=100"]
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.setdefault("ROS_DOMAIN_ID", "42")
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    reader.start()
    pid, cpu = None, 0.0
    while proc.poll() is None:
        time.sleep(0.2)
        if pid is None:
            pid = next((started_pids(x)["recorder"] for x in list(lines)
                        if "recorder" in started_pids(x)), None)
        if pid is not None:
            c = cpu_s(pid)
            if c is not None:
                cpu = max(cpu, c)
    reader.join(timeout=5.0)
    wall = time.monotonic() - t0
    files = sorted(rec.glob("*.mcap"))
    if proc.returncode != 0 or not files:
        tail = " | ".join(x.strip() for x in lines[-3:])
        return dict(mode=mode, error=f"run failed (status {proc.returncode}): {tail}; logs in {work}")
    log = read_log(files[0], {})
    stats = log.recorder.topics if log.recorder is not None else {}
    return dict(mode=mode, wall_s=wall, messages=sum(n for _, n in log.available.values()),
                dropped={t: v["dropped"] for t, v in stats.items() if v.get("dropped")},
                before_start={t: v["before_start"] for t, v in stats.items() if v.get("before_start")},
                recorder_cpu_s=cpu)


def html_figures(path: Path) -> None:
    """``analyze --html`` on the recording: time, file size, and the time headless Chromium
    takes from navigation until every plot is drawn (BokehJS idle), JavaScript errors."""
    from ..analysis.report import AnalysisOptions, write_report
    from .browser import Chromium, available

    t = time.perf_counter()
    write_report([path], CACHE / "report_bench_html", [AnalysisOptions()], plots=False, html=True)
    page = CACHE / "report_bench_html" / "report.html"
    line = (f"RESULT analysis html: report.html {page.stat().st_size / 1e6:.2f} MB (BokehJS inlined), "
            f"analyze + page {time.perf_counter() - t:.2f} s")
    why = available()
    if why is None:
        with Chromium() as browser:
            loads = [browser.open(page) for _ in range(2)]
        line += (f", drawn in headless Chromium {min(p.ready_s for p in loads):.2f} s after navigation "
                 f"(best of 2), JavaScript errors {sum(len(p.errors) for p in loads)}")
    else:
        line += f"; no load time ({why})"
    print(line)


def run(args) -> int:
    import tempfile

    from ..analysis.report import AnalysisOptions, analyze, write_report

    quick = bool(getattr(args, "quick", False))
    duration_s = float(getattr(args, "duration_s", None) or (120.0 if quick else 3600.0))
    CACHE.mkdir(parents=True, exist_ok=True)
    path = CACHE / f"analysis_{int(duration_s)}s.mcap"
    print(f"analysis benchmark: {duration_s:.0f} s synthetic whole-loop recording at 100 Hz")
    if not path.exists() or getattr(args, "fresh", False):
        make_recording(path, duration_s)
    else:
        print(f"  reusing {path} ({path.stat().st_size / 1e6:.1f} MB)")
    # both sides warm: the file in the page cache, the libraries imported (control, scipy)
    with path.open("rb") as f:
        while f.read(1 << 24):
            pass
    import control  # noqa: F401
    import scipy.signal  # noqa: F401
    t_an = math.inf
    for _ in range(2):                                  # best of two
        t = time.perf_counter()
        num = analyze(path)
        t_an = min(t_an, time.perf_counter() - t)
    n_msgs = sum(v["count"] for v in num["recording"]["all_topics"].values())
    print(f"  analyze(): {t_an:.2f} s for {n_msgs} messages (read {num['read_s']:.2f} s), "
          f"{len(num['steps'])} steps")
    t = time.perf_counter()
    write_report([path], CACHE / "report_bench", [AnalysisOptions()], plots=True)
    t_rep = time.perf_counter() - t
    print(f"  analyze() + report with plots: {t_rep:.2f} s")
    html_figures(path)
    print("  baseline: rosbags AnyReader + deserialize of every message ...", flush=True)
    t_base, n_base = baseline(path)
    ratio = t_base / t_an
    print(f"  baseline: {t_base:.2f} s for {n_base} messages")
    print(f"RESULT analysis: analyze {t_an:.2f} s (aim < 15 s: {'met' if t_an < 15 else 'NOT met'}), "
          f"with plots {t_rep:.2f} s, rosbags baseline {t_base:.2f} s, ratio {ratio:.1f}x "
          f"(aim >= 5x: {'met' if ratio >= 5 else 'NOT met'})")
    run_s = float(getattr(args, "duration", None) or (10.0 if quick else 30.0))
    work = Path(tempfile.mkdtemp(prefix="dmpc_pitch_recbench_"))
    status = 0
    for mode, shallow in (("real-time", False), ("sim-time", False), ("real-time", True), ("sim-time", True)):
        what = mode + (", queue_depth 100" if shallow else "")
        print(f"  recorder in a {what} graph run of {run_s:g} s ...", flush=True)
        r = graph_run(mode, run_s, work, shallow)
        if "error" in r:
            print(f"RESULT recording {what}: {r['error']}")
            status = 1
            continue
        lost, before = sum(r["dropped"].values()), sum(r["before_start"].values())
        aim = "" if shallow else f" (aim 0: {'met' if lost + before == 0 else 'NOT met'})"
        print(f"RESULT recording {what}: {r['messages']} messages in {r['wall_s']:.1f} s wall, dropped "
              f"{lost} {r['dropped'] or ''}, sent before the recorder matched {before} "
              f"{r['before_start'] or ''}{aim}, recorder CPU {r['recorder_cpu_s']:.2f} s "
              f"({100 * r['recorder_cpu_s'] / r['wall_s']:.1f} % of a core)")
    return status


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="analysis_bench", description=__doc__.splitlines()[0])
    parser.add_argument("--duration-s", type=float, default=3600.0, help="length of the recording")
    parser.add_argument("--fresh", action="store_true", help="regenerate the cached recording")
    parser.add_argument("--duration", type=float, default=None, help="seconds of each graph run (30)")
    parser.add_argument("--quick", action="store_true", help="2-minute recording, 10 s graph runs")
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())

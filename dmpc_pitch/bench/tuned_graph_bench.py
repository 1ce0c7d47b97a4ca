"""The tuned designs through the node graph against the tuner's batch prediction.

For each shipped tuned design (``config/<law>_tuned.yaml``) and each clock (sim time, real
time): ``dmpc-pitch run --config <it> --duration D --record DIR``, then the step metrics of
the recorded true pitch (/pitch/true, every physics step) over the time since the first
/pitch/reference message (the profile's t = 0; publish times), computed as the tuner
computes them (2 % band, steady state over the last
``repro.studies.SS_WINDOW_S``),
beside those of the batch simulation of the same configuration (``sim.batch``). Figures:
rise time, settling time and overshoot of both, their relative difference, and whether it
is within 1 %. In sim time the graph equals the batch to rounding; in real time the
loop's timing is the machine's (scheduling jitter, a late message is a held sample), so
the load average is printed beside the table.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

KINDS = ("dmpc", "compensator")
KEYS = ("rise_time_s", "settling_time_s", "overshoot_pct")
TOLERANCE = 0.01


def _metrics(t_s, pitch, sc) -> dict:
    from ..analysis.metrics import step_metrics
    from ..repro.studies import SS_WINDOW_S

    ref = sc.reference
    m = step_metrics(t_s, pitch, ref.amplitude_rad, 0.0, ref.start_s, ss_window_s=SS_WINDOW_S)
    return {k: float(m[k]) for k in (*KEYS, "settled")}


def predicted(kind: str, duration_s: float) -> tuple[dict, object, tuple]:
    from ..sim.batch import simulate_plants
    from ..tune import cli as tune_cli

    files = tune_cli.loop_files([f"{kind}_tuned.yaml"], kind)
    sc = tune_cli.base_scenario(files, kind)
    r = simulate_plants(sc, [sc.rocket], [sc.actuator], duration_s=duration_s)
    return _metrics(r.t_s, r.pitch_rad[0], sc), sc, (r.t_s, r.pitch_rad[0])


def recorded(path: Path, sc, real_time: bool) -> tuple[dict, tuple]:
    """The step metrics of a recording, t = 0 at its first reference message.

    Real time: the messages' publish times (system clock). Sim time: the plant's i-th
    state is t_i = i dt and the reference's first message is w(0) (the recorded publish
    time of an unstamped message is only the /clock value then, a tick's resolution)."""
    from ..analysis.log import read_log

    log = read_log(path, topics={"/pitch/true": (), "/pitch/reference": ()})
    ref, pitch = log.get("/pitch/reference"), log.get("/pitch/true")
    order = np.argsort(pitch.sequence, kind="stable")
    y = np.asarray(pitch.fields["data"], float)[order]
    if real_time:
        t = (pitch.publish_time_ns[order] - int(ref.publish_time_ns.min())) * 1e-9
    else:
        t = np.arange(y.size) * sc.timing.dt_s
    keep = np.concatenate(([True], np.diff(t) > 0)) & (t >= 0.0)
    return _metrics(t[keep], y[keep], sc), (t[keep], y[keep])


def graph_run(kind: str, real_time: bool, duration_s: float, work: Path) -> tuple[dict | None, str]:
    """The recording's metrics, plus ``max_diff_rad``: the largest difference of its pitch
    from the batch's (interpolated at the recorded times); None and why if the run failed."""
    from .graph_bench import run_graph

    tag = f"{kind}_{'real' if real_time else 'sim'}"
    rec = work / tag
    stats = work / f"{tag}_stats"
    args = ["--controller", kind, "--config", f"{kind}_tuned.yaml", "--duration", str(duration_s),
            "--record", str(rec), "--quiet", "--real-time" if real_time else "--sim-time",
            "--stats-dir", str(stats)]
    rc, out, _ = run_graph(args, work / f"{tag}_logs", timeout_s=duration_s * 10 + 120)
    files = sorted(rec.glob("*.mcap"))
    if rc != 0 or len(files) != 1:
        return None, f"run failed (exit {rc}): {out.strip().splitlines()[-1] if out.strip() else ''}"
    _, sc, (tb, yb) = predicted(kind, duration_s)
    got, (t, y) = recorded(files[0], sc, real_time)
    inside = t <= tb[-1]
    diff = np.abs(y[inside] - np.interp(t[inside], tb, yb))
    got["max_diff_rad"], got["max_diff_at_s"] = float(diff.max()), float(t[inside][np.argmax(diff)])
    got["controller"] = _controller_counts(stats)
    return got, ""


def _controller_counts(stats_dir: Path) -> dict:
    """What the controller's stats say about the run: watchdog trips, held ticks (a sample
    late or missing), commands published a period or more after their sample."""
    import json

    for p in sorted(stats_dir.glob("*.json")):
        c = json.loads(p.read_text()).get("counters", {})
        if "supervisor_law_ticks" in c:
            return dict(trips=int(c.get("supervisor_watchdog_trips", 0)),
                        held=int(c.get("supervisor_held_ticks", 0)), late=int(c.get("late_publish", 0)))
    return {}


def run(args) -> int:
    duration = getattr(args, "duration", None) or (10.0 if getattr(args, "quick", False) else 15.0)
    work = Path(tempfile.mkdtemp(prefix="dmpc_pitch_tuned_graph_"))
    print(f"  {duration:g} s per run; recordings in {work}; "
          f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')}", flush=True)
    load0 = os.getloadavg()
    failed = 0
    rows, sc_amp = [], {}
    for kind in KINDS:
        want, sc, _ = predicted(kind, duration)
        sc_amp[kind] = sc.reference.amplitude_rad
        for real in (False, True):
            clock = "real time" if real else "sim time"
            print(f"  {kind}, {clock} ...", flush=True)
            got, why = graph_run(kind, real, duration, work)
            if got is None:
                print(f"    {why}", flush=True)
                failed += 1
                continue
            rows.append((kind, clock, want, got))
    load1 = os.getloadavg()
    print("")
    print("  | design | clock | rise [s] graph / batch | settling [s] graph / batch | "
          "overshoot [%] graph / batch | within 1 % | max pitch difference [% of the step] (at t) | "
          "controller: watchdog trips / held ticks / late commands |")
    print("  | --- | --- | --- | --- | --- | --- | --- | --- |")
    for kind, clock, want, got in rows:
        cells, ok = [], True
        for k in KEYS:
            g, w = got[k], want[k]
            rel = abs(g - w) / abs(w) if w else abs(g - w)
            ok = ok and rel <= TOLERANCE
            cells.append(f"{g:.4g} / {w:.4g} ({rel * 100:+.2f} %)".replace("+", "") if np.isfinite(rel)
                         else f"{g} / {w}")
        amp = abs(sc_amp[kind])
        cc = got["controller"]
        print(f"  | {kind} tuned | {clock} | " + " | ".join(cells) + f" | {'yes' if ok else 'NO'} | "
              f"{got['max_diff_rad'] / amp * 100:.3g} ({got['max_diff_at_s']:.2f} s) | "
              f"{cc.get('trips', '-')} / {cc.get('held', '-')} / {cc.get('late', '-')} |")
    print(f"\n  load average before {load0[0]:.2f}, after {load1[0]:.2f} (1 min)")
    if not failed:
        shutil.rmtree(work, ignore_errors=True)
    return 1 if failed else 0

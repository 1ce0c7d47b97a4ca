"""``dmpc-pitch demo`` (``make demo``): the main job.

Runs the node graph on the simulator twice, DMPC then compensator (nominal parameters,
0.1 rad pitch step, simulated time, each node its own process), records every loop topic
to MCAP, and analyses both recordings side by side into a report:

    out/demo/<controller>.mcap      the recordings (rosbag2-compatible MCAP)
    out/demo/report/report.md       metrics tables and plots (PNG), report.json the numbers
    out/demo/report/report.html     the same, interactive (zoom, linked time axes), self-contained

It is the launcher (``dmpc-pitch run``) and the analysis (``dmpc-pitch analyze``) chained;
nothing here that those two commands do not do on their own.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

CONTROLLERS = ("dmpc", "compensator")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="out/demo", help="output directory (default: out/demo)")
    parser.add_argument("--duration", type=float, default=50.0, metavar="S",
                        help="simulated seconds per run (default 50, the paper's figures)")
    parser.add_argument("--controller", action="append", choices=CONTROLLERS,
                        help="run only this controller (repeatable; default both)")
    parser.add_argument("--real-time", action="store_true", help="wall-clock timers instead of sim time")


def _newest_mcap(folder: Path, before: set[Path]) -> Path | None:
    new = [p for p in folder.rglob("*.mcap") if p not in before]
    return max(new, key=lambda p: p.stat().st_mtime) if new else None


def incomplete(path: Path) -> str:
    """What the recorder says it could not record ('' if complete), from the file itself."""
    from .analysis.log import LogError, read_log

    try:
        rec = read_log(path, {}).recorder
    except LogError as exc:
        return f"unreadable: {exc}"
    topics = rec.topics if rec is not None else {}
    lost = [f"{t} {s.get('dropped', 0)} dropped, {s.get('before_start', 0)} sent before it matched"
            for t, s in topics.items() if s.get("dropped") or s.get("before_start")]
    return "; ".join(lost)


def _remove_earlier(rec_dir: Path, earlier: set[Path]) -> int:
    """The demo keeps its latest run: earlier recordings in its own folder go (each a
    rosbag2 directory in ``rec_dir``, or a bare file)."""
    import shutil

    gone = 0
    for p in earlier:
        target = p.parent if p.parent != rec_dir and p.parent.parent == rec_dir else p
        if target.is_dir():
            shutil.rmtree(target, ignore_errors=True)
        else:
            target.unlink(missing_ok=True)
        gone += 1
    return gone


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    recordings: list[Path] = []
    labels: list[str] = []
    for ctrl in args.controller or CONTROLLERS:
        rec_dir = out / ctrl
        rec_dir.mkdir(parents=True, exist_ok=True)
        before = set(rec_dir.rglob("*.mcap"))
        cmd = [sys.executable, "-m", "dmpc_pitch.cli", "run", "--controller", ctrl,
               "--duration", str(args.duration), "--record", str(rec_dir),
               "--log-dir", str(out / "logs" / ctrl)]
        if args.real_time:
            cmd.append("--real-time")
        print(f"[demo] closed loop with the {ctrl} ({args.duration:g} s simulated), recording to {rec_dir}",
              flush=True)
        t0 = time.monotonic()
        rc = subprocess.call(cmd)
        if rc != 0:
            print(f"[demo] the {ctrl} run failed (exit {rc}); node logs in {out / 'logs' / ctrl}",
                  file=sys.stderr)
            return rc
        rec = _newest_mcap(rec_dir, before)
        if rec is None:
            print(f"[demo] the {ctrl} run wrote no recording in {rec_dir}", file=sys.stderr)
            return 1
        print(f"[demo] {ctrl}: {rec} ({rec.stat().st_size / 1e6:.2f} MB, "
              f"{time.monotonic() - t0:.1f} s wall)", flush=True)
        old = _remove_earlier(rec_dir, before)
        if old:
            print(f"[demo] removed {old} recording(s) of earlier demo runs from {rec_dir}", flush=True)
        missing = incomplete(rec)
        if missing:
            print(f"[demo] WARNING: the {ctrl} recording is incomplete ({missing}); the report below "
                  "shows it under 'Recording' (docs/recording.md, 'Known limits')", flush=True)
        recordings.append(rec)
        labels.append(ctrl)
    report_dir = out / "report"
    cmd = [sys.executable, "-m", "dmpc_pitch.cli", "analyze", *map(str, recordings), "-o", str(report_dir),
           "--html"]
    for label in labels:
        cmd += ["--label", label]
    print("[demo] analysing the recordings", flush=True)
    rc = subprocess.call(cmd)
    if rc == 0:
        print(f"[demo] done: {report_dir / 'report.md'} and {report_dir / 'report.html'}", flush=True)
    return rc

"""``dmpc-pitch samples``: regenerate the sample recordings in ``bags/``.

    dmpc-pitch samples [--duration 40] [--out bags]

Runs the real node graph twice through the launcher (``dmpc-pitch run --sim-time
--record``), once per controller, on the nominal step (``<controller>_nominal.yaml``),
and keeps the recordings as ``bags/sample_dmpc.mcap`` and ``bags/sample_compensator.mcap``.
A recording is kept only if it is complete: every loop topic in it, and no topic (the
data topics, /clock, /diagnostics) lost a message or had one sent before the recorder
matched (the recorder's sequence-number counts).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from ..config.topics import LOOP_TOPICS

CONTROLLERS = ("dmpc", "compensator")


def record_one(controller: str, duration_s: float, work: Path) -> Path:
    from ..analysis.log import read_log
    from ..config.kinds import DEFAULT_CONFIG

    rec = work / controller
    cmd = [sys.executable, "-m", "dmpc_pitch.cli", "run", "--controller", controller, "--sim-time",
           "--duration", f"{duration_s:g}", "--config", DEFAULT_CONFIG[controller],
           "--record", str(rec), "--log-dir", str(work / f"{controller}_logs")]
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("ROS_DOMAIN_ID", "42")
    print(f"[samples] {controller}: {' '.join(cmd[2:])}", flush=True)
    done = subprocess.run(cmd, env=env, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"{controller}: the run failed (status {done.returncode}); logs in {work}")
    files = sorted(rec.glob("*.mcap"))
    if len(files) != 1:
        raise RuntimeError(f"{controller}: expected one recording in {rec}, found {len(files)}")
    log = read_log(files[0], {})
    stats = log.recorder.topics if log.recorder is not None else {}
    lost = {t: (v.get("dropped", 0), v.get("before_start", 0)) for t, v in stats.items()
            if v.get("dropped", 0) or v.get("before_start", 0)}
    missing = sorted(set(LOOP_TOPICS) - set(log.available))
    if missing or lost:
        raise RuntimeError(f"{controller}: recording not complete (missing topics {missing}, "
                           f"(dropped, sent before the recorder matched) {lost})")
    print(f"[samples] {controller}: complete, {sum(n for _, n in log.available.values())} messages",
          flush=True)
    return files[0]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--duration", type=float, default=40.0, help="simulated seconds per run")
    parser.add_argument("--out", default="bags", help="where the samples go")
    parser.add_argument("--only", choices=CONTROLLERS, action="append", help="one controller only")


def run(args: argparse.Namespace) -> int:
    if not args.duration > 0:
        print(f"samples: --duration {args.duration}: expected > 0 s", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="dmpc_pitch_samples_"))
    try:
        for controller in args.only or CONTROLLERS:
            try:
                path = record_one(controller, args.duration, work)
            except RuntimeError as exc:
                print(f"samples: {exc}; logs in {work}", file=sys.stderr)
                return 1
            dest = out / f"sample_{controller}.mcap"
            tmp = dest.with_name(dest.name + ".new")
            shutil.copyfile(path, tmp)
            os.replace(tmp, dest)
            print(f"[samples] wrote {dest} ({dest.stat().st_size / 1e6:.2f} MB)", flush=True)
    except BaseException:
        print(f"samples: logs kept in {work}", file=sys.stderr)
        raise
    shutil.rmtree(work, ignore_errors=True)
    return 0

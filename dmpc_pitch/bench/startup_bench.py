"""Node start-up: what a node process spends before it runs, against what it used to.

    dmpc-pitch bench --only startup          (or: python -m dmpc_pitch.bench.startup_bench)

For each loop node kind, in fresh interpreters (median of ``--runs``, default 5):

1. ``import`` of the node's module as the executable does it (with the package's bytecode,
   which ``make install`` writes);
2. the same without the package's bytecode (a copy of the package without
   ``__pycache__`` first on the path: compiled from source at every start, as where
   ``PYTHONDONTWRITEBYTECODE`` is set and nothing wrote it beforehand);
3. the baseline, how the nodes started before: no package bytecode and ``scipy.signal``
   imported too (every node module imported it before the core wrote out scipy.signal's
   conversions, ``core.lti``);
4. the node's executable with the nominal parameters, from the process start to the
   first line it logs once it is constructed (imports, rclpy and DDS set-up, the node's
   own design work, e.g. the DMPC gains), then stopped with SIGINT.

Prints wall and CPU seconds and the ratio 1/3. A loop start pays these once per
node: six processes at once on two cores.
"""

from __future__ import annotations

import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ..config.paths import SOURCE_ROOT as ROOT

LOOP_KINDS = ("plant", "actuator", "sensor", "controller", "compensator", "reference")


def _timed_import(code: str, env: dict) -> tuple[float, float]:
    """(wall, CPU) seconds of one fresh interpreter running ``code``."""
    t = time.perf_counter()
    before = os.times()
    subprocess.run([sys.executable, "-c", code], env=env, check=True)
    after = os.times()
    return time.perf_counter() - t, (after.children_user + after.children_system
                                     - before.children_user - before.children_system)


def _median(samples: list[tuple[float, float]]) -> tuple[float, float]:
    return statistics.median(s[0] for s in samples), statistics.median(s[1] for s in samples)


def ready_time(kind: str, env: dict, timeout_s: float = 120.0) -> float:
    """Seconds from the process start to its first log line (the node is constructed)."""
    configs = [str(ROOT / "config" / "dmpc_nominal.yaml"), str(ROOT / "config" / "compensator_nominal.yaml")]
    cmd = [sys.executable, "-m", "dmpc_pitch.nodes.entry", kind, "--ros-args",
           "--params-file", configs[0], "--params-file", configs[1]]
    t = time.perf_counter()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        for line in proc.stdout:
            if "[INFO]" in line or "[WARN]" in line:
                return time.perf_counter() - t
            if time.perf_counter() - t > timeout_s:
                break
        raise RuntimeError(f"{kind}: no log line within {timeout_s:g} s")
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def run(args) -> int:
    from ..config.kinds import NODE_KINDS

    runs = args.runs or (2 if args.quick else 5)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", OPENBLAS_NUM_THREADS="1")
    env.setdefault("ROS_DOMAIN_ID", "42")
    env["ROS_DOMAIN_ID"] = str((int(env["ROS_DOMAIN_ID"]) + 97) % 230)   # beside a loop on 42
    with tempfile.TemporaryDirectory() as copy:
        shutil.copytree(ROOT / "dmpc_pitch", Path(copy) / "dmpc_pitch",
                        ignore=shutil.ignore_patterns("__pycache__"))
        no_pyc = dict(env, PYTHONDONTWRITEBYTECODE="1")
        # the copy before the editable install's finder (a meta path hook that wins over sys.path)
        first = (f"import sys, importlib.machinery; sys.path.insert(0, {copy!r}); "
                 "sys.meta_path.insert(0, importlib.machinery.PathFinder); ")
        print(f"  fresh interpreters, median of {runs}; load average {os.getloadavg()[0]:.2f} at the start")
        print(f"  {'node':<12} {'import s (CPU)':>16} {'no pkg bytecode':>16} {'before':>16} "
              f"{'ratio':>6} {'ready s':>8}")
        total = {"now": 0.0, "nopyc": 0.0, "before": 0.0}
        for kind in LOOP_KINDS:
            mod = NODE_KINDS[kind].module
            now = _median([_timed_import(f"import {mod}", env) for _ in range(runs)])
            nopyc = _median([_timed_import(first + f"import {mod}", no_pyc) for _ in range(runs)])
            before = _median([_timed_import(first + f"import scipy.signal, {mod}", no_pyc)
                              for _ in range(runs)])
            ready = statistics.median(ready_time(kind, env) for _ in range(max(1, runs // 2)))
            total["now"] += now[1]
            total["nopyc"] += nopyc[1]
            total["before"] += before[1]
            print(f"  {kind:<12} {now[0]:7.2f} ({now[1]:5.2f}) {nopyc[0]:7.2f} ({nopyc[1]:5.2f}) "
                  f"{before[0]:7.2f} ({before[1]:5.2f}) {now[1] / before[1]:6.2f} {ready:8.2f}", flush=True)
    print(f"  six loop nodes' imports: {total['now']:.2f} s CPU now, {total['nopyc']:.2f} s without "
          f"the package's bytecode, {total['before']:.2f} s as before (and scipy.signal); "
          f"ratio {total['now'] / total['before']:.2f}")
    print(f"  load average {os.getloadavg()[0]:.2f} at the end")
    return 0


def main() -> int:
    import argparse

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=None)
    p.add_argument("--quick", action="store_true")
    return run(p.parse_args())


if __name__ == "__main__":
    sys.exit(main())

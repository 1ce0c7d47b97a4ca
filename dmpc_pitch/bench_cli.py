"""``dmpc-pitch bench``: run the benchmark suites and print their figures and ratios.

Each suite is a module exposing ``run(args) -> int``, imported only when it runs; a suite
whose module does not exist yet is reported as not available. Suites read ``args.runs``,
``args.duration`` and ``args.baseline_runs`` (None: the suite's default) and
``args.quick`` (a short run for smoke tests).
"""

from __future__ import annotations

import importlib
import os
import sys

# Small matrices everywhere: OpenBLAS threads only cost here (on a loaded 2-core machine a
# 5x5 scipy.linalg.expm took milliseconds with them, ~10 us without). Set before numpy
# is imported; an explicit setting by the user is kept.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

SUITES = {
    "core": ("dmpc_pitch.bench.core_bench", "batch closed-loop throughput, controller step cost"),
    "graph": ("dmpc_pitch.bench.graph_bench", "the ROS node graph: lockstep rate, latency"),
    "analysis": ("dmpc_pitch.bench.analysis_bench", "MCAP reading and analysis throughput"),
    "soak": ("dmpc_pitch.bench.soak_bench", "hours of lockstep and minutes of real time: memory, misses"),
    "live": ("dmpc_pitch.bench.live_bench", "what the live node (Foxglove) costs the real-time loop"),
    "tune": ("dmpc_pitch.bench.tune_bench", "tuning Monte Carlo: in process against 2 Dask workers"),
    "startup": ("dmpc_pitch.bench.startup_bench",
                "node processes' start-up: imports with and without bytecode, against scipy.signal"),
    "controller": ("dmpc_pitch.bench.controller_bench",
                   "the controller process alone against a minimal rclpy relay: CPU, in-node and "
                   "end-to-end latency at 100, 250, 1000 Hz Imu, idle, loaded, real-time priority"),
    "flood": ("dmpc_pitch.bench.flood_bench",
              "the controller alone under valid Imu at 100, 1300 and 3000 Hz and 1 MB samples"),
    "tuned": ("dmpc_pitch.bench.tuned_graph_bench",
              "the tuned designs through the node graph (sim and real time) against the batch"),
}


def add_arguments(parser) -> None:
    parser.add_argument("--only", choices=sorted(SUITES), action="append",
                        help="run only this suite (repeatable); default: all available")
    parser.add_argument("--runs", type=int, default=None,
                        help="batch size for suites that simulate runs (core: 1000)")
    parser.add_argument("--duration", type=float, default=None,
                        help="simulated seconds per run (core: 50)")
    parser.add_argument("--baseline-runs", type=int, default=None,
                        help="runs the baseline is timed on, scaled to --runs (core: 100)")
    parser.add_argument("--quick", action="store_true",
                        help="short runs (core: 100 runs x 10 s, baseline on 10)")
    parser.add_argument_group("controller suite").add_argument(
        "--flight", default=None, metavar="FILE",
        help="also feed the controller this recorded flight's Imu stream, at its own sample "
             "intervals (MCAP, rosbag2 sqlite3 or PX4 ULog)")
    from .bench import graph_bench

    graph_bench.add_suite_arguments(parser.add_argument_group(
        "graph suite", "real-time runs idle and beside --load busy processes, per executor, "
                       "and with --rt-priority"))


def _load(name: str):
    module = SUITES[name][0]
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name != module:
            raise
        return None


def run(args) -> int:
    for name, value in (("--runs", args.runs), ("--baseline-runs", args.baseline_runs)):
        if value is not None and value < (1 if name == "--runs" else 0):
            print(f"dmpc-pitch bench: {name} = {value}: expected a positive number", file=sys.stderr)
            return 2
    if args.duration is not None and not args.duration > 0:
        print(f"dmpc-pitch bench: --duration = {args.duration}: expected > 0 s", file=sys.stderr)
        return 2
    names = args.only or list(SUITES)
    status = 0
    for name in names:
        mod = _load(name)
        if mod is None:
            print(f"[{name}] suite not available yet ({SUITES[name][0]} does not exist)",
                  file=sys.stderr if args.only else sys.stdout, flush=True)
            if args.only:
                status = status or 3
            continue
        print(f"[{name}] {SUITES[name][1]}", flush=True)
        status = int(mod.run(args) or 0) or status
    return status

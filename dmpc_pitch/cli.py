"""``dmpc-pitch <verb>``: the project's command line.

Each verb lives in its own module and is imported only when used, so that a verb's
dependencies (rclpy, matplotlib, mcap) load only when needed. A verb module exposes
``add_arguments(parser)`` and ``run(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import sys

VERBS = {
    "demo": ("dmpc_pitch.demo", "main job: closed-loop run on the simulator, recorded, analysed"),
    "simulate": ("dmpc_pitch.simulate", "offline closed-loop run (no ROS)"),
    "reproduce": ("dmpc_pitch.repro.run", "reproduce the paper: docs/paper_reproduction.md + figures"),
    "envelope": ("dmpc_pitch.repro.envelope", "fly the envelope: fixed vs scheduled gains along a "
                 "flight profile (docs/envelope.md)"),
    "tune": ("dmpc_pitch.tune.cli", "robust tuning of both controllers over an uncertainty set (Dask)"),
    "bench": ("dmpc_pitch.bench_cli", "benchmarks (core, graph, analysis): figures and ratios"),
    "run": ("dmpc_pitch.launcher", "start the node graph (each node its own process)"),
    "analyze": ("dmpc_pitch.analysis.report", "analyse recordings (MCAP, rosbag2 sqlite3, PX4 ULog) "
                "into a report"),
    "rerun": ("dmpc_pitch.analysis.rerun", "feed a recording's telemetry to a controller, open loop"),
    "import-ulog": ("dmpc_pitch.bag.ulog_import", "write a PX4 ULog as a rosbag2 recording (for replay)"),
    "finish-bag": ("dmpc_pitch.bag.repair", "make a truncated MCAP recording readable again"),
    "samples": ("dmpc_pitch.bag.samples", "regenerate the sample recordings in bags/"),
}


def verb_main(module_name: str, argv: list[str] | None = None) -> int:
    """Run the verb whose module is ``module_name`` with ``argv`` (a module's own ``main``,
    ``python -m <module>``: the same parser as ``dmpc-pitch <verb>``)."""
    verb = next(v for v, (m, _) in VERBS.items() if m == module_name)
    return main([verb, *(sys.argv[1:] if argv is None else argv)])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="dmpc-pitch", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="verb", metavar="verb")
    for verb, (_module, help_text) in VERBS.items():
        sub.add_parser(verb, help=help_text, add_help=False)
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help"):
        parser.print_help()
        return 0
    verb = argv[0]
    if verb not in VERBS:
        parser.error(f"unknown verb {verb!r}; expected one of {', '.join(VERBS)}")
    module = importlib.import_module(VERBS[verb][0])
    vparser = argparse.ArgumentParser(prog=f"dmpc-pitch {verb}", description=VERBS[verb][1])
    module.add_arguments(vparser)
    args = vparser.parse_args(argv[1:])
    try:
        return int(module.run(args) or 0)
    except BrokenPipeError:             # `dmpc-pitch simulate ... | head`: the reader is gone
        import os

        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())     # no second error when Python flushes at exit
        return 141                                # as a shell reports a command ended by SIGPIPE


if __name__ == "__main__":
    sys.exit(main())


def analyze() -> int:
    """The ``analyze`` console script: ``dmpc-pitch analyze``."""
    return verb_main("dmpc_pitch.analysis.report")

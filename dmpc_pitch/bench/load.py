"""A CPU load generator: N busy processes, bounded in time, ended by whoever started them.

    python -m dmpc_pitch.bench.load N [--max-s S] -- COMMAND ...

runs COMMAND with N busy-looping processes beside it and ends them (by their pids) when it
exits; its exit status is COMMAND's. Each busy process also ends by itself after
``--max-s`` seconds (default 2 h), so a killed parent leaves nothing running for long.
``make test-load`` runs the test suite this way (four processes on the two cores of the
project's machines: two per core, as on a busy flight computer). The bench uses
``BusyLoad`` directly (``dmpc-pitch bench --only graph --load N``).
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys

#: one busy process: spins, looks at the clock every 100 000 iterations, ends at its deadline
BUSY = ("import time\n"
        "end = time.monotonic() + {max_s}\n"
        "while time.monotonic() < end:\n"
        "    for _ in range(100000):\n"
        "        pass\n")


class BusyLoad:
    """Context manager: ``n`` busy processes while the block runs (nice 0, any CPU)."""

    def __init__(self, n: int, max_s: float = 7200.0):
        if n < 0:
            raise ValueError(f"load {n}: expected >= 0 busy processes")
        self.n, self.max_s = int(n), float(max_s)
        self.procs: list[subprocess.Popen] = []

    def __enter__(self) -> BusyLoad:
        code = BUSY.format(max_s=self.max_s)
        for _ in range(self.n):
            self.procs.append(subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.DEVNULL,
                                               start_new_session=True))
        return self

    @property
    def pids(self) -> list[int]:
        return [p.pid for p in self.procs]

    def __exit__(self, *exc) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.send_signal(signal.SIGKILL)
        for p in self.procs:
            p.wait()
        self.procs.clear()


def load_average() -> str:
    """The 1, 5 and 15 minute load averages, for figures taken beside them."""
    a, b, c = os.getloadavg()
    return f"{a:.2f} {b:.2f} {c:.2f}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m dmpc_pitch.bench.load",
                                     description="run a command beside N busy processes",
                                     usage="%(prog)s N [--max-s S] -- COMMAND ...")
    parser.add_argument("n", type=int, help="busy processes")
    parser.add_argument("--max-s", type=float, default=7200.0, help="each one ends by itself after this [s]")
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--" not in argv or argv.index("--") == len(argv) - 1:
        parser.error("expected a command after --")
    cut = argv.index("--")
    args, cmd = parser.parse_args(argv[:cut]), argv[cut + 1:]
    if args.n < 0:
        parser.error(f"n = {args.n}: expected >= 0")
    with BusyLoad(args.n, args.max_s) as load:
        print(f"[load] {args.n} busy processes (pids {', '.join(map(str, load.pids))}) beside: "
              f"{' '.join(cmd)}", flush=True)
        child = subprocess.Popen(cmd)
        try:
            rc = child.wait()
        except KeyboardInterrupt:
            child.send_signal(signal.SIGINT)
            rc = child.wait()
    print(f"[load] ended the busy processes; load average {load_average()}", flush=True)
    return rc


if __name__ == "__main__":
    sys.exit(main())

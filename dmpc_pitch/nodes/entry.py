"""The executables' entry point (``ros2 run dmpc_pitch <kind>``): stop handling first.

Every node executable is this one ``main``; the executable's name says which node kind
it is (``config.kinds``). It installs the stop request (``nodes.stop``) before it
imports the node's module (numpy, scipy, rclpy: seconds on a busy machine), then runs
the module's ``main``. A stop requested during the imports ends the process with status 0
before anything starts. ``python -m dmpc_pitch.nodes.entry <kind> [args]`` does the same.
"""

from __future__ import annotations

import faulthandler
import importlib
import signal
import sys
from pathlib import Path

from ..config.kinds import COMPOSED, NODE_KINDS, module_of
from .stop import stop_request


def main() -> int:
    known = [*NODE_KINDS, *COMPOSED]
    kind = Path(sys.argv[0]).name
    if kind not in known and len(sys.argv) > 1 and sys.argv[1] in known:
        kind = sys.argv.pop(1)                       # python -m dmpc_pitch.nodes.entry <kind>
    if kind not in known:
        print(f"dmpc_pitch: executable {kind!r} is not a node of the package "
              f"(expected one of {', '.join(known)})", file=sys.stderr)
        return 2
    stop = stop_request()
    # SIGUSR1 prints every thread's stack and the node runs on: a process that does not
    # stop can be asked where it is (the tests do, before they give up on it)
    faulthandler.register(signal.SIGUSR1, all_threads=True, chain=False)
    module = importlib.import_module(module_of(kind))
    if stop.requested:
        return 0
    return module.main()


if __name__ == "__main__":
    sys.exit(main())

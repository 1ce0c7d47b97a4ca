"""The executables' entry points (``ros2 run dmpc_pitch <kind>``): stop handling first.

Each entry point installs the stop request (``nodes.stop``) before it imports its node
module, then runs its ``main``. A stop requested during the imports ends the process
with status 0 before anything starts.
"""

from __future__ import annotations

import importlib
import sys

from ..config.kinds import NODE_KINDS
from .stop import stop_request


def _run(kind: str) -> int:
    stop = stop_request()
    module = importlib.import_module(NODE_KINDS[kind].module)
    if stop.requested:
        return 0
    return module.main()


def plant() -> int:
    return _run("plant")


def actuator() -> int:
    return _run("actuator")


def sensor() -> int:
    return _run("sensor")


def controller() -> int:
    return _run("controller")


def compensator() -> int:
    return _run("compensator")


def reference() -> int:
    return _run("reference")


def recorder() -> int:
    return _run("recorder")


def replay() -> int:
    return _run("replay")


if __name__ == "__main__":
    sys.exit(_run(sys.argv[1]))

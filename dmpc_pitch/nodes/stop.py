"""SIGINT / SIGTERM as a request the node's loop reads, not an exception (no heavy imports).

Installed first thing in a node process (``nodes.entry``), before numpy, scipy and rclpy
are imported, so a Ctrl-C that arrives during those imports (seconds on a busy machine)
is a request like any other: the node then ends at once with status 0 instead of a
KeyboardInterrupt somewhere inside an extension module's initialisation.

rclpy's own handlers are not installed (``SignalHandlerOptions.NO``): with them a
signal shuts the context down from rclpy's signal thread while the main thread may be
inside a callback or already tearing the node down, and raises KeyboardInterrupt
wherever the main thread happens to be (inside a callback the EventsExecutor logs it as
FATAL). Here the main thread alone stops and tears down, in order. After the first
signal a second one takes the default action (the process ends): a teardown that blocks
in native code can still be stopped by SIGTERM.
"""

from __future__ import annotations

import signal


class StopRequest:
    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.signum: int | None = None
        self.install()

    def install(self) -> None:
        for s in self.SIGNALS:
            signal.signal(s, self._on_signal)

    def _on_signal(self, signum, frame) -> None:
        self.signum = signum
        self.release()

    @property
    def requested(self) -> bool:
        return self.signum is not None

    def __bool__(self) -> bool:
        return self.requested

    def release(self) -> None:
        """From now on a signal has its default action (ends the process)."""
        for s in self.SIGNALS:
            signal.signal(s, signal.SIG_DFL)


_PROCESS: list[StopRequest] = []        # the process's one StopRequest, once installed


def stop_request() -> StopRequest:
    """The process's StopRequest: installed on the first call, re-installed on a later one
    while no stop was requested (a node run in-process after another, in a test)."""
    if not _PROCESS:
        _PROCESS.append(StopRequest())
    elif not _PROCESS[0].requested:
        _PROCESS[0].install()
    return _PROCESS[0]

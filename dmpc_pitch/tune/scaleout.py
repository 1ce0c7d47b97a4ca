"""Scale-out: the units of work of a search or a Monte Carlo run here or on Dask.

A pool maps ``fn(shared, item)`` over items and returns the results in order:

- ``InProcess``: one after the other in this process;
- ``DaskPool``: on a Dask cluster, either an embedded ``distributed.LocalCluster`` (worker
  processes on 127.0.0.1, one thread each, started and stopped here) or an existing
  scheduler (``tcp://host:port``; its workers need this package installed). ``shared``
  is sent to the workers once per map (``Client.scatter``), each item is one task.

The work is split the same way whatever runs it (fixed-size chunks of runs, one design
per search task), and each task is a pure function of its inputs, so the same seed gives
the same results in process and on any cluster, to the bit (``test/test_tune_dask.py``).
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from collections.abc import Callable, Sequence

#: the embedded workers' own monitoring that competes with the work for the GIL, off: the
#: statistical profiler samples the computing thread's stack every 10 ms, and the memory
#: monitor polls every 100 ms (here every second; the memory limits stay in force). An
#: existing cluster keeps its own settings.
LEAN_WORKER_CONFIG = {"distributed.worker.profile.enabled": False,
                      "distributed.worker.memory.monitor-interval": "1s"}


class InProcess:
    """Runs every task in this process, in order."""

    workers = 1
    description = "in process"

    def map(self, fn: Callable, items: Sequence, shared=None) -> list:
        return [fn(shared, x) for x in items]

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class DaskPool:
    """Tasks on a Dask cluster (module doc); a context manager that stops what it started."""

    def __init__(self, scheduler: str | None = None, workers: int = 2, silence_logs: bool = True,
                 lean: bool = True):
        """``silence_logs``: the embedded workers log nothing below CRITICAL (a failing task
        reaches this process as its exception; what they log is their own plumbing, e.g.
        a heartbeat to a scheduler that is being stopped). ``lean``: the embedded workers
        run with ``LEAN_WORKER_CONFIG``."""
        import logging

        import dask
        from distributed import Client, LocalCluster

        self.cluster = None
        self._shared = (None, None)          # (object, its future on the cluster)
        # Ctrl-C while the cluster starts: held (sigint_held), then what started is stopped
        with sigint_held(raise_at_end=False) as held:
            if scheduler:
                self.client = Client(scheduler, timeout="20s")
                self.description = f"Dask scheduler {scheduler}"
            else:
                # one BLAS thread per worker process (the matrices are tiny; see dmpc_pitch/__init__)
                for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
                    os.environ.setdefault(var, "1")
                # the worker processes ignore SIGINT (an ignored signal stays ignored across exec):
                # a terminal's Ctrl-C reaches the whole process group, and only this process should
                # act on it (stop the search, write what was found, then stop the cluster)
                main = threading.current_thread() is threading.main_thread()
                old = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
                try:
                    # the nannies hand the configuration of this moment to their workers
                    level = logging.CRITICAL if silence_logs else logging.INFO
                    with dask.config.set(LEAN_WORKER_CONFIG if lean else {}):
                        self.cluster = LocalCluster(n_workers=int(workers), threads_per_worker=1,
                                                    processes=True, host="127.0.0.1",
                                                    dashboard_address="127.0.0.1:0", silence_logs=level)
                finally:
                    if main:
                        signal.signal(signal.SIGINT, old)
                self.client = Client(self.cluster)
                self.description = f"local Dask cluster, {workers} worker processes on 127.0.0.1"
            self.workers = max(1, len(self.client.scheduler_info().get("workers", {})))
        if held.pending:
            self.close()
            raise KeyboardInterrupt

    def map(self, fn: Callable, items: Sequence, shared=None) -> list:
        """The results in order; Ctrl-C is held while distributed runs (``sigint_held``):
        the tasks are cancelled and KeyboardInterrupt is raised here once they are."""
        items = list(items)
        if not items:
            return []
        with sigint_held(raise_at_end=False) as held:
            shared_f = self._scattered(shared)
            futures = self.client.map(fn, [shared_f] * len(items), items, pure=False)
            results = None                          # a list once gathered
            try:
                # a future's state is local: polling it takes no lock of distributed's
                while not held.pending and not all(f.done() for f in futures):
                    time.sleep(POLL_S)
                results = None if held.pending else self.client.gather(futures)
            finally:
                if held.pending or results is None:
                    self.client.cancel(futures)
                # released here, inside the held block: a Future's __del__ calls into
                # distributed's IO loop (a Ctrl-C raised there is lost as "Exception ignored")
                del futures
        if held.pending:
            raise KeyboardInterrupt
        return results

    def _scattered(self, shared):
        """The cluster's copy of ``shared``: sent once while the same object is passed (a
        search passes its problem at every generation), under a key of its own."""
        if shared is None:
            return None
        obj, fut = self._shared
        if obj is not shared:
            fut = self.client.scatter(shared, broadcast=True, hash=False)
            self._shared = (shared, fut)
        return fut

    def warm_up(self) -> None:
        """Import the package on every worker (the first task's import is not work)."""
        with sigint_held():
            self.client.run(_import_package)

    def close(self) -> None:
        """Stop the client (and the embedded cluster); a Ctrl-C meanwhile is ignored (the
        stop is what it would ask for)."""
        self._shared = (None, None)
        with sigint_held(raise_at_end=False):
            try:
                self.client.close()
            finally:
                if self.cluster is not None:
                    self.cluster.close()
                    self.cluster = None

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


#: how often a map looks at its tasks' state [s]
POLL_S = 0.02


class Held:
    """What ``sigint_held`` saw: ``pending`` once a SIGINT arrived."""

    pending = False


@contextlib.contextmanager
def sigint_held(raise_at_end: bool = True):
    """Ctrl-C (SIGINT) while the block runs is held, not raised inside distributed's calls.

    Raised by the signal handler, a KeyboardInterrupt can land between a lock's acquire and
    the block that releases it (CPython does not ensure a ``with`` block's exit there): in
    ``threading.Event.wait`` inside distributed's ``sync`` it left the Event's lock held, the
    IO-loop thread then waited on it forever to set the Event, and stopping the cluster after
    the interrupt hung (seen beside four busy processes: ``dmpc-pitch tune`` after Ctrl-C).
    Here the handler only records the signal (``Held.pending``, and silences the loggers of
    ``quiet_shutdown``); the block looks at it and ends early, and at its end KeyboardInterrupt
    is raised from this function (``raise_at_end``) or dropped. Outside the main thread, or
    where SIGINT is not handled by Python code (ignored, default), the block runs as is."""
    held = Held()
    main = threading.current_thread() is threading.main_thread()
    old = signal.getsignal(signal.SIGINT) if main else None
    if not callable(old):
        yield held
        return

    def on_sigint(signum, frame):
        quiet_shutdown()
        held.pending = True

    signal.signal(signal.SIGINT, on_sigint)
    try:
        yield held
    finally:
        signal.signal(signal.SIGINT, old)
    if held.pending and raise_at_end:
        raise KeyboardInterrupt


def quiet_on_sigint():
    """A context manager: while it is active, SIGINT (Ctrl-C) first silences the loggers of
    ``quiet_shutdown`` and then raises KeyboardInterrupt as usual. Distributed's own
    interrupt handling can log a traceback at that moment (``sync.<locals>.cancel``: a
    NameError inside distributed, seen under load), before any except clause runs."""

    @contextlib.contextmanager
    def active():
        if threading.current_thread() is not threading.main_thread():
            yield
            return

        def on_sigint(signum, frame):
            quiet_shutdown()
            signal.default_int_handler(signum, frame)

        old = signal.signal(signal.SIGINT, on_sigint)
        try:
            yield
        finally:
            signal.signal(signal.SIGINT, old)
    return active()


def quiet_shutdown() -> None:
    """Silence the loggers that report the cancelled internals of an interrupted gather or
    of a cluster being stopped."""
    import logging

    for name in ("asyncio", "distributed", "tornado"):
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)


def _import_package() -> bool:
    import dmpc_pitch.tune.evaluate  # noqa: F401

    return True


def open_pool(scheduler: str | None = None, workers: int | None = None, in_process: bool = False):
    """The pool of the options: in process, an existing scheduler, or a local cluster
    (default: as many workers as cores)."""
    if in_process:
        return InProcess()
    return DaskPool(scheduler, workers or os.cpu_count() or 1)

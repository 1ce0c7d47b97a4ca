"""Where and how urgently a node process runs: real-time priority and CPU affinity.

On a flight computer the controller shares its cores with estimation, telemetry and
logging. Two standard Linux levers keep its data path on time (docs/latency.md, "Under
load"):

- ``rt_priority`` (1-99): the ``SCHED_RR`` real-time policy at that priority. The process
  (and every thread it starts afterwards: the DDS threads) runs before any normal process
  when it is ready. Our nodes sleep between messages, so a few percent of a core at high
  priority does not starve the rest (and Linux keeps 5 % for normal tasks,
  ``kernel.sched_rt_runtime_us``). Round robin, not ``SCHED_FIFO``: the loop's nodes share
  a priority and, pinned with ``cpus``, a CPU; under FIFO a thread of equal priority runs
  until it blocks, and once a Fast DDS thread did not block (the actuator's
  ``dds.asyn.0.0`` took 2.86 s of CPU in 3 s, every other loop node on that CPU starved,
  the loop hung until SIGKILL). Under RR threads of one priority on one CPU take turns
  (``sched_rr_timeslice_ms``, 100 ms by default), so no thread holds the CPU from the
  others.
- ``cpus``: the set of CPUs the process may run on (``sched_setaffinity``).

Both need permission (root, ``CAP_SYS_NICE``, or an ``rtprio`` limit in
``/etc/security/limits.conf``); ``check`` tries them in a throwaway child first, so a
refusal is one line before anything starts.
"""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import dataclass

#: the real-time policy of ``rt_priority`` (module doc: round robin among the loop's nodes)
POLICY, POLICY_NAME, CHRT_FLAG = os.SCHED_RR, "SCHED_RR", "--rr"


class PlacementError(ValueError):
    """A placement the options or the OS refuse: one line."""


def parse_cpus(text: str) -> frozenset[int]:
    """``"1"``, ``"0,1"``, ``"0-3"`` or ``"0,2-3"`` -> the CPU numbers; checked against the
    CPUs this process may use."""
    cpus: set[int] = set()
    try:
        for part in text.split(","):
            lo, sep, hi = part.strip().partition("-")
            a = int(lo)
            b = int(hi) if sep else a
            if a < 0 or b < a:
                raise ValueError
            cpus.update(range(a, b + 1))
    except ValueError:
        raise PlacementError(f"--cpus {text!r}: expected CPU numbers such as 1, 0,1 or 0-1") from None
    have = os.sched_getaffinity(0)
    if not cpus <= have:
        raise PlacementError(f"--cpus {text!r}: CPU {', '.join(map(str, sorted(cpus - have)))} is not "
                             f"available (this process may use {_ranges(have)})")
    return frozenset(cpus)


def _ranges(cpus) -> str:
    s = sorted(cpus)
    return f"{s[0]}-{s[-1]}" if s == list(range(s[0], s[-1] + 1)) and len(s) > 1 else ",".join(map(str, s))


@dataclass(frozen=True)
class Placement:
    """Scheduling of a process: ``rt_priority`` (None: the normal policy), ``cpus`` (None: all)."""

    rt_priority: int | None = None
    cpus: frozenset[int] | None = None

    def __post_init__(self):
        if self.rt_priority is not None:
            lo, hi = os.sched_get_priority_min(POLICY), os.sched_get_priority_max(POLICY)
            if not lo <= self.rt_priority <= hi:
                raise PlacementError(f"--rt-priority {self.rt_priority}: expected {lo}-{hi} ({POLICY_NAME})")

    @property
    def active(self) -> bool:
        return self.rt_priority is not None or self.cpus is not None

    def describe(self) -> str:
        parts = []
        if self.rt_priority is not None:
            parts.append(f"{POLICY_NAME} priority {self.rt_priority}")
        if self.cpus is not None:
            parts.append(f"CPUs {_ranges(self.cpus)}")
        return ", ".join(parts) or "normal scheduling"

    def apply(self, pid: int = 0) -> None:
        """Set it on ``pid`` (0: this process); raises OSError where the OS refuses."""
        if self.cpus is not None:
            os.sched_setaffinity(pid, self.cpus)
        if self.rt_priority is not None:
            os.sched_setscheduler(pid, POLICY, os.sched_param(self.rt_priority))

    def command_prefix(self) -> list[str] | None:
        """util-linux ``taskset``/``chrt`` words that exec the command so placed (same pid,
        set before the program starts any thread: the DDS threads inherit it); None if the
        tools are missing."""
        import shutil

        words: list[str] = []
        if self.cpus is not None:
            taskset = shutil.which("taskset")
            if taskset is None:
                return None
            words += [taskset, "--cpu-list", ",".join(map(str, sorted(self.cpus)))]
        if self.rt_priority is not None:
            chrt = shutil.which("chrt")
            if chrt is None:
                return None
            words += [chrt, CHRT_FLAG, str(self.rt_priority)]
        return words

    def check(self) -> None:
        """Try it in a throwaway child; PlacementError (one line) if the OS refuses."""
        if not self.active:
            return
        if self.command_prefix() is None:
            raise PlacementError(f"{self.describe()} needs util-linux taskset and chrt on PATH")
        code = ("import os, sys\n"
                f"cpus, prio = {sorted(self.cpus) if self.cpus else None!r}, {self.rt_priority!r}\n"
                "try:\n"
                "    if cpus is not None: os.sched_setaffinity(0, cpus)\n"
                f"    if prio is not None: os.sched_setscheduler(0, {POLICY}, os.sched_param(prio))\n"
                "except OSError as e:\n"
                "    sys.exit(e.strerror or str(e))\n")
        r = subprocess.run([sys.executable, "-c", code], check=False, capture_output=True, text=True)
        if r.returncode != 0:
            why = (r.stderr.strip().splitlines() or ["refused"])[-1]
            hint = (" (needs root, CAP_SYS_NICE or an rtprio limit in /etc/security/limits.conf)"
                    if self.rt_priority is not None else "")
            raise PlacementError(f"the OS refused {self.describe()}: {why}{hint}")

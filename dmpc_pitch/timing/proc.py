"""CPU time of processes and threads, from Linux /proc (proc(5)).

The benches sample each node's CPU; the launcher names the threads of a node that would not
stop. ``None`` / empty where /proc cannot be read (the process is gone, or not Linux).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import NamedTuple

CLK_TCK = os.sysconf("SC_CLK_TCK")


class ThreadStat(NamedTuple):
    name: str
    state: str          # R running or runnable, S sleeping, D uninterruptible, Z ended
    cpu_s: float        # user + system time
    cpu: int            # the CPU it last ran on


def _fields(path: str) -> tuple[str, list[str]] | None:
    """(name, the fields from proc(5) field 3, the state, on) of a ``stat`` file."""
    try:
        text = Path(path).read_text()
    except OSError:
        return None
    head, _, rest = text.rpartition(")")
    return head[head.find("(") + 1:], rest.split()


def cpu_s(pid: int) -> float | None:
    """User + system CPU time of process ``pid`` [s]."""
    got = _fields(f"/proc/{pid}/stat")
    if got is None:
        return None
    f = got[1]
    try:
        return (int(f[11]) + int(f[12])) / CLK_TCK
    except (IndexError, ValueError):
        return None


def steal_s() -> float | None:
    """Time the hypervisor ran something else while this machine's CPUs wanted to run,
    summed over the CPUs [s] (``steal`` of /proc/stat's ``cpu`` line; 0 on bare metal)."""
    try:
        with open("/proc/stat") as f:
            line = f.readline().split()
        return int(line[8]) / CLK_TCK if line[0] == "cpu" else None
    except (OSError, IndexError, ValueError):
        return None


def threads(pid: int) -> dict[int, ThreadStat]:
    """Each thread of process ``pid``, by thread id."""
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return {}
    out = {}
    for tid in tids:
        got = _fields(f"/proc/{pid}/task/{tid}/stat")
        if got is None:
            continue
        name, f = got
        try:
            out[int(tid)] = ThreadStat(name, f[0], (int(f[11]) + int(f[12])) / CLK_TCK, int(f[36]))
        except (IndexError, ValueError):
            continue
    return out

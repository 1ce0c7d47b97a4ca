"""Scheduling priority and CPU affinity of the loop's nodes; the load generator."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time

import pytest
from ros_helpers import alive, free_domain, ros_env

from dmpc_pitch import launcher
from dmpc_pitch.bench.load import BusyLoad
from dmpc_pitch.timing.placement import POLICY, POLICY_NAME, Placement, PlacementError, parse_cpus

#: serial: it pins a real-time loop to one CPU and starts busy processes; a test beside it
#: (above all one of test_faults' real-time loops, unpinned at a higher priority) would take
#: that CPU or be starved by it
pytestmark = pytest.mark.serial


WRAPPERS = {"setpriv", "taskset", "chrt"}


def _wait_exec(pid: int) -> None:
    """Until the process runs the node, past the setpriv/taskset/chrt words that exec it."""
    for _ in range(10000):                               # a hang guard, not a deadline
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                argv0 = f.read().split(b"\0")[0].decode()
        except OSError:
            return
        if argv0 and os.path.basename(argv0) not in WRAPPERS:
            return
        time.sleep(0.001)


def test_cpu_lists_parse_and_unknown_cpus_are_refused():
    have = sorted(os.sched_getaffinity(0))
    assert parse_cpus(str(have[0])) == {have[0]}
    if len(have) > 1:
        assert parse_cpus(f"{have[0]}-{have[1]}") == {have[0], have[1]}
        assert parse_cpus(f"{have[0]},{have[1]}") == {have[0], have[1]}
    for bad in ("", "a", "1-0", "-1", "0,,1"):
        with pytest.raises(PlacementError, match="expected CPU numbers"):
            parse_cpus(bad)
    with pytest.raises(PlacementError, match="is not available"):
        parse_cpus("4096")
    with pytest.raises(PlacementError, match="expected 1-99"):
        Placement(rt_priority=100)


def _starved_from_outside(text: str) -> bool:
    """The run's nodes were killed while runnable but without CPU: every node the launcher
    had to SIGKILL used under 10 % of a CPU in the SIGTERM wait (its report), so the pinned
    CPU went to something outside the loop (a loop node that spins shows its CPU time)."""
    killed = [ln for ln in text.splitlines() if "did not end on SIGINT or SIGTERM" in ln]
    wait_s = float(launcher.SIGTERM_WAIT_S)
    used_s = [sum(float(t) for t in re.findall(r" \w ([\d.]+) s CPU \d+", ln)) for ln in killed]
    return bool(killed) and all(u < 0.1 * wait_s for u in used_s)


def _run_placed(tmp_path, cpu: int) -> tuple[int, str, dict]:
    """One 3 s real-time run with the loop at real-time priority 10 on ``cpu``: status, output, and
    each node's (policy, affinity, priority) read back as it started."""
    with free_domain() as domain:
        cmd = [sys.executable, "-m", "dmpc_pitch.launcher", "--real-time", "--duration", "3",
               "--rt-priority", "10", "--cpus", str(cpu), "--record", str(tmp_path / "rec"),
               "--log-dir", str(tmp_path / "logs")]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                env=ros_env(domain, tmp_path), start_new_session=True)
        seen, out = {}, []
        try:
            for line in proc.stdout:                     # each node is checked when it is started
                out.append(line)
                m = re.search(r"started (\w+) \(pid (\d+)\)", line)
                if m and alive(int(m.group(2))):
                    pid = int(m.group(2))
                    _wait_exec(pid)
                    try:
                        seen[m.group(1)] = (os.sched_getscheduler(pid), os.sched_getaffinity(pid),
                                            os.sched_getparam(pid).sched_priority)
                    except ProcessLookupError:
                        pass
            rc = proc.wait(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    return rc, "".join(out), seen


def test_placement_is_set_on_the_loop_nodes_and_not_on_the_recorder(tmp_path):
    p = Placement(rt_priority=10, cpus=frozenset({min(os.sched_getaffinity(0))}))
    try:
        p.check()
    except PlacementError as exc:
        pytest.skip(f"this machine does not allow it: {exc}")
    cpu = min(os.sched_getaffinity(0))
    rc, text, seen = _run_placed(tmp_path / "first", cpu)
    if rc != 0 and _starved_from_outside(text):
        # seen a few times on this project's shared 2-core machines: one more run; a second
        # starved run fails, and a loop node that itself spins fails at once
        print(f"\nthe pinned CPU {cpu} went to something outside the loop; once more:\n{text}")
        rc, text, seen = _run_placed(tmp_path / "again", cpu)
    assert rc == 0, text
    assert f"at {POLICY_NAME} priority 10, CPUs" in text, text
    for node in ("plant", "sensor", "actuator", "controller", "reference"):
        assert seen[node] == (POLICY, {cpu}, 10), (node, seen)
    assert seen["recorder"][0] == os.SCHED_OTHER, seen


def test_the_starvation_rule_reads_the_launchers_report():
    starved = ("[run] plant (pid 5) did not end on SIGINT or SIGTERM; 3 threads; most CPU in the last 3 s "
               "(name, state, CPU time, CPU): plant S 0.00 s CPU 0; plant R 0.01 s CPU 0\n"
               "[run] sensor (pid 6) did not end on SIGINT or SIGTERM; 1 threads; most CPU in the last 3 s "
               "(name, state, CPU time, CPU): sensor R 0.29 s CPU 0\n")
    assert _starved_from_outside(starved)
    spinning = starved.replace("sensor R 0.29 s", "sensor R 2.95 s")
    assert not _starved_from_outside(spinning)
    assert not _starved_from_outside("[run] the run did not finish within 34.5 s (t = 0 s)")


def test_busy_load_starts_and_ends_its_processes():
    with BusyLoad(2, max_s=60) as load:
        pids = load.pids
        assert len(pids) == 2 and all(alive(p) for p in pids)
    assert not any(alive(p) for p in pids)


def test_the_load_wrapper_returns_the_commands_status_and_ends_the_load():
    r = subprocess.run([sys.executable, "-m", "dmpc_pitch.bench.load", "1", "--max-s", "60", "--",
                        sys.executable, "-c", "import sys; sys.exit(3)"],
                       capture_output=True, text=True, timeout=120, check=False)
    assert r.returncode == 3, r.stdout + r.stderr
    pids = [int(x) for x in re.search(r"pids ([\d, ]+)\)", r.stdout).group(1).split(", ")]
    assert not any(alive(p) for p in pids)

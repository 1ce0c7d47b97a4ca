"""CPU time from /proc: this process, its threads, a process that is gone."""

import os
import subprocess
import sys
import threading
import time

from dmpc_pitch.timing.proc import cpu_s, threads


def test_cpu_time_of_this_process_grows_with_work():
    before = cpu_s(os.getpid())
    end = time.process_time() + 0.2
    while time.process_time() < end:
        pass
    after = cpu_s(os.getpid())
    assert before is not None and after is not None and after - before >= 0.1


def test_threads_name_this_one_running():
    me = threads(os.getpid())[threading.get_native_id()]
    assert me.state == "R" and me.cpu_s > 0 and me.cpu in os.sched_getaffinity(0)


def test_a_process_that_is_gone_reads_as_nothing():
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()                                    # reaped: its /proc entry is gone
    assert cpu_s(p.pid) is None and threads(p.pid) == {}


def test_the_graph_bench_counts_a_process_that_ended_before_the_window_did():
    """The graph bench's CPU window: a node process stopped first (gone from the samples
    nearest the window's end) is still counted, from its own last sample."""
    from dmpc_pitch.bench.graph_bench import _Sampler

    s = _Sampler()
    s.samples = [(0, {"plant": 0.0, "controller": 0.0}), (1_000_000_000, {"plant": 0.5, "controller": 0.2}),
                 (2_000_000_000, {"plant": 1.0})]
    assert s.cpu_between(0, 2_000_000_000) == {"plant": (1.0, 2.0), "controller": (0.2, 1.0)}


def test_steal_time_is_a_count_that_does_not_fall():
    """timing.proc.steal_s: the machine's steal time (what the graph bench prints beside the
    missed periods), read twice: a number of seconds, the second not below the first."""
    from dmpc_pitch.timing.proc import steal_s

    a = steal_s()
    b = steal_s()
    assert a is not None and b is not None and 0.0 <= a <= b


def test_the_graph_bench_tells_a_stall_of_the_machine_from_one_of_a_process():
    """bench.graph_bench.late_calls / shared_late_calls: the calls Periods counts as missed,
    and of them those with a late call of another process within 2 ms."""
    from dmpc_pitch.bench.graph_bench import late_calls, shared_late_calls
    from dmpc_pitch.timing.stats import NodeStats

    ms = 1_000_000
    stats = {n: NodeStats(n, "real") for n in ("plant", "actuator", "reference")}
    for n, period, lates in (("plant", 2.5, {40: 4, 80: 3}), ("actuator", 2.5, {40: 4, 120: 2}),
                             ("reference", 10.0, {10: 6})):
        p, t = stats[n].period("timer", int(period * ms)), 0.0
        for k in range(200):
            t += period + lates.get(k, 0.0)
            p.record(int(t * ms))
    calls = late_calls(stats, 0, 10**12)
    assert sorted(n for _, n in calls) == ["actuator", "actuator", "plant", "plant", "reference"]
    # each is a call after which Periods counts at least one missed period (here 2 + 1)
    assert stats["plant"].summary()["periods"]["timer"]["missed"] == 3
    # plant 40 and actuator 40 coincide (106.5 ms); composed in one process they are one stall
    # of that process; separate, two calls that share the machine's stall
    assert shared_late_calls(calls, lambda n: n) == 2
    assert shared_late_calls(calls, lambda n: "sim" if n in ("plant", "actuator") else n) == 0

"""TickGrid: t_k = t_0 + k Ts, a tick due from t_k - tol, tol = min(Ts / 4, half the source period)."""

import pytest

from dmpc_pitch.core.tick_grid import TickGrid

MS = 1_000_000
TS = 10 * MS


def started(t0_ns=0, lockstep=False):
    g = TickGrid(TS, lockstep)
    assert g.ticks_at(t0_ns, TS) == 1 and g.last_tick_ns(t0_ns, TS) == t0_ns   # the first sample starts it
    g.advance(t0_ns, 1)
    assert g.started and g.t0_ns == t0_ns and g.next_tick == 1
    return g


@pytest.mark.parametrize(("period_ns", "tol_ns"), [(TS, TS // 4), (2 * MS, 1 * MS), (40 * MS, TS // 4)])
def test_a_tick_is_due_from_t_k_minus_tol(period_ns, tol_ns):
    g = started(t0_ns=7)
    assert g.tolerance_ns(period_ns) == tol_ns
    t1 = 7 + TS
    assert g.ticks_at(t1 - tol_ns, period_ns) == 1
    assert g.ticks_at(t1 - tol_ns - 1, period_ns) == 0
    assert g.last_tick_ns(t1 - tol_ns, period_ns) == t1
    assert g.last_tick_ns(t1 - tol_ns - 1, period_ns) is None
    assert g.next_tick == 1                                   # asking has no side effect


def test_slow_telemetry_completes_several_ticks():
    """A 33 Hz source (30 ms): each sample completes the ticks since the last one; never
    one early (tol = Ts / 4, not half the source period)."""
    g = started()
    period = 30 * MS
    assert g.ticks_at(30 * MS, period) == 3 and g.last_tick_ns(30 * MS, period) == 30 * MS
    assert g.ticks_at(30 * MS - TS // 4 - 1, period) == 2      # tick 3 not yet due
    g.advance(30 * MS, 3)
    assert g.next_tick == 4
    assert g.ticks_at(60 * MS, period) == 3
    assert g.ticks_at(60 * MS - 1, period) == 3                # jitter: still due (tol 2.5 ms)


def test_jittered_and_fast_telemetry_give_one_tick_per_period():
    g = started()
    jitter = [0, 2 * MS, -2 * MS, 1 * MS, -1 * MS]             # < tol = 2.5 ms: no tick skipped
    for k in range(1, 200):
        t = k * TS + jitter[k % len(jitter)]
        n = g.ticks_at(t, TS)
        assert n == 1, (k, n)
        g.advance(t, n)
    fast = started()                                           # 400 Hz: every fourth sample
    ticks = []
    for i in range(1, 401):
        t = i * 2_500_000
        n = fast.ticks_at(t, 2_500_000)
        fast.advance(t, n)
        ticks.append(n)
    assert sum(ticks) == 100 and set(ticks) == {0, 1}
    assert all(n == (i % 4 == 0) for i, n in enumerate(ticks, start=1))


def test_source_period():
    g = TickGrid(TS)
    assert g.source_period_ns(50.0, 3 * MS) == 20 * MS         # the measured rate first
    assert g.source_period_ns(None, 3 * MS) == 3 * MS          # else the stamp step
    assert g.source_period_ns(None, None) == TS                # else Ts
    assert g.source_period_ns(0.0, 0) == TS


def test_restart_forgets_the_grid_in_real_time_only():
    g = started(t0_ns=0)
    g.advance(TS, 1)
    g.restart()
    assert not g.started and g.next_tick == 0
    assert g.ticks_at(12_345, TS) == 1                          # the next sample is t_0 again
    g.advance(12_345, 1)
    assert g.t0_ns == 12_345
    lock = started(t0_ns=0, lockstep=True)
    lock.advance(TS, 1)
    lock.restart()
    assert lock.started and lock.t0_ns == 0 and lock.next_tick == 2
    assert lock.ticks_at(2 * TS, TS) == 1 and lock.ticks_at(2 * TS - TS // 4 - 1, TS) == 0

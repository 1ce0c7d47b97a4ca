"""The control law's tick grid on the telemetry's stamps (docs/telemetry.md).

The rule:

- Law ticks lie on t_k = t_0 + k Ts, t_0 the stamp of the first valid sample after a
  (re)start of the grid (that sample completes tick 0).
- A sample stamped t completes every tick not yet completed with t_k - tol <= t,
  tol = min(Ts / 4, half the source's sample period): stamp jitter of fast telemetry
  does not push a tick to the next sample, and slow telemetry never completes a tick
  early. 0 ticks: a sample between ticks; n > 1: slow telemetry (or lost samples), the
  n - 1 ticks before the last one are the held ones.
- The source's sample period is the one its measured rate gives, else the sample's stamp
  step, else Ts.
- A restart forgets t_0: in real time the grid starts again at the next valid sample. In
  lockstep (sim time) the grid is the simulation's and a restart keeps it (every tick of
  it has its command).

Pure: integer nanoseconds in, counts and times out; no clock, no telemetry.
"""

from __future__ import annotations


class TickGrid:
    """t_k = t_0 + k Ts on the sample stamps [ns]; which ticks a stamp completes."""

    def __init__(self, Ts_ns: int, lockstep: bool = False):
        self.Ts_ns = int(Ts_ns)
        self.lockstep = lockstep
        self.t0_ns: int | None = None      # t_0; None: no grid yet (the next sample starts it)
        self.next_tick = 0                 # k of the next tick due

    @property
    def started(self) -> bool:
        return self.t0_ns is not None

    def source_period_ns(self, source_rate_hz: float | None, dt_ns: int | None) -> int:
        """The source's sample period: from its measured rate, else the stamp step, else Ts."""
        return int(1e9 / source_rate_hz) if source_rate_hz else (dt_ns or self.Ts_ns)

    def tolerance_ns(self, period_ns: int) -> int:
        """tol = min(Ts / 4, half the source's sample period)."""
        return min(self.Ts_ns // 4, period_ns // 2)

    def ticks_at(self, stamp_ns: int, period_ns: int) -> int:
        """How many ticks a sample stamped ``stamp_ns`` completes (0: between ticks; 1 before
        the grid has started: that sample starts it)."""
        if self.t0_ns is None:
            return 1
        k_last = (stamp_ns + self.tolerance_ns(period_ns) - self.t0_ns) // self.Ts_ns
        return max(0, k_last - self.next_tick + 1)

    def last_tick_ns(self, stamp_ns: int, period_ns: int) -> int | None:
        """t_k of the last tick a sample stamped ``stamp_ns`` would complete (the stamp itself
        before the grid has started), None if it completes none. No side effect."""
        if self.t0_ns is None:
            return int(stamp_ns)
        n = self.ticks_at(stamp_ns, period_ns)
        return self.t0_ns + (self.next_tick + n - 1) * self.Ts_ns if n else None

    def advance(self, stamp_ns: int, n: int) -> None:
        """``n`` ticks completed by the sample stamped ``stamp_ns`` (the first one: t_0)."""
        if self.t0_ns is None:
            self.t0_ns, self.next_tick = int(stamp_ns), 1
        else:
            self.next_tick += n

    def restart(self) -> None:
        """After a gap or a time-base change: real time, the next sample starts the grid
        again; lockstep, the grid stays."""
        if not self.lockstep:
            self.t0_ns = None
            self.next_tick = 0

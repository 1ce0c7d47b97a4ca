"""Real-time rules of the node graph: grid times and the tick a fin command belongs to.

Every node's timers are aligned to multiples of their period on the system clock, so
the grids agree across processes; a sample's time is its grid time.
"""

from __future__ import annotations


def grid_time(now_ns: int, period_ns: int) -> int:
    """``now_ns`` rounded down to the grid of ``period_ns``."""
    return (int(now_ns) // period_ns) * period_ns


class CommandAttribution:
    """The actuator's rule: a command belongs to the controller tick it was published in.

    t_k = floor(t / Ts) Ts of its publish time t (or arrival, where that is not known),
    never before the previous command's; it reaches Ga at
    t_k + Td, unless the deflection for that time has already been computed (the command
    came later than t_k + Td - dt): then at the next physics step, counted as late.
    """

    def __init__(self, Ts_ns: int, dt_ns: int, delay_ns: int):
        self.Ts_ns, self.dt_ns, self.delay_ns = int(Ts_ns), int(dt_ns), int(delay_ns)
        self.last_ns: int | None = None

    def tick_of(self, t_ns: int) -> int:
        t_k = grid_time(t_ns, self.Ts_ns)
        if self.last_ns is not None and t_k < self.last_ns:
            t_k = self.last_ns
        self.last_ns = t_k
        return t_k

    def applied_at(self, t_k_ns: int, computed_until_ns: int, started: bool) -> tuple[int, bool]:
        """(when Ga sees the command, late?) for a command of tick ``t_k_ns``."""
        due = t_k_ns + self.delay_ns
        if due > computed_until_ns or not started:
            return due, False
        return computed_until_ns + self.dt_ns, True

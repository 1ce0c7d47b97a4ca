"""The actuator's real-time rule (timing.realtime.CommandAttribution) with the core actuator."""

from __future__ import annotations

from dmpc_pitch.core.actuator import Actuator
from dmpc_pitch.core.params import ActuatorParams
from dmpc_pitch.timing.realtime import CommandAttribution

MS = 1_000_000


def test_a_command_published_before_the_actuator_started_counts_from_start_minus_td():
    """Delivered late on a busy machine, a command of a tick before the actuator's start
    must not go back in time (the delay line refuses that): it acts from start - Td."""
    p = ActuatorParams()
    act, rule = Actuator(p), CommandAttribution(10 * MS, int(2.5 * MS), int(p.delay_s * 1e9))
    start = 200 * MS
    act.reset(start)
    rule.start(start)
    t_k = rule.tick_of(120 * MS)                        # published 80 ms before the start
    assert t_k == start - int(p.delay_s * 1e9)
    act.command(t_k, 0.01)                              # accepted
    assert rule.tick_of(230 * MS) == 230 * MS           # later ticks on their grid
    assert rule.tick_of(225 * MS) == 230 * MS           # never before the previous command's
    act.command(230 * MS, 0.02)


def test_ticks_are_the_period_grid_of_the_publish_time():
    rule = CommandAttribution(10 * MS, int(2.5 * MS), 15 * MS)
    assert [rule.tick_of(t) for t in (3 * MS, 10 * MS, 19_999_999, 20 * MS)] == [0, 10 * MS, 10 * MS, 20 * MS]
    due, late = rule.applied_at(20 * MS, 30 * MS, True)
    assert (due, late) == (35 * MS, False)
    due, late = rule.applied_at(20 * MS, 36 * MS, True)    # Ga already computed past t_k + Td
    assert late and due == 36 * MS + int(2.5 * MS)

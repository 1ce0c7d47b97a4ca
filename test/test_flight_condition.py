"""The flight-condition monitor (core/flight_condition.py): bad input held, fallen back from,
counted."""

import math

import pytest

from dmpc_pitch.core.flight_condition import (
    DESIGN,
    HOLDING,
    SCHEDULED,
    WAITING,
    FlightConditionMonitor,
    ScheduleParams,
)

TS_NS = 10_000_000
SP = ScheduleParams(enabled=True)


# --------------------------------------------------------------------------------------
# Bad flight-condition input: hold, fall back, count
# --------------------------------------------------------------------------------------
def test_monitor_holds_then_falls_back_then_resumes():
    sp = SP.replace(stale_s=0.1, fallback_s=0.5, max_log_rate_per_s=1e6)
    m = FlightConditionMonitor(sp, (75.0, 1.225))
    assert m.point(0) == pytest.approx((75.0, 1.225)) and m.state == WAITING
    m.airspeed(0, 120.0)
    m.density(0, 1.0)
    assert m.point(TS_NS) == pytest.approx((120.0, 1.0)) and m.state == SCHEDULED
    assert m.airspeed(TS_NS, math.nan) == "nonfinite"
    assert m.density(TS_NS, 5.0) == "envelope"
    assert m.airspeed(0, 120.0) == "stamp"               # older than one already seen
    assert m.point(50 * TS_NS) == pytest.approx((120.0, 1.0)) and m.state == HOLDING
    assert m.point(51 * TS_NS) == pytest.approx((75.0, 1.225)) and m.state == DESIGN
    m.airspeed(60 * TS_NS, 100.0)
    m.density(60 * TS_NS, 1.1)
    assert m.point(60 * TS_NS) == pytest.approx((100.0, 1.1)) and m.state == SCHEDULED
    c = m.counts
    assert (c["rejected_nonfinite"], c["rejected_envelope"], c["rejected_stamp"]) == (1, 1, 1)
    assert (c["holds"], c["fallbacks"], c["resumes"]) == (1, 1, 1)
    assert c["accepted"] == 4
    assert m.values()["state"] == SCHEDULED and "age_s" in m.values()


def test_samples_from_the_future_are_dropped_and_do_not_lock_the_monitor_out():
    sp = SP.replace(max_log_rate_per_s=1e6)
    m = FlightConditionMonitor(sp, (75.0, 1.225))
    m.airspeed(0, 120.0)
    m.density(0, 1.0)
    assert m.point(0) == pytest.approx((120.0, 1.0))
    m.airspeed(10 ** 18, 200.0)                         # a wild stamp
    m.density(10 ** 18, 0.5)
    assert m.point(TS_NS) == pytest.approx((120.0, 1.0)) and m.state == HOLDING
    assert m.counts["discarded_future"] == 1
    assert m.airspeed(2 * TS_NS, 100.0) is None and m.density(2 * TS_NS, 1.1) is None
    assert m.point(2 * TS_NS) == pytest.approx((100.0, 1.1)) and m.state == SCHEDULED

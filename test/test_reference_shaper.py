"""ReferenceShaper: the envelope, then the rate limit over the law step; it says what it did."""

import math

import pytest

from dmpc_pitch.core.reference_shaper import ReferenceShaper

MS = 1_000_000


def test_non_finite_requests_are_refused_and_the_last_one_kept():
    r = ReferenceShaper(-0.2, 0.3, 1.0)
    assert r.requested_rad == 0.0
    assert r.request(0.1) and r.requested_rad == 0.1
    for bad in (math.nan, math.inf, -math.inf, None, "0.2"):
        assert not r.request(bad)
    assert r.requested_rad == 0.1
    assert r.request(1) and r.requested_rad == 1.0 and isinstance(r.requested_rad, float)


def test_clamp_and_rate_limit_flags():
    """step = 10 rad/s x 10 ms = 0.1 rad: 0 -> 0.1 -> 0.2 -> 0.25 (the envelope's top)."""
    r = ReferenceShaper(-0.2, 0.25, 10.0)
    r.request(5.0)
    out = [r.shape(0.0, 10 * MS) for _ in range(4)]
    assert [o.value_rad for o in out] == pytest.approx([0.1, 0.2, 0.25, 0.25], abs=1e-15)
    assert [o.clamped for o in out] == [True] * 4
    assert [o.rate_limited for o in out] == [True, True, False, False]
    r.request(0.0)                                            # inside: not clamped, rate limited
    o = r.shape(0.0, 10 * MS)
    assert not o.clamped and o.rate_limited and o.value_rad == pytest.approx(0.15, abs=1e-15)
    o = r.shape(0.0, 30 * MS)                                 # three ticks: three steps allowed
    assert not o.clamped and not o.rate_limited and o.value_rad == 0.0


def test_a_restart_starts_from_the_measured_pitch_in_the_envelope():
    r = ReferenceShaper(-0.2, 0.3, 1.0)
    r.request(0.0)
    o = r.shape(0.9, 10 * MS)                                 # starts at 0.3, not at 0.0
    assert o.value_rad == pytest.approx(0.29, abs=1e-15) and o.rate_limited and not o.clamped
    r.shape(0.0, 10 * MS)
    assert r.last_rad == pytest.approx(0.28, abs=1e-15)
    r.restart()
    assert r.last_rad is None
    o = r.shape(-0.005, 10 * MS)                              # from -0.005: 0.0 within one step
    assert o.value_rad == 0.0 and not o.rate_limited


def test_a_change_of_exactly_one_step_is_not_rate_limited():
    r = ReferenceShaper(-0.2, 0.3, 1.0)
    step = 1.0 * (10 * MS) * 1e-9
    r.request(step)
    o = r.shape(0.0, 10 * MS)
    assert o.value_rad == step and not o.rate_limited
    r.request(3 * step)                                       # two steps away: one step taken
    o = r.shape(0.0, 10 * MS)
    assert o.rate_limited and o.value_rad == step + step

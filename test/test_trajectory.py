"""The flight profile and the body flown along it (core/trajectory.py), and the linear model
at any flight condition (eq. (10) at ``core.scheduling.rocket_at``)."""

import math

import numpy as np
import pytest

from dmpc_pitch.core import atmosphere
from dmpc_pitch.core.body_linear import LinearBody, coefficients
from dmpc_pitch.core.body_nonlinear import NonlinearBodyParams, linearize
from dmpc_pitch.core.params import ParameterError, RocketParams
from dmpc_pitch.core.scheduling import rocket_at
from dmpc_pitch.core.trajectory import FlightProfile, FlightProfileParams, TrajectoryBody


# --------------------------------------------------------------------------------------
# The profile
# --------------------------------------------------------------------------------------
def test_default_profile_spans_boost_coast_descent_with_q_varying_over_4x():
    fp = FlightProfile(FlightProfileParams())
    q = [fp.dynamic_pressure_Pa(t) for t in np.arange(0.0, fp.duration_s, 0.1)]
    assert max(q) / min(q) >= 4.0
    i_max = int(np.argmax(q))
    assert 0 < i_max < len(q) - 1                       # q rises (boost), then falls (coast)
    u, du, h = fp.at(3.0)
    assert du > 0 and fp.at(20.0)[1] < 0                # accelerating, then decelerating
    assert fp.at(1e6) == (fp.v[-1], 0.0, fp.h[-1])      # the last row holds


@pytest.mark.parametrize("changes, text", [
    (dict(time_s=(0.0, 1.0), airspeed_m_s=(50.0,), altitude_m=(0.0, 0.0)), "same length"),
    (dict(time_s=(0.0, 2.0, 1.0), airspeed_m_s=(50.0,) * 3, altitude_m=(0.0,) * 3), "increasing"),
    (dict(time_s=(1.0,), airspeed_m_s=(50.0,), altitude_m=(0.0,)), "starting at 0"),
    (dict(altitude_m=(0.0, 1.0, 2.0, 3.0, 4.0, 30000.0)), "altitude_m"),
])
def test_bad_profiles_fail_with_one_line(changes, text):
    with pytest.raises(ParameterError, match=text) as exc:
        FlightProfileParams(**changes)
    assert "\n" not in str(exc.value)


# --------------------------------------------------------------------------------------
# The body along the profile and the linear model at any flight condition
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("V, h", [(45.0, 0.0), (120.0, 2000.0), (200.0, 8000.0)])
def test_nonlinear_body_linearizes_to_eq_10_at_every_flight_condition(V, h):
    """The short-period part of eq. (1)-(8) at (V, rho(h)) is eq. (10) at that condition
    (the linearization's a1 sign, docs/paper_gaps.md gap 6; eq. (10) drops the drag, gap 5)."""
    p = rocket_at(RocketParams(a1_sign="linearized", CD=0.0), V, atmosphere.density_kg_m3(h))
    A, B = linearize(p, NonlinearBodyParams(thrust="none"))[:2]
    c = coefficients(p)
    As, Bs = A[1:3, 1:3], B[1:3]                         # (w, Q) rows and columns
    char = np.poly(As)
    assert char[1] == pytest.approx(c.a1, rel=1e-9)
    assert char[2] == pytest.approx(c.a0, rel=1e-9)
    # numerator of Q/delta: s Bq + (Aqw Bw - Aww Bq)
    assert Bs[1] == pytest.approx(c.ne * c.b1, rel=1e-9)
    assert As[1, 0] * Bs[0] - As[0, 0] * Bs[1] == pytest.approx(c.ne * c.b0, rel=1e-9)


def test_body_on_a_constant_profile_is_the_linear_body_at_that_condition_for_small_inputs():
    V, h = 120.0, 2000.0
    prof = FlightProfileParams(enabled=True, time_s=(0.0,), airspeed_m_s=(V,), altitude_m=(h,))
    body = TrajectoryBody(RocketParams(CD=0.0), prof)
    lin = LinearBody(rocket_at(RocketParams(a1_sign="linearized", CD=0.0), V, atmosphere.density_kg_m3(h)))
    assert body.flight_condition() == pytest.approx((V, atmosphere.density_kg_m3(h)))
    dt = 2_500_000
    worst, peak = 0.0, 0.0
    for i in range(1, 801):
        d = 1e-4 * math.sin(2 * math.pi * i * dt * 1e-9)
        q1, _ = body.step(i * dt, d)
        q2, _ = lin.step(i * dt, d)
        worst, peak = max(worst, abs(q1 - q2)), max(peak, abs(q2))
    assert peak > 0
    assert worst < 1e-3 * peak


def test_body_along_the_profile_follows_it_and_reports_the_axial_force():
    prof = FlightProfileParams(enabled=True)
    body = TrajectoryBody(RocketParams(), prof)
    fp = FlightProfile(prof)
    for t_ns in range(2_500_000, 5_000_000_000, 250_000_000):
        body.step(t_ns, 0.0)
    V, rho = body.flight_condition()
    assert V == pytest.approx(fp.at(body.t_ns * 1e-9)[0])
    assert body.output() == (0.0, 0.0)                   # fins at 0: stays at trim
    assert body.axial_force_N > 0                        # boost: the profile needs thrust


def test_profile_time_starts_at_the_reset():
    """A real-time plant resets at a clock time far from 0: the flight is the same."""
    prof = FlightProfileParams(enabled=True)
    a, b = TrajectoryBody(RocketParams(), prof), TrajectoryBody(RocketParams(), prof)
    t0 = 1_765_000_000_123_456_789
    b.reset(t0)
    for k in range(1, 400):
        d = 0.01 * math.sin(0.05 * k)
        ya = a.step(k * 25_000_000, d)
        yb = b.step(t0 + k * 25_000_000, d)
        assert yb == pytest.approx(ya, rel=1e-12, abs=1e-15)
    assert b.flight_condition() == pytest.approx(a.flight_condition(), rel=1e-12)

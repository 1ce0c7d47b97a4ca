"""The scheduled laws (core/scheduling.py), ROS-free: the DMPC's table against the exact
redesign, the compensator's q_ref / q scaling, the closed loop with air data lost, and
random and malformed flight-condition input between law ticks."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dmpc_pitch.config.scenario import LoopParams, Scenario
from dmpc_pitch.core.compensator import Compensator
from dmpc_pitch.core.flight_condition import SCHEDULED, ScheduleParams
from dmpc_pitch.core.laws import build_law
from dmpc_pitch.core.params import CompensatorParams, DMPCParams, ParameterError, RocketParams, TimingParams
from dmpc_pitch.core.reference import ReferenceParams
from dmpc_pitch.core.scheduling import ScheduledCompensator, ScheduledDMPC
from dmpc_pitch.core.trajectory import FlightProfileParams
from dmpc_pitch.sim.closed_loop import simulate

TS = 0.01
TS_NS = 10_000_000
LIMIT = 0.05
SP = ScheduleParams(enabled=True)


@pytest.fixture(scope="module")
def dmpc_schedule():
    """One table for the module (its design takes about a second)."""
    return ScheduledDMPC(RocketParams(), DMPCParams(), TS, LIMIT, SP).schedule


def scheduled_dmpc(schedule, sp=SP):
    return ScheduledDMPC(RocketParams(), DMPCParams(), TS, LIMIT, sp, schedule=schedule)


# --------------------------------------------------------------------------------------
# The scheduled DMPC
# --------------------------------------------------------------------------------------
def feed(law, t_ns, V=75.0, rho=1.225):
    law.flight.airspeed(t_ns, V)
    law.flight.density(t_ns, rho)


def test_scheduled_dmpc_at_the_design_point_is_the_fixed_dmpc(dmpc_schedule):
    fixed, sched = build_law("dmpc", TS, LIMIT), scheduled_dmpc(dmpc_schedule)
    for k in range(300):
        feed(sched, k * TS_NS)
        w, yp = 0.1, 0.02 * math.sin(0.05 * k)
        u = fixed.step(k * TS_NS, w, yp, 0.0)
        assert sched.step(k * TS_NS, w, yp, 0.0) == pytest.approx(u, abs=1e-12)


@pytest.mark.parametrize("V, rho", [(40.0, 1.3), (97.0, 1.0), (150.0, 1.156), (230.0, 0.35)])
def test_table_is_the_exact_design_off_the_nodes(dmpc_schedule, V, rho):
    """Every entry of the interpolated linear form within 1e-3 of the exact redesign
    (relative to the largest entry of its block)."""
    fi, fe = dmpc_schedule.interpolated(V, rho), dmpc_schedule.exact(V, rho)
    for a, b in ((fi.L, fe.L), (fi.d, fe.d), (fi.M, fe.M), (fi.N, fe.N)):
        assert np.max(np.abs(a - b)) <= 1e-3 * np.max(np.abs(b))
    assert fi.d[0] == pytest.approx(fe.d[0], rel=1e-3)   # Kd


def test_scheduled_dmpc_is_the_exact_redesign_at_the_measured_condition(dmpc_schedule):
    """The law's compiled step equals the exact design's form at the schedule point
    (a law redesigned with scipy at every tick), to the table's accuracy."""
    table = scheduled_dmpc(dmpc_schedule)
    exact = scheduled_dmpc(dmpc_schedule, SP.replace(method="exact"))
    du, us = [], []
    for k in range(200):
        V, rho = 75.0 + 0.5 * k, 1.225 - 0.002 * k
        feed(table, k * TS_NS, V, rho)
        feed(exact, k * TS_NS, V, rho)
        a = table.step(k * TS_NS, 0.05, 0.001 * k, 0.0)
        b = exact.step(k * TS_NS, 0.05, 0.001 * k, 0.0)
        du.append(abs(a - b))
        us.append(abs(b))
    assert max(du) < 1e-3 * max(us)


def test_the_models_carry_across_a_change_of_schedule_point(dmpc_schedule):
    """A change of flight condition moves the coefficients, never the state: the command
    after it is the new form applied to the unchanged state (no reset, no bump)."""
    law = scheduled_dmpc(dmpc_schedule, SP.replace(max_log_rate_per_s=1e6))
    for k in range(100):
        feed(law, k * TS_NS)
        law.step(k * TS_NS, 0.1, 0.0005 * k, 0.0)
    z = law.state()
    feed(law, 100 * TS_NS, 150.0, 0.9)
    u = law.step(100 * TS_NS, 0.1, 0.05, 0.0)
    f = dmpc_schedule.interpolated(150.0, 0.9)
    expected = float(np.clip(f.L @ np.asarray(z) + f.d @ np.array([0.1, 0.05, 0.0]), -LIMIT, LIMIT))
    assert u == pytest.approx(expected, abs=1e-12)
    assert law.flight.state == SCHEDULED


def test_schedule_point_slews_at_the_configured_rate(dmpc_schedule):
    law = scheduled_dmpc(dmpc_schedule, SP.replace(max_log_rate_per_s=2.0))
    feed(law, 0)
    law.step(0, 0.0, 0.0, 0.0)
    feed(law, TS_NS, 150.0, 1.225)                        # a jump of ln 2 in airspeed
    V = []
    for k in range(1, 60):
        law.step(k * TS_NS, 0.0, 0.0, 0.0)
        feed(law, (k + 1) * TS_NS, 150.0, 1.225)
        V.append(law.flight.current[0])
    steps = np.diff(np.log([75.0, *V]))
    assert np.all(steps <= 2.0 * TS + 1e-12)
    assert V[-1] == pytest.approx(150.0)


def test_tr_retune_recomputes_kd_everywhere_and_keeps_the_state(dmpc_schedule):
    law = scheduled_dmpc(dmpc_schedule)
    feed(law, 0, 120.0, 1.0)
    law.step(0, 0.1, 0.0, 0.0)
    z = law.state()
    law.retune(DMPCParams(Tr_s=2.0))
    assert law.state() == z
    exact = scheduled_dmpc(dmpc_schedule).schedule.retuned(DMPCParams(Tr_s=2.0)).exact(120.0, 1.0)
    assert law.schedule.interpolated(120.0, 1.0).d[0] == pytest.approx(exact.d[0], rel=1e-3)
    with pytest.raises(ParameterError, match="H"):
        law.retune(DMPCParams(H=7))


# --------------------------------------------------------------------------------------
# The compensator with the airspeed scaling
# --------------------------------------------------------------------------------------
def test_scaled_compensator_is_the_fixed_one_at_the_reference_and_scales_with_q_ref_over_q():
    p = CompensatorParams()
    fixed, sched = Compensator(p, TS, 1.0), ScheduledCompensator(p, TS, 1.0, SP)
    half = ScheduledCompensator(p, TS, 1.0, SP)
    for k in range(200):
        feed(sched, k * TS_NS)
        feed(half, k * TS_NS, 75.0 * math.sqrt(2.0), 1.225)   # q twice the reference
        w, yp, q = 0.1, 0.01 * math.sin(0.1 * k), 0.05 * math.cos(0.07 * k)
        u = fixed.step(k * TS_NS, w, yp, q)
        assert sched.step(k * TS_NS, w, yp, q) == pytest.approx(u, abs=1e-14)
        assert half.step(k * TS_NS, w, yp, q) == pytest.approx(0.5 * u, abs=1e-14)


def test_compensator_scale_is_clamped():
    law = ScheduledCompensator(CompensatorParams(), TS, LIMIT, SP)
    assert law.scale(31.0, 0.31) == SP.scale_max
    q = 0.5 * 1.39 * 249.0 ** 2
    assert law.scale(249.0, 1.39) == pytest.approx(max(SP.scale_min, law.q_ref_Pa / q))


# --------------------------------------------------------------------------------------
# In the closed loop
# --------------------------------------------------------------------------------------
def test_a_closed_loop_with_air_data_lost_in_flight_falls_back_and_stays_in_limits():
    """Along the profile the feed stops at 8 s: the law holds, then flies the design point."""
    prof = FlightProfileParams(enabled=True)
    ref = ReferenceParams(kind="steps", step_times_s=(1.0, 6.0), step_values_rad=(0.05, 0.0), duration_s=12.0)
    sc = Scenario(profile=prof, schedule=SP.replace(fallback_s=1.0), reference=ref,
                  loop=LoopParams(controller="compensator"), timing=TimingParams(physics_rate_hz=200.0))

    def air(t_ns, V, rho):
        return [(t_ns, V, rho)] if t_ns < 8_000_000_000 else [(t_ns, math.nan, rho)]

    r = simulate(sc, air_data=air)
    assert np.all(np.isfinite(r.command_rad)) and np.max(np.abs(r.command_rad)) <= LIMIT
    c = r.schedule_counts
    assert c["holds"] == 1 and c["fallbacks"] == 1 and c["rejected_nonfinite"] == 401
    assert r.schedule_airspeed_m_s[-1] == pytest.approx(SP.reference_airspeed_m_s)
    i8 = int(round(8.5 / TS))
    assert r.schedule_airspeed_m_s[i8] == pytest.approx(r.airspeed_m_s[int(round(8.0 / TS)) - 1], rel=1e-9)


def test_fixed_gains_stay_the_default():
    assert not Scenario().schedule.enabled and not Scenario().profile.enabled
    assert type(Scenario().law()).__name__ == "DMPC"
    r = simulate(Scenario(reference=ReferenceParams(duration_s=1.0)))
    assert r.airspeed_m_s is None and r.schedule_counts == {}


# --------------------------------------------------------------------------------------
# Fuzz: random and malformed flight-condition samples between law ticks
# --------------------------------------------------------------------------------------
weird = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                  st.sampled_from([0.0, -1.0, 1e308, 5e-324, math.nan, math.inf, -math.inf, 29.9, 250.1]),
                  st.floats(30.0, 250.0), st.floats(0.3, 1.4), st.just(True), st.just(None), st.just("75"))
stamp = st.one_of(st.just("now"), st.just("now"), st.just("old"), st.integers(-2 ** 63, 2 ** 63 - 1),
                  st.just(None), st.just(1.5))
event = st.tuples(st.sampled_from(["airspeed", "density", "tick", "tick"]), weird, stamp,
                  st.sampled_from([TS_NS] * 6 + [0, 1, 300 * TS_NS]))
TOTAL = {"events": 0}


def samples_counted(counts):
    return sum(v for k, v in counts.items() if k == "accepted" or k.startswith("rejected"))


@pytest.fixture(scope="module")
def laws(dmpc_schedule):
    return dict(dmpc=lambda: scheduled_dmpc(dmpc_schedule),
                compensator=lambda: ScheduledCompensator(CompensatorParams(), TS, LIMIT, SP))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(kind=st.sampled_from(["dmpc", "compensator"]), events=st.lists(event, min_size=1, max_size=120),
       telemetry=st.lists(st.floats(-0.3, 0.3), min_size=3, max_size=3))
def test_fuzz_flight_condition_input(laws, kind, events, telemetry):
    law = laws[kind]()
    t = 0
    for what, value, st_, advance in events:
        TOTAL["events"] += 1
        t += advance
        stamp_ns = {"now": t, "old": t - 500 * TS_NS}.get(st_, st_) if isinstance(st_, str) or st_ is None \
            else st_
        if what == "tick":
            u = law.step(t, *telemetry)
            assert math.isfinite(u) and abs(u) <= LIMIT
            assert all(math.isfinite(z) for z in law.state())
            V, rho = law.flight.current
            assert SP.airspeed_min_m_s <= V <= SP.airspeed_max_m_s
            assert SP.density_min_kg_m3 <= rho <= SP.density_max_kg_m3
        else:
            before = samples_counted(law.flight.counts)
            getattr(law.flight, what)(stamp_ns, value)
            after = samples_counted(law.flight.counts)
            assert after == before + 1                   # each sample counted exactly once

"""The flight envelope, ROS-free: ISA density, the profile, the body flown along it, the
linearized model at any flight condition, the scheduled laws and their bad-input rules."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dmpc_pitch.config.scenario import LoopParams, Scenario
from dmpc_pitch.core import atmosphere
from dmpc_pitch.core.body_linear import LinearBody, coefficients
from dmpc_pitch.core.body_nonlinear import NonlinearBodyParams, linearize
from dmpc_pitch.core.compensator import Compensator
from dmpc_pitch.core.flight_condition import (
    DESIGN,
    HOLDING,
    SCHEDULED,
    WAITING,
    FlightConditionMonitor,
    ScheduleParams,
)
from dmpc_pitch.core.laws import build_law
from dmpc_pitch.core.params import CompensatorParams, DMPCParams, ParameterError, RocketParams, TimingParams
from dmpc_pitch.core.reference import ReferenceParams
from dmpc_pitch.core.scheduling import ScheduledCompensator, ScheduledDMPC, rocket_at
from dmpc_pitch.core.trajectory import FlightProfile, FlightProfileParams, TrajectoryBody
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
# ISA and the profile
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("h_m, T_K, p_Pa, rho", [(0.0, 288.15, 101325.0, 1.2250),
                                                  (11000.0, 216.65, 22632.06, 0.36392),
                                                  (20000.0, 216.65, 5474.889, 0.088035)])
def test_isa_matches_the_standard_at_its_layer_bases(h_m, T_K, p_Pa, rho):
    """U.S. Standard Atmosphere 1976 / ISO 2533, Table 4 (geopotential layer bases)."""
    assert atmosphere.temperature_K(h_m) == pytest.approx(T_K, abs=1e-9)
    assert atmosphere.pressure_Pa(h_m) == pytest.approx(p_Pa, rel=1e-5)
    assert atmosphere.density_kg_m3(h_m) == pytest.approx(rho, rel=1e-4)


def test_isa_is_continuous_at_the_tropopause_and_refuses_outside():
    h = atmosphere.H_TROPOPAUSE_M
    assert atmosphere.density_kg_m3(h - 1e-6) == pytest.approx(atmosphere.density_kg_m3(h + 1e-6), rel=1e-9)
    for bad in (-501.0, 20001.0, math.nan):
        with pytest.raises(ValueError, match="altitude"):
            atmosphere.density_kg_m3(bad)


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
# The comparison verb
# --------------------------------------------------------------------------------------
def test_envelope_verb_writes_the_report_from_its_own_numbers(tmp_path):
    import json

    from dmpc_pitch.cli import main

    assert main(["envelope", "--quick", "-o", str(tmp_path)]) == 0
    md = (tmp_path / "envelope.md").read_text()
    data = json.loads((tmp_path / "figures" / "envelope.json").read_text())
    for name in ("profile", "time", "margins", "box", "air_data_lost"):
        assert (tmp_path / "figures" / f"envelope_{name}.png").stat().st_size > 1000
    assert "`dmpc-pitch envelope --quick` (6 runs of the nonlinear body" in md
    assert main(["envelope", "--quick", "--docs"]) == 2            # a smoke run never writes docs/
    for key in ("dmpc/fixed", "dmpc/scheduled", "compensator/fixed", "compensator/scheduled"):
        r = data["runs"][f"{key}/nominal"]
        assert f"| {key} | {r['rms_mrad']:.2f} |" in md
    lost = data["runs"]["compensator/air-data-lost/nominal"]["schedule_counts"]
    assert lost["fallbacks"] == 1 and lost["rejected_nonfinite"] > 0
    assert main(["envelope", "--quick", "-o", str(tmp_path), "--param", "plant:profile.enabled:=false"]) == 2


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

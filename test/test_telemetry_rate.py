"""The law runs at Ts whatever the telemetry rate; failsafe below the minimum; what a person sees.

Offline (``sim.supervised``: the controller node's path in the closed loop) over rates from
well below to well above the law's 100 Hz, compared with the 100 Hz loop; and the
Supervisor's rules one by one.
"""

import math

import numpy as np
import pytest

from dmpc_pitch.analysis.metrics import step_metrics
from dmpc_pitch.config.scenario import LoopParams, Scenario
from dmpc_pitch.core.laws import build_law
from dmpc_pitch.core.params import DMPCParams, TimingParams
from dmpc_pitch.core.supervisor import ERROR, FAILSAFE, OK, RECOVERING, RUNNING, WARN, Supervisor
from dmpc_pitch.core.telemetry import ImuSample, RateMeter, TelemetryParams, imu_sample
from dmpc_pitch.sim.supervised import simulate_supervised

MS = 1_000_000
LIMIT = 0.05
DAY_NS = 86_400 * 10**9


def scenario(kind, physics_rate_hz=2000.0):
    return Scenario(loop=LoopParams(controller=kind), dmpc=DMPCParams(Tr_s=1.0),
                    timing=TimingParams(physics_rate_hz=physics_rate_hz))


@pytest.fixture(scope="module", params=["dmpc", "compensator"])
def at_100(request):
    sc = scenario(request.param)
    res, _ = simulate_supervised(sc, 100.0, duration_s=12.0)
    return sc, res


@pytest.mark.parametrize("rate_hz", [200.0, 500.0, 1000.0, 2000.0])
def test_faster_telemetry_gives_the_100_hz_loop(at_100, rate_hz):
    """The tick samples are the 100 Hz ones; the rest only feed the filter: the same loop
    (over the step and the first seconds of its response: equality holds from the start or
    not at all)."""
    sc, base = at_100
    duration_s = 5.0
    res, sup = simulate_supervised(sc, rate_hz, duration_s=duration_s)
    n = res.t_s.size
    assert n < base.t_s.size and np.array_equal(res.t_s, base.t_s[:n])
    assert np.max(np.abs(res.pitch_rad - base.pitch_rad[:n])) < 1e-12
    assert np.max(np.abs(res.command_rad - base.command_rad[:n])) < 1e-12
    c = sup.counts
    assert c["law_ticks"] == n and c["held_ticks"] == 0
    assert c["between_ticks"] == round(duration_s * rate_hz) - c["law_ticks"] + 1
    assert sup.health().level == OK
    assert sup.values()["telemetry_rate_hz"] == pytest.approx(rate_hz, rel=1e-9)


@pytest.mark.parametrize("rate_hz", [80.0, 400.0 / 6])
def test_slower_telemetry_holds_commands_warns_and_stays_close(at_100, rate_hz):
    """Between the minimum rate (60 Hz) and the law rate: the law still ticks at Ts (the
    models advance with the held command), the loop settles near the 100 Hz one, WARN."""
    sc, base = at_100
    res, sup = simulate_supervised(sc, rate_hz, duration_s=12.0)
    m, m0 = step_metrics(res.t_s, res.pitch_rad, 0.1), step_metrics(base.t_s, base.pitch_rad, 0.1)
    assert m["settled"] and sup.state == RUNNING
    tol = 0.05 if sc.loop.controller == "dmpc" else 1.0     # the compensator (4 deg of phase margin)
    #                                                         settles, up to twice as slowly
    assert abs(m["settling_time_s"] - m0["settling_time_s"]) <= tol * m0["settling_time_s"]
    assert sup.counts["law_ticks"] + sup.counts["held_ticks"] == base.t_s.size
    h = sup.health()
    assert h.level == WARN and "below the law rate" in h.message
    assert np.all(np.isfinite(res.command_rad)) and np.all(np.abs(res.command_rad) <= LIMIT)


@pytest.mark.parametrize("rate_hz", [50.0, 40.0, 20.0])
def test_telemetry_below_the_minimum_puts_the_fins_at_the_safe_value(at_100, rate_hz):
    sc, _ = at_100
    res, sup = simulate_supervised(sc, rate_hz, duration_s=5.0)
    assert sup.state == FAILSAFE and sup.counts["rate_low_trips"] == 1
    first = int(np.argmax(res.command_rad == 0.0))
    assert np.all(res.command_rad[first:] == 0.0)              # safe_command_rad, held from then on
    assert res.t_s[first] <= 4 / rate_hz + 0.011               # after the first few intervals
    h = sup.health()
    assert h.level == ERROR and "too slow" in h.message
    events = sup.take_events()
    assert sum(lv == ERROR and "below telemetry.min_rate_hz" in t for lv, t in events) == 1


def test_the_minimum_rate_is_a_parameter(at_100):
    sc, _ = at_100
    res, sup = simulate_supervised(sc, 50.0, duration_s=5.0, telemetry=TelemetryParams(min_rate_hz=40.0))
    assert sup.state == RUNNING and sup.counts["rate_low_trips"] == 0


def test_rate_meter_source_rate_ignores_losses():
    m = RateMeter()
    rng = np.random.default_rng(5)
    t = [k * 10 * MS for k in range(200) if rng.random() > 0.3]     # 30 % lost
    for x in t[-17:]:
        m.add(x)
    assert m.source_rate_hz() == pytest.approx(100.0)
    assert 50.0 < m.rate_hz() < 90.0


def test_one_law_tick_per_period_with_jittered_fast_stamps():
    """1 kHz samples with +-0.2 ms stamp jitter: exactly one tick per 10 ms, none missed."""
    sup = Supervisor(build_law("dmpc", 0.01, LIMIT), LIMIT, 0.01)
    rng = np.random.default_rng(1)
    ticks = []
    for i in range(2000):
        t = i * MS + int(rng.integers(-200_000, 200_000)) + 10 * MS
        if sup.on_imu(imu_sample(t, 0.0, 0.0), t) is not None:
            ticks.append((t, sup.ticks_done))
    assert all(n == 1 for _, n in ticks)
    assert len(ticks) == 200
    steps = np.diff([t for t, _ in ticks])
    assert np.all(np.abs(steps - 10 * MS) <= 1 * MS)


def test_real_time_gives_one_command_per_tick_whatever_is_refused():
    """Every sample refused (a wrong frame): no command from the samples; the watchdog gives
    the safe value once per period; the refusal names what came and what was expected."""
    sup = Supervisor(build_law("compensator", 0.01, LIMIT), LIMIT, 0.01,
                     telemetry=TelemetryParams(expected_frame_id="imu_link"))
    commands = 0
    for k in range(300):
        t = k * 5 * MS                                        # 200 Hz of refused samples
        if sup.on_imu(imu_sample(t, 0.0, 0.0, frame_id="base_link"), t) is not None:
            commands += 1
        if t % (10 * MS) == 0 and sup.on_timer(t) is not None:
            commands += 1
    assert sup.last_reason == "frame_id"
    assert "'base_link'" in sup.last_detail and "'imu_link'" in sup.last_detail
    assert commands == sum(1 for k in range(300) if k % 2 == 0 and k * 5 > 1000)   # after start-up
    events = sup.take_events()
    assert [lv for lv, _ in events] == [ERROR] and "startup_timeout_s" in events[0][1]


def test_state_changes_are_events_once_each():
    sup = Supervisor(build_law("dmpc", 0.01, LIMIT), LIMIT, 0.01)
    for k in range(10):
        sup.on_imu(imu_sample(k * 10 * MS, 0.0, 0.0), k * 10 * MS)
        sup.on_timer(k * 10 * MS)
    for k in range(10, 40):                                   # telemetry stops for 300 ms
        sup.on_timer(k * 10 * MS)
    for k in range(40, 120):
        sup.on_imu(imu_sample(k * 10 * MS, 0.0, 0.0), k * 10 * MS)
        sup.on_timer(k * 10 * MS)
    texts = [t for _, t in sup.take_events()]
    assert [t.split(":")[0] for t in texts] == ["first valid sample", "watchdog", "valid telemetry again",
                                                "recovered"]
    assert sup.take_events() == []


def test_diagnostic_values_are_meaningful():
    sup = Supervisor(build_law("dmpc", 0.01, LIMIT), LIMIT, 0.01)
    v = sup.values()
    assert "trip_after_s" not in v and "command_rad" not in v and "telemetry_rate_hz" not in v
    for k in range(20):
        sup.on_imu(imu_sample(k * 10 * MS, 0.0, 0.0), k * 10 * MS)
    v = sup.values()
    assert v["commands"] == 20 and v["law_ticks"] == 20 and v["telemetry_rate_hz"] == pytest.approx(100.0)
    assert all(not (isinstance(x, float) and math.isnan(x)) for x in v.values())


@pytest.mark.parametrize("offset_ns", [-int(11.6 * DAY_NS), 365 * DAY_NS])
def test_a_lasting_clock_offset_is_a_lasting_warning(offset_ns):
    """Stamps days in the past (or a year ahead) are used for their steps, not refused
    (max_stamp_age_s is off by default), but the health says so as long as it lasts."""
    sup = Supervisor(build_law("dmpc", 0.01, LIMIT), LIMIT, 0.01)
    levels = []
    for k in range(300):
        arrival = 10**12 + k * 10 * MS
        sup.on_imu(imu_sample(arrival + offset_ns, 0.0, 0.0), arrival)
        if k % 100 == 99:
            levels.append(sup.health())
    assert all(h.level == WARN and "clock offset" in h.message for h in levels)
    assert sup.values()["clock_offset_s"] == pytest.approx(-offset_ns * 1e-9, rel=1e-6)
    warn = [t for lv, t in sup.take_events() if lv == WARN]
    assert len(warn) == 1 and ("behind" in warn[0]) == (offset_ns < 0)


def test_a_resync_restarts_the_law_without_a_jump():
    """A source whose stamps jump back (a replay in receive order, a restarted source):
    after the resync the command slews from where it was (recovery_slew_rad_s), no jump."""
    sup = Supervisor(build_law("dmpc", 0.01, LIMIT, dmpc=DMPCParams(Tr_s=1.0)), LIMIT, 0.01)
    sup.set_reference(0.1)
    u, states, arrival = [], [], 0
    for k in range(300):
        arrival += 10 * MS
        stamp = arrival if k < 200 else arrival - 900 * MS       # time base moves back by 0.9 s
        pitch = 0.0005 * k if k < 200 else 0.02                  # and the pitch it reports jumps
        out = sup.on_imu(imu_sample(stamp, pitch, 0.0), arrival)
        if out is not None:
            u.append(out)
            states.append(sup.state)
    assert sup.filter.resyncs == 1
    i = states.index(RECOVERING)                                 # the first command after the resync
    j = states.index(RUNNING, i)
    assert np.all(np.abs(np.diff(u[i - 1:j + 1])) <= 0.5 * 0.01 + 1e-12)
    assert "time base changed" in " ".join(t for _, t in sup.take_events())


def test_lockstep_refused_sample_completes_its_tick_with_the_held_command():
    sup = Supervisor(build_law("dmpc", 0.01, LIMIT), LIMIT, 0.01, lockstep=True)
    sup.set_reference(0.1)
    u0 = sup.on_imu(imu_sample(0, 0.0, 0.0), 0)
    assert sup.on_imu(ImuSample(10 * MS, wy_rad_s=math.nan), 10 * MS) == u0 and sup.ticks_done == 1
    u2 = sup.on_imu(imu_sample(20 * MS, 0.0, 0.0), 20 * MS)
    assert sup.ticks_done == 1 and u2 is not None

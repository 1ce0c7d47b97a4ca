"""Supervisor: transparent on clean data, reference limits, watchdog timing, bumpless recovery."""

import math

import numpy as np
import pytest

from dmpc_pitch.config.scenario import LoopParams, Scenario
from dmpc_pitch.core.laws import build_law
from dmpc_pitch.core.params import ParameterError, TimingParams
from dmpc_pitch.core.supervisor import (
    ERROR,
    FAILSAFE,
    OK,
    RECOVERING,
    RUNNING,
    WAITING,
    WARN,
    Mode,
    Supervisor,
    SupervisorParams,
    TakeOverWait,
)
from dmpc_pitch.core.telemetry import ImuSample, quaternion_from_theta
from dmpc_pitch.sim.closed_loop import simulate
from dmpc_pitch.sim.supervised import simulate_supervised

MS = 1_000_000
TS_NS = 10 * MS
LIMIT = 0.05


def sample(t_ns, pitch=0.0, rate=0.0):
    qx, qy, qz, qw = quaternion_from_theta(pitch)
    return ImuSample(t_ns, qx=qx, qy=qy, qz=qz, qw=qw, wy_rad_s=-rate)


def supervised(sc, duration_s, sup: Supervisor, drop=None):
    """``sup`` in the offline loop with the node's path (sim.supervised): REP-103 samples at
    the law rate (unless ``drop(t_ns)``), then the watchdog timer at every tick, as the node
    does; the actuator holds the last command when none is given."""
    res, _ = simulate_supervised(sc, duration_s=duration_s, drop=drop, timer=True, sup=sup)
    return res


class Logged(Supervisor):
    """A Supervisor that logs (t_ns, state) at each watchdog check (once per law tick)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.log = []

    def on_timer(self, now_ns):
        safe = super().on_timer(now_ns)
        self.log.append((now_ns, self.state))
        return safe


def scenario(kind):
    return Scenario(loop=LoopParams(controller=kind), timing=TimingParams(physics_rate_hz=400.0))


@pytest.mark.parametrize("kind", ["dmpc", "compensator"])
def test_transparent_on_clean_data(kind):
    """With the default limits the supervised loop is the bare loop (rounding only)."""
    sc = scenario(kind)
    bare = simulate(sc, 10.0)
    sup = Supervisor(sc.law(), LIMIT, 0.01)
    sup_run = supervised(sc, 10.0, sup)
    np.testing.assert_allclose(sup_run.command_rad, bare.command_rad, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sup_run.pitch_rad, bare.pitch_rad, rtol=0, atol=1e-12)
    h = sup.health()
    assert h.values["rejected"] == 0 and h.values["watchdog_trips"] == 0
    assert h.values["held_ticks"] == 0 and h.values["reference_rate_limited"] == 0


def test_reference_envelope_and_rate_limit():
    law = build_law("compensator", 0.01, LIMIT)
    p = SupervisorParams(ref_min_rad=-0.2, ref_max_rad=0.3, ref_rate_max_rad_s=1.0)
    sup = Supervisor(law, LIMIT, 0.01, p)
    sup.set_reference(5.0)
    assert not sup.set_reference(math.nan) and not sup.set_reference(math.inf)
    refs = []
    for k in range(60):
        sup.on_imu(sample(k * TS_NS), k * TS_NS)
        refs.append(sup.shaper.last_rad)
    steps = np.diff([0.0, *refs])
    assert np.all(np.abs(steps) <= 1.0 * 0.01 + 1e-15)          # rate limit per stamp step
    assert refs[-1] == pytest.approx(0.3) and max(refs) <= 0.3   # envelope
    assert sup.counts["reference_rejected"] == 2 and sup.counts["reference_clamped"] == 60
    assert sup.health().level == WARN


def test_watchdog_fires_after_n_periods_and_reports():
    p = SupervisorParams(watchdog_periods=10, safe_command_rad=0.01)
    sup = Supervisor(build_law("dmpc", 0.01, LIMIT), LIMIT, 0.01, p)
    sup.set_reference(0.1)
    for k in range(5):
        t = k * TS_NS
        sup.on_imu(sample(t), t)
        assert sup.on_timer(t) is None
    last = 4 * TS_NS
    for k in range(1, 11):                                   # N periods: still running
        assert sup.on_timer(last + k * TS_NS) is None
    assert sup.health().level == OK
    assert sup.on_timer(last + 11 * TS_NS) == 0.01            # N + 1: fins to the safe value
    assert sup.state == FAILSAFE and sup.counts["watchdog_trips"] == 1
    for k in range(12, 30):                                   # one trip, however long it lasts
        assert sup.on_timer(last + k * TS_NS) == 0.01
    h = sup.health()
    assert h.level == ERROR and h.values["watchdog_trips"] == 1
    assert h.values["trip_after_s"] == pytest.approx(0.11)
    # refused samples do not feed the watchdog, and give no command of their own
    assert sup.on_imu(ImuSample(40 * TS_NS, wy_rad_s=math.nan), 40 * TS_NS) is None
    assert sup.on_timer(40 * TS_NS) == 0.01


def test_waiting_for_first_sample_gives_safe_value_after_deadline():
    """A loop still starting (no sample yet) is not a fault: the safe value after the
    deadline, said once (OK level), health WARN; a louder WARN if nothing comes for 10x the
    deadline (at least 10 s). Samples that came but were all refused: ERROR."""
    sup = Supervisor(build_law("dmpc", 0.01, LIMIT), LIMIT, 0.01, SupervisorParams(startup_timeout_s=0.5))
    assert sup.on_timer(0) is None and sup.health().level == WARN
    assert sup.on_timer(50 * TS_NS) is None
    assert sup.on_timer(51 * TS_NS) == 0.0
    h = sup.health()
    assert h.level == WARN and "waiting for the first sample" in h.message
    assert [lv for lv, _ in sup.take_events()] == [OK]
    assert sup.counts["watchdog_trips"] == 0                   # not a trip: never ran
    for k in range(52, 1001):               # up to 10.00 s
        sup.on_timer(k * TS_NS)
    assert sup.take_events() == []
    sup.on_timer(1002 * TS_NS)                                 # 10.02 s: nothing at all
    ev = sup.take_events()
    assert [lv for lv, _ in ev] == [WARN] and "still no telemetry 10 s" in ev[0][1]
    sup.on_timer(2000 * TS_NS)
    assert sup.take_events() == []                             # once
    # samples that came and were refused: a fault
    sup = Supervisor(build_law("dmpc", 0.01, LIMIT), LIMIT, 0.01, SupervisorParams(startup_timeout_s=0.5))
    sup.on_timer(0)
    assert sup.on_imu(ImuSample(10 * TS_NS, wy_rad_s=math.nan), 10 * TS_NS) is None
    assert sup.on_timer(51 * TS_NS) == 0.0 and sup.health().level == ERROR
    assert ERROR in [lv for lv, _ in sup.take_events()]
    # with a take-over position the way to the safe value is slewed
    sup = Supervisor(build_law("dmpc", 0.01, LIMIT), LIMIT, 0.01, SupervisorParams(startup_timeout_s=0.5))
    sup.on_timer(0)
    sup.take_over(0.02)
    u = [sup.on_timer(k * TS_NS) for k in range(51, 60)]
    np.testing.assert_allclose(u, [0.015, 0.01, 0.005, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize("kind", ["dmpc", "compensator"])
def test_start_after_the_start_up_timeout_is_a_clean_start(kind):
    """Telemetry later than startup_timeout_s (a loop that closes slowly): the fins went from
    rest to the safe value, the law never ran; its first valid sample starts it as if the
    timeout had not fired (the same commands: not slewed like a recovery)."""
    late = Supervisor(build_law(kind, 0.01, LIMIT), LIMIT, 0.01, SupervisorParams(startup_timeout_s=0.5))
    clean = Supervisor(build_law(kind, 0.01, LIMIT), LIMIT, 0.01, SupervisorParams(startup_timeout_s=100.0))
    for sup in (late, clean):
        sup.on_timer(0)
        assert sup.on_timer(60 * TS_NS) == (0.0 if sup is late else None)
        sup.set_reference(0.1)
    u = {id(sup): [] for sup in (late, clean)}
    for k in range(61, 161):
        t = k * TS_NS
        for sup in (late, clean):
            u[id(sup)].append(sup.on_imu(sample(t, pitch=0.001 * (k - 61)), t))
    assert late.state == RUNNING and late.counts["recoveries"] == 0
    np.testing.assert_array_equal(u[id(late)], u[id(clean)])
    assert any("start-up timeout had given" in text for _, text in late.take_events())


def test_safe_value_outside_the_fin_limit_is_refused():
    with pytest.raises(ParameterError, match="safe_command_rad"):
        Supervisor(build_law("dmpc", 0.01, LIMIT), LIMIT, 0.01, SupervisorParams(safe_command_rad=0.06))
    with pytest.raises(ParameterError, match="ref_min_rad"):
        SupervisorParams(ref_min_rad=0.2, ref_max_rad=0.1)


@pytest.mark.parametrize("kind", ["dmpc", "compensator"])
def test_dropout_failsafe_and_bumpless_recovery(kind):
    """0.5 s without telemetry at t = 5 s: safe value within N+1 periods, then a slewed return."""
    sc = scenario(kind)
    p = SupervisorParams(safe_command_rad=0.0, recovery_slew_rad_s=0.5)
    drop_from, drop_to = 5000 * MS, 5500 * MS
    sup = Logged(sc.law(), LIMIT, 0.01, p)
    res = supervised(sc, 40.0, sup, drop=lambda t: drop_from <= t < drop_to)
    clean = simulate(sc, 40.0)
    t = np.array([e[0] for e in sup.log])
    u = res.command_rad
    state = [e[1] for e in sup.log]
    first_safe = next(i for i, s in enumerate(state) if s == FAILSAFE)
    last_valid = drop_from - TS_NS
    assert 0 < t[first_safe] - last_valid <= (p.watchdog_periods + 1) * TS_NS
    back = int(np.searchsorted(t, drop_to))
    assert np.all(u[first_safe:back] == 0.0)
    assert state[back] == RECOVERING
    rec_end = next(i for i in range(back, len(state)) if state[i] == RUNNING)
    du = np.abs(np.diff(u[back - 1:rec_end + 1]))
    assert np.all(du <= p.recovery_slew_rad_s * 0.01 + 1e-12)     # "no jump" during the recovery
    assert np.all(np.abs(res.command_rad) <= LIMIT)
    # the loop recovers: it ends where the clean run ends
    assert abs(res.pitch_rad[-1] - clean.pitch_rad[-1]) < 0.1 * abs(0.1 - clean.pitch_rad[-1]) + 1e-4
    assert sup.counts["watchdog_trips"] == 1 and sup.counts["recoveries"] == 1


def test_recovery_reinitialises_the_dmpc_at_the_last_applied_command():
    law = build_law("dmpc", 0.01, LIMIT)
    p = SupervisorParams(safe_command_rad=0.02)
    sup = Supervisor(law, LIMIT, 0.01, p)
    sup.on_imu(sample(0), 0)
    sup.on_timer(20 * TS_NS)
    ref = build_law("dmpc", 0.01, LIMIT)
    ref.restart(0.02)
    expected_z = ref.state()
    u = sup.on_imu(sample(21 * TS_NS), 21 * TS_NS)
    u_ref = ref.step(0, 0.0, 0.0, 0.0)
    assert expected_z[-1] == 0.02
    assert abs(u - 0.02) <= 0.5 * 0.01 + 1e-15                 # slewed from the safe value
    # the model saw the applied (slewed) input: equal to a reset model stepped then corrected
    ref.applied(u)
    assert law.state() == pytest.approx(ref.state(), abs=1e-15)
    assert u_ref != u


def test_applied_input_correction_equals_the_linear_form():
    law = build_law("dmpc", 0.01, LIMIT)
    M, N = law.form.M, law.form.N
    rng = np.random.default_rng(1)
    for _ in range(50):
        z = np.array(law.state())
        law.step(0, rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), 0.0)
        u_applied = float(rng.uniform(-LIMIT, LIMIT))
        law.applied(u_applied)
        np.testing.assert_allclose(law.state(), M @ z + N * u_applied, rtol=1e-12, atol=1e-15)


def test_missed_samples_advance_the_law_with_the_held_command():
    law = build_law("dmpc", 0.01, LIMIT)
    sup = Supervisor(law, LIMIT, 0.01)
    sup.set_reference(0.1)
    twin = build_law("dmpc", 0.01, LIMIT)
    u0 = sup.on_imu(sample(0), 0)
    assert twin.step(0, 0.1, 0.0, 0.0) == u0
    u1 = sup.on_imu(sample(3 * TS_NS), 3 * TS_NS)                # samples 1 and 2 lost
    for _ in range(2):
        twin.step(0, 0.1, 0.0, 0.0)
        twin.applied(u0)
    assert twin.step(0, 0.1, 0.0, 0.0) == pytest.approx(u1, abs=1e-15)
    assert sup.counts["held_ticks"] == 2


class BadLaw:
    """A ControlLaw whose commands are given (and may be absurd or raise)."""

    Ts_s, limit_rad, u_rad = 0.01, LIMIT, 0.0

    def __init__(self, outputs):
        self.outputs = iter(outputs)

    def step(self, t_ns, ref, pitch, rate):
        v = next(self.outputs)
        if isinstance(v, Exception):
            raise v
        return v

    def applied(self, u_rad):
        pass

    def restart(self, u_rad=0.0, pitch_rad=0.0, rate_rad_s=0.0):
        pass

    def retune(self, params):
        pass

    def internals(self):
        return {}


def test_output_is_always_finite_and_limited_even_from_a_broken_law():
    outs = [math.nan, math.inf, -math.inf, 1e300, -7.0, ValueError("x"), ZeroDivisionError(), 0.01] * 5
    sup = Supervisor(BadLaw(outs), LIMIT, 0.01, SupervisorParams(safe_command_rad=-0.01))
    got = [sup.on_imu(sample(k * TS_NS), k * TS_NS) for k in range(len(outs))]
    assert all(math.isfinite(u) and abs(u) <= LIMIT for u in got)
    assert got[:3] == [-0.01] * 3 and sup.counts["law_faults"] == 25
    assert sup.health().level == WARN


def test_modes_are_seen_as_the_four_states():
    """The modes of the table (core.supervisor.Mode) as callers see them: held at the start
    and from a take-over position are waiting, too slow is failsafe; a law fault while
    running leaves the state and makes a restart pending, done at the next tick."""
    held = Supervisor(build_law("dmpc", 0.01, LIMIT), LIMIT, 0.01, SupervisorParams(startup_timeout_s=0.5))
    held.on_timer(0)
    assert held.mode is Mode.WAITING and held.on_timer(51 * TS_NS) == 0.0
    assert held.mode is Mode.HELD_AT_START and held.state == WAITING == held.values()["state"]
    taken = Supervisor(build_law("dmpc", 0.01, LIMIT), LIMIT, 0.01)
    taken.take_over(0.02)
    assert taken.mode is Mode.FROM_POSITION and taken.state == WAITING
    sup = Supervisor(BadLaw([0.01, math.nan, 0.01]), LIMIT, 0.01)
    sup.on_imu(sample(0), 0)
    assert sup.mode is Mode.RUNNING and not sup.restart_pending
    assert sup.on_imu(sample(TS_NS), TS_NS) == 0.0                 # the fault: the safe value
    assert sup.state == RUNNING and sup.restart_pending
    assert sup.on_imu(sample(2 * TS_NS), 2 * TS_NS) == pytest.approx(0.005)   # slewed
    assert sup.mode is Mode.RECOVERING and not sup.restart_pending and sup.counts["recoveries"] == 1
    slow = Supervisor(build_law("dmpc", 0.01, LIMIT), LIMIT, 0.01)  # 20 Hz < min_rate_hz 60
    for k in range(5):
        slow.on_imu(sample(k * 5 * TS_NS), k * 5 * TS_NS)
    assert slow.mode is Mode.TOO_SLOW and slow.state == FAILSAFE == slow.values()["state"]
    assert slow.health().message.startswith("telemetry too slow")


def test_saturation_time_and_warning():
    sup = Supervisor(BadLaw([1.0] * 700), LIMIT, 0.01, SupervisorParams(saturation_warn_s=5.0))
    for k in range(400):
        sup.on_imu(sample(k * TS_NS), k * TS_NS)
    h = sup.health()
    assert h.values["saturation_time_s"] == pytest.approx(4.0) and h.level == OK
    for k in range(400, 600):
        sup.on_imu(sample(k * TS_NS), k * TS_NS)
    assert sup.health().level == WARN and "fin limit" in sup.health().message


def test_health_levels_follow_the_window():
    sup = Supervisor(build_law("compensator", 0.01, LIMIT), LIMIT, 0.01)
    sup.on_imu(sample(0), 0)
    assert sup.health().level == OK
    sup.on_imu(ImuSample(TS_NS, wy_rad_s=math.inf), TS_NS)
    h = sup.health()
    assert h.level == WARN and "rejected +1" in h.message and h.values["rejected_nonfinite"] == 1
    sup.on_imu(sample(2 * TS_NS), 2 * TS_NS)
    assert sup.health().level == OK                            # counts are kept, the window moved on


def test_refused_first_sample_gives_the_safe_value_and_a_slewed_start():
    """Lockstep (sim time): every tick a command; before any valid sample, the safe value;
    then no jump from it. Real time: a refused sample gives none."""
    p = SupervisorParams(safe_command_rad=0.03, recovery_slew_rad_s=0.5)
    real = Supervisor(build_law("dmpc", 0.01, LIMIT), LIMIT, 0.01, p)
    assert real.on_imu(ImuSample(0, wy_rad_s=math.nan), 0) is None
    sup = Supervisor(build_law("dmpc", 0.01, LIMIT), LIMIT, 0.01, p, lockstep=True)
    sup.set_reference(-0.3)
    assert sup.on_imu(ImuSample(0, wy_rad_s=math.nan), 0) == 0.03 and sup.ticks_done == 1
    u = [sup.on_imu(sample(k * TS_NS), k * TS_NS) for k in range(1, 30)]
    assert abs(u[0] - 0.03) <= 0.005 + 1e-12
    assert np.all(np.abs(np.diff(u)) <= 0.005 + 1e-12) and sup.state == RUNNING


def test_take_over_from_the_fins_another_controller_left():
    sup = Supervisor(build_law("dmpc", 0.01, LIMIT), LIMIT, 0.01)
    sup.take_over(-0.03)
    sup.set_reference(0.2)
    u, states = [], []
    for k in range(20):
        u.append(sup.on_imu(sample(k * TS_NS), k * TS_NS))
        states.append(sup.state)
    n = states.index(RUNNING)                                    # the recovery ends there
    assert n > 3 and abs(u[0] + 0.03) <= 0.005 + 1e-12
    assert np.all(np.abs(np.diff(u[:n + 1])) <= 0.005 + 1e-12)
    sup.take_over(0.04)                                          # only before the first command
    assert sup.u_rad == u[-1]


def test_a_taken_over_position_is_reported_as_held_then_the_timeout_is_said():
    """Before the start-up timeout a taken-over fin position is held, not the safe value: the
    health says waiting, not "fins at the safe value"; when the timeout sends the fins to the
    safe value (slewed), that is one event naming the timeout, and the health then says so."""
    p = SupervisorParams(startup_timeout_s=0.5)
    sup = Supervisor(build_law("dmpc", 0.01, LIMIT), LIMIT, 0.01, p)
    sup.on_timer(0)
    sup.take_over(0.02)
    h = sup.health()
    assert h.level == WARN and "safe value" not in h.message and "waiting" in h.message
    assert sup.on_imu(ImuSample(5 * TS_NS, wy_rad_s=math.nan), 5 * TS_NS) is None   # refused
    h = sup.health()
    assert h.level == WARN and "safe value" not in h.message, h.message
    assert sup.take_events() == []
    assert sup.on_timer(51 * TS_NS) == pytest.approx(0.015)                 # the slew begins
    ev = sup.take_events()
    assert len(ev) == 1 and ev[0][0] == ERROR and "startup_timeout_s" in ev[0][1] \
        and "taken-over position 0.02 rad" in ev[0][1]
    assert sup.health().level == ERROR and "safe value" in sup.health().message
    sup.on_timer(52 * TS_NS)
    assert sup.take_events() == []                                          # said once
    quiet = Supervisor(build_law("dmpc", 0.01, LIMIT), LIMIT, 0.01, p)      # no sample at all: OK level
    quiet.on_timer(0)
    quiet.take_over(0.02)
    quiet.on_timer(51 * TS_NS)
    assert [lv for lv, _ in quiet.take_events()] == [OK]
    assert quiet.health().level == WARN and "safe value" in quiet.health().message


def test_takeover_wait():
    """Before the first command: samples are held until the fin position is heard, at most
    wait_s after the first sample, and only while a publisher is matched or the node is
    young (discovery); a lone controller starts at once."""
    ms = 1_000_000
    w = TakeOverWait(0.5, start_ns=0)                    # actuator matched, position comes late
    assert [w.hold(t * ms, 1) for t in (600, 700)] == [True, True]
    w.heard()
    assert not w.hold(710 * ms, 1) and w.outcome == "fin position heard" and w.held == 2
    w = TakeOverWait(0.5, start_ns=0)                    # matched, never publishes: bounded
    assert w.hold(1000 * ms, 1) and w.hold(1499 * ms, 1) and not w.hold(1500 * ms, 1)
    assert w.outcome == "timed out" and not w.hold(1600 * ms, 1)
    w = TakeOverWait(0.5, start_ns=0)                    # young node: the actuator may be undiscovered
    assert w.hold(100 * ms, 0) and w.hold(499 * ms, 0) and not w.hold(500 * ms, 0)
    assert w.outcome == "no fin position publisher" and w.held == 2
    w = TakeOverWait(0.5, start_ns=0)                    # old node, no publisher: at once
    assert not w.hold(2000 * ms, 0) and w.outcome == "no fin position publisher" and w.held == 0
    w = TakeOverWait(0.0, start_ns=0)                    # 0: no wait
    assert not w.hold(0, 1) and w.outcome == "no wait"


@pytest.mark.parametrize("kind", ["dmpc", "compensator"])
def test_offline_loss_and_delay(kind):
    """Offline reference for the live loss/delay test (docs/telemetry.md): DMPC (Tr = 1 s)
    barely moves with 20 ms more delay or 30 % of the samples lost; the compensator does."""
    from dmpc_pitch.analysis.metrics import step_metrics
    from dmpc_pitch.core.params import ActuatorParams, DMPCParams

    rows = {}
    for name, extra, drop in (("clean", 0.0, 0.0), ("delay 20 ms", 0.02, 0.0), ("drop 10 %", 0.0, 0.1),
                              ("drop 30 %", 0.0, 0.3)):
        sc = scenario(kind).with_(dmpc=DMPCParams(Tr_s=1.0), actuator=ActuatorParams(delay_s=0.015 + extra))
        lost = set(np.nonzero(np.random.default_rng(0).random(3001) < drop)[0])
        sup = Supervisor(sc.law(), LIMIT, 0.01)
        r = supervised(sc, 30.0, sup, drop=lambda t, lost=lost: t // TS_NS in lost)
        rows[name] = step_metrics(r.t_s, r.pitch_rad, 0.1)
        m = rows[name]
        print(f"{kind} {name}: rise {m['rise_time_s']:.2f} s, settling {m['settling_time_s']:.2f} s, "
              f"overshoot {m['overshoot_pct']:.2f} %")
    c = rows["clean"]
    if kind == "dmpc":
        for m in rows.values():
            assert m["settled"] and abs(m["settling_time_s"] - c["settling_time_s"]) < 0.3
            assert m["overshoot_pct"] < 1.0
    else:
        assert rows["delay 20 ms"]["overshoot_pct"] > 5.0 > c["overshoot_pct"]

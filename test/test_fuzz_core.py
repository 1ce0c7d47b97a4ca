"""Fuzzing telemetry + supervisor + both laws: >= 10 000 random and malformed samples, ROS-free.

Invariants: no exception; every command given out is finite and within the fin limit;
every sample is either accepted or refused with exactly one counted reason.
"""

import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dmpc_pitch.core.laws import build_law
from dmpc_pitch.core.supervisor import Supervisor, SupervisorParams
from dmpc_pitch.core.telemetry import ImuSample, TelemetryParams, quaternion_from_theta

LIMIT = 0.05
MS = 1_000_000

weird = st.floats(allow_nan=True, allow_infinity=True)
special = st.sampled_from([0.0, -0.0, -1.0, 1.0, 1e308, -1e308, 5e-324, math.nan, math.inf, -math.inf])
number = st.one_of(st.floats(-0.5, 0.5), st.floats(-20.0, 20.0), weird, special)
unit_quat = st.floats(-1.6, 1.6).map(quaternion_from_theta)
any_quat = st.one_of(unit_quat, unit_quat, st.tuples(number, number, number, number))
cov0 = st.one_of(st.just(0.0), st.just(-1.0), number)
frame = st.sampled_from(["imu_link", "imu_link", "base_link", "", "\x00", "imu_link " * 20])
stamp_mode = st.sampled_from(["ok"] * 6 + ["jitter", "back", "dup", "wild", "zero", "negative"])


@st.composite
def event(draw):
    kind = draw(st.sampled_from(["imu"] * 8 + ["ref", "timer", "pitch", "health"]))
    advance_ns = draw(st.sampled_from([10 * MS] * 8 + [0, 1, 3 * MS, 25 * MS, 300 * MS]))
    if kind == "imu":
        q = draw(any_quat)
        fields = dict(frame_id=draw(frame), qx=q[0], qy=q[1], qz=q[2], qw=q[3],
                      orientation_cov0=draw(cov0), wx_rad_s=draw(number), wy_rad_s=draw(number),
                      wz_rad_s=draw(number), rate_cov0=draw(cov0))
        return kind, advance_ns, (draw(stamp_mode), draw(st.integers(-2 ** 63, 2 ** 63))), fields
    return kind, advance_ns, None, draw(number)


def stamp_for(mode, wild, now_ns, last_ns):
    return {"ok": now_ns, "jitter": now_ns + wild % (3 * MS), "back": last_ns - abs(wild) % (50 * MS),
            "dup": last_ns, "wild": wild, "zero": 0, "negative": -abs(wild)}[mode]


configs = st.fixed_dictionaries(dict(
    kind=st.sampled_from(["dmpc", "compensator"]),
    source=st.sampled_from(["imu", "integrate", "topic"]),
    frame=st.sampled_from(["", "imu_link"]),
    safe=st.floats(-LIMIT, LIMIT),
    periods=st.integers(1, 20),
))

TOTAL = {"imu": 0, "events": 0}


def run_events(cfg, events):
    tel = TelemetryParams(pitch_source=cfg["source"], expected_frame_id=cfg["frame"])
    sup = Supervisor(build_law(cfg["kind"], 0.01, LIMIT), LIMIT, 0.01,
                     SupervisorParams(safe_command_rad=cfg["safe"], watchdog_periods=cfg["periods"]),
                     tel)
    now, last, n_imu, n_pitch_refused = 0, 0, 0, 0
    for kind, advance, stamp, payload in events:
        now += advance
        out = None
        if kind == "imu":
            mode, wild = stamp
            s = ImuSample(stamp_for(mode, wild, now, last), **payload)
            last = s.stamp_ns
            out = sup.on_imu(s, now)
            n_imu += 1
        elif kind == "ref":
            sup.set_reference(payload)
        elif kind == "pitch":
            n_pitch_refused += sup.on_pitch(payload, now).reason is not None
        elif kind == "timer":
            out = sup.on_timer(now)
        else:
            h = sup.health()
            assert h.level in (0, 1, 2) and isinstance(h.message, str)
        if out is not None:
            assert isinstance(out, float) and math.isfinite(out) and abs(out) <= LIMIT
    f = sup.filter
    assert f.accepted + f.rejected == n_imu + n_pitch_refused
    TOTAL["imu"] += n_imu
    TOTAL["events"] += len(events)


def test_fuzz_ten_thousand_samples():
    @settings(max_examples=400, deadline=None, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                     HealthCheck.large_base_example])
    @given(configs, st.lists(event(), min_size=30, max_size=60))
    def fuzz(cfg, events):
        run_events(cfg, events)

    TOTAL.update(imu=0, events=0)
    fuzz()
    print(f"fuzzed {TOTAL['events']} events, {TOTAL['imu']} Imu samples")
    assert TOTAL["imu"] >= 10_000

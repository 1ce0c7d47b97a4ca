"""Telemetry: one Imu sample (as plain numbers) -> validated (stamp, Theta, Q), or a reason.

Conventions (docs/telemetry.md). The paper's Theta and Q are positive nose-up. ROS
messages use REP-103 (body FLU), where a positive rotation about +y is nose-down, so by
default ``Theta = -pitch_y`` and ``Q = -angular_velocity.y`` (``pitch_axis = '-y'``:
axis y, sign -1). ``pitch_y`` is the middle angle of the ZYX (yaw, pitch, roll)
decomposition of the orientation quaternion; for an axis x or z the roll or yaw angle of
that decomposition is used instead (a sensor mounted turned).

Where the orientation is absent (``orientation_covariance[0] == -1``, Imu.msg) or the
pitch source is ``integrate``, Theta is the rate integrated over the message stamps
(trapezoid, from ``initial_pitch_rad``). With pitch source ``topic`` Theta is the latest
value of a separate Float64 pitch topic (paper signs), which must be fresher than
``pitch_topic_timeout_s``.

A sample that fails a rule is rejected with a reason code (``REASONS``), counted, and
the previous valid state is kept. Everything here is plain numbers: the node converts
the message, so the rules are fuzzable without ROS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from .params import Params, spec

#: rejection reason codes, in the order the rules are checked
REASONS = (
    "nonfinite",        # a NaN or Inf in a field that is read
    "frame_id",         # header.frame_id is not the expected one
    "rate_absent",      # angular_velocity_covariance[0] == -1: no rate in the message
    "rate_range",       # |angular velocity| on some axis above max_rate_rad_s
    "quaternion_norm",  # orientation present but | |q| - 1 | above quaternion_norm_tol
    "pitch_range",      # |Theta| above max_pitch_rad
    "pitch_stale",      # pitch source 'topic' and no fresh pitch value
    "stamp_backwards",  # stamp not later than the last accepted one
    "stamp_jump",       # stamp ahead of the arrival clock (latency and step, see _stamp_reason)
    "stamp_age",        # |arrival - stamp| above max_stamp_age_s (when that rule is on)
    "undecodable",      # the message's bytes are not an Imu (counted by the node that reads them)
)

AXES = ("x", "y", "z")
#: samples after a (re)start during which the stamp-jump rule only refuses a stamp ahead
#: of the arrival clock (a reader queue of up to 10 samples drained at start-up)
STARTUP_SAMPLES = 10
#: signed axes: the sign is part of the name (a bare y would be a boolean in YAML 1.1)
MAPPINGS = ("-y", "+y", "-x", "+x", "-z", "+z")


@dataclass(frozen=True)
class TelemetryParams(Params):
    """How Theta and Q are read from an Imu, and which samples are refused."""

    pitch_axis: str = spec("-y", "", "REP-103", "signed body axis (FLU) that is the paper's Theta: "
                           "Theta = sign * angle about the axis, Q = sign * angular_velocity.<axis> "
                           "('-y': REP-103 +y is nose-down, the paper's Theta nose-up; '+y' for FRD)",
                           choices=MAPPINGS)
    pitch_source: str = spec("imu", "", "docs/telemetry.md",
                             "'imu': orientation, or the integrated rate where "
                             "it is absent; 'integrate': always the integrated rate; 'topic': a "
                             "separate Float64 pitch topic", choices=("imu", "integrate", "topic"))
    initial_pitch_rad: float = spec(0.0, "rad", "docs/telemetry.md", "start value of the integrated pitch",
                                    lo=-1.5, hi=1.5)
    expected_frame_id: str = spec("", "", "Imu.msg header", "required header.frame_id ('' accepts any)")
    max_rate_rad_s: float = spec(10.0, "rad/s", "docs/telemetry.md", "absurd angular rate on any axis",
                                 lo=0.0, lo_open=True)
    max_pitch_rad: float = spec(1.5, "rad", "docs/telemetry.md", "absurd pitch magnitude", lo=0.0,
                                lo_open=True,
                                hi=math.pi)
    quaternion_norm_tol: float = spec(0.01, "1", "Imu.msg", "allowed | |q| - 1 | (q is normalized)",
                                      lo=0.0, lo_open=True, hi=0.5)
    max_stamp_jump_s: float = spec(0.1, "s", "docs/telemetry.md", "how far a stamp may run ahead of the "
                                   "arrival clock: its latency (arrival - stamp) may be this much "
                                   "below the smallest latency of the accepted samples",
                                   lo=0.0, lo_open=True)
    max_stamp_age_s: float = spec(0.0, "s", "docs/telemetry.md",
                                  "allowed |arrival - stamp| (0: rule off, for "
                                  "sources whose clock differs from the node's)", lo=0.0)
    stamp_resync_count: int = spec(5, "samples", "docs/telemetry.md", "consecutive self-consistent samples "
                                   "refused only for their stamps after which their time base is "
                                   "accepted (a restarted source)", lo=1, hi=100000)
    min_rate_hz: float = spec(60.0, "Hz", "docs/telemetry.md", "lowest rate of the telemetry source "
                              "(lower quartile of the last 16 stamp intervals: lost samples do not "
                              "lower it) the law runs on: below it "
                              "the fins go to the safe value; between it and the law rate commands "
                              "are held between samples (WARN)", lo=0.0, hi=10000.0)
    max_clock_offset_s: float = spec(1.0, "s", "docs/telemetry.md", "a lasting offset between the "
                                     "telemetry stamps and the node's clock above this is a WARN "
                                     "(samples are not refused for it unless max_stamp_age_s is set)",
                                     lo=0.0, lo_open=True)
    pitch_topic_timeout_s: float = spec(0.1, "s", "docs/telemetry.md", "maximum age of the Float64 pitch "
                                        "(pitch_source 'topic')", lo=0.0, lo_open=True)

    @property
    def axis(self) -> str:
        return self.pitch_axis[1]

    @property
    def sign(self) -> int:
        return -1 if self.pitch_axis[0] == "-" else 1


@dataclass(frozen=True)
class ImuSample:
    """The fields of one sensor_msgs/Imu that are read, as plain numbers."""

    stamp_ns: int
    frame_id: str = ""
    qx: float = 0.0
    qy: float = 0.0
    qz: float = 0.0
    qw: float = 1.0
    orientation_cov0: float = 0.0
    wx_rad_s: float = 0.0
    wy_rad_s: float = 0.0
    wz_rad_s: float = 0.0
    rate_cov0: float = 0.0


@dataclass(frozen=True)
class TelemetrySample:
    """A valid sample in the paper's signs: stamp, Theta, Q, and the stamp step."""

    t_ns: int
    pitch_rad: float
    rate_rad_s: float
    dt_ns: int | None      # since the previous accepted sample; None after a (re)start


class Verdict(NamedTuple):
    sample: TelemetrySample | None
    reason: str | None     # None when accepted


#: the telemetry rate is measured over the last RATE_WINDOW stamp intervals
RATE_WINDOW = 16


class RateMeter:
    """The rate of a sample stream from its stamps, over the last ``window`` intervals.

    ``rate_hz``: the delivered rate, intervals / time span (lost samples lower it in
    proportion). ``source_rate_hz``: the rate the source sends at, from the lower quartile
    of the intervals (lost samples only lengthen some intervals, so it stays the source's:
    a 100 Hz IMU that loses 30 % is still a 100 Hz IMU; a 20 Hz one is 20 Hz). Both None
    until three intervals are known. ``reset()`` after a time-base change or a failsafe.
    """

    def __init__(self, window: int = RATE_WINDOW):
        from collections import deque

        self._stamps = deque(maxlen=window + 1)
        self._source = False           # source_rate_hz of these stamps once asked (False: not yet)

    def reset(self) -> None:
        self._stamps.clear()
        self._source = False

    def add(self, stamp_ns: int) -> None:
        self._stamps.append(int(stamp_ns))
        self._source = False

    def rate_hz(self) -> float | None:
        st = self._stamps
        if len(st) < 4:
            return None
        span = st[-1] - st[0]
        return (len(st) - 1) * 1e9 / span if span > 0 else None

    def source_rate_hz(self) -> float | None:
        if self._source is False:       # the supervisor asks several times per sample
            self._source = self._source_rate_hz()
        return self._source

    def _source_rate_hz(self) -> float | None:
        st = list(self._stamps)
        if len(st) < 4:
            return None
        d = sorted(b - a for a, b in zip(st, st[1:], strict=False))
        q = d[(len(d) - 1) // 4]
        return 1e9 / q if q > 0 else None


def euler_zyx_rad(qx: float, qy: float, qz: float, qw: float) -> tuple[float, float, float]:
    """(roll about x, pitch about y, yaw about z) of a unit quaternion, ZYX order."""
    roll = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    s = 2.0 * (qw * qy - qz * qx)
    pitch = math.asin(-1.0 if s < -1.0 else (1.0 if s > 1.0 else s))
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return roll, pitch, yaw


def theta_from_quaternion(qx: float, qy: float, qz: float, qw: float,
                          axis: str = "y", sign: int = -1) -> float:
    """The paper's Theta from an orientation quaternion (normalized here)."""
    n = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    angle = euler_zyx_rad(qx / n, qy / n, qz / n, qw / n)[AXES.index(axis)]
    return sign * angle


def theta_from_quaternions(qx, qy, qz, qw, axis: str = "y", sign: int = -1):
    """``theta_from_quaternion`` over arrays (numpy): the same definition, the angle of
    ``euler_zyx_rad`` about ``axis`` of the normalized quaternion, times ``sign``. The log
    analysis reads Theta with it, so it reports the Theta the controller saw."""
    import numpy as np

    qx, qy, qz, qw = (np.asarray(v, dtype=float) for v in (qx, qy, qz, qw))
    n = np.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    n = np.where(n > 0, n, 1.0)
    qx, qy, qz, qw = qx / n, qy / n, qz / n, qw / n
    if axis == "x":
        angle = np.arctan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    elif axis == "y":
        angle = np.arcsin(np.clip(2.0 * (qw * qy - qz * qx), -1.0, 1.0))
    elif axis == "z":
        angle = np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    else:
        raise ValueError(f"axis = {axis!r}: expected one of {', '.join(AXES)}")
    return sign * angle


def quaternion_from_theta(theta_rad: float, axis: str = "y", sign: int = -1):
    """(x, y, z, w) of a rotation by ``sign * theta`` about the body axis (inverse mapping)."""
    half = 0.5 * sign * theta_rad
    v = [0.0, 0.0, 0.0]
    v[AXES.index(axis)] = math.sin(half)
    return v[0], v[1], v[2], math.cos(half)


def rep103_imu(pitch_rad: float, rate_rad_s: float) -> tuple[float, float, float, float, float]:
    """(qx, qy, qz, qw, angular_velocity.y) of a REP-103 Imu for the paper's Theta and Q
    (nose-up positive): the orientation a rotation of -Theta about +y, angular_velocity.y = -Q.
    The one owner of the writers' signs (the sensor node, synthesized recordings, imu_sample)."""
    half = -0.5 * pitch_rad
    return 0.0, math.sin(half), 0.0, math.cos(half), -rate_rad_s


def imu_sample(t_ns: int, pitch_rad: float, rate_rad_s: float, frame_id: str = "imu_link",
               variance: float = 1e-6) -> ImuSample:
    """The ImuSample a REP-103 IMU gives for the paper's Theta and Q (``rep103_imu``)."""
    qx, qy, qz, qw, wy = rep103_imu(pitch_rad, rate_rad_s)
    return ImuSample(int(t_ns), frame_id=frame_id, qx=qx, qy=qy, qz=qz, qw=qw, orientation_cov0=variance,
                     wy_rad_s=wy, rate_cov0=variance)


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def _is_time(value) -> bool:
    """An integer time [ns] (a float only when finite and whole)."""
    if isinstance(value, bool):
        return False
    if isinstance(value, int):
        return True
    return isinstance(value, float) and math.isfinite(value) and value.is_integer()


class TelemetryFilter:
    """Validates samples and keeps the last valid state; counts refusals by reason.

    ``imu(sample, arrival_ns)`` and ``pitch_topic(value_rad, arrival_ns)`` return a
    Verdict; ``arrival_ns`` is the node's clock when the message arrived (used only for
    the stamp-jump, stamp-age and staleness rules; time steps come from the stamps).
    """

    def __init__(self, p: TelemetryParams | None = None):
        self.p = p or TelemetryParams()
        self._axis = AXES.index(self.p.axis)
        self._sign = self.p.sign
        self.counts = dict.fromkeys(REASONS, 0)
        self.accepted = 0
        self.resyncs = 0
        self.last: TelemetrySample | None = None
        self._min_latency_ns = 0                              # min (arrival - stamp) accepted
        self._since_restart = 0                               # samples accepted since a (re)start
        self._last_arrival_ns = 0
        self._pitch_rad = self.p.initial_pitch_rad
        self._topic_pitch: tuple[float, int] | None = None   # (value, arrival)
        self._chain: tuple[int, int, int] | None = None      # stamp-refused chain (stamp, arrival, n)
        self.last_detail = ""                                 # what the last refusal saw

    @property
    def rejected(self) -> int:
        return sum(self.counts.values())

    @property
    def clock_offset_ns(self) -> int | None:
        """The smallest arrival - stamp of the samples since the last (re)start: the offset
        of the telemetry's clock from the node's (plus the transport latency); None before."""
        return self._min_latency_ns if self.last is not None else None

    def undecodable(self, detail: str) -> Verdict:
        """A message that could not be read at all: refused and counted like the others."""
        return self._refuse("undecodable", detail)

    def _refuse(self, reason: str, detail: str = "") -> Verdict:
        self.counts[reason] += 1
        self.last_detail = detail
        return Verdict(None, reason)

    # -- the separate Float64 pitch ------------------------------------------------------
    def pitch_topic(self, value_rad: float, arrival_ns: int) -> Verdict:
        """A value of the Float64 pitch topic (paper signs, nose-up positive)."""
        if not _finite(value_rad):
            return self._refuse("nonfinite", f"pitch topic value {value_rad!r}")
        if abs(value_rad) > self.p.max_pitch_rad:
            return self._refuse("pitch_range", f"pitch topic value {value_rad:.4g} rad, "
                                f"|limit| {self.p.max_pitch_rad:g} rad")
        self._topic_pitch = (float(value_rad), int(arrival_ns))
        return Verdict(None, None)

    # -- one Imu -------------------------------------------------------------------------
    def _content(self, s: ImuSample, arrival_ns: int) -> tuple[str | None, str, float, float | None]:
        """(reason, detail, Q, Theta or None when it must be integrated) from the fields."""
        p = self.p
        rates = (s.wx_rad_s, s.wy_rad_s, s.wz_rad_s)
        if not _finite(*rates, s.rate_cov0, s.orientation_cov0):
            return "nonfinite", f"angular_velocity {rates}, covariances {s.rate_cov0}, " \
                f"{s.orientation_cov0}", 0.0, None
        use_q = p.pitch_source == "imu" and s.orientation_cov0 != -1.0
        if use_q and not _finite(s.qx, s.qy, s.qz, s.qw):
            return "nonfinite", f"orientation {(s.qx, s.qy, s.qz, s.qw)}", 0.0, None
        if p.expected_frame_id and s.frame_id != p.expected_frame_id:
            return "frame_id", f"frame_id {s.frame_id!r}, expected {p.expected_frame_id!r} " \
                "(telemetry.expected_frame_id)", 0.0, None
        if s.rate_cov0 == -1.0:
            return "rate_absent", "angular_velocity_covariance[0] = -1 (no rate in the message)", 0.0, None
        big = max(abs(r) for r in rates)
        if big > p.max_rate_rad_s:
            return "rate_range", f"|angular velocity| {big:.4g} rad/s above telemetry.max_rate_rad_s " \
                f"= {p.max_rate_rad_s:g}", 0.0, None
        rate = self._sign * rates[self._axis]
        theta = None
        if use_q:
            norm = math.sqrt(s.qx * s.qx + s.qy * s.qy + s.qz * s.qz + s.qw * s.qw)
            if abs(norm - 1.0) > p.quaternion_norm_tol:
                return "quaternion_norm", f"|q| = {norm:.6g}, tolerance {p.quaternion_norm_tol:g}", rate, None
            theta = theta_from_quaternion(s.qx, s.qy, s.qz, s.qw, p.axis, p.sign)
        elif p.pitch_source == "topic":
            tp = self._topic_pitch
            if tp is None or arrival_ns - tp[1] > p.pitch_topic_timeout_s * 1e9:
                age = "none received" if tp is None else f"last {(arrival_ns - tp[1]) * 1e-9:.3g} s ago"
                return "pitch_stale", f"pitch topic {age}, timeout {p.pitch_topic_timeout_s:g} s", rate, None
            theta = tp[0]
        if theta is not None and abs(theta) > p.max_pitch_rad:
            return "pitch_range", f"|pitch| {abs(theta):.4g} rad above telemetry.max_pitch_rad " \
                f"= {p.max_pitch_rad:g}", rate, None
        return None, "", rate, theta

    def _stamp_reason(self, stamp_ns: int, arrival_ns: int) -> str | None:
        p = self.p
        if p.max_stamp_age_s > 0.0 and abs(arrival_ns - stamp_ns) > p.max_stamp_age_s * 1e9:
            return "stamp_age"
        last = self.last
        if last is None:
            return None
        if stamp_ns <= last.t_ns:
            return "stamp_backwards"
        # a stamp ahead of the arrival clock: its latency (arrival - stamp) below the
        # smallest latency of the accepted samples (our own stalls only raise latencies)
        # AND a stamp step beyond the arrival step (a source catching up after a slow
        # start lowers the latency by at most one sample step at a time)
        tol_ns = p.max_stamp_jump_s * 1e9
        if self._since_restart < STARTUP_SAMPLES and arrival_ns - stamp_ns >= -tol_ns:
            # start-up: the first samples may have waited in the reader's queue before the
            # node spun (their latency too high a baseline), and the queue drops the oldest
            # while it drains: a stamp not ahead of the arrival clock is no jump yet
            return None
        if (arrival_ns - stamp_ns) < self._min_latency_ns - tol_ns and \
                (stamp_ns - last.t_ns) - (arrival_ns - self._last_arrival_ns) > tol_ns:
            return "stamp_jump"
        return None

    def _stamp_detail(self, reason: str, stamp_ns: int, arrival_ns: int) -> str:
        last = self.last
        if reason == "stamp_age":
            return (f"stamp {(arrival_ns - stamp_ns) * 1e-9:+.6g} s from the node's clock, "
                    f"allowed {self.p.max_stamp_age_s:g} s (telemetry.max_stamp_age_s)")
        if reason == "stamp_backwards" and last is not None:
            return f"stamp {stamp_ns} ns not after the last accepted {last.t_ns} ns"
        if last is not None:
            return (f"stamp {stamp_ns} ns is {(stamp_ns - last.t_ns) * 1e-9:.6g} s after the last, "
                    f"the arrival {(arrival_ns - self._last_arrival_ns) * 1e-9:.6g} s after")
        return ""

    def _resync(self, stamp_ns: int, arrival_ns: int) -> bool:
        """Track consecutive stamp-refused samples that agree among themselves."""
        c = self._chain
        if c is not None and stamp_ns > c[0] and \
                abs((arrival_ns - stamp_ns) - (c[1] - c[0])) <= self.p.max_stamp_jump_s * 1e9:
            n = c[2] + 1
        else:
            n = 1
        self._chain = (stamp_ns, arrival_ns, n)
        return n >= self.p.stamp_resync_count

    def imu(self, s: ImuSample, arrival_ns: int) -> Verdict:
        """Validate one Imu sample; on success update and return the state."""
        if not (_is_time(s.stamp_ns) and _is_time(arrival_ns)):
            return self._refuse("nonfinite", f"stamp {s.stamp_ns!r}")
        stamp_ns, arrival_ns = int(s.stamp_ns), int(arrival_ns)
        reason, detail, rate, theta = self._content(s, arrival_ns)
        if reason is not None:
            return self._refuse(reason, detail)
        reason = self._stamp_reason(stamp_ns, arrival_ns)
        restart = self.last is None
        if reason is not None:
            if reason == "stamp_age" or not self._resync(stamp_ns, arrival_ns):
                return self._refuse(reason, self._stamp_detail(reason, stamp_ns, arrival_ns))
            self.resyncs += 1
            restart = True
        self._chain = None
        last = self.last
        dt_ns = None if restart else stamp_ns - last.t_ns
        if theta is None:                                   # integrate the rate over the stamps
            theta = self._pitch_rad if dt_ns is None else \
                self._pitch_rad + 0.5 * (last.rate_rad_s + rate) * dt_ns * 1e-9
            if abs(theta) > self.p.max_pitch_rad:
                return self._refuse("pitch_range", f"integrated |pitch| {abs(theta):.4g} rad above "
                                    f"telemetry.max_pitch_rad = {self.p.max_pitch_rad:g}")
        self._pitch_rad = theta
        self.last = TelemetrySample(stamp_ns, theta, rate, dt_ns)
        latency = arrival_ns - stamp_ns
        self._min_latency_ns = latency if restart else min(self._min_latency_ns, latency)
        self._since_restart = 1 if restart else self._since_restart + 1
        self._last_arrival_ns = arrival_ns
        self.accepted += 1
        return Verdict(self.last, None)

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


def quaternion_from_theta(theta_rad: float, axis: str = "y", sign: int = -1):
    """(x, y, z, w) of a rotation by ``sign * theta`` about the body axis (inverse mapping)."""
    half = 0.5 * sign * theta_rad
    v = [0.0, 0.0, 0.0]
    v[AXES.index(axis)] = math.sin(half)
    return v[0], v[1], v[2], math.cos(half)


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

    @property
    def rejected(self) -> int:
        return sum(self.counts.values())

    def _refuse(self, reason: str) -> Verdict:
        self.counts[reason] += 1
        return Verdict(None, reason)

    # -- the separate Float64 pitch ------------------------------------------------------
    def pitch_topic(self, value_rad: float, arrival_ns: int) -> Verdict:
        """A value of the Float64 pitch topic (paper signs, nose-up positive)."""
        if not _finite(value_rad):
            return self._refuse("nonfinite")
        if abs(value_rad) > self.p.max_pitch_rad:
            return self._refuse("pitch_range")
        self._topic_pitch = (float(value_rad), int(arrival_ns))
        return Verdict(None, None)

    # -- one Imu -------------------------------------------------------------------------
    def _content(self, s: ImuSample, arrival_ns: int) -> tuple[str | None, float, float | None]:
        """(reason, Q, Theta or None when it must be integrated) from the message fields."""
        p = self.p
        rates = (s.wx_rad_s, s.wy_rad_s, s.wz_rad_s)
        if not _finite(*rates, s.rate_cov0, s.orientation_cov0):
            return "nonfinite", 0.0, None
        use_q = p.pitch_source == "imu" and s.orientation_cov0 != -1.0
        if use_q and not _finite(s.qx, s.qy, s.qz, s.qw):
            return "nonfinite", 0.0, None
        if p.expected_frame_id and s.frame_id != p.expected_frame_id:
            return "frame_id", 0.0, None
        if s.rate_cov0 == -1.0:
            return "rate_absent", 0.0, None
        if max(abs(r) for r in rates) > p.max_rate_rad_s:
            return "rate_range", 0.0, None
        rate = self._sign * rates[self._axis]
        theta = None
        if use_q:
            norm = math.sqrt(s.qx * s.qx + s.qy * s.qy + s.qz * s.qz + s.qw * s.qw)
            if abs(norm - 1.0) > p.quaternion_norm_tol:
                return "quaternion_norm", rate, None
            theta = theta_from_quaternion(s.qx, s.qy, s.qz, s.qw, p.axis, p.sign)
        elif p.pitch_source == "topic":
            tp = self._topic_pitch
            if tp is None or arrival_ns - tp[1] > p.pitch_topic_timeout_s * 1e9:
                return "pitch_stale", rate, None
            theta = tp[0]
        if theta is not None and abs(theta) > p.max_pitch_rad:
            return "pitch_range", rate, None
        return None, rate, theta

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
            return self._refuse("nonfinite")
        stamp_ns, arrival_ns = int(s.stamp_ns), int(arrival_ns)
        reason, rate, theta = self._content(s, arrival_ns)
        if reason is not None:
            return self._refuse(reason)
        reason = self._stamp_reason(stamp_ns, arrival_ns)
        restart = self.last is None
        if reason is not None:
            if reason == "stamp_age" or not self._resync(stamp_ns, arrival_ns):
                return self._refuse(reason)
            self.resyncs += 1
            restart = True
        self._chain = None
        last = self.last
        dt_ns = None if restart else stamp_ns - last.t_ns
        if theta is None:                                   # integrate the rate over the stamps
            theta = self._pitch_rad if dt_ns is None else \
                self._pitch_rad + 0.5 * (last.rate_rad_s + rate) * dt_ns * 1e-9
            if abs(theta) > self.p.max_pitch_rad:
                return self._refuse("pitch_range")
        self._pitch_rad = theta
        self.last = TelemetrySample(stamp_ns, theta, rate, dt_ns)
        latency = arrival_ns - stamp_ns
        self._min_latency_ns = latency if restart else min(self._min_latency_ns, latency)
        self._since_restart = 1 if restart else self._since_restart + 1
        self._last_arrival_ns = arrival_ns
        self.accepted += 1
        return Verdict(self.last, None)

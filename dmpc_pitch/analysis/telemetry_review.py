"""What the controller's telemetry rules do to a recorded Imu stream (no ROS).

    review(imu_series, law, limit_rad, Ts_s, supervisor, telemetry, reference)

Each recorded sample goes to the controller node's own ``core.supervisor.Supervisor``
(telemetry validation, law ticks on the stamp grid, held ticks, reference limits,
watchdog) in the order it arrived, with its arrival time (the log time: when the
recorder received it; for a PX4 ULog the estimate's own time). The watchdog runs as the
node's timer does, every Ts on the arrival clock, from the first sample to the last
(a log ends when its recording ends: no trip is counted after the last sample). The
result: per-sample verdicts (accepted, or the reason), the commands the law would have
given and when, the supervisor's counters and its events.

The interval statistics of the stream itself (rate, p1 / p50 / p99, gaps, the clock
offset against the log time) are ``stream_facts``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..core.supervisor import Supervisor, SupervisorParams
from ..core.telemetry import REASONS, ImuSample, TelemetryParams

#: an interval longer than GAP_FACTOR times the median interval is a gap
GAP_FACTOR = 2.0


@dataclass
class Review:
    """The supervisor over a recorded stream."""

    held_reference_rad: float | None      # the constant reference flown (given, or the first pitch)
    counts: dict                          # Supervisor.values() at the end
    reasons: np.ndarray                   # per sample (arrival order): '' accepted, else the reason
    stamp_ns: np.ndarray                  # per sample, arrival order
    arrival_ns: np.ndarray
    t_cmd_ns: np.ndarray                  # when each command was given (arrival clock)
    tick_ns: np.ndarray                   # the stamp time of the tick it stands for (NaN: watchdog)
    u_rad: np.ndarray                     # the commands
    pitch_rad: np.ndarray                 # the law's Theta and Q per command (NaN: watchdog)
    rate_rad_s: np.ndarray
    reference_rad: np.ndarray             # the reference in force per command
    events: list = field(default_factory=list)     # (arrival_ns, level, text)

    @property
    def refused(self) -> dict:
        """reason -> count, for the reasons that occurred."""
        return {r: int(self.counts.get(f"rejected_{r}", 0)) for r in REASONS
                if self.counts.get(f"rejected_{r}", 0)}


def imu_samples(fields: dict) -> list[ImuSample]:
    """ImuSamples from a Series' decoded fields (``analysis.log.IMU_FIELDS`` names)."""
    n = fields["stamp_ns"].size
    zero = np.zeros(n)
    col = {k: np.asarray(fields.get(k, zero), dtype=float).tolist() for k in (
        "orientation.x", "orientation.y", "orientation.z", "orientation.w", "orientation_covariance.0",
        "angular_velocity.x", "angular_velocity.y", "angular_velocity.z", "angular_velocity_covariance.0")}
    st = np.asarray(fields["stamp_ns"], dtype=np.int64).tolist()
    return [ImuSample(st[i], "", col["orientation.x"][i], col["orientation.y"][i], col["orientation.z"][i],
                      col["orientation.w"][i], col["orientation_covariance.0"][i],
                      col["angular_velocity.x"][i], col["angular_velocity.y"][i],
                      col["angular_velocity.z"][i], col["angular_velocity_covariance.0"][i])
            for i in range(n)]


def first_valid_pitch(samples: list, arrival: np.ndarray, order: np.ndarray,
                      telemetry: TelemetryParams | None = None) -> float | None:
    """Theta of the first sample (arrival order) the telemetry rules accept, or None."""
    from ..core.telemetry import TelemetryFilter

    f = TelemetryFilter(telemetry)
    for i in order.tolist():
        v = f.imu(samples[i], int(arrival[i]))
        if v.sample is not None:
            return float(v.sample.pitch_rad)
    return None


def review(imu, law, limit_rad: float, Ts_s: float, supervisor: SupervisorParams | None = None,
           telemetry: TelemetryParams | None = None, reference=None, reference_rad: float | None = None,
           hold_first_pitch: bool = False) -> Review:
    """Run the recorded Imu ``Series`` through a Supervisor around ``law`` (module doc).

    ``reference``: ``(t_ns, values)`` on the stamp clock, held; else ``reference_rad``
    (a constant); else, with ``hold_first_pitch``, the first accepted pitch; else 0."""
    sup = Supervisor(law, limit_rad, Ts_s, supervisor, telemetry)
    samples = imu_samples(imu.fields)
    arrival = np.asarray(imu.log_time_ns, dtype=np.int64)
    order = np.argsort(arrival, kind="stable")
    Ts_ns = sup.Ts_ns
    n = len(samples)
    reasons = np.full(n, "", dtype=object)
    out_t, out_tick, out_u, out_p, out_q, out_w = [], [], [], [], [], []
    events = []
    t_ref, w_ref = (np.asarray(reference[0], dtype=np.int64), np.asarray(reference[1], dtype=float)) \
        if reference is not None else (None, None)
    w_const = reference_rad
    if t_ref is None and w_const is None and hold_first_pitch:
        w_const = first_valid_pitch(samples, arrival, order, telemetry)
    next_timer = int(arrival[order[0]]) + Ts_ns if n else 0

    def take(now):
        events.extend((now, lvl, txt) for lvl, txt in sup.take_events())

    for i in order.tolist():
        now = int(arrival[i])
        while next_timer <= now:                 # the node's watchdog timer, every Ts
            safe = sup.on_timer(next_timer)
            if safe is not None:
                out_t.append(next_timer)
                out_tick.append(np.nan)
                out_u.append(safe)
                out_p.append(np.nan)
                out_q.append(np.nan)
                out_w.append(np.nan)
            take(next_timer)
            next_timer += Ts_ns
        s = samples[i]
        tick = sup.tick_due(s.stamp_ns) if isinstance(s.stamp_ns, int) else None
        if t_ref is not None:
            at = tick if tick is not None else s.stamp_ns
            j = int(np.searchsorted(t_ref, at, side="right")) - 1
            w = float(w_ref[j]) if j >= 0 else (float(w_ref[0]) if w_ref.size else 0.0)
        elif w_const is not None:
            w = float(w_const)
        else:
            w = None
        if w is not None:
            sup.set_reference(w)
        u = sup.on_imu(s, now)
        reasons[i] = sup.last_reason or ""
        if u is not None:
            last = sup.filter.last
            out_t.append(now)
            out_tick.append(float(tick) if tick is not None else float(s.stamp_ns))
            out_u.append(u)
            out_p.append(last.pitch_rad if last is not None else np.nan)
            out_q.append(last.rate_rad_s if last is not None else np.nan)
            out_w.append(w if w is not None else 0.0)
        take(now)
    stamps = np.asarray([samples[i].stamp_ns for i in order.tolist()], dtype=np.int64)
    f = [np.asarray(v, dtype=float) for v in (out_tick, out_u, out_p, out_q, out_w)]
    return Review(w_const, sup.values(), reasons[order], stamps, arrival[order],
                  np.asarray(out_t, dtype=np.int64), *f, events)


def stream_facts(stamp_ns, log_time_ns, gap_factor: float = GAP_FACTOR) -> dict:
    """Rate, interval distribution, gaps and clock offset of a sample stream.

    Intervals are between consecutive stamps (sorted); a gap is an interval above
    ``gap_factor`` times the median. The clock offset is log time - stamp (the recorder's
    clock against the source's: transport latency plus any offset of the clocks)."""
    st = np.sort(np.asarray(stamp_ns, dtype=np.int64))
    out: dict = dict(samples=int(st.size))
    if st.size < 3:
        return out
    d = np.diff(st) / 1e6
    span = (st[-1] - st[0]) / 1e9
    med = float(np.median(d))
    big = np.flatnonzero(d > gap_factor * med)
    out.update(duration_s=float(span), rate_hz=float((st.size - 1) / span) if span > 0 else None,
               interval_ms=dict(p1=float(np.percentile(d, 1)), p50=med, p99=float(np.percentile(d, 99)),
                                min=float(d.min()), max=float(d.max())),
               gaps=dict(threshold_ms=gap_factor * med, count=int(big.size),
                         longest_ms=float(d[big].max()) if big.size else None,
                         longest_at_s=float((st[big[np.argmax(d[big])]] - st[0]) / 1e9) if big.size else None,
                         at_s=[float((st[k] - st[0]) / 1e9) for k in big[:20]]),
               non_increasing=int(np.count_nonzero(np.diff(np.asarray(stamp_ns, dtype=np.int64)) <= 0)))
    off = (np.asarray(log_time_ns, dtype=np.int64) - np.asarray(stamp_ns, dtype=np.int64)) / 1e9
    if off.size:
        out["clock_offset_s"] = dict(min=float(off.min()), median=float(np.median(off)), max=float(off.max()))
    return out

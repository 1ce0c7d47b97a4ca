"""Supervisor: the safety layer between telemetry and the control law (docs/telemetry.md).

    Imu sample -> TelemetryFilter -> reference envelope / rate limit -> law -> final clamp

- The reference is clamped to [ref_min_rad, ref_max_rad] and its change per sample to
  ref_rate_max_rad_s times the stamp step; a non-finite reference is refused.
- Watchdog (``on_timer``, on the node's clock): no valid telemetry for more than
  ``watchdog_periods`` periods -> the command is ``safe_command_rad`` and the state is
  FAILSAFE (counted as a trip).
- Recovery: the first valid sample after a safe command re-initialises the law (DMPC:
  models at the equilibrium of the last applied command, ``law.restart(u, pitch, rate)``;
  compensator: filter at rest for the measured rate) and the command then moves from the
  last published value at most ``recovery_slew_rad_s`` per second of stamp time until it
  meets the law's command ("no jump": |u(k) - u(k-1)| <= recovery_slew_rad_s * dt_k on
  every sample of the recovery). The DMPC's models see the applied (slewed) input.
- Missed samples (a stamp step of n > 1 periods): the law is advanced n - 1 times with
  the held command, so its models stay on the actuator's time line.
- The output is ALWAYS finite and within +-limit_rad: a final clamp, and a non-finite
  value or a failing law gives the safe value (the law is re-initialised).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from .limits import check_limit, clamp_fin
from .params import ParameterError, Params, spec
from .telemetry import ImuSample, TelemetryFilter, TelemetryParams, TelemetrySample, Verdict

WAITING, RUNNING, FAILSAFE, RECOVERING = "waiting", "running", "failsafe", "recovering"
OK, WARN, ERROR = 0, 1, 2          # diagnostic_msgs/DiagnosticStatus levels
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR"}


@dataclass(frozen=True)
class SupervisorParams(Params):
    """Reference envelope, watchdog, safe value, recovery slew, health thresholds."""

    ref_min_rad: float = spec(-0.5, "rad", "docs/telemetry.md", "lowest reference accepted (clamped)",
                              lo=-1.5, hi=1.5)
    ref_max_rad: float = spec(0.5, "rad", "docs/telemetry.md", "highest reference accepted (clamped)",
                              lo=-1.5, hi=1.5)
    ref_rate_max_rad_s: float = spec(20.0, "rad/s", "docs/telemetry.md", "reference rate limit (the default "
                                     "lets a 0.1 rad step through in one 10 ms sample)",
                                     lo=0.0, lo_open=True)
    watchdog_periods: int = spec(10, "periods", "docs/telemetry.md", "no valid telemetry for more than this "
                                 "many periods -> safe fin command", lo=1, hi=100000)
    startup_timeout_s: float = spec(1.0, "s", "docs/telemetry.md", "before the first valid sample: wait this "
                                    "long (discovery) before giving the safe command", lo=0.0)
    safe_command_rad: float = spec(0.0, "rad", "docs/telemetry.md", "fin command in failsafe (within the "
                                   "fin limit)", lo=-1.0, hi=1.0)
    recovery_slew_rad_s: float = spec(0.5, "rad/s", "docs/telemetry.md", "command rate limit from the safe "
                                      "value back to the law's command", lo=0.0, lo_open=True)
    saturation_warn_s: float = spec(5.0, "s", "docs/telemetry.md", "continuous time at the fin limit that "
                                    "makes the health WARN", lo=0.0, lo_open=True)
    diagnostics_period_s: float = spec(1.0, "s", "docs/telemetry.md", "period of the /diagnostics report "
                                       "(0: none)", lo=0.0)

    def _check_relations(self) -> None:
        if not self.ref_min_rad < self.ref_max_rad:
            raise ParameterError(f"SupervisorParams.ref_min_rad = {self.ref_min_rad!r}: expected "
                                 f"a value below ref_max_rad = {self.ref_max_rad!r}")


@dataclass
class Health:
    """One diagnostics report: level (OK/WARN/ERROR), one-line message, counts."""

    level: int
    message: str
    values: dict = field(default_factory=dict)

    @property
    def level_name(self) -> str:
        return LEVEL_NAMES[self.level]


class Supervisor:
    """Telemetry validation, reference limits, watchdog and recovery around one law.

    ``law`` is a ``core.laws.ControlLaw``; the supervisor never asks which one. The node
    calls ``on_imu`` / ``on_pitch`` / ``set_reference`` per
    message and ``on_timer`` per period; times are the node's clock [ns] except the
    sample stamps, which give every time step.
    """

    def __init__(self, law, limit_rad: float, Ts_s: float, p: SupervisorParams | None = None,
                 telemetry: TelemetryParams | None = None):
        self.p = p or SupervisorParams()
        try:
            check_limit(limit_rad)
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        if abs(self.p.safe_command_rad) > limit_rad:
            raise ParameterError(f"SupervisorParams.safe_command_rad = {self.p.safe_command_rad!r}: "
                                 f"expected a value within the fin limit +-{limit_rad!r} rad")
        self.law = law
        self.limit_rad = float(limit_rad)
        self.Ts_ns = int(round(Ts_s * 1e9))
        self.filter = TelemetryFilter(telemetry)
        self.state = WAITING
        self.u_rad: float | None = None          # last command given out
        self._safe_given = False                  # a safe command was given since the law ran
        self._ref_in = 0.0
        self._ref: float | None = None
        self._prev: TelemetrySample | None = None
        self._start_ns: int | None = None
        self._last_valid_ns: int | None = None    # node clock of the last valid sample
        self._sat_run_ns = 0
        self.counts = dict(watchdog_trips=0, law_faults=0, reference_rejected=0,
                           reference_clamped=0, reference_rate_limited=0, catchup_steps=0,
                           failsafe_ticks=0, recoveries=0, commands=0)
        self.saturation_time_ns = 0
        self.trip_after_ns: int | None = None     # last trip: time since the last valid sample
        self.last_reason: str | None = None       # why the last Imu sample was refused (None: taken)
        self._window: dict = {}

    # -- inputs ----------------------------------------------------------------------------
    def set_reference(self, value_rad: float) -> bool:
        """A new reference value [rad]; a non-finite one is refused (the last one is kept)."""
        if not (isinstance(value_rad, (int, float)) and math.isfinite(value_rad)):
            self.counts["reference_rejected"] += 1
            return False
        self._ref_in = float(value_rad)
        return True

    def on_pitch(self, value_rad: float, arrival_ns: int) -> Verdict:
        """A value of the separate Float64 pitch topic."""
        return self.filter.pitch_topic(value_rad, arrival_ns)

    def take_over(self, applied_rad: float) -> None:
        """Start from a fin position another controller left (a restart): the first
        commands slew from it and the law starts at its equilibrium, as after a trip."""
        if self.u_rad is None and math.isfinite(applied_rad):
            self.u_rad = clamp_fin(applied_rad, self.limit_rad, self.p.safe_command_rad)
            self._safe_given = True

    def on_imu(self, sample: ImuSample, arrival_ns: int) -> float:
        """One Imu sample -> the command to publish: the law's, or for a refused sample the
        held one (the safe value if none was given yet). One command per sample."""
        v = self.filter.imu(sample, arrival_ns)
        self.last_reason = v.reason
        if v.sample is not None:
            return self._control(v.sample, arrival_ns)
        if self.u_rad is None:
            self._safe_given = True
            self.u_rad = self.p.safe_command_rad
        return self.u_rad

    def on_timer(self, now_ns: int) -> float | None:
        """Watchdog check once per period: the safe command when it has fired, else None."""
        if self._start_ns is None:
            self._start_ns = now_ns
        safe = self.p.safe_command_rad
        if self.state == WAITING:                  # never ran: a longer deadline, no jump
            if now_ns - self._start_ns <= self.p.startup_timeout_s * 1e9:
                return None
            if self.u_rad is not None:             # from a take-over position, slewed
                step = self.p.recovery_slew_rad_s * self.Ts_ns * 1e-9
                safe = self.u_rad + max(-step, min(step, safe - self.u_rad))
        else:
            last = self._last_valid_ns
            if now_ns - last <= self.p.watchdog_periods * self.Ts_ns:
                return None
            if self.state in (RUNNING, RECOVERING):
                self.counts["watchdog_trips"] += 1
                self.trip_after_ns = now_ns - last
            self.state = FAILSAFE
        self.counts["failsafe_ticks"] += 1
        self._safe_given = True
        self._sat_run_ns = 0
        self.u_rad = safe
        return self.u_rad

    # -- the law ---------------------------------------------------------------------------
    def _reinit(self, s: TelemetrySample) -> None:
        """Re-initialise the law at the last applied command (bumpless restart)."""
        u = self.u_rad if self.u_rad is not None else self.p.safe_command_rad
        self.law.restart(u, s.pitch_rad, s.rate_rad_s)
        self._ref = None
        self.counts["recoveries"] += 1

    def _reference(self, s: TelemetrySample) -> float:
        """Safety limits on the reference: the envelope, then the rate over the stamp step."""
        p = self.p
        w = min(max(self._ref_in, p.ref_min_rad), p.ref_max_rad)
        if w != self._ref_in:
            self.counts["reference_clamped"] += 1
        if self._ref is None:           # start (or restart) from the measured pitch
            self._ref = min(max(s.pitch_rad, p.ref_min_rad), p.ref_max_rad)
        dt_ns = s.dt_ns if s.dt_ns is not None else self.Ts_ns
        step = p.ref_rate_max_rad_s * dt_ns * 1e-9
        delta = w - self._ref
        if abs(delta) > step:
            self.counts["reference_rate_limited"] += 1
            w = self._ref + math.copysign(step, delta)
        self._ref = w
        return w

    def _law(self, t_ns: int, w: float, s: TelemetrySample) -> float | None:
        try:
            u = float(self.law.step(t_ns, w, s.pitch_rad, s.rate_rad_s))
        except (ValueError, ArithmeticError):
            u = math.nan
        return u if math.isfinite(u) else None

    def _control(self, s: TelemetrySample, arrival_ns: int) -> float:
        self._last_valid_ns = arrival_ns
        if self._start_ns is None:
            self._start_ns = arrival_ns
        fresh = False
        if self._safe_given:                                       # back from a safe command
            self._reinit(s)
            self.state, self._safe_given, fresh = RECOVERING, False, True
        elif self.state == WAITING:
            self.state, fresh = RUNNING, True
        w = self._reference(s)
        if not fresh and s.dt_ns is not None and self._prev is not None and self.u_rad is not None:
            missed = min(round(s.dt_ns / self.Ts_ns) - 1, self.p.watchdog_periods)
            for _ in range(max(missed, 0)):                        # held command on missed samples
                self._law(self._prev.t_ns, w, self._prev)
                self.law.applied(self.u_rad)
                self.counts["catchup_steps"] += 1
        self._prev = s
        u_law = self._law(s.t_ns, w, s)
        if u_law is None:                                          # the law failed: safe value
            self.counts["law_faults"] += 1
            self._safe_given = True
            return self._give(self.p.safe_command_rad, s)
        u = u_law
        if self.state == RECOVERING:
            dt_ns = s.dt_ns if (s.dt_ns is not None and not fresh) else self.Ts_ns
            step = self.p.recovery_slew_rad_s * dt_ns * 1e-9
            prev = self.u_rad if self.u_rad is not None else self.p.safe_command_rad
            if abs(u_law - prev) <= step:
                self.state = RUNNING
            else:
                u = prev + math.copysign(step, u_law - prev)
        u = clamp_fin(u, self.limit_rad, self.p.safe_command_rad)
        if u != u_law:
            self.law.applied(u)
        return self._give(u, s)

    def _give(self, u: float, s: TelemetrySample) -> float:
        u = clamp_fin(u, self.limit_rad, self.p.safe_command_rad)
        dt_ns = s.dt_ns if s.dt_ns is not None else self.Ts_ns
        if abs(u) >= self.limit_rad * (1.0 - 1e-12):
            self.saturation_time_ns += dt_ns
            self._sat_run_ns += dt_ns
        else:
            self._sat_run_ns = 0
        self.counts["commands"] += 1
        self.u_rad = u
        return u

    # -- health ----------------------------------------------------------------------------
    def values(self) -> dict:
        """All counters (cumulative) for /diagnostics."""
        f = self.filter
        out = dict(state=self.state, accepted=f.accepted, rejected=f.rejected,
                   stamp_resyncs=f.resyncs, saturation_time_s=self.saturation_time_ns * 1e-9,
                   saturated_now_s=self._sat_run_ns * 1e-9,
                   trip_after_s=math.nan if self.trip_after_ns is None else self.trip_after_ns * 1e-9,
                   command_rad=self.u_rad if self.u_rad is not None else math.nan)
        out.update({f"rejected_{k}": v for k, v in f.counts.items()})
        out.update(self.counts)
        return out

    def health(self) -> Health:
        """Level rule (docs/telemetry.md), on the changes since the previous call.

        ERROR: failsafe (the fins are at the safe value, no valid telemetry).
        WARN: recovering, waiting for the first sample, or since the last report: a
        sample or reference refused, a watchdog trip, a law fault, a reference clamped to
        the envelope; or at the fin limit for saturation_warn_s without a break.
        OK: otherwise.
        """
        v = self.values()
        prev, self._window = self._window, v
        delta = {k: v[k] - prev.get(k, 0) for k in ("rejected", "watchdog_trips", "law_faults",
                                                     "reference_rejected", "reference_clamped")}
        if self.state == FAILSAFE or (self.state == WAITING and self._safe_given):
            return Health(ERROR, "no valid telemetry: fins at the safe value", v)
        why = [f"{k.replace('_', ' ')} +{n}" for k, n in delta.items() if n > 0]
        if self.state in (RECOVERING, WAITING):
            why.insert(0, self.state)
        if self._sat_run_ns * 1e-9 >= self.p.saturation_warn_s:
            why.append(f"at the fin limit for {self._sat_run_ns * 1e-9:.1f} s")
        if why:
            return Health(WARN, "; ".join(why), v)
        return Health(OK, "running", v)

"""Supervisor: the safety layer between telemetry and the control law (docs/telemetry.md).

    Imu sample -> TelemetryFilter -> law tick? (TickGrid) -> reference envelope / rate limit
    (ReferenceShaper) -> law -> clamp

- The law runs at its design period Ts whatever the telemetry rate. Law ticks lie on a
  grid t_k = t_0 + k Ts of the sample stamps (t_0: the first valid sample after a (re)start);
  tick k is computed with the first valid sample whose stamp is at least t_k - tol
  (tol = min(Ts / 4, half the sample period), for stamp jitter), at once when it arrives (no
  timer period of latency); the grid's arithmetic is ``core.tick_grid.TickGrid``. Faster
  telemetry: the samples in between only feed the telemetry filter (validation, the
  integrated pitch, the rate meter). Slower telemetry:
  a sample that completes n > 1 ticks advances the law n - 1 times with the held command
  first (its models stay on the actuator's time line), then computes; health WARNs while
  the measured rate is below the law rate, and below ``telemetry.min_rate_hz`` the fins
  go to the safe value (FAILSAFE) until the rate is back.

- The reference is clamped to [ref_min_rad, ref_max_rad] and its change per sample to
  ref_rate_max_rad_s times the stamp step; a non-finite reference is refused
  (``core.reference_shaper.ReferenceShaper``; the supervisor counts what it did).
- Watchdog (``on_timer``, on the node's clock): no valid telemetry for more than
  ``watchdog_periods`` periods -> the command is ``safe_command_rad`` and the state is
  FAILSAFE (counted as a trip).
- Recovery: the first valid sample after a safe command re-initialises the law (DMPC:
  models at the equilibrium of the last applied command, ``law.restart(u, pitch, rate)``;
  compensator: filter at rest for the measured rate) and the command then moves from the
  last published value at most ``recovery_slew_rad_s`` per second of stamp time until it
  meets the law's command ("no jump": |u(k) - u(k-1)| <= recovery_slew_rad_s * dt_k on
  every sample of the recovery). The DMPC's models see the applied (slewed) input.
- Start-up: before the first valid sample the law waits ``startup_timeout_s``, then the
  safe command is given; the first valid sample after that starts the law as without
  the timeout (models at the safe command's equilibrium, not slewed), unless a take-over
  position was given (then it is a recovery, slewed). A taken-over position is held until
  the timeout (health: waiting), then slewed to the safe value, said in one event.
- A change of the telemetry's time base (a resync: a restarted source, a replay) restarts
  the tick grid and re-initialises the law like a recovery (slewed, no jump).
- One command per law tick at most: a refused sample gives none (the watchdog gives the
  safe value when valid telemetry stops). In lockstep (sim time) every tick must have its
  command: a refused sample then completes its ticks with the held command.
- State changes are ``events`` (level, text) the node logs once each. The supervisor's
  modes and what moves it between them: ``Mode`` (its table); callers see four states.
- The output is ALWAYS finite and within +-limit_rad: a final clamp, and a non-finite
  value or a failing law gives the safe value (the law is re-initialised).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

from .limits import check_limit, clamp_fin
from .params import ParameterError, Params, spec
from .reference_shaper import ReferenceShaper
from .telemetry import ImuSample, RateMeter, TelemetryFilter, TelemetryParams, TelemetrySample, Verdict
from .tick_grid import TickGrid

WAITING, RUNNING, FAILSAFE, RECOVERING = "waiting", "running", "failsafe", "recovering"
OK, WARN, ERROR = 0, 1, 2          # diagnostic_msgs/DiagnosticStatus levels
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR"}


class Mode(Enum):
    """The supervisor's mode; ``state`` is the one of the four states callers see.

    ======================  ==========  ==================================================
    mode                    state       meaning; event -> next mode
    ======================  ==========  ==================================================
    WAITING                 waiting     never ran, no command given yet (``u_rad`` None).
                                        ``take_over`` -> FROM_POSITION; a refused sample
                                        in lockstep (the safe value) -> FROM_POSITION;
                                        start-up timeout -> HELD_AT_START; first valid
                                        sample on a tick -> RUNNING.
    FROM_POSITION           waiting     never ran; the fins are at a position the law did
                                        not give (a take-over, or the safe value of a
                                        refused sample in lockstep); after the start-up
                                        timeout they slew to the safe value. First valid
                                        sample on a tick: the law restarts at ``u_rad``
                                        -> RECOVERING (slewed).
    HELD_AT_START           waiting     never ran; the start-up timeout sent the fins from
                                        rest to the safe value. First valid sample on a
                                        tick: the law starts at the safe value as without
                                        the timeout -> RUNNING (not slewed).
    RUNNING                 running     the law's command. Watchdog -> FAILSAFE (a trip);
                                        rate below min_rate_hz -> TOO_SLOW; a law fault or
                                        a time-base change: restart pending (below).
    RECOVERING              recovering  the command slews from the last one to the law's.
                                        It meets it (on the restart's own sample too) ->
                                        RUNNING; watchdog -> FAILSAFE (a trip); rate too
                                        low -> TOO_SLOW; a law fault or a time-base
                                        change: restart pending.
    FAILSAFE                failsafe    no valid telemetry (watchdog): the safe value.
                                        Rate too low -> TOO_SLOW; valid sample on a tick:
                                        the law restarts at ``u_rad`` -> RECOVERING.
    TOO_SLOW                failsafe    telemetry below min_rate_hz: the safe value on
                                        every tick (the watchdog keeps this mode). Rate
                                        back -> FAILSAFE, and that sample goes on as
                                        there (-> RECOVERING).
    ======================  ==========  ==================================================

    Restart pending (``Supervisor.restart_pending``, RUNNING and RECOVERING only): a law
    fault (the safe value was given) or a change of the telemetry's time base; the next
    law tick restarts the law at ``u_rad`` -> RECOVERING. In a waiting mode a time-base
    change only restarts the grid and the rate meter (the law has not run); in FAILSAFE
    and TOO_SLOW the restart is due anyway. A waiting mode -> TOO_SLOW is possible in lockstep only (the
    rate meter needs four valid samples; in real time the first valid one is on a tick
    and ends the wait).
    """

    WAITING = "waiting"
    FROM_POSITION = "waiting from a fin position"
    HELD_AT_START = "held at the safe value from the start"
    RUNNING = "running"
    RECOVERING = "recovering"
    FAILSAFE = "failsafe"
    TOO_SLOW = "failsafe: telemetry too slow"

    @property
    def state(self) -> str:
        """waiting, running, failsafe or recovering."""
        return _STATE[self]


_STATE = {Mode.WAITING: WAITING, Mode.FROM_POSITION: WAITING, Mode.HELD_AT_START: WAITING,
          Mode.RUNNING: RUNNING, Mode.RECOVERING: RECOVERING, Mode.FAILSAFE: FAILSAFE,
          Mode.TOO_SLOW: FAILSAFE}
#: waiting with a command out that the law did not give
_WAITING_GIVEN = frozenset((Mode.FROM_POSITION, Mode.HELD_AT_START))
#: the modes whose next law tick restarts the law at u_rad (besides a restart pending)
_RESTART_FROM_U = frozenset((Mode.FROM_POSITION, Mode.FAILSAFE, Mode.TOO_SLOW))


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
    takeover_wait_s: float = spec(0.5, "s", "docs/telemetry.md", "real time, with a fin position topic: "
                                  "before the first command, wait at most this long after the first "
                                  "sample for the fins' position (a restart takes over from it; 0: no "
                                  "wait)", lo=0.0)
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


class TakeOverWait:
    """Before a real-time controller's first command: has it heard where the fins are?

    A restarted controller takes over from the fin position another controller left
    (``Supervisor.take_over``), but only if that position arrives before its first
    command; the telemetry may be matched first (discovery is per process). So samples
    are held (no command; the actuator keeps its last one) until the position is heard,
    for at most ``wait_s`` after the first sample, and only while a fin position publisher
    is matched or the node is younger than ``wait_s`` (one may not be discovered yet);
    a controller with no fin position topic at all starts at once. Times [ns], monotonic.
    """

    def __init__(self, wait_s: float, start_ns: int):
        self.wait_ns = int(wait_s * 1e9)
        self.start_ns = start_ns
        self.first_ns: int | None = None
        self.done = wait_s <= 0.0
        self.outcome = "no wait" if self.done else ""
        self.held = 0

    def heard(self) -> None:
        """A fin position arrived (any value, 0 included)."""
        if not self.done:
            self.done, self.outcome = True, "fin position heard"

    def hold(self, now_ns: int, publishers: int) -> bool:
        """True: hold this sample (no command yet)."""
        if self.done:
            return False
        if self.first_ns is None:
            self.first_ns = now_ns
        if now_ns - self.first_ns >= self.wait_ns:
            self.done, self.outcome = True, "timed out"
            return False
        if publishers > 0 or now_ns - self.start_ns < self.wait_ns:
            self.held += 1
            return True
        self.done, self.outcome = True, "no fin position publisher"
        return False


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
    """Telemetry validation, law ticks, reference limits, watchdog and recovery around one law.

    ``law`` is a ``core.laws.ControlLaw``; the supervisor never asks which one. The node
    calls ``on_imu`` / ``on_pitch`` / ``set_reference`` per message and ``on_timer`` per
    period; times are the node's clock [ns] except the sample stamps, which give the law's
    time line. ``lockstep``: every law tick must get a command (sim time). ``mode``: where
    it is (``Mode``, its table); ``state``: the four states callers see.
    """

    def __init__(self, law, limit_rad: float, Ts_s: float, p: SupervisorParams | None = None,
                 telemetry: TelemetryParams | None = None, lockstep: bool = False):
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
        self.lockstep = lockstep
        self.filter = TelemetryFilter(telemetry)
        self.tp = self.filter.p
        self.rate = RateMeter()
        self.grid = TickGrid(self.Ts_ns, lockstep)
        self.shaper = ReferenceShaper(self.p.ref_min_rad, self.p.ref_max_rad, self.p.ref_rate_max_rad_s)
        self.mode = Mode.WAITING
        self.restart_pending = False              # RUNNING / RECOVERING: the next tick restarts the law
        self.u_rad: float | None = None          # last command given out
        self._silence_warned = False              # "still no telemetry" said (never a sample)
        self._safe_out = False                    # waiting: the safe value (or the slew to it) went out
        self._prev: TelemetrySample | None = None  # the sample of the last law tick
        self._start_ns: int | None = None
        self._last_valid_ns: int | None = None    # node clock of the last valid sample
        self._resyncs = 0
        self._sat_run_ns = 0
        self._offset_warned = False
        self.ticks_done = 0                       # law ticks the last on_imu completed
        self.counts = dict(watchdog_trips=0, law_faults=0, reference_rejected=0,
                           reference_clamped=0, reference_rate_limited=0, law_ticks=0, held_ticks=0,
                           between_ticks=0, failsafe_ticks=0, recoveries=0, commands=0,
                           rate_low_trips=0, takeover_held=0)
        self.saturation_time_ns = 0
        self.trip_after_ns: int | None = None     # last trip: time since the last valid sample
        self.last_reason: str | None = None       # why the last Imu sample was refused (None: taken)
        self.events: list[tuple[int, str]] = []   # state changes to log: (level, text)
        self._window: dict = {}

    @property
    def state(self) -> str:
        """waiting, running, failsafe or recovering (``Mode.state``)."""
        return self.mode.state

    # -- events ------------------------------------------------------------------------------
    def _event(self, level: int, text: str) -> None:
        self.events.append((level, text))

    def take_events(self) -> list[tuple[int, str]]:
        """The state changes since the last call (the node logs each once)."""
        ev, self.events = self.events, []
        return ev

    @property
    def last_detail(self) -> str:
        """What the last refused sample showed (names the received and the expected value)."""
        return self.filter.last_detail

    # -- inputs ----------------------------------------------------------------------------
    def set_reference(self, value_rad: float) -> bool:
        """A new reference value [rad]; a non-finite one is refused (the last one is kept)."""
        if not self.shaper.request(value_rad):
            self.counts["reference_rejected"] += 1
            return False
        return True

    def on_pitch(self, value_rad: float, arrival_ns: int) -> Verdict:
        """A value of the separate Float64 pitch topic."""
        return self.filter.pitch_topic(value_rad, arrival_ns)

    def take_over(self, applied_rad: float) -> None:
        """Start from a fin position another controller left (a restart): the first
        commands slew from it and the law starts at its equilibrium, as after a trip."""
        if self.u_rad is None and math.isfinite(applied_rad):
            self.u_rad = clamp_fin(applied_rad, self.limit_rad, self.p.safe_command_rad)
            self.mode = Mode.FROM_POSITION

    def held_for_takeover(self) -> None:
        """A sample not given to the law: the node waits for the fin position
        (``TakeOverWait``); counted, so that received = accepted + rejected + held."""
        self.counts["takeover_held"] += 1

    # -- the tick grid (core.tick_grid) --------------------------------------------------------
    def _ticks_at(self, stamp_ns: int, dt_ns: int | None) -> int:
        """How many law ticks a sample stamped ``stamp_ns`` completes (0: between ticks),
        with the source's period from the measured rate (else ``dt_ns``, else Ts)."""
        return self.grid.ticks_at(stamp_ns, self.grid.source_period_ns(self.rate.source_rate_hz(), dt_ns))

    def tick_due(self, stamp_ns: int) -> int | None:
        """The time [ns] of the last law tick a sample stamped ``stamp_ns`` would complete,
        None if it completes none (no side effect; the sim-time node pairs references by it)."""
        last = self.filter.last
        dt = stamp_ns - last.t_ns if (last is not None and self.grid.started) else None
        return self.grid.last_tick_ns(stamp_ns, self.grid.source_period_ns(self.rate.source_rate_hz(), dt))

    def _restart_grid(self) -> None:
        """After a gap or a time-base change: the rate meter starts again, and the grid at
        the next valid sample (real time; in lockstep the grid is the simulation's and stays:
        every tick of it has its command, counted by the actuator)."""
        self.rate.reset()
        self.grid.restart()

    # -- one sample --------------------------------------------------------------------------
    def on_imu(self, sample: ImuSample, arrival_ns: int) -> float | None:
        """One Imu sample -> the command for the law tick(s) it completes, or None.

        None: a sample between ticks (faster telemetry) or a refused one (real time).
        ``ticks_done`` says how many ticks the returned command completes (the earlier
        ones held the previous command).
        """
        self.ticks_done = 0
        v = self.filter.imu(sample, arrival_ns)
        self.last_reason = v.reason
        if v.sample is None:
            return self._refused(sample)
        s = v.sample
        self._last_valid_ns = arrival_ns
        if self._start_ns is None:
            self._start_ns = arrival_ns
        if self.filter.resyncs != self._resyncs:                   # a new time base
            self._resyncs = self.filter.resyncs
            if self.state != WAITING:
                if self.mode in (Mode.RUNNING, Mode.RECOVERING):   # (failsafe: a restart anyway)
                    self.restart_pending = True                    # restart the law bumplessly
                self._event(WARN, "telemetry time base changed (stamps resynchronised): the law "
                                  "restarts from the last command, slewed")
            self._restart_grid()
        self._check_offset()
        self.rate.add(s.t_ns)
        n = self._ticks_at(s.t_ns, s.dt_ns)
        if n == 0:
            self.counts["between_ticks"] += 1
            return None
        self.grid.advance(s.t_ns, n)
        self.ticks_done = n
        if self._rate_check():
            return self._failsafe_ticks(n)
        return self._control(s, n)

    def _refused(self, sample: ImuSample) -> float | None:
        """Real time: no command. Lockstep: the ticks the stamp completes get the held one."""
        if not self.lockstep:
            return None
        stamp = sample.stamp_ns
        if not (isinstance(stamp, int) and not isinstance(stamp, bool)):
            return None
        last = self.filter.last
        n = self._ticks_at(stamp, stamp - last.t_ns if last is not None else None)
        if n == 0:
            return None
        self.grid.advance(stamp, n)
        self.ticks_done = n
        if self.u_rad is None:                                     # WAITING: the safe value
            self.mode = Mode.FROM_POSITION
            self.u_rad = self.p.safe_command_rad
            self._safe_out = True
        self.counts["commands"] += n
        return self.u_rad

    def _rate_check(self) -> bool:
        """True while the measured telemetry rate is below telemetry.min_rate_hz (TOO_SLOW)."""
        r = self.rate.source_rate_hz()
        low = r is not None and r < self.tp.min_rate_hz
        if low and self.mode is not Mode.TOO_SLOW:
            self.mode, self.restart_pending = Mode.TOO_SLOW, False
            self.counts["rate_low_trips"] += 1
            self._event(ERROR, f"telemetry at {r:.1f} Hz, below telemetry.min_rate_hz = "
                               f"{self.tp.min_rate_hz:g} Hz: fins at the safe value "
                               f"{self.p.safe_command_rad:g} rad")
        elif self.mode is Mode.TOO_SLOW and r is not None and not low:
            self.mode = Mode.FAILSAFE
            self._event(WARN, f"telemetry back at {r:.1f} Hz: recovering")
        return self.mode is Mode.TOO_SLOW

    def _failsafe_ticks(self, n: int) -> float:
        self._sat_run_ns = 0
        self.counts["failsafe_ticks"] += n
        self.counts["commands"] += n
        self.u_rad = self.p.safe_command_rad
        return self.u_rad

    def _check_offset(self) -> None:
        off = self.filter.clock_offset_ns
        big = off is not None and abs(off) > self.tp.max_clock_offset_s * 1e9
        if big and not self._offset_warned:
            self._offset_warned = True
            self._event(WARN, f"telemetry clock {_duration_text(off)} "
                              f"{'behind' if off > 0 else 'ahead of'} the node's clock "
                              f"(stamps are used for time steps only; telemetry.max_stamp_age_s "
                              f"refuses such samples)")
        elif self._offset_warned and not big:
            self._offset_warned = False
            self._event(OK, "telemetry clock agrees with the node's clock again")

    def _samples_seen(self) -> bool:
        """Any sample received (valid or refused) since the start."""
        return bool(self.filter.accepted or self.filter.rejected)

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
            if self.mode is Mode.FROM_POSITION and not self._safe_out:   # from a taken-over position
                self._event(ERROR if self._samples_seen() else OK,
                            f"no valid telemetry {self.p.startup_timeout_s:g} s after the start "
                            f"(safety.startup_timeout_s): fins slewed from the taken-over position "
                            f"{self.u_rad:g} rad to the safe value")
            self._safe_out = True
            if self.mode is Mode.WAITING:          # from rest: the start-up timeout fires
                self.mode = Mode.HELD_AT_START
                if self._samples_seen():           # samples came, none valid: a fault
                    self._event(ERROR, f"no valid telemetry {self.p.startup_timeout_s:g} s after the start "
                                       f"(safety.startup_timeout_s): fins at the safe value")
                else:                              # nothing yet: a loop that is still starting
                    self._event(OK, f"no telemetry yet {self.p.startup_timeout_s:g} s after the start "
                                    f"(safety.startup_timeout_s): fins at the safe value until the "
                                    f"first valid sample")
            silent_s = max(10.0, 10.0 * self.p.startup_timeout_s)
            if (not self._silence_warned and not self._samples_seen()
                    and now_ns - self._start_ns > silent_s * 1e9):
                self._silence_warned = True
                self._event(WARN, f"still no telemetry {silent_s:g} s after the start: "
                                  f"is the Imu topic right? (fins at the safe value)")
        else:
            last = self._last_valid_ns
            if now_ns - last <= self.p.watchdog_periods * self.Ts_ns:
                return None
            if self.mode in (Mode.RUNNING, Mode.RECOVERING):
                self.counts["watchdog_trips"] += 1
                self.trip_after_ns = now_ns - last
                self._event(ERROR, f"watchdog: no valid telemetry for {(now_ns - last) * 1e-6:.0f} ms "
                                   f"(> {self.p.watchdog_periods} periods): fins at the safe value")
            if self.mode is not Mode.TOO_SLOW:     # too slow stays too slow
                self.mode, self.restart_pending = Mode.FAILSAFE, False
            self._restart_grid()
        self.counts["failsafe_ticks"] += 1
        self.counts["commands"] += 1
        self._sat_run_ns = 0
        self.u_rad = safe
        return self.u_rad

    # -- the law ---------------------------------------------------------------------------
    def _reinit(self, s: TelemetrySample) -> None:
        """Re-initialise the law at the last applied command (bumpless restart)."""
        u = self.u_rad if self.u_rad is not None else self.p.safe_command_rad
        self.law.restart(u, s.pitch_rad, s.rate_rad_s)
        self.shaper.restart()
        self.counts["recoveries"] += 1

    def _reference(self, s: TelemetrySample, dt_ns: int) -> float:
        """Safety limits on the reference (core.reference_shaper), counted."""
        r = self.shaper.shape(s.pitch_rad, dt_ns)
        if r.clamped:
            self.counts["reference_clamped"] += 1
        if r.rate_limited:
            self.counts["reference_rate_limited"] += 1
        return r.value_rad

    def _law(self, t_ns: int, w: float, s: TelemetrySample) -> float | None:
        try:
            u = float(self.law.step(t_ns, w, s.pitch_rad, s.rate_rad_s))
        except (ValueError, ArithmeticError):
            u = math.nan
        return u if math.isfinite(u) else None

    def _restart_from(self, s: TelemetrySample, mode: Mode, n: int) -> int:
        """After the law's restart: ``mode``, and (real time) the tick grid from this sample;
        the number of ticks this sample completes."""
        self.mode, self.restart_pending = mode, False
        if not self.lockstep:
            self._restart_grid()
            self.grid.advance(s.t_ns, 1)
            n = self.ticks_done = 1
        return n

    def _control(self, s: TelemetrySample, n: int) -> float:
        """Law ticks: n - 1 held (the models advance with the last command), then this one."""
        fresh = False
        if self.mode is Mode.HELD_AT_START:
            # never ran, fins sent from rest to the safe value by the start-up timeout: a start
            # like one without it (models at the safe value's equilibrium, not slewed)
            self.law.restart(self.p.safe_command_rad, s.pitch_rad, s.rate_rad_s)
            self.shaper.restart()
            n, fresh = self._restart_from(s, Mode.RUNNING, n), True
            self._event(OK, "first valid sample: running (from the safe value the start-up "
                            "timeout had given)")
        elif self.mode in _RESTART_FROM_U or self.restart_pending:  # back from a safe command
            was = self.state
            self._reinit(s)
            n, fresh = self._restart_from(s, Mode.RECOVERING, n), True
            self._event(WARN, "valid telemetry again: recovering, command slewed from the safe value"
                        if was != WAITING else "first valid sample: starting from the held fin position")
        elif self.mode is Mode.WAITING:
            self.mode, fresh = Mode.RUNNING, True
            self._event(OK, "first valid sample: running")
        dt_ns = n * self.Ts_ns
        w = self._reference(s, dt_ns)
        if not fresh and self._prev is not None and self.u_rad is not None and n > 1:
            for _ in range(min(n - 1, self.p.watchdog_periods)):  # held command on missed ticks
                self._law(self._prev.t_ns, w, self._prev)
                self.law.applied(self.u_rad)
                self.counts["held_ticks"] += 1
                self.counts["commands"] += 1
        self._prev = s
        self.counts["law_ticks"] += 1
        u_law = self._law(s.t_ns, w, s)
        if u_law is None:                                          # the law failed: safe value
            self.counts["law_faults"] += 1
            self.restart_pending = True
            return self._give(self.p.safe_command_rad, dt_ns)
        u = u_law
        if self.mode is Mode.RECOVERING:
            step = self.p.recovery_slew_rad_s * (self.Ts_ns if fresh else dt_ns) * 1e-9
            prev = self.u_rad if self.u_rad is not None else self.p.safe_command_rad
            if abs(u_law - prev) <= step:
                self.mode = Mode.RUNNING
                self._event(OK, "recovered: running")
            else:
                u = prev + math.copysign(step, u_law - prev)
        u = clamp_fin(u, self.limit_rad, self.p.safe_command_rad)
        if u != u_law:
            self.law.applied(u)
        return self._give(u, dt_ns)

    def _give(self, u: float, dt_ns: int) -> float:
        u = clamp_fin(u, self.limit_rad, self.p.safe_command_rad)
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
        """All counters (cumulative) and the measured rates for /diagnostics; a value that
        does not exist yet (no trip, no command, no rate) is left out, never NaN."""
        f = self.filter
        out = dict(state=self.state, accepted=f.accepted, rejected=f.rejected,
                   stamp_resyncs=f.resyncs, law_rate_hz=1e9 / self.Ts_ns,
                   saturation_time_s=self.saturation_time_ns * 1e-9,
                   saturated_now_s=self._sat_run_ns * 1e-9)
        r, src = self.rate.rate_hz(), self.rate.source_rate_hz()
        if r is not None:
            out["telemetry_rate_hz"] = r                 # delivered (valid samples)
            out["telemetry_source_rate_hz"] = src        # the source's (losses do not count)
        off = f.clock_offset_ns
        if off is not None:
            out["clock_offset_s"] = off * 1e-9
        if self.u_rad is not None:
            out["command_rad"] = self.u_rad
        if self.trip_after_ns is not None:
            out["trip_after_s"] = self.trip_after_ns * 1e-9
        out.update({f"rejected_{k}": v for k, v in f.counts.items()})
        out.update(self.counts)
        return out

    def health(self) -> Health:
        """Level rule (docs/telemetry.md), on the changes since the previous call.

        ERROR: failsafe (the fins are at the safe value: no valid telemetry, or too slow).
        WARN: recovering, waiting for the first sample, or since the last report: a
        sample or reference refused, a watchdog trip, a law fault, a reference clamped to
        the envelope; telemetry slower than the law (commands held between samples); a
        lasting clock offset; or at the fin limit for saturation_warn_s without a break.
        OK: otherwise.
        """
        v = self.values()
        prev, self._window = self._window, v
        delta = {k: v[k] - prev.get(k, 0) for k in ("rejected", "watchdog_trips", "law_faults",
                                                     "reference_rejected", "reference_clamped")}
        # waiting, with the safe value out (the start-up timeout, or lockstep's refused sample);
        # a taken-over position held before the timeout is a plain wait
        safe_out = self.mode in _WAITING_GIVEN and self._safe_out
        if safe_out and not self._samples_seen():
            return Health(WARN, "waiting for the first sample: fins at the safe value", v)
        if self.state == FAILSAFE or safe_out:
            why = "telemetry too slow" if self.mode is Mode.TOO_SLOW else "no valid telemetry"
            return Health(ERROR, f"{why}: fins at the safe value", v)
        why = [f"{k.replace('_', ' ')} +{n}" for k, n in delta.items() if n > 0]
        if self.state in (RECOVERING, WAITING):
            why.insert(0, self.state)
        r = v.get("telemetry_source_rate_hz")
        if r is not None and r < 0.95 * v["law_rate_hz"]:
            why.append(f"telemetry at {r:.1f} Hz below the law rate {v['law_rate_hz']:g} Hz: "
                       "commands held between samples")
        if self._offset_warned:
            why.append(f"telemetry clock offset {_duration_text(v['clock_offset_s'] * 1e9)}")
        if self._sat_run_ns * 1e-9 >= self.p.saturation_warn_s:
            why.append(f"at the fin limit for {self._sat_run_ns * 1e-9:.1f} s")
        if why:
            return Health(WARN, "; ".join(why), v)
        return Health(OK, "running", v)


def _duration_text(ns: float) -> str:
    """A duration for people: 3.2 ms, 4.0 s, 11.6 days."""
    a = abs(ns) * 1e-9
    if a >= 86400:
        return f"{a / 86400:.1f} days"
    if a >= 3600:
        return f"{a / 3600:.1f} h"
    if a >= 1:
        return f"{a:.1f} s"
    return f"{a * 1e3:.1f} ms"

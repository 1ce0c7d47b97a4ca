"""The measured flight condition (airspeed V, air density rho) of the scheduled laws.

``ScheduleParams`` holds the envelope box and the rules below, and the parameters of the
two scheduled laws of ``core.scheduling`` (one parameter group, ``schedule.``).

A ``FlightConditionMonitor`` (a scheduled law's ``law.flight``) takes samples of
airspeed and density with their times; at each law tick ``point(t_ns)`` gives the
schedule point. Rules (docs/envelope.md): a sample that is not finite (or not a number,
or has no integer stamp), outside the envelope box, or older than the last one of its
kind is refused (counted by reason, the previous one kept); the pair is as old as its
older member. Up to ``stale_s`` old it is used (state 'scheduled'); older, the last point
scheduled is held ('holding') until ``fallback_s`` after that point's stamp, then the law
flies its design point ('design') until a valid pair returns; before any valid pair it is
at the design point ('waiting'). A pair stamped more than ``stale_s`` ahead of the tick
(a wrong time base) is dropped and counted (``discarded_future``), so that samples on the
right time base are taken again. The point moves towards its target by at most
``max_log_rate_per_s`` in ln V and in ln rho per second of tick time, so a return from
the design point (or a hold) is gradual; the first tick starts at its target.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .atmosphere import dynamic_pressure_Pa
from .params import ParameterError, Params, spec

SCHEDULED, HOLDING, DESIGN, WAITING = "scheduled", "holding", "design", "waiting"
_TICKS = {SCHEDULED: "scheduled_ticks", HOLDING: "holding_ticks", DESIGN: "design_ticks",
          WAITING: "design_ticks"}
REASONS = ("nonfinite", "envelope", "stamp")


@dataclass(frozen=True)
class ScheduleParams(Params):
    """Scheduling on the measured flight condition (docs/envelope.md)."""

    enabled: bool = spec(False, "", "docs/envelope.md", "schedule the law on the measured airspeed and "
                         "density (false: fixed gains at the design point, the paper's)")
    method: str = spec("table", "", "docs/envelope.md", "DMPC: 'table' (designs precomputed on the grid, "
                       "interpolated each tick) or 'exact' (redesigned each tick; milliseconds)",
                       choices=("table", "exact"))
    airspeed_min_m_s: float = spec(30.0, "m/s", "docs/envelope.md", "envelope: lowest airspeed accepted",
                                   lo=1.0, hi=340.0)
    airspeed_max_m_s: float = spec(250.0, "m/s", "docs/envelope.md", "envelope: highest airspeed accepted",
                                   lo=1.0, hi=340.0)
    density_min_kg_m3: float = spec(0.3, "kg/m^3", "docs/envelope.md, ISA", "envelope: lowest density "
                                    "accepted (0.3: about 9.5 km ISA)", lo=0.01, hi=2.0)
    density_max_kg_m3: float = spec(1.4, "kg/m^3", "docs/envelope.md, ISA", "envelope: highest density "
                                    "accepted", lo=0.01, hi=2.0)
    airspeed_points: int = spec(25, "", "docs/envelope.md", "DMPC table: nodes in ln(airspeed) over the "
                                "envelope", lo=2, hi=1000)
    density_points: int = spec(13, "", "docs/envelope.md", "DMPC table: nodes in ln(density) over the "
                               "envelope", lo=2, hi=1000)
    stale_s: float = spec(0.1, "s", "docs/envelope.md", "a condition older than this at a law tick is "
                          "stale: the last valid point is held", lo=0.0, lo_open=True)
    fallback_s: float = spec(1.0, "s", "docs/envelope.md", "without a valid condition for this long the "
                             "law goes back to its design point", lo=0.0, lo_open=True)
    max_log_rate_per_s: float = spec(2.0, "1/s", "docs/envelope.md", "fastest change of ln(airspeed) and "
                                     "of ln(density) of the schedule point (a return from a hold or "
                                     "the design point is gradual)", lo=0.0, lo_open=True)
    reference_airspeed_m_s: float = spec(75.0, "m/s", "Sec. 2 trim; PX4 FW_AIRSPD_TRIM", "compensator: "
                                         "airspeed its gains are for", lo=1.0, hi=340.0)
    reference_density_kg_m3: float = spec(1.225, "kg/m^3", "docs/paper_gaps.md, gap 1", "compensator: "
                                          "density its gains are for", lo=0.01, hi=2.0)
    scale_min: float = spec(0.2, "1", "ArduPilot speed scaler limits", "compensator: lowest q_ref/q "
                            "applied", lo=0.0, lo_open=True)
    scale_max: float = spec(5.0, "1", "ArduPilot speed scaler limits", "compensator: highest q_ref/q "
                            "applied", lo=0.0, lo_open=True)

    def _check_relations(self) -> None:
        for lo, hi in (("airspeed_min_m_s", "airspeed_max_m_s"), ("density_min_kg_m3", "density_max_kg_m3"),
                       ("scale_min", "scale_max")):
            if not getattr(self, lo) < getattr(self, hi):
                raise ParameterError(f"ScheduleParams.{lo} = {getattr(self, lo)!r}: expected a value below "
                                     f"{hi} = {getattr(self, hi)!r}")
        if self.fallback_s < self.stale_s:
            raise ParameterError(f"ScheduleParams.fallback_s = {self.fallback_s!r}: expected at least "
                                 f"stale_s = {self.stale_s!r}")

    def inside(self, airspeed_m_s: float, density_kg_m3: float) -> bool:
        return (self.airspeed_min_m_s <= airspeed_m_s <= self.airspeed_max_m_s
                and self.density_min_kg_m3 <= density_kg_m3 <= self.density_max_kg_m3)



class FlightConditionMonitor:
    """Airspeed and density samples in, the schedule point of each law tick out (module doc)."""

    def __init__(self, p: ScheduleParams, design_point: tuple[float, float]):
        self.p = p
        self.design_point = (float(design_point[0]), float(design_point[1]))
        self._design_log = (math.log(self.design_point[0]), math.log(self.design_point[1]))
        self._stale_ns = int(round(p.stale_s * 1e9))
        self._fallback_ns = int(round(p.fallback_s * 1e9))
        self.counts = {f"rejected_{r}": 0 for r in REASONS}
        self.counts.update(accepted=0, scheduled_ticks=0, holding_ticks=0, design_ticks=0, holds=0,
                           fallbacks=0, resumes=0, discarded_future=0)
        self.reset()

    def reset(self) -> None:
        """Forget every sample (the counters stay)."""
        self._last = {"airspeed": None, "density": None}      # (t_ns, value) of the last valid
        self._seen = {"airspeed": None, "density": None}      # t_ns of the last sample (valid or not)
        self.state = WAITING
        self._point_log: tuple[float, float] | None = None
        self._tick_ns: int | None = None
        self._valid_log: tuple[float, float] | None = None     # (ln V, ln rho) of the last valid pair
        self._pair_ns: int | None = None                        # its age: the older stamp
        self._pair_max_ns = 0                                   # and its newer stamp
        self._hold_ns: int | None = None                        # stamp of the last point scheduled
        self._hold_log: tuple[float, float] | None = None       # and the point
        self.age_ns: int | None = None

    # -- samples -------------------------------------------------------------------------
    def _sample(self, name: str, t_ns: int, value, lo: float, hi: float) -> str | None:
        if type(value) is not float:                                  # fast path: a float
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
                value = math.nan
            value = float(value)
        if type(t_ns) is not int:
            t_ns = int(t_ns) if isinstance(t_ns, np.integer) else None
        seen = self._seen[name]
        if t_ns is None or value - value != 0.0:                      # NaN or inf (or no stamp)
            reason = "nonfinite"
        elif seen is not None and t_ns < seen:
            reason = "stamp"
        elif not lo <= value <= hi:
            reason = "envelope"
        else:
            self._seen[name] = t_ns
            self._last[name] = (t_ns, value)
            a, d = self._last["airspeed"], self._last["density"]
            if a is not None and d is not None:
                self._valid_log = (math.log(a[1]), math.log(d[1]))
                self._pair_ns, self._pair_max_ns = (a[0], d[0]) if a[0] <= d[0] else (d[0], a[0])
            self.counts["accepted"] += 1
            return None
        if reason != "stamp" and t_ns is not None:
            self._seen[name] = t_ns if seen is None else max(seen, t_ns)
        self.counts[f"rejected_{reason}"] += 1
        return reason

    def airspeed(self, t_ns: int, value_m_s: float) -> str | None:
        """A true-airspeed sample [m/s] of time ``t_ns``; None if taken, else the reason."""
        return self._sample("airspeed", t_ns, value_m_s, self.p.airspeed_min_m_s, self.p.airspeed_max_m_s)

    def density(self, t_ns: int, value_kg_m3: float) -> str | None:
        """An air-density sample [kg/m^3] of time ``t_ns``; None if taken, else the reason."""
        return self._sample("density", t_ns, value_kg_m3, self.p.density_min_kg_m3, self.p.density_max_kg_m3)

    # -- the point of a tick ---------------------------------------------------------------
    def point_log(self, t_ns: int) -> tuple[float, float]:
        """The schedule point (ln V, ln rho) of the law tick at ``t_ns`` (module doc)."""
        pair_ns, stale_ns = self._pair_ns, self._stale_ns
        if pair_ns is not None and self._pair_max_ns > t_ns + stale_ns:
            # stamped ahead of the law's clock by more than stale_s: a wrong time base;
            # the samples are dropped (so that later, correct ones are taken again)
            self.counts["discarded_future"] += 1
            self._last = {"airspeed": None, "density": None}
            self._seen = {"airspeed": None, "density": None}
            self._pair_ns = pair_ns = None
        if pair_ns is not None and t_ns - pair_ns <= stale_ns:
            state = SCHEDULED
            target = self._hold_log = self._valid_log
            self._hold_ns = pair_ns
        elif self._hold_ns is not None and t_ns - self._hold_ns <= self._fallback_ns:
            state, target = HOLDING, self._hold_log
        else:
            state = DESIGN if self._hold_ns is not None or self.state != WAITING else WAITING
            target = self._design_log
        self.age_ns = None if self._hold_ns is None else t_ns - self._hold_ns
        if state != self.state:
            self._transition(state)
        self.counts[_TICKS[state]] += 1
        last, pl = self._tick_ns, self._point_log
        if pl is None:
            pl = target
        elif pl != target and last is not None and t_ns > last:
            step = self.p.max_log_rate_per_s * (t_ns - last) * 1e-9
            dv, dr = target[0] - pl[0], target[1] - pl[1]
            dv = step if dv > step else (-step if dv < -step else dv)
            dr = step if dr > step else (-step if dr < -step else dr)
            pl = target if (dv == target[0] - pl[0] and dr == target[1] - pl[1]) else (pl[0] + dv, pl[1] + dr)
        self._point_log, self._tick_ns = pl, t_ns
        return pl

    def _transition(self, state: str) -> None:
        if state == HOLDING:
            self.counts["holds"] += 1
        elif state == DESIGN and self.state in (SCHEDULED, HOLDING):
            self.counts["fallbacks"] += 1
        elif state == SCHEDULED and self.state in (HOLDING, DESIGN):
            self.counts["resumes"] += 1
        self.state = state

    def point(self, t_ns: int) -> tuple[float, float]:
        """The schedule point (V [m/s], rho [kg/m^3]) of the law tick at ``t_ns``."""
        lv, lr = self.point_log(t_ns)
        return math.exp(lv), math.exp(lr)

    @property
    def current(self) -> tuple[float, float]:
        """The last schedule point given out (the design point before any)."""
        if self._point_log is None:
            return self.design_point
        return math.exp(self._point_log[0]), math.exp(self._point_log[1])

    def values(self) -> dict:
        """Counters and the current point for /diagnostics (nothing that does not exist yet)."""
        V, rho = self.current
        out = dict(state=self.state, airspeed_m_s=V, density_kg_m3=rho,
                   dynamic_pressure_Pa=dynamic_pressure_Pa(rho, V),
                   design_airspeed_m_s=self.design_point[0], design_density_kg_m3=self.design_point[1])
        if self.age_ns is not None:
            out["age_s"] = self.age_ns * 1e-9
        out.update(self.counts)
        return out

"""What a design must meet over the uncertainty set, and the number the search minimises.

Per run of the set (``evaluate``): 2 % settling time, rise time, overshoot, fin total
variation, pitch-rate energy above 1 Hz (``analysis.metrics``, the definitions of
docs/paper_reproduction.md) and 'settled' (inside +-2 % of the step over the last
``repro.studies.SS_WINDOW_S`` seconds); per point of the margin set (the nominal point
and the corners, or every point): gain, phase and delay margin of the linearized loop
(``analysis.margins``). The gain margin required is symmetric: the loop must stay stable
for a gain change by a factor g either way (upper margin >= g and lower margin <= 1/g).

Score of a design (smaller is better): the objective if every requirement holds; else
``INFEASIBLE`` + 100 x the sum over the requirements not met of v / (1 + v), v the
relative violation (each requirement counts at most 1, so one far-off bound does not drown
the others), plus the objective: the search is drawn towards the feasible region first,
then along the objective.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..core.params import ParameterError, Params, spec

OBJECTIVES = ("worst_settling_s", "mean_settling_s", "nominal_settling_s", "worst_overshoot_pct",
              "worst_fin_tv_rad", "worst_rate_energy")
INFEASIBLE = 1000.0
SRC = "dmpc-pitch tune (docs/tuning.md)"


@dataclass(frozen=True)
class RequirementParams(Params):
    """Requirements over the uncertainty set and the objective (module doc); 0 for a bound
    that is not required."""

    objective: str = spec("worst_settling_s", "", SRC, "what the search minimises over the set "
                          "(an unsettled run counts as the run's length)", choices=OBJECTIVES)
    max_overshoot_pct: float = spec(10.0, "%", SRC, "largest overshoot of any run (0: any)", lo=0.0)
    max_fin_tv_rad: float = spec(2.0, "rad", SRC, "largest fin total variation of any run (0: any)",
                                 lo=0.0)
    min_gain_margin: float = spec(2.0, "1", SRC, "smallest gain margin factor over the margin set "
                                  "(both ways; 0: not required)", lo=0.0, hi=1000.0)
    min_phase_margin_deg: float = spec(30.0, "deg", SRC, "smallest phase margin over the margin set "
                                       "(0: not required)", lo=0.0, hi=90.0)
    min_delay_margin_s: float = spec(0.015, "s", SRC, "smallest delay margin over the margin set "
                                     "(0: not required)", lo=0.0, hi=10.0)
    all_settled: bool = spec(True, "", SRC, "every run of the set settled (+-2 % over the last 5 s)")
    margins_on: str = spec("corners", "", SRC, "where the margins are required: 'corners' (the "
                           "nominal point and the box's corners) or 'all' (every point of the set)",
                           choices=("corners", "all"))

    def _check_relations(self) -> None:
        if 0.0 < self.min_gain_margin <= 1.0:
            raise ParameterError(f"RequirementParams.min_gain_margin = {self.min_gain_margin!r}: "
                                 "expected 0 (not required) or a factor above 1 (1 is the stability "
                                 "limit itself)")


@dataclass
class Summary:
    """A design's figures over a set of runs and margin points (module doc)."""

    runs: int
    settled: int
    linear_stable: int
    worst_settling_s: float          # inf if a run did not settle
    mean_settling_s: float
    nominal_settling_s: float
    worst_rise_s: float
    worst_overshoot_pct: float
    worst_fin_tv_rad: float
    worst_rate_energy: float
    worst_time_at_limit_s: float
    min_gain_margin: float
    min_phase_margin_deg: float
    min_delay_margin_s: float
    min_stability_margin: float
    margin_points: int
    duration_s: float

    def objective(self, name: str) -> float:
        if name == "worst_settling_s" and not math.isfinite(self.worst_settling_s):
            return self.duration_s
        return float(getattr(self, name))

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def violations(s: Summary, r: RequirementParams) -> dict[str, float]:
    """Relative violation of each requirement (0: met)."""
    v = {}
    if r.all_settled:
        v["settled"] = (s.runs - s.settled) / s.runs
    v["linear_stable"] = (s.runs - s.linear_stable) / s.runs
    if r.max_overshoot_pct > 0:
        v["overshoot"] = max(0.0, s.worst_overshoot_pct - r.max_overshoot_pct) / r.max_overshoot_pct
    if r.max_fin_tv_rad > 0:
        v["fin_tv"] = max(0.0, s.worst_fin_tv_rad - r.max_fin_tv_rad) / r.max_fin_tv_rad
    if r.min_gain_margin > 0:
        v["gain_margin"] = max(0.0, r.min_gain_margin - s.min_gain_margin) / r.min_gain_margin
    if r.min_phase_margin_deg > 0:
        v["phase_margin"] = max(0.0, r.min_phase_margin_deg - s.min_phase_margin_deg) / r.min_phase_margin_deg
    if r.min_delay_margin_s > 0:
        v["delay_margin"] = max(0.0, r.min_delay_margin_s - s.min_delay_margin_s) / r.min_delay_margin_s
    return {k: (x if math.isfinite(x) else 1.0) for k, x in v.items()}


def score(s: Summary, r: RequirementParams) -> tuple[float, bool, dict[str, float]]:
    """(score, feasible, violations) of a summary (module doc)."""
    v = violations(s, r)
    obj = s.objective(r.objective)
    obj = obj if math.isfinite(obj) else s.duration_s
    bad = sum(x / (1.0 + x) for x in v.values())        # each requirement counts at most 1
    if bad > 0.0:
        return INFEASIBLE + 100.0 * bad + min(obj, INFEASIBLE / 10), False, v
    return obj, True, v


def describe_violations(v: dict[str, float]) -> str:
    """Short text of the requirements not met."""
    bad = [f"{k} ({x:.2g})" for k, x in v.items() if x > 0]
    return ", ".join(bad) if bad else "none"

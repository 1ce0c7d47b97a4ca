"""One design over a set of plants: the batch runs, their metrics, the loop margins.

A ``Problem`` is what stays fixed during a search (the user's loop as a Scenario, the
controller kind, the plants of the set, which of them need margins, the run length and
the requirements). ``run_chunk`` is the unit of work that the scale-out sends to a worker:
one design, one chunk of plants -> per-run metrics (small arrays, not trajectories).
``evaluate`` runs every chunk of a problem for one design (in the calling process) and
summarises them (``requirements.Summary``).

Runs are the batch simulator with a plant per run (``sim.batch.simulate_plants``), the
controller designed once on the design's model; metrics are ``repro.studies.run_metrics``
(the reproduction's definitions) on the true pitch and rate; linear stability is the
closed-loop spectral radius of the linearized loop (no fin limit); margins are
``analysis.margins.fast_margins`` of L(z) = -C(z) P(z) at the point's plant (its extra delay
included, the controller's model delay unchanged).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..analysis.margins import (
    closed_loop_radius,
    fast_margins,
    feedback_part,
    law_controller,
    loop_transfer,
    plant_discrete,
    plant_matrices,
)
from ..config.scenario import Scenario
from ..core.params import ActuatorParams, RocketParams
from ..repro.studies import run_metrics
from ..sim.batch import simulate_plants
from .requirements import RequirementParams, Summary, score

KEEP = ("pitch_rad", "rate_rad_s", "command_rad")
METRICS = ("settling_time_s", "rise_time_s", "overshoot_pct", "total_variation_rad", "time_at_limit_s",
           "oscillation_energy", "settled", "radius")
MARGINS = ("gain_factor", "phase_margin_deg", "delay_margin_s", "stability_margin", "stable")


@dataclass(frozen=True)
class Chunk:
    """Plants of one unit of work: rockets, actuators and which need margins."""

    rockets: tuple[RocketParams, ...]
    actuators: tuple[ActuatorParams, ...]
    margins: tuple[bool, ...]


@dataclass(frozen=True)
class Problem:
    """What stays fixed while designs are evaluated (module doc)."""

    base: Scenario
    kind: str
    chunks: tuple[Chunk, ...]
    duration_s: float
    requirements: RequirementParams
    nominal_index: int = 0
    kinds: tuple[str, ...] = field(default=())      # 'nominal' / 'corner' / 'mc' per run

    @property
    def runs(self) -> int:
        return sum(len(c.rockets) for c in self.chunks)


def make_chunks(rockets, actuators, margin_mask, size: int) -> tuple[Chunk, ...]:
    """Fixed-size chunks in order (the same split whatever runs them: results to the bit)."""
    n = len(rockets)
    return tuple(Chunk(tuple(rockets[i:i + size]), tuple(actuators[i:i + size]),
                       tuple(bool(x) for x in margin_mask[i:i + size])) for i in range(0, n, size))


def symmetric_gain_factor(m: dict) -> float:
    """The gain change (factor, either way) the loop tolerates: min(GM, 1 / lower GM)."""
    if not m["closed_loop_stable"]:
        return 0.0
    low = m["lower_gain_margin"]
    return float(min(m["gain_margin"], 1.0 / low if low > 0 else math.inf))


def run_chunk(sc: Scenario, chunk: Chunk, duration_s: float) -> dict[str, np.ndarray]:
    """Metrics of every run of ``chunk`` under the design ``sc`` (the unit of scale-out work).

    A run that diverges to a non-finite value (a statically unstable rocket) stops the
    batch; every run of the chunk then counts as not settled (NaN metrics)."""
    try:
        with np.errstate(over="ignore", invalid="ignore"):
            r = simulate_plants(sc, chunk.rockets, chunk.actuators, duration_s=duration_s, fields=KEEP)
        rows = [run_metrics(r.t_s, r.pitch_rad[b], r.rate_rad_s[b], r.command_rad[b], sc)
                for b in range(r.runs)]
    except ValueError as exc:
        if "not finite" not in str(exc):
            raise
        rows = [run_metrics([0.0, 1.0], [np.nan, np.nan], [np.nan, np.nan], [0.0, 0.0], sc)
                for _ in chunk.rockets]
    out = {k: np.array([m[k] for m in rows], float) for k in METRICS if k != "radius"}
    ctrl = feedback_part(law_controller(sc.law().form))
    radius, marg = [], {k: [] for k in MARGINS}
    for b, (rocket, act) in enumerate(zip(chunk.rockets, chunk.actuators, strict=True)):
        radius.append(closed_loop_radius(plant_matrices(rocket, act, sc.sensor, sc.Ts_s), ctrl))
        if chunk.margins[b]:
            m = fast_margins(loop_transfer(plant_discrete(rocket, act, sc.sensor, sc.Ts_s), ctrl),
                             stable=radius[-1] < 1.0)
            vals = (symmetric_gain_factor(m), m["phase_margin_deg"] if m["closed_loop_stable"] else 0.0,
                    m["delay_margin_s"], m["stability_margin"], float(m["closed_loop_stable"]))
        else:
            vals = (math.nan,) * len(MARGINS)
        for k, v in zip(MARGINS, vals, strict=True):
            marg[k].append(v)
    out["radius"] = np.array(radius)
    out.update({k: np.array(v, float) for k, v in marg.items()})
    return out


def join(parts: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def summarise(table: dict[str, np.ndarray], duration_s: float, nominal_index: int = 0) -> Summary:
    """The Summary of a metrics table (every run; margins where computed)."""
    st = table["settling_time_s"]
    settled = table["settled"] > 0.5
    finite = np.isfinite(st) & settled
    has_m = np.isfinite(table["stable"])

    def mmin(k):
        v = table[k][has_m]
        return float(np.min(v)) if v.size else math.nan

    def worst(k):
        v = table[k]
        return float(np.max(v)) if np.all(np.isfinite(v)) else math.inf

    nominal = float(st[nominal_index]) if 0 <= nominal_index < st.size and finite[nominal_index] else math.inf
    return Summary(runs=int(st.size), settled=int(np.sum(settled)),
                   linear_stable=int(np.sum(table["radius"] < 1.0)),
                   worst_settling_s=float(np.max(st)) if np.all(finite) else math.inf,
                   mean_settling_s=float(np.mean(np.where(finite, st, duration_s))),
                   nominal_settling_s=nominal,
                   worst_rise_s=worst("rise_time_s"), worst_overshoot_pct=worst("overshoot_pct"),
                   worst_fin_tv_rad=worst("total_variation_rad"),
                   worst_rate_energy=worst("oscillation_energy"),
                   worst_time_at_limit_s=worst("time_at_limit_s"),
                   min_gain_margin=mmin("gain_factor"), min_phase_margin_deg=mmin("phase_margin_deg"),
                   min_delay_margin_s=mmin("delay_margin_s"), min_stability_margin=mmin("stability_margin"),
                   margin_points=int(np.sum(has_m)), duration_s=float(duration_s))


@dataclass
class Evaluation:
    """One design's result on a problem: its parameters, summary, score."""

    kind: str
    params: dict
    summary: Summary
    score: float
    feasible: bool
    violations: dict
    stage: str = "search"
    round: int = 1           # search round (search-set scores compare within a round only)

    def as_dict(self) -> dict:
        return dict(kind=self.kind, params=self.params, summary=self.summary.as_dict(), score=self.score,
                    feasible=self.feasible, violations=self.violations, stage=self.stage, round=self.round)


def evaluate_table(problem: Problem, params: dict, table: dict, stage: str = "search") -> Evaluation:
    s = summarise(table, problem.duration_s, problem.nominal_index)
    sc_, ok, v = score(s, problem.requirements)
    return Evaluation(problem.kind, params, s, sc_, ok, v, stage)

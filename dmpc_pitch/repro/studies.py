"""Closed-loop studies of the reproduction: corners, Monte Carlo, Tr/H sweep, discretization.

All runs are the offline loop (``sim.batch.simulate_batch``, the same semantics as
``sim.closed_loop.simulate``) with the fin limit; margins and linear stability come from
``analysis.margins`` (no fin limit). Metrics are computed on the true pitch Theta and
true pitch rate Q of the body (``analysis.metrics``).

Operational stability of a run ("settled"): every sample finite and the pitch inside
+-2 % of the step around the reference over the last ``SS_WINDOW_S`` seconds of the run.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..analysis.margins import (
    closed_loop_radius,
    feedback_part,
    law_controller,
    loop_margins,
    plant_matrices,
)
from ..analysis.metrics import OSCILLATION_CUTOFF_HZ, fin_metrics, oscillation_energy, step_metrics
from ..config.scenario import Scenario
from ..core.params import UNCERTAINTY_BOX, TimingParams
from ..sim.batch import simulate_batch

KINDS = ("dmpc", "compensator")
FACTORS = (UNCERTAINTY_BOX[0], 1.0, UNCERTAINTY_BOX[1])
CORNERS = tuple((a, d) for a in FACTORS for d in FACTORS)
SS_WINDOW_S = 5.0
FIELDS = ("pitch_rad", "rate_rad_s", "command_rad")
METRIC_KEYS = ("rise_time_s", "settling_time_s", "overshoot_pct", "ss_error", "total_variation_rad",
               "time_at_limit_s", "oscillation_energy", "settled")


class Progress:
    """Prints one line per stage with the elapsed time."""

    def __init__(self, enabled: bool = True):
        self.enabled = enabled
        self.t0 = time.perf_counter()

    def __call__(self, text: str) -> None:
        if self.enabled:
            print(f"[{time.perf_counter() - self.t0:6.1f} s] {text}", flush=True)


def with_controller(sc: Scenario, kind: str, Ts_s: float | None = None,
                    physics_dt_s: float | None = None) -> Scenario:
    """The scenario with another controller (and sample time / physics step)."""
    sc = sc.with_(loop=sc.loop.replace(controller=kind))
    if Ts_s is not None or physics_dt_s is not None:
        sc = sc.with_(timing=TimingParams(rate_hz=1.0 / (Ts_s or sc.Ts_s),
                                          physics_rate_hz=1.0 / (physics_dt_s or sc.timing.dt_s)))
    return sc


# --------------------------------------------------------------------------------------
# Metrics of runs
# --------------------------------------------------------------------------------------
def run_metrics(t_s, pitch_rad, rate_rad_s, command_rad, sc: Scenario) -> dict:
    """Step, fin and oscillation metrics of one run (reference step of the scenario)."""
    pitch, rate, cmd = (np.asarray(x, float) for x in (pitch_rad, rate_rad_s, command_rad))
    if not (np.all(np.isfinite(pitch)) and np.all(np.isfinite(rate))):
        return dict(rise_time_s=math.nan, settling_time_s=math.nan, overshoot_pct=math.nan,
                    ss_error=math.nan, total_variation_rad=math.nan, time_at_limit_s=math.nan,
                    oscillation_energy=math.nan, settled=False)
    ref = sc.reference
    m = step_metrics(t_s, pitch, ref.amplitude_rad, 0.0, ref.start_s, ss_window_s=SS_WINDOW_S)
    f = fin_metrics(t_s, cmd, sc.actuator.limit_rad)
    return dict(rise_time_s=m["rise_time_s"], settling_time_s=m["settling_time_s"],
                overshoot_pct=m["overshoot_pct"], ss_error=m["ss_error"],
                total_variation_rad=f["total_variation_rad"], time_at_limit_s=f["time_at_limit_s"],
                oscillation_energy=oscillation_energy(t_s, rate, OSCILLATION_CUTOFF_HZ),
                settled=bool(m["settled"]))


def batch_metrics(sc: Scenario, a, d, duration_s=None):
    """simulate_batch over the factors, and the metrics of every run."""
    r = simulate_batch(sc, a, d, duration_s=duration_s, fields=FIELDS)
    mets = [run_metrics(r.t_s, r.pitch_rad[b], r.rate_rad_s[b], r.command_rad[b], sc) for b in range(r.runs)]
    return r, mets


def table_of(mets: list[dict]) -> dict:
    """Metrics as arrays keyed like METRIC_KEYS."""
    return {k: np.array([m[k] for m in mets], dtype=float) for k in METRIC_KEYS}


# --------------------------------------------------------------------------------------
# The nine corners
# --------------------------------------------------------------------------------------
def corner_study(base: Scenario, progress: Progress, margins_too: bool = True) -> dict:
    """Both controllers at the nine corners: runs, metrics, margins."""
    a = np.array([c[0] for c in CORNERS])
    d = np.array([c[1] for c in CORNERS])
    out = {}
    for kind in KINDS:
        sc = with_controller(base, kind)
        res, mets = batch_metrics(sc, a, d)
        margs = [loop_margins(sc, kind, ca, cd) for ca, cd in CORNERS] if margins_too else None
        out[kind] = dict(result=res, metrics=mets, margins=margs)
        progress(f"corners: {kind} ({len(CORNERS)} runs{' + margins' if margins_too else ''})")
    return out


# --------------------------------------------------------------------------------------
# Monte Carlo over the +-40 % box
# --------------------------------------------------------------------------------------
def feedback_controller(sc: Scenario, kind: str):
    """The scenario's controller as a linear [pitch, rate] -> u system (designed once)."""
    return feedback_part(law_controller(with_controller(sc, kind).law().form))


def sampled_plants(sc: Scenario, a, d) -> list:
    """plant_matrices per sample of the factors."""
    return [plant_matrices(sc.rocket.varied(float(x), float(y)), sc.actuator, sc.sensor, sc.Ts_s)
            for x, y in zip(a, d, strict=True)]


def linear_radius(sc: Scenario, kind: str, a, d, plants=None) -> np.ndarray:
    """Closed-loop spectral radius (no fin limit) per sample; controller designed once."""
    C = feedback_controller(sc, kind)
    plants = sampled_plants(sc, a, d) if plants is None else plants
    return np.array([closed_loop_radius(p, C) for p in plants])


@dataclass
class MonteCarlo:
    """Samples of the box, per controller: metrics table and linear stability."""

    a: np.ndarray
    d: np.ndarray
    seed: int
    rho_kg_m3: float
    tables: dict = field(default_factory=dict)      # kind -> table_of(metrics)
    radius: dict = field(default_factory=dict)      # kind -> spectral radius per sample

    def settled_share(self, kind: str) -> float:
        return float(np.mean(self.tables[kind]["settled"] > 0.5))

    def linear_stable_share(self, kind: str) -> float:
        return float(np.mean(self.radius[kind] < 1.0))


def monte_carlo(base: Scenario, n: int, seed: int, progress: Progress) -> MonteCarlo:
    rng = np.random.default_rng(seed)
    a = rng.uniform(*UNCERTAINTY_BOX, n)
    d = rng.uniform(*UNCERTAINTY_BOX, n)
    mc = MonteCarlo(a=a, d=d, seed=seed, rho_kg_m3=base.rocket.rho_kg_m3)
    plants = sampled_plants(base, a, d)
    for kind in KINDS:
        sc = with_controller(base, kind)
        _r, mets = batch_metrics(sc, a, d)
        mc.tables[kind] = table_of(mets)
        mc.radius[kind] = linear_radius(sc, kind, a, d, plants)
        progress(f"Monte Carlo rho = {base.rocket.rho_kg_m3:g}: {kind}, {n} runs, "
                 f"settled {100 * mc.settled_share(kind):.1f} %")
    return mc


# --------------------------------------------------------------------------------------
# Tr / H sweep (docs/paper_gaps.md, gap 7)
# --------------------------------------------------------------------------------------
def tr_h_sweep(base: Scenario, Trs, Hs, progress: Progress) -> list[dict]:
    """DMPC at each (Tr, H): nominal metrics and margins, corners settled / linearly stable."""
    a = np.array([c[0] for c in CORNERS])
    d = np.array([c[1] for c in CORNERS])
    nominal = CORNERS.index((1.0, 1.0))
    rows = []
    for H in Hs:
        for Tr in Trs:
            sc = with_controller(base.with_(dmpc=base.dmpc.replace(Tr_s=float(Tr), H=int(H))), "dmpc")
            _r, mets = batch_metrics(sc, a, d)
            t = table_of(mets)
            rad = linear_radius(sc, "dmpc", a, d)
            rows.append(dict(Tr_s=float(Tr), H=int(H), nominal=mets[nominal],
                             margins=loop_margins(sc, "dmpc"),
                             corners_settled=int(np.sum(t["settled"] > 0.5)),
                             corners_linear_stable=int(np.sum(rad < 1.0)),
                             unstable_corners=[c for c, x in zip(CORNERS, rad, strict=True) if x >= 1.0],
                             nominal_radius=float(rad[nominal]),
                             worst_settling_s=float(np.max(t["settling_time_s"])) if np.all(
                                 np.isfinite(t["settling_time_s"])) else math.nan,
                             worst_oscillation=float(np.max(t["oscillation_energy"])),
                             worst_time_at_limit_s=float(np.max(t["time_at_limit_s"]))))
        progress(f"Tr/H sweep: H = {H}, {len(Trs)} values of Tr")
    return rows


# --------------------------------------------------------------------------------------
# Compensator discretization
# --------------------------------------------------------------------------------------
CONTINUOUS_TS_S = 0.001


def compensator_variants(base: Scenario, progress: Progress, duration_s: float | None = None) -> list[dict]:
    """Nominal compensator: ZOH, Tustin, FOH at Ts, and a near-continuous one at 1 ms."""
    rows = []
    variants = [("zoh", base.Ts_s), ("tustin", base.Ts_s), ("foh", base.Ts_s),
                ("continuous", CONTINUOUS_TS_S)]
    for name, Ts in variants:
        method = "tustin" if name == "continuous" else name
        sc = base.with_(compensator=base.compensator.replace(discretization=method))
        sc = with_controller(sc, "compensator", Ts_s=Ts,
                             physics_dt_s=min(base.timing.dt_s, CONTINUOUS_TS_S))
        r, mets = batch_metrics(sc, [1.0], [1.0], duration_s)
        rows.append(dict(name=name, Ts_s=Ts, metrics=mets[0], margins=loop_margins(sc, "compensator"),
                         t_s=r.t_s, pitch_rad=r.pitch_rad[0], command_rad=r.command_rad[0]))
    progress("compensator discretization: zoh, tustin, foh, continuous (1 ms)")
    return rows


def default_scenario(physics_dt_s: float = 0.001) -> Scenario:
    return Scenario(timing=TimingParams(physics_rate_hz=1.0 / physics_dt_s))

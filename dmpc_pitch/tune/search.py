"""The search: design spaces of both controllers, scipy's differential evolution over them,
verification on the whole uncertainty set.

Design spaces (``SearchParams``; the compensator's discretization and the DMPC's model
delay and readings stay those of the user's files):

- DMPC: x = [log10 Tr, H, design CLalpha factor, design CLdelta factor, design rho
  factor, design airspeed factor, log10 Tf]: the reference-model time, the coincidence
  horizon (an integer), the rocket the DMPC is designed on (the files' model with these
  factors: the design need not be the nominal model; density and airspeed move its
  short-period damping, which the internal model keeps as a closed-loop pole, docs/tuning.md),
  the model-error filter's time constant (below log10 Ts the filter is off), and the
  estimator's poles, x += [log10 omega_e, zeta_e] (``core.estimator``, mode 'poles'; below
  the low end of the omega range the estimator is off, the paper's eq. (19));
- compensator: x = [Kp, Kr, log10 wf, zf] of eq. (23)-(24).

Procedure (``tune``), per controller:

1. search set: the nominal point, the box's corners and ``search_samples`` Monte Carlo
   points (its own seed), runs of ``search_duration_s``;
2. ``scipy.optimize.differential_evolution`` (seeded, deferred updating so that a whole
   generation is evaluated at once: that is what the scale-out spreads over workers;
   the paper's design is a member of the first generation), minimising the score of
   ``requirements`` over the search set;
3. verification: the best ``verify_top`` distinct designs on the whole set (the user's
   ``samples`` Monte Carlo points, runs as long as the files' reference profile);
   the best verified feasible one is chosen;
4. if none is feasible there, the verification runs that failed worst (up to
   ``add_per_round``) join the search set and the search goes on from its last
   generation, up to ``rounds`` rounds (the scenario approach to robust design).

Every evaluated design is kept (``History``): the Pareto front and the report come from
it, and Ctrl-C (KeyboardInterrupt) ends the search with what was found so far.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.optimize

from ..config.scenario import Scenario
from ..core.decomposition import DecompositionError
from ..core.dmpc import DMPCDesignError
from ..core.params import ParameterError, Params, spec
from .evaluate import Evaluation, Problem, evaluate_table, join, make_chunks, run_chunk
from .requirements import RequirementParams
from .uncertainty import SampleSet, UncertaintyParams, plants, sample_set

SRC = "dmpc-pitch tune (docs/tuning.md)"


def _rng(default, unit, doc, lo=None, hi=None):
    return spec(default, unit, SRC, doc, lo=lo, hi=hi)


@dataclass(frozen=True)
class SearchParams(Params):
    """Design spaces, the optimiser's budget and the search set (module doc)."""

    Tr_s: tuple = _rng((0.05, 10.0), "s", "range of the DMPC's reference-model time Tr", lo=1e-3)
    H: tuple = _rng((1.0, 40.0), "samples", "range of the coincidence horizon H", lo=1.0, hi=10000.0)
    design_CLalpha_factor: tuple = _rng((0.4, 1.6), "1", "range of the CLalpha factor of the model "
                                        "the DMPC is designed on", lo=0.01, hi=10.0)
    design_CLdelta_factor: tuple = _rng((0.4, 1.6), "1", "range of the CLdelta factor of that model",
                                        lo=0.01, hi=10.0)
    design_rho_factor: tuple = _rng((0.5, 1.6), "1", "range of the factor on the air density of that "
                                    "model", lo=0.01, hi=10.0)
    design_u_factor: tuple = _rng((0.5, 2.0), "1", "range of the factor on the airspeed of that model",
                                  lo=0.01, hi=10.0)
    model_error_filter_s: tuple = _rng((0.0, 5.0), "s", "range of the model-error filter's time "
                                       "constant Tf (the search may also turn it off)", lo=0.0, hi=100.0)
    estimator_omega_rad_s: tuple = _rng((0.3, 30.0), "rad/s", "range of the DMPC estimator's pole "
                                        "frequency (the search may also turn the estimator off)",
                                        lo=1e-3, hi=1000.0)
    estimator_zeta: tuple = _rng((0.3, 1.5), "1", "range of the DMPC estimator's pole damping",
                                 lo=0.01, hi=10.0)
    Kp: tuple = _rng((-8.0, -0.2), "rad/rad", "range of the compensator's Kp")
    Kr: tuple = _rng((-3.0, -0.02), "rad/(rad/s)", "range of the compensator's Kr")
    omega_f_rad_s: tuple = _rng((6.0, 300.0), "rad/s", "range of the rate filter's wf", lo=0.01)
    zeta_f: tuple = _rng((0.3, 1.5), "1", "range of the rate filter's damping zf", lo=0.01)
    popsize: int = spec(10, "", SRC, "population per search dimension (scipy differential_evolution)",
                        lo=1, hi=1000)
    maxiter: int = spec(12, "", SRC, "generations per round", lo=0, hi=100000)
    tol: float = spec(0.0, "1", SRC, "relative convergence tolerance of the optimiser (0: every "
                      "generation runs; penalised scores make a relative tolerance stop early)", lo=0.0)
    optimizer_seed: int = spec(1, "", SRC, "seed of the optimiser", lo=0)
    search_samples: int = spec(24, "samples", SRC, "Monte Carlo points in the search set (plus the "
                               "nominal point and the corners)", lo=0, hi=100000)
    search_seed: int = spec(7, "", SRC, "seed of the search set's Monte Carlo points", lo=0)
    search_duration_s: float = spec(15.0, "s", SRC, "length of a search run (the settled check "
                                    "needs more than 5 s)", lo=5.0, lo_open=True, hi=1000.0)
    verify_top: int = spec(3, "", SRC, "best designs of a round verified on the whole set", lo=1, hi=100)
    rounds: int = spec(2, "", SRC, "search rounds (failed verification runs join the search set)",
                       lo=1, hi=20)
    add_per_round: int = spec(12, "samples", SRC, "verification runs added to the search set per round",
                              lo=1, hi=10000)
    chunk_runs: int = spec(50, "runs", SRC, "runs per unit of work (a Dask task); the split is fixed, "
                           "so results do not depend on where the chunks run", lo=1, hi=100000)

    def _check_relations(self) -> None:
        for name in ("Tr_s", "H", "design_CLalpha_factor", "design_CLdelta_factor", "design_rho_factor",
                     "design_u_factor", "model_error_filter_s", "estimator_omega_rad_s", "estimator_zeta",
                     "Kp", "Kr", "omega_f_rad_s", "zeta_f"):
            r = getattr(self, name)
            if len(r) != 2 or not r[0] < r[1]:
                raise ParameterError(f"SearchParams.{name} = {list(r)!r}: expected [low, high] "
                                     "with low < high")


# --------------------------------------------------------------------------------------
# Design spaces: vector <-> scenario
# --------------------------------------------------------------------------------------
DIGITS = 6


def _sig(v: float) -> float:
    return float(f"{v:.{DIGITS}g}")


@dataclass(frozen=True)
class Space:
    """One controller's design space: bounds of x, integrality, x -> (params, scenario)."""

    kind: str
    names: tuple[str, ...]
    bounds: tuple[tuple[float, float], ...]
    integrality: tuple[bool, ...]
    Ts_s: float
    model_rho_kg_m3: float = 1.225      # the files' design model (the factors multiply these)
    model_u_m_s: float = 75.0
    estimator_off_below: float = -math.inf   # log10 omega_e below which the estimator is off

    def params(self, x) -> dict:
        """The design's parameters (YAML names and values) of the vector x, each rounded to
        ``DIGITS`` significant digits (the values evaluated are the values written)."""
        x = [float(v) for v in x]
        if self.kind == "dmpc":
            log_tr, H, a, d, rf, uf, log_tf, log_we, ze = x
            Tf = 10.0 ** log_tf if log_tf >= math.log10(self.Ts_s) else 0.0
            on = log_we >= self.estimator_off_below
            return dict(Tr_s=_sig(10.0 ** log_tr), H=int(round(H)), design_CLalpha_factor=_sig(a),
                        design_CLdelta_factor=_sig(d), design_rho_kg_m3=_sig(self.model_rho_kg_m3 * rf),
                        design_u_m_s=_sig(self.model_u_m_s * uf), model_error_filter_s=_sig(Tf),
                        estimator_omega_rad_s=_sig(10.0 ** log_we) if on else 0.0,
                        estimator_zeta=_sig(ze))
        Kp, Kr, log_wf, zf = x
        return dict(Kp=_sig(Kp), Kr=_sig(Kr), omega_f_rad_s=_sig(10.0 ** log_wf), zeta_f=_sig(zf))

    def vector(self, params: dict) -> np.ndarray:
        """The vector of a design's parameters, clipped into the bounds."""
        if self.kind == "dmpc":
            tf = params["model_error_filter_s"]
            we = params.get("estimator_omega_rad_s", 0.0)
            x = [math.log10(params["Tr_s"]), params["H"], params["design_CLalpha_factor"],
                 params["design_CLdelta_factor"], params["design_rho_kg_m3"] / self.model_rho_kg_m3,
                 params["design_u_m_s"] / self.model_u_m_s, math.log10(tf) if tf > 0 else self.bounds[6][0],
                 math.log10(we) if we > 0 else self.bounds[7][0], params.get("estimator_zeta", 0.7)]
        else:
            x = [params["Kp"], params["Kr"], math.log10(params["omega_f_rad_s"]), params["zeta_f"]]
        lo, hi = np.array(self.bounds).T
        return np.clip(np.array(x, float), lo, hi)


def space_of(kind: str, p: SearchParams, Ts_s: float, base: Scenario | None = None) -> Space:
    """The design space of ``kind``; the DMPC's density and airspeed factors multiply the
    design model of ``base`` (default: the paper's rocket)."""
    if kind == "dmpc":
        model = (base or Scenario()).nominal_design_rocket()
        tf_hi = max(p.model_error_filter_s[1], 2 * Ts_s)
        tf_lo = math.log10(p.model_error_filter_s[0]) if p.model_error_filter_s[0] > 0 \
            else math.log10(Ts_s) - 0.5
        we_lo, we_hi = (math.log10(v) for v in p.estimator_omega_rad_s)
        return Space("dmpc", ("log10 Tr", "H", "design CLalpha factor", "design CLdelta factor",
                              "design rho factor", "design airspeed factor", "log10 Tf",
                              "log10 estimator omega", "estimator zeta"),
                     ((math.log10(p.Tr_s[0]), math.log10(p.Tr_s[1])), tuple(p.H),
                      tuple(p.design_CLalpha_factor), tuple(p.design_CLdelta_factor),
                      tuple(p.design_rho_factor), tuple(p.design_u_factor), (tf_lo, math.log10(tf_hi)),
                      (we_lo - 0.3, we_hi), tuple(p.estimator_zeta)),
                     (False, True, False, False, False, False, False, False, False), Ts_s,
                     model_rho_kg_m3=model.rho_kg_m3, model_u_m_s=model.u_m_s, estimator_off_below=we_lo)
    return Space("compensator", ("Kp", "Kr", "log10 wf", "zf"),
                 (tuple(p.Kp), tuple(p.Kr), (math.log10(p.omega_f_rad_s[0]), math.log10(p.omega_f_rad_s[1])),
                  tuple(p.zeta_f)), (False,) * 4, Ts_s)


def design_scenario(base: Scenario, kind: str, params: dict) -> Scenario:
    """The user's loop with the design's parameters (ParameterError / DMPCDesignError)."""
    sc = base.with_(loop=base.loop.replace(controller=kind))
    if kind == "dmpc":
        model = base.nominal_design_rocket()
        model = model.replace(CLalpha_factor=params["design_CLalpha_factor"],
                              CLdelta_factor=params["design_CLdelta_factor"],
                              rho_kg_m3=params["design_rho_kg_m3"], u_m_s=params["design_u_m_s"])
        return sc.with_(dmpc=base.dmpc.replace(Tr_s=params["Tr_s"], H=params["H"],
                                               model_error_filter_s=params["model_error_filter_s"],
                                               **estimator_fields(params)),
                        design_rocket=model, dmpc_design=None)
    return sc.with_(compensator=base.compensator.replace(**params))


def estimator_fields(params: dict) -> dict:
    """The DMPCParams estimator fields of a design's parameters (omega 0: off)."""
    we = float(params.get("estimator_omega_rad_s", 0.0))
    if we <= 0.0:
        return dict(estimator="none")
    return dict(estimator="poles", estimator_omega_rad_s=we, estimator_zeta=float(params["estimator_zeta"]))


def base_params(base: Scenario, kind: str) -> dict:
    """The files' own design (the paper's, for the shipped configuration) as parameters."""
    if kind == "dmpc":
        m = base.nominal_design_rocket()
        on = base.dmpc.estimator == "poles"
        return dict(Tr_s=base.dmpc.Tr_s, H=base.dmpc.H, design_CLalpha_factor=m.CLalpha_factor,
                    design_CLdelta_factor=m.CLdelta_factor, design_rho_kg_m3=m.rho_kg_m3,
                    design_u_m_s=m.u_m_s, model_error_filter_s=base.dmpc.model_error_filter_s,
                    estimator_omega_rad_s=base.dmpc.estimator_omega_rad_s if on else 0.0,
                    estimator_zeta=base.dmpc.estimator_zeta)
    c = base.compensator
    return dict(Kp=c.Kp, Kr=c.Kr, omega_f_rad_s=c.omega_f_rad_s, zeta_f=c.zeta_f)


# --------------------------------------------------------------------------------------
# Problems and their evaluation through a pool
# --------------------------------------------------------------------------------------
def make_problem(base: Scenario, kind: str, s: SampleSet, duration_s: float, req: RequirementParams,
                 chunk_runs: int) -> Problem:
    rockets, acts = plants(s, base.rocket, base.actuator, base.timing.dt_s)
    mask = np.ones(len(s), bool) if req.margins_on == "all" else np.isin(s.kind, ("nominal", "corner"))
    return Problem(base=base, kind=kind, chunks=make_chunks(rockets, acts, mask, chunk_runs),
                   duration_s=float(duration_s), requirements=req, nominal_index=max(s.nominal_index, 0),
                   kinds=tuple(s.kind))


def evaluate_design(problem: Problem, params: dict, stage: str = "search") -> Evaluation:
    """Every chunk of ``problem`` for one design, in this process (a search task)."""
    try:
        sc = design_scenario(problem.base, problem.kind, params)
        sc.law()
    except (ParameterError, DMPCDesignError, DecompositionError) as exc:
        return failed(problem, params, str(exc), stage)
    table = join([run_chunk(sc, c, problem.duration_s) for c in problem.chunks])
    return evaluate_table(problem, params, table, stage)


def _chunk_task(shared, item):
    """Dask/pool task: (problem, (params, chunk index)) -> metrics table of that chunk."""
    params, i = item
    sc = design_scenario(shared.base, shared.kind, params)
    return run_chunk(sc, shared.chunks[i], shared.duration_s)


def _design_task(shared, params):
    return evaluate_design(shared, params)


def failed(problem: Problem, params: dict, why: str, stage: str) -> Evaluation:
    """An Evaluation for a design that cannot even be built (score: infeasible, worst)."""
    from .requirements import INFEASIBLE, Summary

    nan = math.nan
    s = Summary(runs=problem.runs, settled=0, linear_stable=0, worst_settling_s=math.inf,
                mean_settling_s=problem.duration_s, nominal_settling_s=math.inf, worst_rise_s=math.inf,
                worst_overshoot_pct=math.inf, worst_fin_tv_rad=math.inf, worst_rate_energy=math.inf,
                worst_time_at_limit_s=math.inf, min_gain_margin=nan, min_phase_margin_deg=nan,
                min_delay_margin_s=nan, min_stability_margin=nan, margin_points=0,
                duration_s=problem.duration_s)
    return Evaluation(problem.kind, params, s, 2 * INFEASIBLE, False, {"design": 1.0, "why": why}, stage)


def verify(pool, problem: Problem, params: dict, stage: str = "verify") -> tuple[Evaluation, dict]:
    """One design on a (large) problem, its chunks spread over the pool: (evaluation, table)."""
    try:
        design_scenario(problem.base, problem.kind, params).law()
    except (ParameterError, DMPCDesignError, DecompositionError) as exc:
        return failed(problem, params, str(exc), stage), {}
    parts = pool.map(_chunk_task, [(params, i) for i in range(len(problem.chunks))], shared=problem)
    table = join(parts)
    return evaluate_table(problem, params, table, stage), table


# --------------------------------------------------------------------------------------
# The search
# --------------------------------------------------------------------------------------
@dataclass
class History:
    """Every evaluation of a controller's search, in order."""

    evaluations: list[Evaluation] = field(default_factory=list)
    verified: list[Evaluation] = field(default_factory=list)
    chosen: Evaluation | None = None
    chosen_table: dict | None = None
    interrupted: bool = False
    rounds_done: int = 0
    wall_s: float = 0.0
    without_estimator: Evaluation | None = None    # DMPC: the best design with the estimator off

    def best(self, n: int = 1, feasible_only: bool = False, rnd: int | None = None) -> list[Evaluation]:
        """The ``n`` best distinct designs (of search round ``rnd``, default the last)."""
        rnd = max((e.round for e in self.evaluations), default=1) if rnd is None else rnd
        seen, out = set(), []
        for e in sorted((e for e in self.evaluations if e.round == rnd), key=lambda e: e.score):
            key = tuple(sorted((k, round(v, 6) if isinstance(v, float) else v) for k, v in e.params.items()))
            if key in seen or (feasible_only and not e.feasible):
                continue
            seen.add(key)
            out.append(e)
            if len(out) == n:
                break
        return out


def search_round(pool, problem: Problem, space: Space, sp: SearchParams, history: History,
                 x0: np.ndarray | None, init, progress: Callable[[str], None], label: str, rnd: int = 1):
    """One differential-evolution run over ``problem``; returns the final population."""
    gen = [0]
    mine: list[Evaluation] = []

    def workers(_func, xs):
        xs = [np.asarray(x, float) for x in xs]
        params = [space.params(x) for x in xs]
        evs = pool.map(_design_task, params, shared=problem)
        for e in evs:
            e.round = rnd
        history.evaluations.extend(evs)
        mine.extend(evs)
        return [e.score for e in evs]

    def callback(intermediate_result):
        gen[0] += 1
        best = min(mine, key=lambda e: e.score)
        feas = sum(e.feasible for e in mine)
        progress(f"{label}: generation {gen[0]}/{sp.maxiter}, {len(mine)} designs "
                 f"evaluated ({feas} feasible on the search set), best score {best.score:.3f} "
                 f"({_short(best)})")

    res = scipy.optimize.differential_evolution(
        lambda x: 0.0, space.bounds, maxiter=sp.maxiter, popsize=sp.popsize, tol=sp.tol,
        rng=sp.optimizer_seed, callback=callback, polish=False, init=init, updating="deferred",
        workers=workers, x0=x0, integrality=list(space.integrality))
    return getattr(res, "population", None)


def _short(e: Evaluation) -> str:
    p = ", ".join(f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}" for k, v in e.params.items())
    s = e.summary
    return f"{p}; worst settling {s.worst_settling_s:.2f} s, {s.settled}/{s.runs} settled"


def tune_controller(pool, base: Scenario, kind: str, unc: UncertaintyParams, req: RequirementParams,
                    sp: SearchParams, full_duration_s: float, progress: Callable[[str], None],
                    full_set: SampleSet | None = None) -> History:
    """Steps 1-4 of the module doc for one controller; KeyboardInterrupt ends it early with
    ``history.interrupted`` set (what was found so far is kept)."""
    t0 = time.perf_counter()
    history = History()
    space = space_of(kind, sp, base.Ts_s, base)
    search_unc = unc.replace(seed=sp.search_seed)
    search_set = sample_set(search_unc, samples=sp.search_samples)
    full_set = full_set if full_set is not None else sample_set(unc)
    full = make_problem(base, kind, full_set, full_duration_s, req, sp.chunk_runs)
    x0 = space.vector(base_params(base, kind))
    init = "latinhypercube"
    try:
        for rnd in range(1, sp.rounds + 1):
            problem = make_problem(base, kind, search_set, sp.search_duration_s, req, sp.chunk_runs)
            label = f"{kind} round {rnd}"
            progress(f"{label}: search set of {len(search_set)} runs x {sp.search_duration_s:g} s, "
                     f"{len(space.bounds)} parameters, population {sp.popsize * len(space.bounds)}")
            pop = search_round(pool, problem, space, sp, history, x0 if rnd == 1 else None, init,
                               progress, label, rnd)
            history.rounds_done = rnd
            if pop is not None and len(pop) >= 5:
                init = pop
            tops = history.best(sp.verify_top, rnd=rnd)
            worst_runs = None
            for e in tops:
                ev, table = verify(pool, full, e.params)
                history.verified.append(ev)
                progress(f"{label}: verified on {full.runs} runs x {full_duration_s:g} s: "
                         f"{'feasible' if ev.feasible else 'NOT feasible'} ({_short(ev)})")
                if ev.feasible and (history.chosen is None or ev.score < history.chosen.score):
                    history.chosen, history.chosen_table = ev, table
                if worst_runs is None and table:
                    worst_runs = _worst_runs(table, full_set, sp.add_per_round)
            if history.chosen is not None or rnd == sp.rounds:
                break
            if worst_runs is None or not len(worst_runs):
                break
            search_set = search_set.concat(full_set.take(worst_runs))
            progress(f"{label}: no verified design meets the requirements; {len(worst_runs)} failing "
                     "runs join the search set")
    except KeyboardInterrupt:
        history.interrupted = True
        progress(f"{kind}: interrupted; keeping the {len(history.evaluations)} designs evaluated so far")
    if history.chosen is None:
        cands = history.verified or history.best(1)
        if cands:
            history.chosen = min(cands, key=lambda e: e.score)
    if kind == "dmpc" and not history.interrupted and history.chosen is not None \
            and estimator_fields(history.chosen.params)["estimator"] != "none":
        off = [e for e in history.evaluations if e.round == history.rounds_done and e.stage == "search"
               and estimator_fields(e.params)["estimator"] == "none"]
        if off:             # the same search's best without the estimator, for the comparison
            best_off = min(off, key=lambda e: e.score)
            history.without_estimator, _ = verify(pool, full, best_off.params)
            progress(f"{kind}: best design without the estimator, verified on {full.runs} runs: "
                     f"{'feasible' if history.without_estimator.feasible else 'NOT feasible'} "
                     f"({_short(history.without_estimator)})")
    history.wall_s = time.perf_counter() - t0
    return history


def _worst_runs(table: dict, s: SampleSet, n: int) -> np.ndarray:
    """Indices of the runs that failed worst: not settled, then by settling time."""
    st = np.where(np.isfinite(table["settling_time_s"]) & (table["settled"] > 0.5),
                  table["settling_time_s"], np.inf)
    bad = (table["settled"] < 0.5) | (table["radius"] >= 1.0)
    order = np.lexsort((-np.nan_to_num(st, posinf=1e9), ~bad))
    order = [i for i in order if s.kind[i] == "mc"]
    return np.array(order[:n], int)

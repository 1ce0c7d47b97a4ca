"""The tuning report: Markdown and PNG plots, written by ``dmpc-pitch tune``.

- the uncertainty set, the requirements and the search budget, and the command;
- per controller: the files' design (the paper's, for the shipped configuration) and the
  tuned one over the whole set (settled, linearly stable, worst-case step metrics, fin use,
  oscillation, the smallest margins), the search's course;
- the Pareto front of speed (worst-case 2 % settling over the search set) against
  worst-case robustness (the smallest stability margin min |1 + L| over the margin set:
  the distance of the loop to -1, which bounds both the gain and the phase margin)
  among every design evaluated, with the chosen points;
- the paper's three claims (faster, less oscillation, more robust) judged again between the
  two tuned designs: both tuned against the same requirements over the same set.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .uncertainty import DIMENSIONS

FIG_DIR = "figures"


def _f(x, nd: int = 2, unit: str = "") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.{nd}f}{unit}"


def _g(x) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.3g}"


def pareto(points: list[tuple[float, float]]) -> list[int]:
    """Indices of the non-dominated points (minimise x, maximise y), by increasing x."""
    order = sorted(range(len(points)), key=lambda i: (points[i][0], -points[i][1]))
    front, best_y = [], -math.inf
    for i in order:
        if points[i][1] > best_y:
            front.append(i)
            best_y = points[i][1]
    return front


def _front_data(history):
    last = max((e.round for e in history.evaluations), default=1)
    evs = [e for e in history.evaluations if e.stage == "search" and e.round == last
           and math.isfinite(e.summary.worst_settling_s)
           and math.isfinite(e.summary.min_stability_margin)]
    pts = [(e.summary.worst_settling_s, e.summary.min_stability_margin) for e in evs]
    return evs, pts, pareto(pts)


def _plot_pareto(results, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    colors = {"dmpc": "tab:blue", "compensator": "tab:red"}
    for k, r in results.items():
        h = r["history"]
        if h is None:
            continue
        evs, pts, front = _front_data(h)
        if pts:
            xy = np.array(pts)
            ax.scatter(xy[:, 0], xy[:, 1], s=8, color=colors[k], alpha=0.25, label=f"{k}: designs evaluated")
            f = xy[front]
            ax.step(f[:, 0], f[:, 1], where="post", color=colors[k], lw=1.5, label=f"{k}: Pareto front")
        c = h.chosen
        if c is not None:
            key = c.params
            match = [e for e in evs if e.params == key]
            if match:
                s = match[0].summary
                ax.plot(s.worst_settling_s, s.min_stability_margin, "*", ms=14, color=colors[k],
                        mec="k", label=f"{k}: chosen")
    ax.set_xlabel("worst-case 2 % settling time over the search set [s]")
    ax.set_ylabel("smallest stability margin min |1 + L| [1]")
    ax.set_xscale("log")
    ax.grid(True, which="both", lw=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    else:
        ax.text(0.5, 0.5, "no design settled every search run", transform=ax.transAxes, ha="center")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _plot_responses(results, path: Path) -> None:
    """Pitch at the nominal point and the corners, files' and tuned design of each controller."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..sim.batch import simulate_plants
    from .search import design_scenario
    from .uncertainty import plants, sample_set

    panels = []
    for k, r in results.items():
        panels.append((k, "files' design", r["paper"].params, r))
        if r["history"] is not None and r["history"].chosen is not None:
            panels.append((k, "tuned", r["history"].chosen.params, r))
    fig, axes = plt.subplots(len(panels), 1, figsize=(7, 2.2 * len(panels)), sharex=True, squeeze=False)
    for ax, (k, label, params, r) in zip(axes[:, 0], panels, strict=True):
        base, unc = r["base"], r["unc"]
        s = sample_set(unc, samples=0, corners=True)
        rockets, acts = plants(s, base.rocket, base.actuator, base.timing.dt_s)
        try:
            res = simulate_plants(design_scenario(base, k, params), rockets, acts, fields=("pitch_rad",))
        except Exception as exc:         # noqa: BLE001 - a panel that cannot be drawn says why
            ax.text(0.5, 0.5, str(exc)[:80], transform=ax.transAxes, ha="center")
            continue
        amp = base.reference.amplitude_rad
        for b in range(res.runs):
            ax.plot(res.t_s, np.clip(res.pitch_rad[b], -2 * amp, 3 * amp), lw=0.8,
                    color="k" if s.kind[b] == "nominal" else None)
        ax.axhspan(0.98 * amp, 1.02 * amp, color="g", alpha=0.15)
        ax.set_ylabel("pitch [rad]")
        ax.set_title(f"{k}, {label}: nominal (black) and the {res.runs - 1} corners", fontsize=8)
    axes[-1, 0].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def _row(name: str, e) -> str:
    s = e.summary
    ok = "yes" if e.feasible else "no"
    return (f"| {name} | {100 * s.settled / s.runs:.1f} % | {100 * s.linear_stable / s.runs:.1f} % | "
            f"{_f(s.nominal_settling_s)} | {_f(s.worst_settling_s)} | {_f(s.worst_rise_s)} | "
            f"{_f(s.worst_overshoot_pct, 1)} | {_f(s.worst_fin_tv_rad, 3)} | {_f(s.worst_time_at_limit_s)} | "
            f"{_f(s.worst_rate_energy, 6)} | {_f(s.min_gain_margin)} | {_f(s.min_phase_margin_deg, 1)} | "
            f"{_f(s.min_delay_margin_s, 4)} | {_f(s.min_stability_margin, 3)} | {ok} |")


HEADER = ("| design | settled | lin. stable | nominal settling [s] | worst settling [s] | worst rise [s] | "
          "worst overshoot [%] | worst fin TV [rad] | worst at limit [s] | worst rate energy > 1 Hz | "
          "min gain factor | min PM [deg] | min delay margin [s] | min stab. margin | meets req. |\n"
          "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")


def _params_text(k: str, p: dict) -> str:
    if k == "dmpc":
        tf = p["model_error_filter_s"]
        we = p.get("estimator_omega_rad_s", 0.0)
        return (f"Tr = {p['Tr_s']:.4g} s, H = {p['H']}, "
                f"designed on CLalpha x{p['design_CLalpha_factor']:.4g}, "
                f"CLdelta x{p['design_CLdelta_factor']:.4g}, rho {p['design_rho_kg_m3']:.4g} kg/m^3, "
                f"airspeed {p['design_u_m_s']:.4g} m/s, model-error filter "
                + (f"Tf = {tf:.4g} s" if tf > 0 else "off") + ", estimator "
                + (f"poles {we:.4g} rad/s, zeta {p['estimator_zeta']:.4g}" if we > 0 else "off"))
    return (f"Kp = {p['Kp']:.4g}, Kr = {p['Kr']:.4g}, wf = {p['omega_f_rad_s']:.4g} rad/s, "
            f"zf = {p['zeta_f']:.4g}")


def slow_modes(r, params: dict, kind: str = "dmpc") -> list[dict]:
    """The slowest closed-loop pole (linearized, no fin limit) that the responses contain
    (``analysis.margins.excited_poles``) at the nominal point and the corners, and for the
    DMPC the short-period pole of its design model."""
    from ..analysis.margins import excited_poles, feedback_part, law_controller, plant_matrices
    from ..core.body_linear import coefficients
    from .search import design_scenario
    from .uncertainty import plants, sample_set

    base, unc = r["base"], r["unc"]
    sc = design_scenario(base, kind, params)
    ctrl = feedback_part(law_controller(sc.law().form))
    s = sample_set(unc, samples=0, corners=True)
    rockets, acts = plants(s, base.rocket, base.actuator, base.timing.dt_s)
    rows = []
    for b, (rocket, act) in enumerate(zip(rockets, acts, strict=True)):
        poles, _ = excited_poles(plant_matrices(rocket, act, sc.sensor, sc.Ts_s), ctrl)
        z = poles[np.argmax(np.abs(poles))]
        sp = np.log(complex(z)) / sc.Ts_s
        c = coefficients(rocket)
        rows.append(dict(point=s.point(b), kind=s.kind[b], radius=float(abs(z)), sigma=float(-sp.real),
                         omega=float(abs(sp.imag)), body_sigma=c.a1 / 2.0,
                         body_omega=float(np.sqrt(max(c.a0 - c.a1 ** 2 / 4.0, 0.0)))))
    if kind == "dmpc":
        c = coefficients(sc.nominal_design_rocket())
        for row in rows:
            row["model_sigma"] = c.a1 / 2.0
            row["model_omega"] = float(np.sqrt(max(c.a0 - c.a1 ** 2 / 4.0, 0.0)))
    return rows


def _slow_section(results) -> list[str]:
    if "dmpc" not in results:
        return []
    r = results["dmpc"]
    L = ["## What limits the DMPC's speed", "",
         "Eq. (19) runs the DMPC's internal models on the input alone, so under a plant/model "
         "mismatch the loop's slowest poles are the design model's lightly damped short-period "
         "pair, moved by the mismatch (an internal-model controller does not damp the body mode: "
         "docs/paper_reproduction.md section 8). A transient excited in such a mode decays as "
         "exp(-sigma t); to fall from a fraction A of the step to the 2 % band takes ln(A / 0.02) / "
         "sigma. The estimator (core/estimator.py, docs/dmpc.md) corrects the models from the "
         "measured rate, which moves those poles (the rows of a design with the estimator). The slowest "
         "closed-loop pole that the loop's responses contain (linearized, no fin limit; "
         "`analysis.margins.excited_poles`: the realization also holds the model's own pair in a "
         "mode nothing excites) at the nominal point and the corners, next to the design model's "
         "and the plant's short-period poles "
         "(s = -sigma +- j w):", "",
         "| design | point | slowest pole: sigma [1/s], w [rad/s] | design model: sigma, w | "
         "plant body: sigma, w | 2 % time of exp(-sigma t) from 100 % [s] |",
         "| --- | --- | --- | --- | --- | --- |"]
    h = r["history"]
    for label, params in (("files'", r["paper"].params),
                          *((name, c.params) for name, c in r.get("compare", [])),
                          ("tuned", h.chosen.params if h and h.chosen else None)):
        if params is None:
            continue
        for row in slow_modes(r, params):
            p = row["point"]
            name = "nominal" if row["kind"] == "nominal" else \
                f"CLalpha x{p['CLalpha_factor']:g}, CLdelta x{p['CLdelta_factor']:g}"
            L.append(f"| {label} | {name} | {row['sigma']:.3f}, {row['omega']:.3f} | "
                     f"{row['model_sigma']:.3f}, {row['model_omega']:.3f} | {row['body_sigma']:.3f}, "
                     f"{row['body_omega']:.3f} | {np.log(50.0) / row['sigma']:.2f} |")
    L.append("")
    return L


def side_by_side(results) -> list[str]:
    """The designs of both controllers in one table: files', tuned without and with the
    estimator (DMPC), tuned (compensator)."""
    rows = []
    for k, r in results.items():
        h = r["history"]
        rows.append((f"{k}, files' design", r["paper"]))
        if h is not None and h.without_estimator is not None:
            rows.append((f"{k}, tuned, estimator off (the same search)", h.without_estimator))
        for name, e in r.get("compare", []):
            rows.append((f"{k}, {name}", e))
        if h is not None and h.chosen is not None:
            on = k == "dmpc" and h.chosen.params.get("estimator_omega_rad_s", 0.0) > 0
            rows.append((f"{k}, tuned" + (", estimator on" if on else ""), h.chosen))
    L = ["| design | settled | nominal / worst settling [s] | worst overshoot [%] | worst rate energy > 1 Hz "
         "| worst fin TV [rad] | min gain factor / PM [deg] / delay margin [s] | min stab. margin |",
         "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, e in rows:
        s = e.summary
        L.append(f"| {name} | {s.settled}/{s.runs} | {_f(s.nominal_settling_s)} / "
                 f"{_f(s.worst_settling_s)} | {_f(s.worst_overshoot_pct, 1)} | "
                 f"{_f(s.worst_rate_energy, 6)} | "
                 f"{_f(s.worst_fin_tv_rad, 3)} | {_f(s.min_gain_margin)} / {_f(s.min_phase_margin_deg, 1)} / "
                 f"{_f(s.min_delay_margin_s, 4)} | {_f(s.min_stability_margin, 3)} |")
    return L


def claims(results) -> list[str]:
    """The paper's claims judged between the two tuned designs (both must be present)."""
    if not all(k in results and results[k]["history"] and results[k]["history"].chosen
               for k in ("dmpc", "compensator")):
        return ["Both controllers must be tuned (--controller both) to judge the claims again."]
    d, c = (results[k]["history"].chosen.summary for k in ("dmpc", "compensator"))
    fd, fc = (results[k]["history"].chosen.feasible for k in ("dmpc", "compensator"))
    out = []
    if not (fd and fc):
        out.append("Not both tuned designs meet the requirements; the comparison below is between the "
                   "best designs found.")

    def cmp(a, b, smaller_better=True):
        if not (math.isfinite(a) and math.isfinite(b)):
            return "undecided (a worst case is not finite)" if a == b else \
                ("yes" if (math.isfinite(a) if smaller_better else math.isfinite(b)) else "no")
        return "yes" if (a < b if smaller_better else a > b) else "no"

    out.append(f"- **Faster** (worst-case 2 % settling over the set): DMPC {_f(d.worst_settling_s)} s, "
               f"compensator {_f(c.worst_settling_s)} s; nominal {_f(d.nominal_settling_s)} s against "
               f"{_f(c.nominal_settling_s)} s; worst rise {_f(d.worst_rise_s)} s against "
               f"{_f(c.worst_rise_s)} s. "
               f"DMPC faster in the worst case: **{cmp(d.worst_settling_s, c.worst_settling_s)}**.")
    out.append(f"- **Less oscillation** (worst pitch-rate energy above 1 Hz; fin total variation): DMPC "
               f"{_f(d.worst_rate_energy, 6)} against {_f(c.worst_rate_energy, 6)}; fin TV "
               f"{_f(d.worst_fin_tv_rad, 3)} against {_f(c.worst_fin_tv_rad, 3)} rad. DMPC less oscillatory: "
               f"**{cmp(d.worst_rate_energy, c.worst_rate_energy)}**.")
    out.append(f"- **More robust** (runs settled, smallest margins over the margin set): settled "
               f"{d.settled}/{d.runs} against {c.settled}/{c.runs}; gain factor {_f(d.min_gain_margin)} "
               "against "
               f"{_f(c.min_gain_margin)}, phase {_f(d.min_phase_margin_deg, 1)} against "
               f"{_f(c.min_phase_margin_deg, 1)} deg, delay {_f(d.min_delay_margin_s, 4)} against "
               f"{_f(c.min_delay_margin_s, 4)} s, stability margin {_f(d.min_stability_margin, 3)} against "
               f"{_f(c.min_stability_margin, 3)}. DMPC more robust (stability margin): "
               f"**{cmp(d.min_stability_margin, c.min_stability_margin, smaller_better=False)}**.")
    return out


def write_report(path, results, unc, req, sp, command: str, pool_text: str, wall_s: float,
                 interrupted: bool = False) -> Path:
    path = Path(path)
    figs = path.parent / FIG_DIR
    figs.mkdir(parents=True, exist_ok=True)
    for r in results.values():
        r["unc"] = unc
    _plot_pareto(results, figs / "tuning_pareto.png")
    _plot_responses(results, figs / "tuning_responses.png")
    n_set = 1 + (2 ** len(unc.varied()) if unc.corners else 0) + unc.samples
    L = ["# Robust tuning of both controllers", "",
         f"Generated by `{command}` (module `dmpc_pitch.tune`); do not edit by hand: every number "
         "below is computed by that command. "
         + ("**The search was interrupted (Ctrl-C): these are the designs found so far.** "
            if interrupted else "")
         + f"Wall time {wall_s:.0f} s on {pool_text}.", "",
         "## The problem", "",
         "Uncertainty set (`--help` of `dmpc-pitch tune` for every option): "
         + ", ".join(f"{n} {list(getattr(unc, n))}" for n in DIMENSIONS)
         + f"; the nominal point, {'the box corners and ' if unc.corners else ''}{unc.samples} Monte Carlo "
         f"samples (seed {unc.seed}): {n_set} runs, each as long as the files' reference profile.", "",
         f"Requirements: objective `{req.objective}`; overshoot <= {req.max_overshoot_pct:g} %, fin total "
         f"variation <= {req.max_fin_tv_rad:g} rad, gain factor >= {req.min_gain_margin:g} (both ways), "
         f"phase margin >= {req.min_phase_margin_deg:g} deg, delay margin >= {req.min_delay_margin_s:g} s "
         f"(margins on {'every point' if req.margins_on == 'all' else 'the nominal point and the corners'}), "
         f"every run settled: {'yes' if req.all_settled else 'no'} (0: not required).", "",
         f"Search: differential evolution (scipy), population {sp.popsize} per parameter, up to "
         f"{sp.maxiter} generations per round, {sp.rounds} round(s); search set = nominal + corners + "
         f"{sp.search_samples} Monte Carlo points (seed {sp.search_seed}), runs of "
         f"{sp.search_duration_s:g} s; "
         f"the best {sp.verify_top} designs of a round verified on the whole set. Metric definitions: "
         "docs/paper_reproduction.md section 4; margins: section 5 (`analysis.margins.fast_margins`).", ""]
    L += ["## Designs over the whole set", "", HEADER]
    for k, r in results.items():
        L.append(_row(f"{k}, files' design", r["paper"]))
        h = r["history"]
        if h is not None and h.chosen is not None:
            L.append(_row(f"{k}, tuned" if h.chosen.stage == "verify" else
                          f"{k}, tuned (search set only: not verified, interrupted)", h.chosen))
        if h is not None and h.without_estimator is not None:
            L.append(_row(f"{k}, tuned, estimator off", h.without_estimator))
        for name, e in r.get("compare", []):
            L.append(_row(f"{k}, {name}", e))
    L.append("")
    for k, r in results.items():
        h = r["history"]
        L.append(f"- {k}, files' design: {_params_text(k, r['paper'].params)}.")
        if h is None or h.chosen is None:
            L.append(f"- {k}: no tuned design (interrupted before the first generation).")
            continue
        e = h.chosen
        verdict = ("meets every requirement over the whole set" if e.feasible and e.stage == "verify"
                   else "does NOT meet the requirements (the best found); not met: "
                   + ", ".join(f"{a}" for a, v in e.violations.items() if isinstance(v, float) and v > 0))
        rounds = (f"before the interrupt, in round {max(ev.round for ev in h.evaluations)}"
                  if h.interrupted and h.evaluations else f"in {h.rounds_done} round(s)")
        L.append(f"- {k}, tuned: {_params_text(k, e.params)}: {verdict}. {len(h.evaluations)} designs "
                 f"evaluated {rounds}, {h.wall_s:.0f} s.")
        for name, c in r.get("compare", []):
            L.append(f"- {k}, {name} (`--compare`): {_params_text(k, c.params)}: "
                     + ("meets every requirement" if c.feasible else "does NOT meet the requirements") + ".")
        if h.without_estimator is not None:
            w = h.without_estimator
            L.append(f"- {k}, tuned, estimator off (the same search's best design without the estimator, "
                     f"verified on the whole set): {_params_text(k, w.params)}: "
                     + ("meets every requirement" if w.feasible else "does NOT meet the requirements") + ".")
    L += ["", "![pitch at the corners](figures/tuning_responses.png)", "",
          "## Speed against robustness", "",
          "Every design the search evaluated whose runs all settled on the search set: worst-case "
          "settling time against the smallest stability margin min |1 + L| over the margin set "
          "(1 / peak sensitivity: a margin s guarantees a gain factor of at least 1 / (1 - s) and a "
          "phase margin of at least 2 asin(s / 2)). The Pareto front is the set of designs that no other "
          "is both faster and more robust than; the star is the chosen design (search-set figures; "
          "the table above has its figures over the whole set).", "",
          "![Pareto front](figures/tuning_pareto.png)", ""]
    for k, r in results.items():
        h = r["history"]
        if h is None:
            continue
        evs, pts, front = _front_data(h)
        L += [f"{k}: {len(pts)} of {len(h.evaluations)} designs settled every search run; the front:", "",
              "| worst settling [s] | min stab. margin | parameters | meets req. (search set) |",
              "| --- | --- | --- | --- |"]
        for i in front[:12]:
            e = evs[i]
            L.append(f"| {_f(e.summary.worst_settling_s)} | {_f(e.summary.min_stability_margin, 3)} | "
                     f"{_params_text(k, e.params)} | {'yes' if e.feasible else 'no'} |")
        L.append("")
    L += _slow_section(results)
    L += ["## The paper's claims under fair tuning of both", "",
          "Both controllers tuned by the same search against the same requirements over the same "
          "uncertainty set; judged on the whole set:", ""] + claims(results)
    L += ["", "The designs side by side (whole set):", ""] + side_by_side(results)
    L += ["", "## How to re-run", "", f"    {command}", "",
          "Code: `dmpc_pitch/tune/` (uncertainty.py: the set; requirements.py: requirements and score; "
          "search.py: design spaces and the search; evaluate.py: runs, metrics and margins; scaleout.py: "
          "Dask; report.py: this file). Tests: `test/test_tune*.py`. Throughput on Dask: "
          "`dmpc-pitch bench --only tune`.", ""]
    path.write_text("\n".join(L))
    return path

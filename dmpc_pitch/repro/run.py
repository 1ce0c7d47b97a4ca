"""``dmpc-pitch reproduce``: the paper's numbers and figures, docs/paper_reproduction.md.

Stages (progress printed): gains and the readings of the paper's gaps, the figures of
Fig. 3-7, metrics and margins at the nine corners, a Monte Carlo over the +-40 % box
(also at the Kd-matching density), the compensator's discretization, the Tr/H sweep,
then the report. ``--quick`` runs a reduced version (fewer samples, coarser sweeps).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
import scipy.signal

from ..analysis.margins import closed_loop_poles, plant_matrices
from ..analysis.metrics import dominant_frequency_hz
from ..config.paths import SOURCE_DOCS
from ..core.body_linear import coefficients
from ..core.compensator import rate_filter_discrete
from ..core.laws import design_for_rocket
from ..core.params import ParameterError
from ..core.process import resonance_rad_s
from ..sim.batch import simulate_batch
from . import figures, readings, report, studies, verdicts
from .readings import PAPER, Reading


class Results:
    """Everything the report needs (attributes set by ``compute``)."""

    def consistency_by(self, reading: Reading) -> dict:
        return next(r for r in self.consistency if r["reading"] == reading)


def default_out_dir() -> Path:
    """The repository's docs/ when run from a source tree, else ./docs."""
    return SOURCE_DOCS if (SOURCE_DOCS / "architecture.md").exists() else Path.cwd() / "docs"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true", help="reduced version (for tests): fewer samples")
    parser.add_argument("--out-dir", type=Path, default=None,
                        help="where paper_reproduction.md and figures/ go (default: the repo's docs/)")
    parser.add_argument("--samples", type=int, default=None,
                        help="Monte Carlo samples (default 1000; --quick: 40)")
    parser.add_argument("--seed", type=int, default=20050704, help="Monte Carlo seed (numpy default_rng)")
    parser.add_argument("--physics-dt", type=float, default=0.001, help="physics step [s] (divides 5 ms)")
    parser.add_argument("--quiet", action="store_true", help="no progress output")


def compute(quick: bool, samples: int, seed: int, physics_dt_s: float, progress) -> Results:
    R = Results()
    t0 = time.perf_counter()
    base = studies.default_scenario(physics_dt_s)
    R.base = base
    R.options = dict(quick=quick, samples=samples, seed=seed)
    rocket, act, sens = base.rocket, base.actuator, base.sensor

    # ---- gains at the defaults ----------------------------------------------------------
    R.coeff = coefficients(rocket)
    Ts = base.Ts_s
    R.design = design_for_rocket(rocket, base.dmpc, Ts)
    R.design_obs = design_for_rocket(rocket, base.dmpc.replace(realization="observable"), Ts)
    R.resonance_rad_s = resonance_rad_s(rocket, act, sens)
    R.filters = {}
    for method in ("tustin", "zoh"):
        A, B, C, D = rate_filter_discrete(base.compensator.replace(discretization=method), Ts)
        num, den = scipy.signal.ss2tf(A, B[:, None], C[None, :], np.array([[D]]))
        R.filters[method] = (np.squeeze(num), den)
    R.kxm1_by_H = [(H, design_for_rocket(rocket, base.dmpc.replace(H=H), Ts).Kxm1) for H in (2, 5, 10)]
    R.b1_ratio = rocket.CLalpha_nominal / rocket.CLdelta_nominal
    p = base.dmpc
    ar1, ar3 = math.exp(-Ts / p.Tr_s), math.exp(-3 * Ts / p.Tr_s)
    R.ar_ratio = (1 - ar3 ** p.H) / (1 - ar1 ** p.H)
    progress("gains at the defaults")

    # ---- readings (docs/paper_gaps.md, gaps 1-4) ------------------------------------------------------
    chosen = [r for r in readings.READINGS if r.a1 == "printed"] if quick else readings.READINGS
    R.consistency = readings.consistency_table(chosen, n_scan=8 if quick else 16)
    progress(f"readings: rho fits for {len(R.consistency)} readings")
    R.rhos = np.array([0.2, 0.6, 1.0, 1.225, 1.6]) if quick else np.round(
        np.sort(np.append(np.arange(0.2, 1.61, 0.1), 1.225)), 3)
    R.sweep = readings.rho_sweep(R.rhos)
    R.comp_unstable_rho = readings.compensator_stability_rho()
    R.comp_margins_sea = readings.compensator_margins(Reading(), rocket.rho_kg_m3)
    R.realization = readings.realization_check(rocket, base.dmpc)
    runs = {}
    for real in ("companion", "observable"):
        sc = studies.with_controller(base.with_(dmpc=base.dmpc.replace(realization=real)), "dmpc")
        runs[real] = simulate_batch(sc, [1.0], [1.0], fields=("command_rad",)).command_rad[0]
    R.realization_sim_diff = float(np.max(np.abs(runs["companion"] - runs["observable"])))
    progress("readings: rho sweep, compensator stability limit, realization check")

    # ---- corners, figures 3-7 ---------------------------------------------------------------
    R.corners = studies.corner_study(base, progress)
    cres = R.corners["compensator"]["result"]
    R.comp_dominant_hz = [(c, dominant_frequency_hz(cres.t_s, cres.rate_rad_s[i], 0.5))
                          for i, c in enumerate(studies.CORNERS)]

    # ---- Monte Carlo ---------------------------------------------------------------------------
    R.mc = studies.monte_carlo(base, samples, seed, progress)
    rho_kd = R.consistency_by(Reading())["rho_Kd"]
    R.mc_alt = R.corners_alt = None
    if math.isfinite(rho_kd):
        alt = base.with_(rocket=base.rocket.replace(rho_kg_m3=round(rho_kd, 3)))
        R.corners_alt = studies.corner_study(alt, progress)
        R.mc_alt = studies.monte_carlo(alt, samples, seed, progress)

    # ---- compensator discretization, Tr/H sweep ---------------------------------------------
    R.comp_variants = studies.compensator_variants(base, progress, duration_s=20.0 if quick else None)
    Trs = (0.2, 1.0, 7.0) if quick else (0.1, 0.2, 0.35, 0.5, 1.0, 2.0, 3.5, 7.0)
    Hs = (5,) if quick else (2, 5, 10, 20)
    R.sweep_rows = studies.tr_h_sweep(base, Trs, Hs, progress)
    body_z = np.exp(np.roots(R.coeff.den) * Ts)
    R.body_pole_radius = float(np.max(np.abs(body_z)))
    cl = closed_loop_poles(plant_matrices(rocket, act, sens, Ts),
                           studies.feedback_controller(base, "dmpc"))
    R.body_pole_gap = float(max(np.min(np.abs(cl - z)) for z in body_z))

    # ---- conclusions ---------------------------------------------------------------------------
    R.defaults_verdict = verdicts.defaults_verdict(R)
    R.discretization_verdict = verdicts.discretization_verdict(R)
    R.sweep_verdict = verdicts.sweep_verdict(R)
    R.readings_summary = verdicts.readings_summary(R)
    R.verdicts = verdicts.claims(R)
    R.wall_s = time.perf_counter() - t0
    return R


def write(R: Results, out_dir: Path, progress) -> Path:
    fig_dir = out_dir / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    b = R.base
    figures.fig3_bode(fig_dir / "fig3_bode.png", b.rocket, b.actuator, b.sensor, R.resonance_rad_s)
    figures.fig4_open_loop_step(fig_dir / "fig4_open_loop_step.png", b.rocket, b.actuator, b.sensor)
    figures.fig5_nominal(fig_dir / "fig5_nominal.png", R.corners)
    figures.fig_variation(fig_dir / "fig6_dmpc_variation.png", R.corners, "dmpc",
                          "DMPC, CLalpha and CLdelta factors in {0.6, 1, 1.4}")
    figures.fig_variation(fig_dir / "fig7_compensator_variation.png", R.corners, "compensator",
                          "compensator, CLalpha and CLdelta factors in {0.6, 1, 1.4}")
    figures.fig_rho_sweep(fig_dir / "rho_sweep.png", R.rhos, R.sweep, R.comp_unstable_rho)
    cn = R.corners["compensator"]["metrics"][studies.CORNERS.index((1.0, 1.0))]
    figures.fig_tr_sweep(fig_dir / "tr_sweep.png", R.sweep_rows, cn)
    figures.fig_compensator_discretization(fig_dir / "compensator_discretization.png", R.comp_variants)
    figures.fig_monte_carlo(fig_dir / "monte_carlo.png", R.mc)
    progress(f"figures written to {fig_dir}")
    md = out_dir / "paper_reproduction.md"
    md.write_text(report.render(R), encoding="utf-8")
    progress(f"report written to {md}")
    return md


def run(args) -> int:
    samples = args.samples if args.samples is not None else (40 if args.quick else 1000)
    if samples < 1:
        print(f"dmpc-pitch reproduce: --samples = {samples}: expected at least 1", file=sys.stderr)
        return 2
    out_dir = args.out_dir or default_out_dir()
    progress = studies.Progress(not args.quiet)
    try:
        R = compute(args.quick, samples, args.seed, args.physics_dt, progress)
    except ParameterError as exc:
        print(f"dmpc-pitch reproduce: {exc}", file=sys.stderr)
        return 2
    write(R, out_dir, progress)
    return 0


__all__ = ["add_arguments", "run", "compute", "write", "PAPER"]

"""``dmpc-pitch envelope``: fixed against scheduled gains along a flight profile, offline.

    dmpc-pitch envelope                        # out/envelope/envelope.md + figures/
    dmpc-pitch envelope --docs                 # the project's docs/envelope.md + docs/figures/
    dmpc-pitch envelope --quick -o out/env     # a short smoke run (nominal plant, 8 s)

The envelope study (``repro.envelope_study``: every run, metric and margin) written out:
the figures, the markdown report and ``envelope.json`` with every number it quotes.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from ..config.paths import SOURCE_DOCS
from ..config.scenario import Scenario
from ..core import atmosphere
from ..core.params import UNCERTAINTY_BOX, ParameterError
from ..core.trajectory import FlightProfile
from .envelope_study import CONTROLLERS, MODES, PLANTS, base_scenarios, compare, summary

COMMAND = "dmpc-pitch envelope"
DEFAULT_OUT = "out/envelope"


# --------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------
STYLE = {"dmpc/fixed": ("C0", "--"), "dmpc/scheduled": ("C0", "-"),
         "compensator/fixed": ("C3", "--"), "compensator/scheduled": ("C3", "-")}


def figures(res: dict, bases: dict[str, Scenario], fig_dir: Path) -> dict[str, Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig_dir.mkdir(parents=True, exist_ok=True)
    out = {}
    dpi = 80
    tr = res["traces"]
    r0 = tr["dmpc/fixed"]
    step_t = [s[0] for s in res["steps"]]

    # the profile
    fig, axs = plt.subplots(3, 1, figsize=(7.0, 6.0), sharex=True)
    axs[0].plot(r0.t_s, r0.airspeed_m_s, "k")
    axs[0].set_ylabel("airspeed [m/s]")
    fp = FlightProfile(bases["dmpc"].profile)
    axs[1].plot(r0.t_s, [fp.at(t)[2] * 1e-3 for t in r0.t_s], "k")
    axs[1].set_ylabel("altitude [km]")
    axs[2].plot(r0.t_s, r0.dynamic_pressure_Pa * 1e-3, "k")
    axs[2].set_ylabel("q [kPa]")
    axs[2].set_xlabel("t [s]")
    for ax in axs:
        for t in step_t:
            ax.axvline(t, color="0.7", lw=0.8, ls=":")
        ax.grid(alpha=0.3)
    out["profile"] = _save(fig, fig_dir / "envelope_profile.png", dpi, plt)

    # pitch and fin against time (nominal plant)
    fig, axs = plt.subplots(2, 2, figsize=(10.0, 6.0), sharex=True)
    for j, kind in enumerate(CONTROLLERS):
        for mode in MODES:
            key = f"{kind}/{mode}"
            c, ls = STYLE[key]
            r = tr[key]
            axs[0, j].plot(r.t_s, r.pitch_rad * 1e3, color=c, ls=ls, lw=1, label=mode)
            axs[1, j].plot(r.t_s, r.command_rad * 1e3, color=c, ls=ls, lw=0.8, label=mode)
        axs[0, j].plot(r0.t_s, r0.ref_rad * 1e3, "k:", lw=1, label="reference")
        axs[0, j].set_title(kind)
        axs[0, j].set_ylabel("pitch [mrad]")
        axs[1, j].set_ylabel("fin command [mrad]")
        axs[1, j].set_xlabel("t [s]")
        for ax in axs[:, j]:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
    out["time"] = _save(fig, fig_dir / "envelope_time.png", dpi, plt)

    # margins against q and against time
    m = res["margins"]
    q = np.asarray(m["q_Pa"]) * 1e-3
    fig, axs = plt.subplots(3, 2, figsize=(10.0, 7.5))
    for key, (c, ls) in STYLE.items():
        rows = m[key]["margins"]
        for i, (field, label) in enumerate((("gain_margin_db", "gain margin [dB]"),
                                            ("phase_margin_deg", "phase margin [deg]"),
                                            ("delay_margin_s", "delay margin [s]"))):
            y = np.array([row[field] if row["closed_loop_stable"] else np.nan for row in rows], float)
            order = np.argsort(q)
            axs[i, 0].plot(q[order], y[order], color=c, ls=ls, marker=".", lw=1, label=key)
            axs[i, 1].plot(m["t_s"], y, color=c, ls=ls, marker=".", lw=1, label=key)
            axs[i, 0].set_ylabel(label)
    for ax in axs[:, 0]:
        ax.set_xscale("log")
        ax.set_xlabel("q [kPa]")
    for ax in axs[:, 1]:
        ax.set_xlabel("t [s]")
    for ax in axs.ravel():
        ax.grid(alpha=0.3)
    axs[2, 1].set_yscale("log")
    axs[2, 0].set_yscale("log")
    axs[0, 0].legend(fontsize=7)
    out["margins"] = _save(fig, fig_dir / "envelope_margins.png", dpi, plt)

    # tracking and fin use at every plant of the box
    names = sorted({k.split("/")[2] for k in res["runs"] if "/air-data-lost/" not in k},
                   key=[p[0] for p in PLANTS].index)
    fig, axs = plt.subplots(1, 2, figsize=(10.0, 3.6))
    width = 0.2
    for i, key in enumerate(STYLE):
        c, ls = STYLE[key]
        rms = [res["runs"][f"{key}/{n}"]["rms_mrad"] for n in names]
        sat = [res["runs"][f"{key}/{n}"]["fin_at_limit_pct"] for n in names]
        x = np.arange(len(names)) + (i - 1.5) * width
        hatch = "//" if ls == "--" else None
        axs[0].bar(x, rms, width, color=c, hatch=hatch, alpha=0.8, label=key)
        axs[1].bar(x, sat, width, color=c, hatch=hatch, alpha=0.8, label=key)
    for ax, label in zip(axs, ("tracking RMS [mrad]", "time at the fin limit [%]"), strict=True):
        ax.set_xticks(np.arange(len(names)), names, fontsize=8)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, axis="y")
    axs[0].legend(fontsize=7)
    out["box"] = _save(fig, fig_dir / "envelope_box.png", dpi, plt)

    # the air-data loss
    fig, axs = plt.subplots(2, 1, figsize=(7.0, 5.0), sharex=True)
    for kind, c in (("dmpc", "C0"), ("compensator", "C3")):
        r = tr[f"{kind}/air-data-lost"]
        axs[0].plot(r.t_s, r.schedule_airspeed_m_s, color=c, label=f"{kind}: schedule point")
        axs[1].plot(r.t_s, r.command_rad * 1e3, color=c, lw=0.8, label=kind)
    axs[0].plot(r0.t_s, r0.airspeed_m_s, "k:", label="airspeed flown")
    axs[0].axvline(res["loss_at_s"], color="0.5", ls="--", lw=1)
    axs[1].axvline(res["loss_at_s"], color="0.5", ls="--", lw=1)
    axs[0].set_ylabel("airspeed [m/s]")
    axs[1].set_ylabel("fin command [mrad]")
    axs[1].set_xlabel("t [s]")
    for ax in axs:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    out["loss"] = _save(fig, fig_dir / "envelope_air_data_lost.png", dpi, plt)
    return out


def _save(fig, path: Path, dpi: int, plt) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


# --------------------------------------------------------------------------------------
# The report
# --------------------------------------------------------------------------------------
def _f(x, nd=1, unit="") -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    if isinstance(x, float) and math.isinf(x):
        return "not settled" if unit == "s" else "inf"
    return f"{x:.{nd}f}"


def markdown(res: dict, bases: dict[str, Scenario], figs: dict[str, Path], md_path: Path,
             command: str) -> str:
    sc = bases["dmpc"]
    prof, sp = sc.profile, sc.schedule
    fp = FlightProfile(prof)
    grid = np.arange(0.0, fp.duration_s + 1e-9, 0.1)
    q_all = [fp.dynamic_pressure_Pa(t) for t in grid]
    S = summary(res)
    rel = {k: Path(p).relative_to(md_path.parent).as_posix() if Path(p).is_relative_to(md_path.parent)
           else Path(p).as_posix() for k, p in figs.items()}
    L = ["# Flying the envelope: fixed and scheduled gains along a flight profile", "",
         f"Generated by `{command}` ({len(res['runs'])} runs of the nonlinear body, "
         f"{res.get('elapsed_s', 0.0) / 60:.1f} min on the machine that wrote it); every number below "
         "comes from it (all of them, unrounded: `envelope.json` next to the figures). "
         "Parameters: docs/parameters.md (`profile.*` on the plant, `schedule.*` on both controllers); "
         "the file that switches them on is `config/envelope.yaml`.", "",
         "## The flight", "",
         "The body is eq. (1)-(8) flown along a profile of airspeed and altitude over time, linear "
         "between rows (`core/trajectory.py`): the profile prescribes the axial speed u (the engine and "
         "the drag are whatever makes u follow it), the ISA model gives the density from the altitude "
         "(`core/atmosphere.py`), and w, Q and Theta obey eq. (1)-(8) with the fin as input. The "
         "linearized model at any instant is eq. (9)-(12) at that instant's (V, rho).", "",
         "| t [s] | airspeed [m/s] | altitude [m] | density [kg/m^3] | q [kPa] |",
         "| --- | --- | --- | --- | --- |"]
    for t, v, h in zip(prof.time_s, prof.airspeed_m_s, prof.altitude_m, strict=True):
        L.append(f"| {t:g} | {v:g} | {h:g} | {atmosphere.density_kg_m3(h):.4f} | "
                 f"{atmosphere.dynamic_pressure_Pa(atmosphere.density_kg_m3(h), v) * 1e-3:.2f} |")
    q_design = sc.nominal_design_rocket().q_Pa
    L += ["", f"q ranges from {min(q_all) * 1e-3:.2f} to {max(q_all) * 1e-3:.2f} kPa "
          f"({max(q_all) / min(q_all):.1f}x); the design point of the fixed laws (Sec. 2: "
          f"{sc.nominal_design_rocket().u_m_s:g} m/s, {sc.nominal_design_rocket().rho_kg_m3:g} kg/m^3) "
          f"has q = {q_design * 1e-3:.2f} kPa. Reference steps (pitch, about the trajectory's attitude): "
          + ", ".join(f"{y1 * 1e3:g} mrad at {t0:g} s (q = {s['q_Pa'] * 1e-3:.2f} kPa)"
                      for (t0, y0, y1, _), s in zip(res["steps"], res["runs"]["dmpc/fixed/nominal"]["steps"],
                                                   strict=True)) + ".", "",
          f"![profile]({rel['profile']})", "",
          "## The scheduled laws", "",
          "**DMPC, redesigned from the measured flight condition.** Eq. (13)-(22) are closed-form, so "
          "the DMPC can be redesigned at any (V, rho): the body model of eq. (10) at that condition, its "
          "decomposition, ZOH discretization, the delayed model and the gains g0, Kd, Kxm1. Done exactly "
          "(scipy's tf2ss, c2d and the split-delay matrices) that costs milliseconds, too much for a "
          "10 ms tick next to the rest of the node, so the design is precomputed on a grid of "
          f"{sp.airspeed_points} x {sp.density_points} points in ln V x ln rho over the envelope "
          f"({sp.airspeed_min_m_s:g}-{sp.airspeed_max_m_s:g} m/s, {sp.density_min_kg_m3:g}-"
          f"{sp.density_max_kg_m3:g} kg/m^3; one node at the design point, where the scheduled law "
          "equals the fixed one) and the law's linear form is interpolated at every tick. Each moving "
          "coefficient F is written F = G rho^a V^b with the power law that fits it (Kd ~ 1/q, the "
          "delayed model's gain ~ q, the integrator's ~ 1/V) and G, which varies slowly, is interpolated "
          "linearly on the triangles of each grid cell; the interpolated form is within 1e-3 of the "
          "exact redesign off the nodes (`test/test_scheduling.py`). `schedule.method: exact` redesigns at "
          "every tick instead (for checks). The internal model states (xm1, the delayed model, the past "
          "inputs) keep their layout at every point and are carried over unchanged: a redesign moves the "
          "coefficients, not the state, so the command moves only as much as the coefficients do (no "
          "bump, no re-initialisation). The schedule point also slews at most "
          f"{sp.max_log_rate_per_s:g} per second in ln V and ln rho.", "",
          "**Compensator, classical airspeed scaling.** Eq. (23)'s command is multiplied by q_ref / q "
          f"(q_ref at {sp.reference_airspeed_m_s:g} m/s, {sp.reference_density_kg_m3:g} kg/m^3), clamped to "
          f"[{sp.scale_min:g}, {sp.scale_max:g}]: the body's control power is proportional to q "
          "(eq. (10): b1, a0 ~ q), so this keeps the loop gain at the fin constant. It is the rule of "
          "PX4's fixed-wing rate loop ((trim airspeed / airspeed)^2 on the feedback terms) and of "
          "ArduPilot Plane's speed scaler (applied squared to the rate terms), both in equivalent "
          "airspeed, whose square is proportional to q. The rate filter's state does not depend on the "
          "gains and is kept.", "",
          "**Bad flight-condition input** (`core/flight_condition.FlightConditionMonitor`). A sample that "
          "is not finite or outside the envelope box is refused and counted by reason (`rejected_nonfinite`, "
          "`rejected_envelope`, `rejected_stamp` for one older than the last); the pair (airspeed, "
          f"density) is as old as its older member. Up to `stale_s` = {sp.stale_s:g} s old it is used; "
          f"older, the last valid schedule point is held; after `fallback_s` = {sp.fallback_s:g} s without a "
          "valid pair the law flies its design point (the fixed law) until valid data return; samples "
          "stamped more than `stale_s` ahead of the law's clock are dropped (`discarded_future`). Holds, "
          "fallbacks and resumes are counted. The command always passes the fin clamp and is finite "
          "(fuzzed in `test/test_scheduling.py`).", "",
          "## Results", "",
          "Nominal plant, whole flight (RMS of pitch minus reference; settling: 2 % band of the step, "
          "within the time to the next step):", "",
          "| law | tracking RMS [mrad] | worst overshoot [%] | worst settling [s] | fin RMS [mrad] | "
          "time at fin limit [%] | fin activity [rad/s] |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for key in STYLE:
        r = res["runs"][f"{key}/nominal"]
        L.append(f"| {key} | {_f(r['rms_mrad'], 2)} | {_f(r['worst_overshoot_pct'], 1)} | "
                 f"{_f(r['worst_settling_s'], 1, 's')} | {_f(r['fin_rms_mrad'], 2)} | "
                 f"{_f(r['fin_at_limit_pct'], 1)} | {_f(r['fin_rate_rad_s'], 3)} |")
    L += ["", "Each step, nominal plant (overshoot % / settling s):", "",
          "| step | q [kPa] | " + " | ".join(STYLE) + " |", "| --- | --- |" + " --- |" * len(STYLE)]
    for i, (t0, _y0, y1, _t1) in enumerate(res["steps"]):
        cells = []
        for key in STYLE:
            s = res["runs"][f"{key}/nominal"]["steps"][i]
            cells.append(f"{_f(s['overshoot_pct'], 1)} / {_f(s['settling_time_s'], 1, 's')}")
        q0 = res["runs"]["dmpc/fixed/nominal"]["steps"][i]["q_Pa"]
        L.append(f"| {y1 * 1e3:g} mrad at {t0:g} s | {q0 * 1e-3:.2f} | " + " | ".join(cells) + " |")
    L += ["", f"![pitch and fin against time]({rel['time']})", "",
          f"Over the box (plant CLalpha and CLdelta factors {UNCERTAINTY_BOX[0]:g} / "
          f"{UNCERTAINTY_BOX[1]:g}, laws designed on the nominal "
          "model): tracking RMS [mrad] / worst overshoot [%] / time at the fin limit [%]:", "",
          "| plant | " + " | ".join(STYLE) + " |", "| --- |" + " --- |" * len(STYLE)]
    names = [p[0] for p in PLANTS if f"dmpc/fixed/{p[0]}" in res["runs"]]
    for n in names:
        cells = []
        for key in STYLE:
            r = res["runs"][f"{key}/{n}"]
            cells.append(f"{_f(r['rms_mrad'], 2)} / {_f(r['worst_overshoot_pct'], 1)} / "
                         f"{_f(r['fin_at_limit_pct'], 1)}")
        L.append(f"| {n} | " + " | ".join(cells) + " |")
    L += ["", f"![box]({rel['box']})", "",
          "## Margins along the trajectory", "",
          f"The linearized loop (eq. (9)-(12) at the profile's (V, rho) every "
          f"{res['margins']['t_s'][1] - res['margins']['t_s'][0]:g} s, no fin limit; broken at the fin "
          "command, `analysis/margins.py`), nominal plant; the fixed laws keep their design-point gains, "
          "the scheduled ones take the gains of that instant. Minimum over the flight (and where):", "",
          "| law | min gain margin [dB] | at t [s] (q [kPa]) | min phase margin [deg] | at t [s] | "
          "min delay margin [s] | unstable points | worst closed-loop radius over the box |",
          "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for key in STYLE:
        s = S[key]
        worst = max(s["max_radius"].values())
        L.append(f"| {key} | {_f(s['min_gm_db'], 1)} | {s['min_gm_t_s']:g} ({s['min_gm_q_Pa'] * 1e-3:.2f}) | "
                 f"{_f(s['min_pm_deg'], 1)} | {s['min_pm_t_s']:g} | {_f(s['min_dm_s'], 3)} | "
                 f"{s['unstable_points']} | {worst:.6f} ({'stable' if worst < 1 else 'unstable'}) |")
    L += ["", "At the design point itself both variants are the same law; its margins there: "
          + "; ".join(f"{kind} {_f(res['margins'][f'{kind}/design_point']['gain_margin_db'], 1)} dB, "
                      f"{_f(res['margins'][f'{kind}/design_point']['phase_margin_deg'], 1)} deg, "
                      f"{_f(res['margins'][f'{kind}/design_point']['delay_margin_s'], 3)} s"
                      for kind in CONTROLLERS)
          + ". Scheduling can at best keep the design point's margins along the flight; the "
          "compensator's are thin there already. In the figure, points where the linearized loop is "
          "unstable are left out (the table counts them).", "",
          f"![margins against q and time]({rel['margins']})", "",
          "## Air data lost in flight", "",
          f"The scheduled laws on the nominal plant with the airspeed NaN from {res['loss_at_s']:g} s on "
          "(the density still valid): the law holds the last valid point, then flies its design point.", "",
          "| law | tracking RMS [mrad] (with air data) | refused samples | holds | fallbacks | "
          "time at fin limit [%] |", "| --- | --- | --- | --- | --- | --- |"]
    for kind in CONTROLLERS:
        r = res["runs"][f"{kind}/air-data-lost/nominal"]
        ok = res["runs"][f"{kind}/scheduled/nominal"]
        c = r["schedule_counts"]
        L.append(f"| {kind} | {_f(r['rms_mrad'], 2)} ({_f(ok['rms_mrad'], 2)}) | {c['rejected_nonfinite']} | "
                 f"{c['holds']} | {c['fallbacks']} | {_f(r['fin_at_limit_pct'], 1)} |")
    L += ["", f"![air data lost]({rel['loss']})", "", "## What scheduling bought, and where it did not", ""]
    L += findings(res, S)
    L += ["", "## In the node graph", "",
          "With `profile.enabled` the plant node flies the profile and publishes the flight condition at "
          "every law tick on `air_data/airspeed` (true airspeed [m/s]) and `air_data/density` (air density "
          "[kg/m^3]), both `std_msgs/Float64`, relative names (remap them onto a real air-data computer's "
          "topics; docs/topics.md). A controller with `schedule.enabled` subscribes to both. Float64 has no"
          " header: in real time the controller stamps each sample with its clock at arrival and applies "
          "the rules above to those stamps; in sim time the k-th pair is the condition of t_k (counted, as "
          "the reference is), and tick k waits for it, so the graph flies the offline loop exactly however "
          "late a sample is delivered (with no publisher on the topics, a plant that flies no profile, the "
          "controller stops waiting 2 s after the plant's /clock appeared without them, at most 10 s after "
          "its start, with one warning, and flies its design point until samples come). The controller's "
          "/diagnostics array gets a second status, `<node>: flight condition`, with the state "
          "(`scheduled`, `holding`, `design`, `waiting`; WARN unless scheduled) and the counters. "
          "`dmpc-pitch run --config dmpc_nominal.yaml --config envelope.yaml` flies this report's scheduled"
          " case through the graph. In sim time the graph's commands are the offline loop's to rounding "
          "(within 1e-12 rad, while one tick of air-data lag would show; "
          "`test/test_envelope_graph.py`). In real time a tick uses the latest sample that has arrived, so "
          "the air data can be a tick late.", "",
          "## What is not here", "",
          "- The comparison through the node graph (recorded, analysed): the recorder's default topics do "
          "not include the air-data topics yet and `dmpc-pitch analyze` has no envelope metrics; the "
          "numbers above are offline.",
          "- Compressibility, thrust misalignment and the change of mass and inertia along the flight are "
          "not modelled; gravity is off as everywhere in the package (docs/nonlinear_model.md).", ""]
    return "\n".join(L)


def findings(res: dict, S: dict) -> list[str]:
    """Sentences computed from the numbers (no number typed by hand)."""
    out = []
    n = len(res["margins"]["t_s"])
    for kind in CONTROLLERS:
        f, s = S[f"{kind}/fixed"], S[f"{kind}/scheduled"]
        fn, sn = f["nominal"], s["nominal"]
        better = sn["rms_mrad"] < fn["rms_mrad"]
        out.append(
            f"- **{kind}**: on the nominal plant scheduling {'lowered' if better else 'raised'} the "
            f"tracking RMS from {fn['rms_mrad']:.2f} to {sn['rms_mrad']:.2f} mrad, the worst overshoot from "
            f"{fn['worst_overshoot_pct']:.1f} to {sn['worst_overshoot_pct']:.1f} %, the time at the fin "
            f"limit from {fn['fin_at_limit_pct']:.1f} to {sn['fin_at_limit_pct']:.1f} % and the fin activity "
            f"from {fn['fin_rate_rad_s']:.3f} to {sn['fin_rate_rad_s']:.3f} rad/s; over the box the worst "
            f"RMS went from {f['worst_rms_mrad']:.2f} to {s['worst_rms_mrad']:.2f} mrad. The smallest gain "
            f"margin along the flight went from {f['min_gm_db']:.1f} dB (at {f['min_gm_t_s']:g} s) to "
            f"{s['min_gm_db']:.1f} dB (at {s['min_gm_t_s']:g} s), the smallest delay margin from "
            f"{f['min_dm_s']:.3f} to {s['min_dm_s']:.3f} s (over the points where the linearized loop is "
            f"stable: {n - f['unstable_points']} and {n - s['unstable_points']} of {n}).")
    worse = []
    for key, r in res["runs"].items():
        kind, mode, plant = key.split("/")
        if mode != "scheduled":
            continue
        fixed = res["runs"][f"{kind}/fixed/{plant}"]
        what = [f"{label} {fixed[k]:.{nd}f} -> {r[k]:.{nd}f} {unit}"
                for k, label, unit, nd in (("rms_mrad", "RMS", "mrad", 2),
                                           ("worst_overshoot_pct", "worst overshoot", "%", 1),
                                           ("fin_at_limit_pct", "time at the fin limit", "%", 1))
                if r[k] > fixed[k] + (0.005 if nd == 2 else 0.05)]
        if what:
            worse.append(f"{kind} at {plant} ({', '.join(what)})")
    out.append("- Where the scheduled law did worse than the fixed one (tracking RMS, worst overshoot or "
               "time at the fin limit): " + ("; ".join(worse) if worse else "nowhere") + ".")
    return out


# --------------------------------------------------------------------------------------
# The verb
# --------------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", action="append", default=None, metavar="FILE",
                        help="params file(s) (default: envelope.yaml, a bare name is looked up in config/)")
    parser.add_argument("--param", action="append", default=[], metavar="NODE:NAME:=VALUE",
                        help="override one node's parameter, e.g. controller:Tr_s:=2.0")
    out = parser.add_mutually_exclusive_group()
    out.add_argument("-o", "--output", default=None, metavar="DIR",
                     help=f"write envelope.md and figures/ (with envelope.json) here "
                          f"(default: {DEFAULT_OUT})")
    out.add_argument("--docs", action="store_true",
                     help="write the checkout's docs/envelope.md and docs/figures/ (the full run only)")
    parser.add_argument("--quick", action="store_true",
                        help="smoke run: nominal plant only, 8 s, margins at 0 and 8 s")


def run(args: argparse.Namespace) -> int:
    files = args.config or ["envelope.yaml"]
    try:
        bases = base_scenarios(files, args.param)
    except (ParameterError, ValueError, FileNotFoundError) as exc:
        print(f"dmpc-pitch envelope: {exc}", file=sys.stderr)
        return 2
    if args.docs and args.quick:
        print("dmpc-pitch envelope: --docs with --quick: a smoke run does not rewrite the project's "
              "docs; give -o DIR (or nothing: out/envelope)", file=sys.stderr)
        return 2
    if args.docs:
        md_path, fig_dir = SOURCE_DOCS / "envelope.md", SOURCE_DOCS / "figures"
    else:
        out = Path(args.output or DEFAULT_OUT)
        md_path, fig_dir = out / "envelope.md", out / "figures"
    command = COMMAND + "".join(f" --config {f}" for f in (args.config or [])) \
        + "".join(f" --param {p}" for p in args.param) + (" --quick" if args.quick else "") \
        + (" --docs" if args.docs else "")
    t0 = time.perf_counter()
    if args.quick:
        res = compare(bases, 8.0, plants=PLANTS[:1], margin_step_s=8.0, n_freq=300)
    else:
        res = compare(bases, None)
    res["elapsed_s"] = time.perf_counter() - t0
    figs = figures(res, bases, fig_dir)
    md_path.parent.mkdir(parents=True, exist_ok=True)
    md_path.write_text(markdown(res, bases, figs, md_path, command))
    data = {k: v for k, v in res.items() if k != "traces"}
    data["summary"] = summary(res)
    (fig_dir / "envelope.json").write_text(json.dumps(data, indent=1, default=float))
    print(f"wrote {md_path}, {len(figs)} figures and envelope.json in {fig_dir} "
          f"({time.perf_counter() - t0:.0f} s)")
    return 0

"""PNG figures of the reproduction (matplotlib, Agg), small enough to commit."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..core.params import UNCERTAINTY_BOX  # noqa: E402
from ..core.process import frequency_response, step_response  # noqa: E402
from .readings import PAPER  # noqa: E402
from .studies import CORNERS  # noqa: E402

DPI = 80


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def fig3_bode(path: Path, rocket, act, sens, resonance_rad_s: float) -> Path:
    """Fig. 3: Bode of Gr(s) = Ga Grb Gs e^{-s Td} (eq. (12))."""
    w = np.logspace(-2, 2, 2000)
    mag, ph = frequency_response(rocket, act, sens, w)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(6.4, 5.0), sharex=True)
    ax1.semilogx(w, 20 * np.log10(mag))
    ax1.axvline(resonance_rad_s, color="C1", ls="--", lw=1, label=f"peak {resonance_rad_s:.2f} rad/s")
    ax1.axvline(PAPER["resonance_rad_s"], color="C3", ls=":", lw=1, label="paper: about 2.1 rad/s")
    ax1.set_ylabel("amplitude [dB]")
    ax1.legend(fontsize=8)
    ax2.semilogx(w, ph)
    ax2.set_ylabel("phase [deg]")
    ax2.set_xlabel("w [rad/s]")
    for ax in (ax1, ax2):
        ax.grid(True, which="both", lw=0.3)
    ax1.set_title(f"Gr(jw), measured rate per fin command (rho = {rocket.rho_kg_m3:g} kg/m^3)", fontsize=9)
    return _save(fig, path)


def fig4_open_loop_step(path: Path, rocket, act, sens, duration_s: float = 10.0) -> Path:
    """Fig. 4: open-loop measured rate for a unit fin-command step (delay included)."""
    t = np.linspace(0.0, duration_s, 4001)
    y = step_response(rocket, act, sens, t)
    fig, ax = plt.subplots(figsize=(6.4, 3.2))
    ax.plot(t, y)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("measured rate [rad/s per rad]")
    ax.grid(True, lw=0.3)
    ax.set_title("open-loop step of Gr (eq. (12))", fontsize=9)
    return _save(fig, path)


def fig5_nominal(path: Path, corners: dict) -> Path:
    """Fig. 5: both controllers at the nominal point: pitch and fin command."""
    i = CORNERS.index((1.0, 1.0))
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(6.4, 5.0), sharex=True)
    for kind, style in (("dmpc", "-"), ("compensator", "--")):
        r = corners[kind]["result"]
        ax1.plot(r.t_s, r.pitch_rad[i], style, label=kind)
        ax2.plot(r.t_s, r.command_rad[i], style, label=kind, lw=0.8)
    ax1.set_ylabel("pitch yp [rad]")
    ax2.set_ylabel("fin command u [rad]")
    ax2.set_xlabel("t [s]")
    ax1.legend(fontsize=8)
    for ax in (ax1, ax2):
        ax.grid(True, lw=0.3)
    return _save(fig, path)


def fig_variation(path: Path, corners: dict, kind: str, title: str) -> Path:
    """Fig. 6 / 7: one controller at the nine corners (nominal, both +, both - highlighted)."""
    r = corners[kind]["result"]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(6.4, 5.0), sharex=True)
    lo, hi = UNCERTAINTY_BOX
    bold = {(1.0, 1.0): "k", (hi, hi): "C3", (lo, lo): "C0"}
    for i, c in enumerate(CORNERS):
        color = bold.get(c, "0.6")
        lw = 1.2 if c in bold else 0.6
        label = f"CLa x{c[0]:g}, CLd x{c[1]:g}" if c in bold else None
        ax1.plot(r.t_s, r.pitch_rad[i], color=color, lw=lw, label=label)
        ax2.plot(r.t_s, r.command_rad[i], color=color, lw=lw * 0.7)
    ax1.set_ylabel("pitch yp [rad]")
    ax2.set_ylabel("fin command u [rad]")
    ax2.set_xlabel("t [s]")
    ax1.legend(fontsize=7, title="grey: other corners", title_fontsize=7)
    ax1.set_title(title, fontsize=9)
    for ax in (ax1, ax2):
        ax.grid(True, lw=0.3)
    return _save(fig, path)


def fig_rho_sweep(path: Path, rhos, sweep: dict, comp_unstable_rho: float) -> Path:
    """Kd, Kxm1 and the resonance against rho for the readings (a1 sign: one line, it is
    indistinguishable at this scale)."""
    fig, axes = plt.subplots(2, 2, figsize=(8.0, 5.6), sharex=True)
    (ax_kd, ax_res), (ax_k0, ax_k1) = axes
    for rd, v in sweep.items():
        if rd.a1 != "printed":
            continue
        label = f"b1 {rd.b1}, {rd.ar}"
        ls = "-" if rd.ar == "exp(-Ts/Tr)" else "--"
        color = "C0" if rd.b1 == "CLdelta" else "C2"
        ax_kd.plot(rhos, v["Kd"], ls, color=color, label=label)
        ax_k0.plot(rhos, v["Kxm1"][:, 0], ls, color=color)
        ax_k1.plot(rhos, v["Kxm1"][:, 1], ls, color=color)
        if rd.ar == "exp(-Ts/Tr)":
            ax_res.plot(rhos, v["resonance_rad_s"], color=color, label=f"b1 {rd.b1}")
    ax_kd.axhline(PAPER["Kd"], color="C3", lw=1, label="paper")
    ax_kd.set_ylim(-3.0, 0.0)
    ax_k0.axhline(PAPER["Kxm1"][0], color="C3", lw=1)
    ax_k1.axhline(PAPER["Kxm1"][1], color="C3", lw=1)
    ax_res.axhline(PAPER["resonance_rad_s"], color="C3", lw=1, label="paper (about)")
    for ax in axes.ravel():
        ax.axvline(1.225, color="0.5", ls=":", lw=1)
        ax.axvline(comp_unstable_rho, color="C1", ls="-.", lw=1)
        ax.grid(True, lw=0.3)
    ax_kd.set_ylabel("Kd")
    ax_res.set_ylabel("resonance [rad/s]")
    ax_k0.set_ylabel("Kxm1[0] (companion)")
    ax_k1.set_ylabel("Kxm1[1] (companion)")
    ax_k0.set_xlabel("rho [kg/m^3]")
    ax_k1.set_xlabel("rho [kg/m^3]")
    ax_kd.legend(fontsize=7)
    ax_res.legend(fontsize=7)
    ax_kd.set_title("dotted: ISA sea level; dash-dot: compensator unstable above", fontsize=8)
    return _save(fig, path)


def fig_tr_sweep(path: Path, rows: list[dict], comp_nominal: dict) -> Path:
    """Trade-off of Tr and H: nominal settling, oscillation, saturation, delay margin."""
    Hs = sorted({r["H"] for r in rows})
    fig, axes = plt.subplots(2, 2, figsize=(8.0, 5.6), sharex=True)
    (ax_ts, ax_osc), (ax_lim, ax_dm) = axes
    for j, H in enumerate(Hs):
        rr = [r for r in rows if r["H"] == H]
        Tr = [r["Tr_s"] for r in rr]
        c = f"C{j}"
        ax_ts.plot(Tr, [r["nominal"]["settling_time_s"] for r in rr], "o-", color=c, ms=3, label=f"H = {H}")
        ax_osc.plot(Tr, [r["worst_oscillation"] for r in rr], "o-", color=c, ms=3)
        ax_lim.plot(Tr, [r["worst_time_at_limit_s"] for r in rr], "o-", color=c, ms=3)
        ax_dm.plot(Tr, [r["margins"]["delay_margin_s"] for r in rr], "o-", color=c, ms=3)
    ax_ts.axhline(comp_nominal["settling_time_s"], color="k", ls="--", lw=1, label="compensator")
    ax_osc.axhline(comp_nominal["oscillation_energy"], color="k", ls="--", lw=1)
    ax_lim.axhline(comp_nominal["time_at_limit_s"], color="k", ls="--", lw=1)
    ax_ts.set_ylabel("nominal 2 % settling [s]")
    ax_osc.set_ylabel("worst corner rate energy > 1 Hz")
    ax_lim.set_ylabel("worst corner time at fin limit [s]")
    ax_dm.set_ylabel("nominal delay margin [s]")
    for ax in axes.ravel():
        ax.set_xscale("log")
        ax.grid(True, which="both", lw=0.3)
    ax_osc.set_yscale("log")
    ax_dm.set_yscale("log")
    ax_lim.set_xlabel("Tr [s]")
    ax_dm.set_xlabel("Tr [s]")
    ax_ts.legend(fontsize=7)
    return _save(fig, path)


def fig_compensator_discretization(path: Path, rows: list[dict]) -> Path:
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(6.4, 5.0), sharex=True)
    for r in rows:
        lab = f"{r['name']} (Ts = {1e3 * r['Ts_s']:g} ms)"
        ax1.plot(r["t_s"], r["pitch_rad"], lw=0.9, label=lab)
        ax2.plot(r["t_s"], r["command_rad"], lw=0.6)
    ax1.set_xlim(0, 10)
    ax1.set_ylabel("pitch [rad]")
    ax2.set_ylabel("fin command [rad]")
    ax2.set_xlabel("t [s]")
    ax1.legend(fontsize=7)
    for ax in (ax1, ax2):
        ax.grid(True, lw=0.3)
    ax1.set_title("compensator at the nominal point: discretization of Gf", fontsize=9)
    return _save(fig, path)


def fig_monte_carlo(path: Path, mc) -> Path:
    """Samples of the box: settled (dot) or not (cross), per controller."""
    fig, axes = plt.subplots(1, 2, figsize=(8.0, 3.6), sharey=True)
    for ax, kind in zip(axes, ("dmpc", "compensator"), strict=True):
        ok = mc.tables[kind]["settled"] > 0.5
        ax.plot(mc.a[ok], mc.d[ok], ".", ms=2, color="C0", label="settled")
        ax.plot(mc.a[~ok], mc.d[~ok], "x", ms=3, color="C3", label="not settled")
        ax.set_title(f"{kind}: {100 * ok.mean():.1f} % settled (rho = {mc.rho_kg_m3:g})", fontsize=9)
        ax.set_xlabel("CLalpha factor")
        ax.grid(True, lw=0.3)
    axes[0].set_ylabel("CLdelta factor")
    axes[1].legend(fontsize=7, loc="upper left")
    return _save(fig, path)

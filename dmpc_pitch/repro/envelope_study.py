"""The envelope study: fixed against scheduled gains along a flight profile, offline.

The numbers of ``dmpc-pitch envelope`` (``repro.envelope`` writes the figures and the
report from them).

Both controllers (DMPC, compensator), each with fixed gains (designed at the trim point of
Sec. 2, the paper's) and scheduled on the flight condition the plant flies
(``core.scheduling``), fly the profile of ``config/envelope.yaml`` (eq. (1)-(8) along it,
``core.trajectory``) with the nominal plant and the four corners of the +-40 % box of
Sec. 4 (CLalpha, CLdelta factors 0.6 / 1.4; the laws are designed on the nominal model).
Per run: tracking RMS, overshoot and settling after each reference step, fin use. Along
the profile: the loop margins of the linearized loop (eq. (9)-(12) at the flight
condition of each instant, ``analysis.margins``) for the nominal plant, and closed-loop
stability (spectral radius) at the corners. One run per controller with the air data lost
mid-flight shows the hold and the fall-back to the design point. Every number of the
report comes from this command; ``envelope.json`` next to it holds them all.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..analysis import margins as mg
from ..analysis import metrics
from ..config.scenario import Scenario
from ..core import atmosphere
from ..core.params import UNCERTAINTY_BOX, ParameterError
from ..core.scheduling import rocket_at
from ..core.trajectory import FlightProfile
from ..sim.closed_loop import SimResult, simulate

CONTROLLERS = ("dmpc", "compensator")
MODES = ("fixed", "scheduled")
PLANTS = (("nominal", 1.0, 1.0),
          *((f"a{a}_d{d}", a, d) for a in UNCERTAINTY_BOX for d in UNCERTAINTY_BOX))
LOSS_AT_S = 20.0              # the air-data loss run: NaN airspeed from this time on


# --------------------------------------------------------------------------------------
# Scenarios
# --------------------------------------------------------------------------------------
def base_scenarios(files: list[str], params: list[str]) -> dict[str, Scenario]:
    """controller -> the Scenario of the params files (the profile on, as configured)."""
    from ..config.build import scenario_from_configs
    from ..config.kinds import CONTROLLER_NODE
    from ..config.loading import loop_configs, parse_param_option
    from ..config.paths import resolve_config

    paths = [resolve_config(f) for f in files]
    overrides: dict = {}
    for text in params:
        node, name, value = parse_param_option(text)
        overrides.setdefault(node, {})[name] = value
    out = {}
    for law in CONTROLLERS:
        sc = scenario_from_configs(loop_configs(paths, law, overrides), CONTROLLER_NODE[law])
        if not sc.profile.enabled:
            raise ParameterError("profile.enabled = false: the envelope comparison needs the plant to "
                                 "fly a profile (config/envelope.yaml sets it)")
        if sc.reference.kind != "steps":
            raise ParameterError(f"reference kind = {sc.reference.kind!r}: expected 'steps' (the "
                                 "comparison measures each step)")
        out[law] = sc
    return out


def case(base: Scenario, mode: str, a: float, d: float) -> Scenario:
    return base.with_(schedule=base.schedule.replace(enabled=mode == "scheduled"),
                      rocket=base.rocket.varied(a, d))


def steps_of(sc: Scenario, duration_s: float) -> list[tuple[float, float, float, float]]:
    """(t_step, from, to, t_end) of each reference step inside the run."""
    times, values = sc.reference.step_times_s, sc.reference.step_values_rad
    out, prev = [], 0.0
    for i, (t, v) in enumerate(zip(times, values, strict=True)):
        end = times[i + 1] if i + 1 < len(times) else duration_s
        if t < duration_s and v != prev:
            out.append((t, prev, v, min(end, duration_s)))
        prev = v
    return out


# --------------------------------------------------------------------------------------
# Metrics of one run
# --------------------------------------------------------------------------------------
def run_metrics(r: SimResult, steps) -> dict:
    e = r.pitch_rad - r.ref_rad
    fins = metrics.fin_metrics(r.t_s, r.command_rad, r.limit_rad)
    per_step = []
    for t0, y0, y1, t1 in steps:
        keep = (r.t_s >= t0 - 1e-9) & (r.t_s < t1 - 1e-9)
        s = metrics.step_metrics(r.t_s[keep], r.pitch_rad[keep], y1, y0, t_step_s=t0,
                                 ss_window_s=min(2.0, 0.5 * (t1 - t0)))
        settled = s["settled"] and math.isfinite(s["settling_time_s"])
        q_Pa = float(np.interp(t0, r.t_s, r.dynamic_pressure_Pa)) if r.airspeed_m_s is not None else math.nan
        per_step.append(dict(t_s=t0, q_Pa=q_Pa, overshoot_pct=float(s["overshoot_pct"]),
                             settling_time_s=float(s["settling_time_s"]) if settled else math.inf))
    duration = float(r.t_s[-1] - r.t_s[0])
    return dict(rms_mrad=1e3 * float(np.sqrt(np.mean(e * e))),
                max_error_mrad=1e3 * float(np.max(np.abs(e))),
                worst_overshoot_pct=max((s["overshoot_pct"] for s in per_step), default=math.nan),
                worst_settling_s=max((s["settling_time_s"] for s in per_step), default=math.nan),
                fin_rms_mrad=1e3 * float(np.sqrt(np.mean(r.command_rad ** 2))),
                fin_at_limit_pct=100.0 * fins["fraction_at_limit"],
                fin_rate_rad_s=fins["total_variation_rad"] / duration,
                steps=per_step, schedule_counts=r.schedule_counts)


# --------------------------------------------------------------------------------------
# Margins along the profile
# --------------------------------------------------------------------------------------
def _feedback(law, mode: str, V: float, rho: float):
    form = law.form_at(V, rho) if mode == "scheduled" else law.form
    return mg.feedback_part(mg.law_controller(form))


def margins_along(bases: dict[str, Scenario], times_s, n_freq: int) -> dict:
    """Margins (nominal plant) and the closed-loop spectral radius (every plant) at each
    time of ``times_s``, for each controller and mode, at the profile's flight condition."""
    out: dict = {"t_s": [float(t) for t in times_s], "q_Pa": []}
    sc0 = bases["dmpc"]
    fp = FlightProfile(sc0.profile)
    cond = [fp.condition(t) for t in times_s]
    out["q_Pa"] = [atmosphere.dynamic_pressure_Pa(rho, V) for V, rho in cond]
    for kind in CONTROLLERS:
        sc = bases[kind]
        sched = case(sc, "scheduled", 1.0, 1.0).law()
        fixed = case(sc, "fixed", 1.0, 1.0).law()
        omega = mg.frequency_grid(sc.Ts_s, n_freq)
        d = sc.nominal_design_rocket()
        P = mg.plant_discrete(d, sc.actuator, sc.sensor, sc.Ts_s)
        m = mg.margins(mg.loop_transfer(P, _feedback(fixed, "fixed", d.u_m_s, d.rho_kg_m3)), omega)
        out[f"{kind}/design_point"] = {k: m[k] for k in ("gain_margin_db", "phase_margin_deg",
                                                         "delay_margin_s", "closed_loop_stable")}
        for mode, law in (("fixed", fixed), ("scheduled", sched)):
            rows, radius = [], {name: [] for name, _, _ in PLANTS}
            for V, rho in cond:
                ctrl = _feedback(law, mode, V, rho)
                for name, a, d in PLANTS:
                    plant = rocket_at(sc.rocket.varied(a, d), V, rho)
                    abc = mg.plant_matrices(plant, sc.actuator, sc.sensor, sc.Ts_s)
                    radius[name].append(mg.closed_loop_radius(abc, ctrl))
                P = mg.plant_discrete(rocket_at(sc.rocket, V, rho), sc.actuator, sc.sensor, sc.Ts_s)
                m = mg.margins(mg.loop_transfer(P, ctrl), omega)
                rows.append({k: m[k] for k in ("gain_margin_db", "phase_margin_deg", "delay_margin_s",
                                               "closed_loop_stable")})
            out[f"{kind}/{mode}"] = dict(margins=rows, radius=radius)
    return out


# --------------------------------------------------------------------------------------
# The whole comparison
# --------------------------------------------------------------------------------------
def compare(bases: dict[str, Scenario], duration_s: float | None, plants=PLANTS, margin_step_s: float = 5.0,
            n_freq: int = 600, progress=print) -> dict:
    sc0 = bases["dmpc"]
    duration = sc0.reference.duration_s if duration_s is None else duration_s
    steps = steps_of(sc0, duration)
    res: dict = {"duration_s": duration, "steps": steps, "runs": {}, "traces": {}}
    for kind in CONTROLLERS:
        for mode in MODES:
            for name, a, d in plants:
                t0 = time.perf_counter()
                r = simulate(case(bases[kind], mode, a, d), duration)
                res["runs"][f"{kind}/{mode}/{name}"] = run_metrics(r, steps)
                if name == "nominal":
                    res["traces"][f"{kind}/{mode}"] = r
                progress(f"  {kind:11s} {mode:9s} {name:9s} {time.perf_counter() - t0:5.1f} s")
    # air data lost mid-flight (NaN airspeed, density still valid)
    loss_ns = int(round(min(LOSS_AT_S, 0.5 * duration) * 1e9))

    def lost(t_ns, V, rho):
        return [(t_ns, V if t_ns < loss_ns else math.nan, rho)]

    for kind in CONTROLLERS:
        r = simulate(case(bases[kind], "scheduled", 1.0, 1.0), duration, air_data=lost)
        res["runs"][f"{kind}/air-data-lost/nominal"] = run_metrics(r, steps)
        res["traces"][f"{kind}/air-data-lost"] = r
        progress(f"  {kind:11s} air data lost at {loss_ns * 1e-9:g} s")
    res["loss_at_s"] = loss_ns * 1e-9
    times = np.arange(0.0, duration + 1e-9, margin_step_s)
    res["margins"] = margins_along(bases, times, n_freq)
    progress(f"  margins at {times.size} points along the profile")
    return res


# --------------------------------------------------------------------------------------
# The figures the report quotes
# --------------------------------------------------------------------------------------
def _argmin_stable(rows, field: str) -> int:
    """Index of the smallest ``field`` (an unstable point counts as the smallest)."""
    return int(np.argmin([r[field] if r["closed_loop_stable"] else -np.inf for r in rows]))


def summary(res: dict) -> dict:
    """The figures the text quotes: per controller, fixed vs scheduled on the nominal plant
    and worst over the box; the minimum margins along the profile."""
    out: dict = {}
    names = [p[0] for p in PLANTS if any(k.endswith("/" + p[0]) for k in res["runs"])]
    for kind in CONTROLLERS:
        for mode in MODES:
            runs = [res["runs"][f"{kind}/{mode}/{n}"] for n in names]
            rows = res["margins"][f"{kind}/{mode}"]["margins"]
            radius = res["margins"][f"{kind}/{mode}"]["radius"]
            stable = [r for r in rows if r["closed_loop_stable"]]
            i_gm = _argmin_stable(rows, "gain_margin_db")
            i_pm = _argmin_stable(rows, "phase_margin_deg")
            out[f"{kind}/{mode}"] = dict(
                nominal=runs[0], worst_rms_mrad=max(r["rms_mrad"] for r in runs),
                worst_overshoot_pct=max(r["worst_overshoot_pct"] for r in runs),
                worst_at_limit_pct=max(r["fin_at_limit_pct"] for r in runs),
                min_gm_db=float(rows[i_gm]["gain_margin_db"]) if stable else math.nan,
                min_gm_t_s=res["margins"]["t_s"][i_gm], min_gm_q_Pa=res["margins"]["q_Pa"][i_gm],
                min_pm_deg=float(rows[i_pm]["phase_margin_deg"]) if stable else math.nan,
                min_pm_t_s=res["margins"]["t_s"][i_pm],
                min_dm_s=min((r["delay_margin_s"] for r in stable), default=math.nan),
                unstable_points=len(rows) - len(stable),
                max_radius={n: max(v) for n, v in radius.items()})
    return out

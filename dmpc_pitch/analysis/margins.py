"""Loop margins (gain, phase, delay) of both controllers, linearized (no fin limit).

The loop is a discrete-time system at the controller's Ts, broken at the fin command u
(the controller's output, before the delay Td and the actuator):

    L(z) = -C(z) P(z),   closed loop stable  <=>  1 + L has no zeros outside |z| = 1,

so ``control.stability_margins(L)`` gives the usual margins of negative unity feedback.

- P(z): u(k) (held over [t_k, t_k+1)) -> [measured pitch, measured rate] at t_k, the
  exact sampled model of Ga Grb Gs (eq. (11)-(12)) with the sensor's integrated pitch,
  and the delay Td represented exactly by the split interval (Td = m Ts + f,
  ``core.delay.split_delay_matrices``): x(k+1) = Phi x + G_old u(k-m-1) + G_new u(k-m).
- C(z) of either law: unsaturated it is its linear form (``core.linear_law``),
  u = L z + d v, z+ = M z + N u + E v with v = [w, yp, q], so
  z+ = (M + N L) z + (N d + E) v, u = L z + d v (DMPC: eq. (19)-(20); compensator:
  eq. (23), u = Kp (w - theta) - Kr Gf(z) omega_s).

Delay margin: the extra continuous delay that turns the phase margin at a gain
crossover w_c to zero, DM = PM / w_c, the smallest over all crossovers. For a sampled
loop this is exact for whole samples and a close approximation in between (the plant is
low-pass); ``closed_loop_spectral_radius(extra_delay_s=...)`` gives the exact answer to
compare with (the tests do).
"""

from __future__ import annotations

import functools
import math

import control as ct
import numpy as np

from ..core.actuator import actuator_tf
from ..core.body_linear import body_rate_tf
from ..core.compensator import linear_form as compensator_form
from ..core.delay import split_delay_matrices
from ..core.dmpc import DMPCDesign
from ..core.dmpc import linear_form as dmpc_form
from ..core.linear_law import LinearForm
from ..core.lti import StateSpace
from ..core.params import ActuatorParams, CompensatorParams, RocketParams, SensorParams
from ..core.sensor import sensor_tf

KINDS = ("dmpc", "compensator")


# --------------------------------------------------------------------------------------
# The sampled plant, eq. (11)-(12)
# --------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=32)
def _actuator_ss(act: ActuatorParams) -> StateSpace:
    return StateSpace.from_tf(*actuator_tf(act))


@functools.lru_cache(maxsize=32)
def _sensor_ss(sens: SensorParams) -> StateSpace:
    return StateSpace.from_tf(*sensor_tf(sens)).with_integrated_output(0)


def continuous_chain(rocket: RocketParams, act: ActuatorParams, sens: SensorParams) -> StateSpace:
    """Ga, Grb, Gs in series; outputs [measured rate, measured pitch] (rational part of eq. (12))."""
    grb = StateSpace.from_tf(*body_rate_tf(rocket))
    return _actuator_ss(act).series(grb).series(_sensor_ss(sens))


def plant_matrices(rocket: RocketParams, act: ActuatorParams, sens: SensorParams, Ts_s: float,
                   delay_s: float | None = None):
    """(A, B, C) of ``plant_discrete`` as numpy arrays (D = 0)."""
    delay_s = act.delay_s if delay_s is None else delay_s
    ch = continuous_chain(rocket, act, sens)
    Phi, G_old, G_new, m = split_delay_matrices(ch, Ts_s, delay_s)
    n, nh = ch.n, m + 1
    A = np.zeros((n + nh, n + nh))
    B = np.zeros((n + nh, 1))
    A[:n, :n] = Phi
    A[:n, n + m:n + m + 1] = G_old                    # u(k-m-1)
    if m == 0:
        B[:n] = G_new
    else:
        A[:n, n + m - 1:n + m] = G_new                # u(k-m)
    B[n, 0] = 1.0                                     # u(k) -> u(k-1)
    for i in range(1, nh):
        A[n + i, n + i - 1] = 1.0
    C = np.hstack([ch.C[::-1], np.zeros((2, nh))])    # [pitch, rate]
    return A, B, C


def plant_discrete(rocket: RocketParams, act: ActuatorParams, sens: SensorParams, Ts_s: float,
                   delay_s: float | None = None) -> ct.StateSpace:
    """Exact sampled plant u(k) -> [pitch_meas, rate_meas](k) with the delay split (eq. (12)).

    States: the chain's x, then the held inputs u(k-1), ..., u(k-m-1).
    """
    A, B, C = plant_matrices(rocket, act, sens, Ts_s, delay_s)
    return ct.ss(A, B, C, np.zeros((2, 1)), Ts_s, inputs=["u"], outputs=["pitch", "rate"])


def closed_loop_poles(plant_abc, controller: ct.StateSpace) -> np.ndarray:
    """Poles of plant (A, B, C; D = 0) closed by a [pitch, rate] -> u controller (numpy only).

    The same loop as ``feedback(loop_transfer(...), 1)``, without building python-control
    objects (for Monte Carlo samples).
    """
    Ap, Bp, Cp = plant_abc
    Ac, Bc, Cc, Dc = controller.A, controller.B, controller.C, controller.D
    A = np.block([[Ap + Bp @ Dc @ Cp, Bp @ Cc], [Bc @ Cp, Ac]])
    return np.linalg.eigvals(A)


def excited_poles(plant_abc, controller: ct.StateSpace, rel_tol: float = 1e-6):
    """The closed-loop poles that the loop's responses contain: (poles, weights).

    A realization of the loop can hold modes that no input reaches (the DMPC with its
    estimator keeps the difference of its two models, an open-loop mode of the model that
    nothing excites). A pole's weight is the size of its modal residue from a disturbance
    at the fin input and a disturbance on the measured pitch to the measured pitch, relative
    to the largest; poles with a weight below ``rel_tol`` are left out.
    """
    Ap, Bp, Cp = plant_abc
    Ac, Bc, Cc, Dc = controller.A, controller.B, controller.C, controller.D
    A = np.block([[Ap + Bp @ Dc @ Cp, Bp @ Cc], [Bc @ Cp, Ac]])
    nc = Ac.shape[0]
    B = np.hstack([np.vstack([Bp, np.zeros((nc, 1))]), np.vstack([Bp @ Dc[:, :1], Bc[:, :1]])])
    C = np.hstack([Cp[:1], np.zeros((1, nc))])
    lam, V = np.linalg.eig(A)
    W = np.linalg.inv(V)
    res = np.abs(C @ V).ravel() * np.linalg.norm(W @ B, axis=1)
    weight = res / max(float(np.max(res)), 1e-300)
    keep = weight >= rel_tol
    return lam[keep], weight[keep]


def closed_loop_radius(plant_abc, controller: ct.StateSpace) -> float:
    """Largest |pole| of ``closed_loop_poles`` (< 1: stable)."""
    return float(np.max(np.abs(closed_loop_poles(plant_abc, controller))))


# --------------------------------------------------------------------------------------
# The controllers as linear systems (reference = 0)
# --------------------------------------------------------------------------------------
def law_controller(form: LinearForm) -> ct.StateSpace:
    """Either law, unsaturated, from [ref, pitch, rate] to u (its linear form)."""
    A, B, C, D = form.state_space()
    return ct.ss(A, B, C, D, form.Ts_s, inputs=["ref", "pitch", "rate"], outputs=["u"])


def dmpc_controller(design: DMPCDesign) -> ct.StateSpace:
    """Unsaturated DMPC from [ref, pitch, rate] to u (rate unused), eq. (19)-(20)."""
    return law_controller(dmpc_form(design))


def compensator_controller(p: CompensatorParams, Ts_s: float) -> ct.StateSpace:
    """Compensator eq. (23) from [ref, pitch, rate] to u: u = Kp (w - theta) - Kr Gf(z) omega."""
    return law_controller(compensator_form(p, Ts_s))


def feedback_part(controller: ct.StateSpace) -> ct.StateSpace:
    """The controller with the reference set to zero: [pitch, rate] -> u."""
    return ct.ss(controller.A, controller.B[:, 1:], controller.C, controller.D[:, 1:], controller.dt,
                 inputs=["pitch", "rate"], outputs=["u"])


def dmpc_feedback(design: DMPCDesign) -> ct.StateSpace:
    """DMPC from [pitch, rate] to u with w = 0."""
    return feedback_part(dmpc_controller(design))


def compensator_feedback(p: CompensatorParams, Ts_s: float) -> ct.StateSpace:
    """Compensator from [pitch, rate] to u with w = 0: u = -Kp theta - Kr Gf(z) omega."""
    return feedback_part(compensator_controller(p, Ts_s))


def closed_loop(plant: ct.StateSpace, controller: ct.StateSpace) -> ct.StateSpace:
    """Linear closed loop from the reference to [pitch, rate, u] (no fin limit)."""
    return ct.interconnect([plant, controller], inplist=["ref"], outlist=["pitch", "rate", "u"])


def loop_transfer(plant: ct.StateSpace, controller: ct.StateSpace) -> ct.StateSpace:
    """Return ratio at the fin command: L = -C P (SISO, same Ts)."""
    return -ct.series(plant, controller)


def scenario_loop(sc, kind: str, CLalpha_factor: float = 1.0, CLdelta_factor: float = 1.0,
                  Ts_s: float | None = None, extra_delay_s: float = 0.0) -> ct.StateSpace:
    """L(z) for a ``sim.closed_loop.Scenario``: controller designed on the nominal rocket
    (``sc.design_rocket`` or factors 1), plant at the given factors, its delay Td
    increased by ``extra_delay_s`` (the controller's internal model keeps its own)."""
    if kind not in KINDS:
        raise ValueError(f"kind = {kind!r}: expected one of {KINDS}")
    Ts = sc.Ts_s if Ts_s is None else Ts_s
    if Ts != sc.Ts_s:
        sc = sc.with_(timing=sc.timing.replace(rate_hz=1.0 / Ts, physics_rate_hz=1.0 / Ts))
    plant = plant_discrete(sc.rocket.varied(CLalpha_factor, CLdelta_factor), sc.actuator,
                           sc.sensor, Ts, delay_s=sc.actuator.delay_s + extra_delay_s)
    ctrl = feedback_part(law_controller(sc.with_(loop=sc.loop.replace(controller=kind)).law().form))
    return loop_transfer(plant, ctrl)


# --------------------------------------------------------------------------------------
# Margins
# --------------------------------------------------------------------------------------
def closed_loop_spectral_radius(L: ct.StateSpace) -> float:
    """Largest |pole| of the unity negative feedback around L (< 1: stable)."""
    return float(np.max(np.abs(ct.poles(ct.feedback(L, 1)))))


def frequency_grid(Ts_s: float, n: int = 2000) -> np.ndarray:
    """Log grid from 1e-3 rad/s to just below the Nyquist frequency pi/Ts [rad/s]."""
    return np.logspace(-3.0, np.log10(0.9999 * np.pi / Ts_s), n)


#: points of ``margins``' default grid: python-control's FRD method evaluates its spline one
#: frequency at a time, so its cost is the grid's length; on this package's loops (both laws,
#: the corners of the box, Ts 5-20 ms) 800 points give the margins of a 2000-point grid to
#: 3e-5 (gain margin, stability margin) and 2e-8 (phase margin, crossover, delay margin) relative
MARGIN_GRID_POINTS = 800


def margins(L: ct.StateSpace, omega_rad_s: np.ndarray | None = None) -> dict:
    """Gain, phase and delay margins of the discrete loop L (python-control, all crossovers).

    The crossings are found by ``control.stability_margins`` on the frequency response
    of L over ``omega_rad_s`` (default ``frequency_grid`` of ``MARGIN_GRID_POINTS``): its polynomial method is
    ill-conditioned for loops of this order (17-20 states) and reports spurious
    crossings near w = 0. The Nyquist frequency, where L is real, is checked directly.

    Keys: ``gain_margin`` (smallest factor > 1 at a -180 deg crossing, inf if none; for
    an unstable loop the largest factor < 1, i.e. a negative margin in dB),
    ``gain_margin_db``, ``lower_gain_margin`` (stable loop: largest factor < 1, 0 if none:
    the loop goes unstable if its gain drops below it), ``phase_margin_deg`` (smallest over the
    gain crossovers), ``w_gain_crossover_rad_s`` (where that is), ``delay_margin_s``
    (min PM/w_c over the crossovers; 0 if the loop is unstable), ``stability_margin``
    (min |1 + L|), ``closed_loop_stable``, ``open_loop_unstable_poles``.
    """
    omega = (frequency_grid(L.dt, MARGIN_GRID_POINTS) if omega_rad_s is None
             else np.asarray(omega_rad_s, float))
    gm, pm, sm, w180, wc, _ws = ct.stability_margins(ct.frd(L, omega), returnall=True)
    gm, pm, wc = np.atleast_1d(gm), np.atleast_1d(pm), np.atleast_1d(wc)
    nyquist = complex(np.squeeze(L(-1.0)))        # L(-1) is real: a -180 deg crossing if < 0
    if nyquist.real < 0.0:
        gm = np.append(gm, 1.0 / abs(nyquist))
    upper = gm[gm > 1.0]
    lower = gm[gm < 1.0]
    stable = closed_loop_spectral_radius(L) < 1.0
    g_low = float(np.max(lower)) if lower.size else 0.0
    if stable:
        g_up = float(np.min(upper)) if upper.size else math.inf
    else:                        # unstable: the factor (< 1) that would restore stability, if any
        g_up, g_low = (g_low if lower.size else math.nan), math.nan
    g_db = 20 * math.log10(g_up) if (g_up > 0 and math.isfinite(g_up)) else g_up
    if pm.size:
        i = int(np.argmin(np.abs(pm)))
        pm_min, w_pm = float(pm[i]), float(wc[i])
        dms = np.remainder(np.radians(pm), 2 * np.pi) / wc
        dm = float(np.min(dms)) if stable else 0.0
    else:
        pm_min, w_pm, dm = math.inf, math.nan, math.inf if stable else 0.0
    n_unstable = int(np.sum(np.abs(ct.poles(L)) > 1.0 + 1e-9))
    return dict(gain_margin=g_up, gain_margin_db=g_db, lower_gain_margin=g_low,
                phase_margin_deg=pm_min, w_gain_crossover_rad_s=w_pm, delay_margin_s=dm,
                stability_margin=float(np.min(sm)) if np.size(sm) else math.inf,
                closed_loop_stable=bool(stable), open_loop_unstable_poles=n_unstable)


def loop_margins(sc, kind: str, CLalpha_factor: float = 1.0, CLdelta_factor: float = 1.0,
                 Ts_s: float | None = None) -> dict:
    """``margins`` of ``scenario_loop``: the one call the reports use."""
    return margins(scenario_loop(sc, kind, CLalpha_factor, CLdelta_factor, Ts_s))


# --------------------------------------------------------------------------------------
# The same margins from numpy alone (Monte Carlo and tuning: about 100x faster)
# --------------------------------------------------------------------------------------
def frequency_response(A, B, C, D, Ts_s: float, omega_rad_s) -> np.ndarray:
    """SISO L(e^{j w Ts}) = C (zI - A)^-1 B + D at the frequencies ``omega_rad_s``."""
    A, B, C = np.asarray(A, float), np.asarray(B, float), np.asarray(C, float)
    z = np.exp(1j * np.asarray(omega_rad_s, float) * Ts_s)
    n = A.shape[0]
    M = z[:, None, None] * np.eye(n)[None] - A[None]
    X = np.linalg.solve(M, np.broadcast_to(B[:, :1], (z.size, n, 1)))
    return (C[:1] @ X)[:, 0, 0] + float(np.asarray(D).ravel()[0])


def _crossings(f, omega: np.ndarray, L_grid: np.ndarray, resp_of, refine):
    """Frequencies where the real function f(L) changes sign between grid points, each
    placed by linear interpolation in log w and refined by secant steps on L itself."""
    v = f(L_grid)
    idx = np.flatnonzero(np.sign(v[:-1]) * np.sign(v[1:]) < 0)
    if not idx.size:
        return np.zeros(0)
    lw = np.log(omega)
    t = v[idx] / (v[idx] - v[idx + 1])
    w = np.exp(lw[idx] + t * (lw[idx + 1] - lw[idx]))
    for _ in range(refine):
        fv = f(resp_of(w))
        lo_in = np.sign(fv) == np.sign(v[idx])
        a = np.where(lo_in, np.log(w), lw[idx])
        b = np.where(lo_in, lw[idx + 1], np.log(w))
        fa = np.where(lo_in, fv, v[idx])
        fb = np.where(lo_in, v[idx + 1], fv)
        with np.errstate(invalid="ignore", divide="ignore"):
            t = np.where(fa != fb, fa / (fa - fb), 0.5)
        w = np.exp(a + t * (b - a))
    return w


FAST_GRID_POINTS = 600


def fast_margins(L: ct.StateSpace, omega_rad_s: np.ndarray | None = None, stable: bool | None = None,
                 refine: int = 2) -> dict:
    """``margins`` computed with numpy only (same keys, same conventions).

    The response of L is evaluated on the grid by one batched linear solve; gain and
    phase crossings are found where |L| - 1 and Im L change sign between grid points
    (phase crossings with Re L <= 0, as ``control.stability_margins``), placed by
    interpolation in log w and refined by secant steps on L itself (so a grid of
    ``FAST_GRID_POINTS`` does); the smallest |1 + L| is refined around the grid's minimum;
    the Nyquist frequency is checked directly; closed-loop stability is from the
    eigenvalues of the loop (or ``stable`` when the caller knows it).
    ``test/test_tune.py`` checks it against ``margins``.
    """
    import scipy.optimize

    Ts = float(L.dt)
    omega = (frequency_grid(Ts, FAST_GRID_POINTS) if omega_rad_s is None
             else np.asarray(omega_rad_s, float))
    A, B, C, D = (np.asarray(x, float) for x in (L.A, L.B, L.C, L.D))

    def resp(w):
        return frequency_response(A, B, C, D, Ts, w)

    Lw = resp(omega)
    wc = _crossings(lambda r: np.abs(r) - 1.0, omega, Lw, resp, refine)
    w180 = _crossings(np.imag, omega, Lw, resp, refine)
    r180 = resp(w180) if w180.size else np.zeros(0, complex)
    keep = np.real(r180) <= 0.0
    w180, r180 = w180[keep], r180[keep]
    with np.errstate(divide="ignore"):
        gm = 1.0 / np.abs(r180)
    nyq = complex(resp(np.array([np.pi / Ts]))[0])
    if nyq.real < 0.0:
        gm = np.append(gm, 1.0 / abs(nyq))
    pm = np.remainder(np.angle(resp(wc), deg=True), 360.0) - 180.0 if wc.size else np.zeros(0)
    if stable is None:
        A_cl = A - B @ np.linalg.solve(np.eye(1) + D, C)       # unity negative feedback around L
        stable = bool(np.max(np.abs(np.linalg.eigvals(A_cl))) < 1.0)
    upper, lower = gm[gm > 1.0], gm[gm < 1.0]
    g_low = float(np.max(lower)) if lower.size else 0.0
    if stable:
        g_up = float(np.min(upper)) if upper.size else math.inf
    else:
        g_up, g_low = (g_low if lower.size else math.nan), math.nan
    g_db = 20 * math.log10(g_up) if (g_up > 0 and math.isfinite(g_up)) else g_up
    if pm.size:
        i = int(np.argmin(np.abs(pm)))
        pm_min, w_pm = float(pm[i]), float(wc[i])
        dm = float(np.min(np.remainder(np.radians(pm), 2 * np.pi) / wc)) if stable else 0.0
    else:
        pm_min, w_pm, dm = math.inf, math.nan, math.inf if stable else 0.0
    n_unstable = int(np.sum(np.abs(np.linalg.eigvals(A)) > 1.0 + 1e-9))
    dist = np.abs(1.0 + Lw)
    i = int(np.argmin(dist))
    lo, hi = np.log(omega[max(i - 1, 0)]), np.log(omega[min(i + 1, omega.size - 1)])
    sm = float(dist[i])
    if hi > lo:
        best = scipy.optimize.minimize_scalar(lambda lw: abs(1.0 + resp(np.array([np.exp(lw)]))[0]),
                                              bounds=(lo, hi), method="bounded",
                                              options=dict(xatol=1e-6))
        sm = min(sm, float(best.fun))
    return dict(gain_margin=g_up, gain_margin_db=g_db, lower_gain_margin=g_low,
                phase_margin_deg=pm_min, w_gain_crossover_rad_s=w_pm, delay_margin_s=dm,
                stability_margin=sm, closed_loop_stable=bool(stable),
                open_loop_unstable_poles=n_unstable)

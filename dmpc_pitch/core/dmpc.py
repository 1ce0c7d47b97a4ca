"""Decomposed-model predictive control (DMPC), eq. (13)-(22).

Design (``design_dmpc``), for a continuous model Gm(s) without its delay:

1. If Gm has one pole at s = 0, split it by eq. (21)-(22) into Gmp(s) = Q/A and
   Gmi(s) = K/s; a stable model is used whole (eq. (14)), with K = 0.
2. Discretize Gmp with ZOH at Ts and realize it as (Am1, Bm1, Cm1); Gmi becomes
   xm2(k+1) = xm2(k) + Ts u(k), ym2 = K xm2 (Am2 = 1, Bm2 = Ts, Cm2 = K).
3. Mean-level prediction over the coincidence horizon H (eq. (16)-(18)); its input
   gain, the unnumbered expression after eq. (18) used by eq. (20):
   g0 = Cm1 (Am1^H - I)(Am1 - I)^-1 Bm1 + H Cm2 Bm2.
4. Control law eq. (20):  u(k) = Kd (w(k) - yp0(k)) + Kxm1 xm1(k), with
   Kd = (1 - ar^H) / g0 and Kxm1 = Cm1 (I - Am1^H) / g0.

Run time (``DMPC.step``: the shared linear form of ``core.linear_law``): the undelayed
output is estimated by eq. (19), yp0(k) = yp(k) - ym_d(k) + ym(k), where ym_d is the model
driven by the input delayed by the model delay (represented exactly,
``delay.split_delay_matrices``). The internal models are driven by the input actually
applied, after the fin limit.

Only ym - ym_d enters the law, and for the integrating part that difference is K times
the integral of u over the last delay window, so no integrator state is kept:
ym2 - ym2_d = K (Ts sum_{i=1..m} u(k-i) + f u(k-m-1)) for delay = m Ts + f.

Model-error filter (not in the paper; ``DMPCParams.model_error_filter_s`` = Tf, 0 = off,
which is the paper's law exactly). The internal-model-control remedy for model mismatch:
the model error e(k) = yp(k) - ym_d(k) of eq. (19) is fed back through a first-order
low-pass of unit DC gain,

    e_f(k) = af e_f(k-1) + (1 - af) e(k),   af = exp(-Ts/Tf),
    yp0(k) = ym(k) + e_f(k)                                           (eq. (19) filtered)

so the loop gain from a plant/model mismatch falls above 1/Tf while the nominal response
(model = plant: e = 0) and the steady state (unit DC gain) are unchanged. ym and ym_d
contain the integrator K/s; it cancels without an integrator state: s(k) = e_f(k) + ym2(k)
satisfies

    s(k) = af s(k-1) + (1 - af) (yp(k) - ym1_d(k) + ym2(k) - ym2_d(k)) + af K Ts u(k-1),

(because ym2(k) = ym2(k-1) + K Ts u(k-1)), and yp0(k) = ym1(k) + s(k); ym2 - ym2_d is the
finite window above. So the filter adds one stable state (pole af) to the linear form.

Estimator (not in the paper; ``DMPCParams.estimator``, 'none' = the paper's law): the
models' states are corrected each tick from the measured pitch rate before eq. (19)-(20)
(``core.estimator``: equations, gain design, the offset-free argument). It changes the
linear form's matrices, not its state, and works with or without the model-error filter.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from .decomposition import Decomposition, DecompositionError, decompose, integrator_count
from .delay import split_delay_matrices
from .estimator import PARAM_FIELDS, EstimatorDesign, EstimatorDesignError, corrected_form, design_estimator
from .linear_law import LinearForm, LinearLaw
from .lti import StateSpace, cont2discrete, ss2tf, tf2ss
from .params import DMPCParams, ParameterError


class DMPCDesignError(ValueError):
    """The DMPC cannot be designed for this model and tuning."""


@dataclass(frozen=True)
class DMPCDesign:
    """Everything the DMPC law needs; gains named as in eq. (20)."""

    Ts_s: float
    H: int
    ar: float
    Am1: np.ndarray
    Bm1: np.ndarray          # shape (n,)
    Cm1: np.ndarray          # shape (n,)
    K: float                 # integrating part Gmi = K/s (0 for a stable model)
    g0: float
    Kd: float
    Kxm1: np.ndarray         # shape (n,)
    delay_s: float
    decomposition: Decomposition | None = None
    # delayed model (eq. (19)): any realization of Gmp, exact fractional delay
    Ad: np.ndarray = field(default=None, repr=False)
    Bd_old: np.ndarray = field(default=None, repr=False)
    Bd_new: np.ndarray = field(default=None, repr=False)
    Cd: np.ndarray = field(default=None, repr=False)
    delay_whole: int = 0     # m in delay = m Ts + f
    delay_frac_s: float = 0.0
    af: float = 0.0          # pole of the model-error filter (0: off, eq. (19) as printed)
    # continuous realization of Gmp (the delayed model's coordinates) and the estimator
    Ac: np.ndarray = field(default=None, repr=False)
    Bc: np.ndarray = field(default=None, repr=False)
    estimator: EstimatorDesign | None = None

    @property
    def n(self) -> int:
        return self.Am1.shape[0]

    def summary(self) -> dict:
        return dict(Kd=self.Kd, Kxm1=[float(v) for v in self.Kxm1], g0=self.g0,
                    ar=self.ar, H=self.H, Ts_s=self.Ts_s, K=self.K)

    def predict(self, xm1: np.ndarray, u: float) -> float:
        """H-step change of the model output under constant u, eq. (16) minus ym(k)."""
        AH = np.linalg.matrix_power(self.Am1, self.H)
        return float(self.Cm1 @ (AH - np.eye(self.n)) @ xm1 + self.g0 * u)


def _c2d_tf(num, den, Ts: float):
    """ZOH discretization of num/den; the structurally zero leading term is dropped.

    scipy returns a numerator of the denominator's length whose first coefficient is
    zero up to rounding for a strictly proper model; it is removed so tf2ss sees a
    strictly proper discrete model (and does not warn about it).
    """
    A, B, C, D = tf2ss(num, den)
    Ad, Bd, Cd, Dd, _ = cont2discrete((A, B, C, D), Ts, method="zoh")
    num_d, den_d = ss2tf(Ad, Bd, Cd, Dd)
    num_d = np.atleast_1d(np.squeeze(num_d))
    scale = np.max(np.abs(num_d)) if num_d.size else 1.0
    while num_d.size > 1 and abs(num_d[0]) <= 1e-12 * scale:
        num_d = num_d[1:]
    return num_d, den_d


def _realize(num_d, den_d, realization: str):
    A, B, C, _D = tf2ss(num_d, den_d)
    if realization == "observable":
        A, B, C = A.T, C.T, B.T
    return A, B[:, 0], C[0]


def dmpc_gains(Am1, Bm1, Cm1, K: float, Ts: float, H: int, ar: float):
    """g0 (after eq. (18)), Kd and Kxm1 (eq. (20)) for a discrete proportional part and Gmi = K/s.

    Raises DMPCDesignError when g0 = 0 (H below the model's relative order) or when
    Am1 - I is singular (the "proportional" part still integrates).
    """
    Am1, Bm1, Cm1 = np.asarray(Am1, float), np.asarray(Bm1, float), np.asarray(Cm1, float)
    n = Am1.shape[0]
    I = np.eye(n)
    AH = np.linalg.matrix_power(Am1, H)
    try:
        Km = (AH - I) @ np.linalg.solve(Am1 - I, Bm1)
    except np.linalg.LinAlgError as exc:
        raise DMPCDesignError("Am1 has an eigenvalue at 1: the proportional part still "
                              "integrates; decompose the model first (eq. (21))") from exc
    g0 = float(Cm1 @ Km + H * K * Ts)                          # g0 (law after eq. (18))
    scale = float(np.linalg.norm(Cm1) * np.linalg.norm(Bm1) + abs(K) * Ts) * H
    if not np.isfinite(g0) or abs(g0) <= 1e-12 * max(scale, 1e-300):
        raise DMPCDesignError(f"g0 = {g0:.3g} is zero: the model's step response at H Ts is zero "
                              f"(H = {H} is below the relative order of the model, or a non-minimum-"
                              "phase model crosses zero there; the law of eq. (20) divides by g0)")
    Kd = (1.0 - ar ** H) / g0                                  # eq. (20)
    Kxm1 = Cm1 @ (I - AH) / g0                                 # eq. (20)
    return g0, float(Kd), np.asarray(Kxm1)


def design_dmpc(num, den, p: DMPCParams, Ts_s: float) -> DMPCDesign:
    """DMPC gains for the continuous model num/den (no delay in it) at the sampling time
    ``Ts_s`` [s] (the loop's, ``TimingParams``), eq. (14)-(22)."""
    Ts, H, ar = float(Ts_s), p.H, p.ar(Ts_s)
    k = integrator_count(den)
    if k == 1:
        dec = decompose(num, den)
        qn, qd, K = dec.q, dec.a, dec.K
    elif k == 0:
        dec, qn, qd, K = None, np.atleast_1d(num), np.atleast_1d(den), 0.0
        if np.any(np.real(np.roots(qd)) >= 0.0):
            raise DMPCDesignError("model has unstable poles: eq. (14) needs a stable model "
                                  "or one integrator to decompose (eq. (21))")
    else:
        raise DecompositionError(f"model has {k} poles at s = 0: cannot be decomposed by eq. (21)")
    num_d, den_d = _c2d_tf(qn, qd, Ts)
    Am1, Bm1, Cm1 = _realize(num_d, den_d, p.realization)
    g0, Kd, Kxm1 = dmpc_gains(Am1, Bm1, Cm1, K, Ts, H, ar)
    # delayed model, exact fractional delay of the input (modified z-transform)
    ssc = StateSpace.from_tf(qn, qd)
    Ad, G_old, G_new, m = split_delay_matrices(ssc, Ts, p.model_delay_s)
    d = DMPCDesign(Ts_s=Ts, H=H, ar=ar, Am1=Am1, Bm1=Bm1, Cm1=Cm1, K=K, g0=g0, Kd=Kd,
                   Kxm1=np.asarray(Kxm1), delay_s=p.model_delay_s, decomposition=dec,
                   Ad=Ad, Bd_old=G_old[:, 0], Bd_new=G_new[:, 0], Cd=ssc.C[0],
                   delay_whole=m, delay_frac_s=p.model_delay_s - m * Ts, af=p.filter_pole(Ts),
                   Ac=ssc.A, Bc=ssc.B[:, 0])
    return with_estimator(d, p)


def estimator_changed(old: DMPCParams, new: DMPCParams) -> bool:
    """Whether the estimator's parameters differ between two tunings."""
    return any(getattr(old, f) != getattr(new, f) for f in PARAM_FIELDS)


def with_estimator(d: DMPCDesign, p: DMPCParams) -> DMPCDesign:
    """The design with the estimator of ``p`` (``core.estimator``; 'none': no estimator)."""
    try:
        est = design_estimator(p.estimator, Ac=d.Ac, Bc=d.Bc, Cc=d.Cd, K=d.K, Ad=d.Ad,
                               Bw=d.Bd_old + d.Bd_new, Am1=d.Am1, Cm1=d.Cm1, Ts_s=d.Ts_s,
                               tau_s=d.delay_s, omega_rad_s=p.estimator_omega_rad_s,
                               zeta=p.estimator_zeta, ratio_s2=p.estimator_ratio_s2)
    except EstimatorDesignError as exc:
        raise DMPCDesignError(str(exc)) from exc
    return dataclasses.replace(d, estimator=est)


def with_reference_pole(d: DMPCDesign, ar: float) -> DMPCDesign:
    """The design with another reference pole ar: only Kd changes, eq. (20)."""
    return dataclasses.replace(d, ar=float(ar), Kd=float((1.0 - ar ** d.H) / d.g0))


def linear_form(d: DMPCDesign) -> LinearForm:
    """Eq. (19)-(20) as the shared form  u = Kd (w - yp) + L z,  z+ = M z + N u.

    z = [xm1 (n), xd (n), u(k-1), ..., u(k-m-1)]: the undelayed and delayed model states
    and the past applied inputs; yp0 = yp - ym_d + ym (eq. (19)) is folded into L, and
    for the integrating part ym2 - ym2_d = K (Ts sum u(k-i) + f u(k-m-1)) (module doc).
    With the model-error filter on (af > 0) z ends with s(k-1) (module doc) and
    u = Kd w - Kd (1 - af) yp + L z. With an estimator the models are corrected from the
    measured rate first (``core.estimator.corrected_form``).
    """
    form = _filtered_form(d) if d.af > 0.0 else _paper_form(d)
    if d.estimator is None:
        return form
    G, c = estimator_vectors(d, form.p)
    return corrected_form(form, G, c)


def estimator_vectors(d: DMPCDesign, p: int):
    """(G, c) of the estimator on a state of length p: z <- z + G (q - c . z)."""
    n, m, est = d.n, d.delay_whole, d.estimator
    G, c = np.zeros(p), np.zeros(p)
    G[:n], G[n:2 * n] = est.Lm, est.Ld
    c[n:2 * n] = est.Cq
    c[2 * n + m] = est.Dq                           # u(k-m-1), the input just before t_k
    return G, c


def _paper_form(d: DMPCDesign) -> LinearForm:
    """Eq. (19)-(20) without the filter or the estimator."""
    n, m = d.n, d.delay_whole
    M, N = _model_shift(d)
    p = M.shape[0]
    L = np.zeros(p)
    L[:n] = d.Kxm1 - d.Kd * d.Cm1                  # + Kxm1 xm1, - Kd ym1
    L[n:2 * n] = d.Kd * d.Cd                        # + Kd ym1_d
    L[2 * n:2 * n + m] = -d.Kd * d.K * d.Ts_s       # - Kd (ym2 - ym2_d), whole samples
    L[2 * n + m] += -d.Kd * d.K * d.delay_frac_s    # ... and the fractional one
    return LinearForm(L=L, d=np.array([d.Kd, -d.Kd, 0.0]), M=M, N=N, E=np.zeros((p, 3)), Ts_s=d.Ts_s)


def _model_shift(d: DMPCDesign):
    """(M, N) of the models and the input history on [xm1, xd, u(k-1..k-m-1)] (eq. (19))."""
    n, m = d.n, d.delay_whole
    p = 2 * n + m + 1
    M = np.zeros((p, p))
    N = np.zeros(p)
    M[:n, :n] = d.Am1
    N[:n] = d.Bm1
    M[n:2 * n, n:2 * n] = d.Ad
    M[n:2 * n, 2 * n + m] = d.Bd_old                # u(k-m-1)
    if m == 0:
        N[n:2 * n] += d.Bd_new                      # u(k-m) = u(k)
    else:
        M[n:2 * n, 2 * n + m - 1] = d.Bd_new        # u(k-m)
    N[2 * n] = 1.0                                  # history shift: u(k) becomes u(k-1)
    for i in range(1, m + 1):
        M[2 * n + i, 2 * n + i - 1] = 1.0
    return M, N


def _filtered_form(d: DMPCDesign) -> LinearForm:
    """The form with the model-error filter: z = [xm1, xd, u(k-1..k-m-1), s(k-1)] (module doc).

    s(k) = r . z + (1 - af) yp with r = [0, -(1 - af) Cd, (1 - af) c2 + af K Ts e_0, af],
    c2 . hist = ym2 - ym2_d; u = Kd w + (Kxm1 - Kd Cm1) xm1 - Kd s(k) (eq. (20)).
    """
    n, m, af = d.n, d.delay_whole, d.af
    M0, N0 = _model_shift(d)
    p0 = M0.shape[0]
    p = p0 + 1
    c2 = np.zeros(m + 1)
    c2[:m] = d.K * d.Ts_s
    c2[m] += d.K * d.delay_frac_s
    r = np.zeros(p)
    r[n:2 * n] = -(1.0 - af) * d.Cd
    r[2 * n:p0] = (1.0 - af) * c2
    r[2 * n] += af * d.K * d.Ts_s                   # ym2(k) - ym2(k-1) = K Ts u(k-1)
    r[p0] = af
    L = -d.Kd * r
    L[:n] += d.Kxm1 - d.Kd * d.Cm1
    M = np.zeros((p, p))
    M[:p0, :p0] = M0
    M[p0] = r
    N = np.append(N0, 0.0)
    E = np.zeros((p, 3))
    E[p0, 1] = 1.0 - af
    return LinearForm(L=L, d=np.array([d.Kd, -d.Kd * (1.0 - af), 0.0]), M=M, N=N, E=E, Ts_s=d.Ts_s)


class DMPC(LinearLaw):
    """The DMPC law, eq. (19)-(20), behind the common interface (``core.laws.ControlLaw``).

    ``limit_rad`` is the fin limit; the internal models see the limited (and, through
    ``applied``, the actually applied) input. The rate input is used by the estimator
    only (none: not at all). ``params``
    (the tuning the design came from) is needed for run-time retuning of Tr.
    """

    def __init__(self, design: DMPCDesign, limit_rad: float, params: DMPCParams | None = None):
        self.design = design
        self.params = params
        super().__init__(linear_form(design), limit_rad)

    def set_reference_time(self, Tr_s: float) -> None:
        """Run-time change of Tr: Kd is recomputed (eq. (20)), the models keep their state."""
        if self.params is None:
            raise ParameterError("Tr_s: this DMPC was given explicit gains (Kd is not designed "
                                 "from Tr); restart it with new gains instead")
        p = self.params.replace(Tr_s=Tr_s)
        self.design = with_reference_pole(self.design, p.ar(self.design.Ts_s))
        self.params = p
        self._set_form(linear_form(self.design))

    def retune(self, p: DMPCParams) -> None:
        """Take the run-time fields of ``p`` (Tr_s, the estimator); any other change is
        refused. The state is kept (bumpless): the estimator changes the form, not its layout."""
        cur = self.params
        if cur is None:
            raise ParameterError("DMPC tuning: this DMPC was given explicit gains; nothing to retune")
        cur.check_runtime_change(p)
        p.ar(self.design.Ts_s)                                # Tr_s checked before anything changes
        if estimator_changed(cur, p):
            self.design = with_estimator(self.design, p)      # DMPCDesignError: nothing changed
            self.params = cur.replace(**{f: getattr(p, f) for f in PARAM_FIELDS})
            self._set_form(linear_form(self.design))
        if p.Tr_s != cur.Tr_s:
            self.set_reference_time(p.Tr_s)

    def step_reference(self, w_rad: float, yp_rad: float, rate_rad_s: float = 0.0) -> float:
        """The same law written with the design's matrices (slow; for tests)."""
        d = self.design
        z = np.asarray(self._z)
        n, m = d.n, d.delay_whole
        xm1, xd, hist = z[:n], z[n:2 * n], z[2 * n:2 * n + m + 1]
        if d.estimator is not None:    # models corrected from the measured rate (core.estimator)
            e = rate_rad_s - float(d.estimator.Cq @ xd) - d.estimator.Dq * hist[m]
            xm1, xd = xm1 + d.estimator.Lm * e, xd + d.estimator.Ld * e
        ym2_minus_ym2d = d.K * (d.Ts_s * hist[:m].sum() + d.delay_frac_s * hist[m])
        if d.af > 0.0:                 # model-error filter: s(k) = e_f(k) + ym2(k) (module doc)
            e = yp_rad - float(d.Cd @ xd) + ym2_minus_ym2d
            s = d.af * z[-1] + (1.0 - d.af) * e + d.af * d.K * d.Ts_s * hist[0]
            yp0 = float(d.Cm1 @ xm1) + s                         # eq. (19), filtered
        else:
            yp0 = yp_rad + float(d.Cm1 @ xm1 - d.Cd @ xd) + ym2_minus_ym2d   # eq. (19)
        u = d.Kd * (w_rad - yp0) + float(d.Kxm1 @ xm1)           # eq. (20)
        u = float(np.clip(u, -self.limit_rad, self.limit_rad))
        u_new = u if m == 0 else hist[m - 1]
        xd = d.Ad @ xd + d.Bd_old * hist[m] + d.Bd_new * u_new
        xm1 = d.Am1 @ xm1 + d.Bm1 * u
        hist = np.concatenate([[u], hist[:-1]])
        tail = [s] if d.af > 0.0 else []
        self._z = [float(v) for v in np.concatenate([xm1, xd, hist, tail])]
        self.u_rad = u
        return u

    def internals(self) -> dict:
        """Model states for logging: xm1, delayed model state, input history."""
        n, m = self.design.n, self.design.delay_whole
        out = dict(xm1=self._z[:n], xd=self._z[n:2 * n], u_hist=self._z[2 * n:2 * n + m + 1])
        if self.design.af > 0.0:
            out["model_error_filter"] = self._z[-1]
        return out

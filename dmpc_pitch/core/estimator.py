"""A state estimator for the DMPC's internal models (not in the paper).

Eq. (19) runs the internal models on the input alone and the measured pitch rate is not
used: under a plant/model mismatch the loop's slowest poles are the design model's lightly
damped short-period pair, moved by the mismatch. The estimator corrects the models each tick
from the measured rate, which moves those poles by a gain the design sets (docs/dmpc.md has
the measured poles). The prediction and the law, eq. (16)-(20), are kept.

The delayed model of eq. (19) is the model of what is measured now: with the continuous
realization (Ac, Bc, Cc) of Gmp and the integrating part K/s, its pitch rate at t_k is

    q_d(k) = Cq xd(k) + Dq u(k-m-1),    Cq = Cc Ac,  Dq = Cc Bc + K        (rate of ym_d)

(Dq is zero for a model of relative degree one or more; u(k-m-1) is the input just before
t_k, delay = m Ts + f). Each tick, before eq. (19)-(20):

    e(k)    = q(k) - q_d(k)                               (innovation, measured rate)
    xd(k)  <- xd(k) + Ld e(k)                             (delayed model corrected)
    xm1(k) <- xm1(k) + T exp(Ac tau) Ld e(k)              (undelayed model: the same
                                                           correction carried over the
                                                           model delay tau)

T maps the continuous coordinates to those of xm1 (T = Om1^-1 Od from the two
observability matrices; xm1 = T x for the same input history). The estimation error of
the delayed model then obeys eps(k+1) = Ad (I - Ld Cq) eps(k), Ad = exp(Ac Ts). Ld is
designed on that pair:

- ``poles``: eig(Ad (I - Ld Cq)) at exp(s Ts) for the continuous pair of natural frequency
  ``estimator_omega_rad_s`` and damping ``estimator_zeta`` (Ackermann's formula on the
  prediction gain Ad Ld; a third and later pole, if the model has them, at
  exp(-omega Ts));
- ``kalman``: the steady-state Kalman filter gain for a white disturbance on the fin input
  (variance Qw) and white rate noise (variance Rq), ratio = Qw / Rq [s^2]
  (``scipy.linalg.solve_discrete_are``).

Offset-free: at rest (u = 0 on the integrating body, any gain mismatch) the measured and
modelled rates are both zero, the innovation is zero and the law is eq. (19)-(20), which
holds the measured pitch at the reference; the remaining model error yp - ym_d still enters
as eq. (19) prints it. A constant bias on the measured rate is not rejected: it is a
constant innovation and moves the pitch held (docs/dmpc.md gives the size).

In the linear form of the law (``core.linear_law``) the correction is z <- z + G e with
e = q - c . z, so it changes L, d, M and E only (``corrected_form``); the state layout and
N stay, which is what makes a run-time change bumpless and ``applied`` unchanged. With a
zero gain the form is returned as it is: the paper's law, bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .linear_law import LinearForm

#: estimator modes of ``DMPCParams.estimator``
MODES = ("none", "poles", "kalman")       # not 'off': YAML (and so rcl) reads off as false
#: the DMPCParams fields the estimator is designed from (all of them run-time)
PARAM_FIELDS = ("estimator", "estimator_omega_rad_s", "estimator_zeta", "estimator_ratio_s2")


class EstimatorDesignError(ValueError):
    """The estimator cannot be designed for this model and tuning."""


@dataclass(frozen=True)
class EstimatorDesign:
    """The correction of the models from the rate innovation (module doc)."""

    mode: str
    Ld: np.ndarray          # (n,) gain on the delayed model state (continuous coordinates)
    Lm: np.ndarray          # (n,) gain on xm1: T exp(Ac tau) Ld
    Cq: np.ndarray          # (n,) modelled rate of the delayed model: Cc Ac
    Dq: float               # ... and its feedthrough of u(k-m-1): Cc Bc + K
    poles: np.ndarray       # eig(Ad (I - Ld Cq)), discrete

    def summary(self) -> dict:
        return dict(mode=self.mode, Ld=[float(v) for v in self.Ld], Lm=[float(v) for v in self.Lm],
                    poles=[complex(p) for p in self.poles])


def _obsv(A: np.ndarray, C: np.ndarray) -> np.ndarray:
    rows = [C]
    for _ in range(A.shape[0] - 1):
        rows.append(rows[-1] @ A)
    return np.vstack(rows)


def coordinate_map(Ad: np.ndarray, Cd: np.ndarray, Am1: np.ndarray, Cm1: np.ndarray) -> np.ndarray:
    """T with xm1 = T x: T Ad = Am1 T, Cm1 T = Cd (both realizations of one Gmp(z))."""
    Om1, Od = _obsv(Am1, Cm1), _obsv(Ad, Cd)
    if np.linalg.cond(Om1) > 1e12:
        raise EstimatorDesignError("the proportional model part is not observable from its output "
                                   "(a pole-zero cancellation in Gmp): no estimator can be placed")
    return np.linalg.solve(Om1, Od)


def desired_poles(n: int, omega_rad_s: float, zeta: float, Ts_s: float) -> np.ndarray:
    """Discrete poles exp(s Ts) of the continuous pair (omega, zeta), the rest at exp(-omega Ts)."""
    w, z = float(omega_rad_s), float(zeta)
    if z < 1.0:
        s = [complex(-z * w, w * math.sqrt(1.0 - z * z)), complex(-z * w, -w * math.sqrt(1.0 - z * z))]
    else:
        r = w * math.sqrt(z * z - 1.0)
        s = [complex(-z * w + r, 0.0), complex(-z * w - r, 0.0)]
    s = (s + [complex(-w, 0.0)] * n)[:n]
    return np.exp(np.array(s) * Ts_s)


def place_gain(Ad: np.ndarray, Cq: np.ndarray, poles: np.ndarray) -> np.ndarray:
    """Ld with eig(Ad (I - Ld Cq)) = poles (Ackermann on the prediction gain Lp = Ad Ld)."""
    n = Ad.shape[0]
    O = _obsv(Ad, Cq[None, :])
    if np.linalg.cond(O) > 1e12:
        raise EstimatorDesignError("the model's state is not observable from the pitch rate: "
                                   "no estimator poles can be placed")
    coeffs = np.real(np.poly(poles))                   # z^n + a1 z^(n-1) + ... + an
    phi = np.zeros_like(Ad)
    for c in coeffs:
        phi = phi @ Ad + c * np.eye(n)
    en = np.zeros(n)
    en[-1] = 1.0
    Lp = phi @ np.linalg.solve(O, en)
    return np.linalg.solve(Ad, Lp)


def kalman_gain(Ad: np.ndarray, Bw: np.ndarray, Cq: np.ndarray, ratio_s2: float) -> np.ndarray:
    """Steady-state Kalman filter (measurement-update) gain for the input disturbance
    variance / rate noise variance ``ratio_s2`` (module doc)."""
    Q = ratio_s2 * np.outer(Bw, Bw)
    try:
        P = scipy.linalg.solve_discrete_are(Ad.T, Cq[:, None], Q, np.ones((1, 1)))
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise EstimatorDesignError(f"estimator_ratio = {ratio_s2!r}: the Riccati equation has no "
                                   f"stabilizing solution ({exc})") from exc
    return (P @ Cq) / float(Cq @ P @ Cq + 1.0)


def design_estimator(mode: str, *, Ac, Bc, Cc, K: float, Ad, Bw, Am1, Cm1, Ts_s: float, tau_s: float,
                     omega_rad_s: float = 20.0, zeta: float = 0.7, ratio_s2: float = 100.0
                     ) -> EstimatorDesign | None:
    """The estimator of ``mode`` for the model parts of a DMPC design (None for 'none')."""
    if mode == "none":
        return None
    Ac, Bc, Cc = np.asarray(Ac, float), np.asarray(Bc, float).reshape(-1), np.asarray(Cc, float).reshape(-1)
    Cq = Cc @ Ac
    Dq = float(Cc @ Bc + K)
    if mode == "poles":
        Ld = place_gain(Ad, Cq, desired_poles(Ad.shape[0], omega_rad_s, zeta, Ts_s))
    elif mode == "kalman":
        Ld = kalman_gain(Ad, np.asarray(Bw, float).reshape(-1), Cq, ratio_s2)
    else:
        raise EstimatorDesignError(f"estimator = {mode!r}: expected one of {', '.join(MODES)}")
    T = coordinate_map(Ad, Cc, Am1, Cm1)
    Lm = T @ scipy.linalg.expm(Ac * tau_s) @ Ld
    poles = np.linalg.eigvals(Ad @ (np.eye(Ad.shape[0]) - np.outer(Ld, Cq)))
    if not np.all(np.isfinite(Ld)) or np.max(np.abs(poles)) >= 1.0:
        raise EstimatorDesignError(f"estimator ({mode}): the error dynamics are not stable "
                                   f"(largest pole magnitude {np.max(np.abs(poles)):.4g})")
    return EstimatorDesign(mode=mode, Ld=Ld, Lm=Lm, Cq=Cq, Dq=Dq, poles=poles)


def corrected_form(form: LinearForm, G: np.ndarray, c: np.ndarray) -> LinearForm:
    """The law with its state corrected by z <- z + G (q - c . z) before each step (module doc):

        u  = (L - (L.G) c) z + (d + (L.G) e_q) v
        z+ = (M - (M G) c) z + N u + (E + (M G) e_q) v        (e_q picks q out of v)

    A zero G returns ``form`` itself (the law without the estimator, bit for bit)."""
    G, c = np.asarray(G, float), np.asarray(c, float)
    if not np.any(G):
        return form
    lg = float(form.L @ G)
    mg = form.M @ G
    d = form.d.copy()
    d[2] += lg
    E = form.E.copy()
    E[:, 2] += mg
    return LinearForm(L=form.L - lg * c, d=d, M=form.M - np.outer(mg, c), N=form.N, E=E,
                      Ts_s=form.Ts_s)

"""Nonlinear longitudinal rigid body, eq. (1)-(8), and its numerical linearization.

States x = (u, w, Q, Theta) [m/s, m/s, rad/s, rad], body axes of Fig. 2 (x forward,
z down, Q and Theta positive nose-up):

    m (u' + Q w) = FX - m g sin(Theta)               eq. (1)
    m (w' - Q u) = FZ + m g cos(Theta)
    Iy Q' = M,   Theta' = Q
    alpha = arctan((w + Q lcp) / u),  q = rho V^2 / 2,  V^2 = u^2 + w^2      eq. (2)
    FL = q S CLalpha alpha,  FD = q S CD                                    eq. (2)
    FXB = -FD cos(alpha) + FL sin(alpha),  FZB = -FL cos(alpha) - FD sin(alpha)   eq. (3)
    MB = q S l CMalpha alpha,  CMalpha = CLalpha lcp / l                    eq. (4), (5)
    FC = q S CLdelta delta                                                  eq. (6)
    FXC = ne FC sin(alpha),  FZC = ne FC cos(alpha),  MC = FZC lc           eq. (7)
    FX = FXB + FXC (+ T),  FZ = FZB + FZC,  M = MB + MC                     eq. (8)

Eq. (8) is printed "FZ = FYB + FZC"; there is no Y force in a longitudinal model, so it
is read as FZB (docs/paper_gaps.md, gap 6). CD and rho are not in the paper (docs/paper_gaps.md, gaps 1, 5):
they come from RocketParams.

Trim (docs/nonlinear_model.md). At u = 75 m/s, w = alpha = Q = Theta = 0 the equations
are not in equilibrium: drag decelerates (u' = -FD/m = -0.50 m/s^2) and, with gravity,
nothing carries the weight (w' = g). The plant is trimmed by
- a constant thrust T along body x equal to the drag at trim (the engine; the paper's
  body is a rocket), so the airspeed stays near 75 m/s (NonlinearBodyParams.thrust);
- gravity off by default (NonlinearBodyParams.gravity): at 75 m/s lift carries the
  weight only at alpha = 0.217 rad with a fin trim of -0.068 rad (level_trim_with_gravity),
  beyond the +-0.05 rad fin limit, so no level trim exists with gravity on,
  and eq. (9)-(10) drop gravity too. With gravity on the loop sees the weight as an
  unbalanced disturbance (w' = g at trim).

The outputs are deviations from the trim point, (Q, Theta - 0), like LinearBody's.
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass

import numpy as np

from .body_linear import BodyCoefficients, coefficients
from .lti import ss2tf
from .params import Params, RocketParams, spec

STATES = ("u_m_s", "w_m_s", "Q_rad_s", "Theta_rad")


@dataclass(frozen=True)
class NonlinearBodyParams(Params):
    """Options of the nonlinear plant only (the physics is in RocketParams)."""

    gravity: bool = spec(False, "", "eq. (1), docs/nonlinear_model.md",
                         "include m g of eq. (1); off by default: no level trim exists with it "
                         "within the fin limit, and eq. (9)-(10) drop it")
    thrust: str = spec("trim", "", "not in paper (docs/nonlinear_model.md)",
                       "'trim': constant body-x thrust equal to the drag at the trim point, so u "
                       "stays near u_m_s; 'none': no thrust, the body decelerates",
                       choices=("trim", "none"))
    alpha_q_sign: str = spec("+", "", "eq. (2), docs/paper_gaps.md, gap 6",
                             "sign of Q lcp in alpha = arctan((w +- Q lcp)/u): '+' as printed "
                             "(linearizes to a1_sign 'linearized'); '-' (linearizes to a1 as printed)",
                             choices=("+", "-"))
    max_substep_s: float = spec(0.001, "s", "numerics", "longest RK4 substep inside one step",
                                lo=0.0, lo_open=True, hi=0.01)


@dataclass(frozen=True)
class _Constants:
    """Numbers the derivative needs, gathered once."""

    rho: float
    S: float
    CLalpha: float
    CD: float
    CLdelta: float
    l: float
    CMalpha: float
    lc: float
    lcp_q: float      # alpha_q_sign * lcp
    ne: float
    m: float
    Iy: float
    g: float
    thrust_N: float


def constants(p: RocketParams, bp: NonlinearBodyParams) -> _Constants:
    """Constants of eq. (1)-(8); the trim thrust balances the drag at u = u_m_s, w = 0."""
    drag_trim_N = p.q_Pa * p.S_m2 * p.CD
    return _Constants(rho=p.rho_kg_m3, S=p.S_m2, CLalpha=p.CLalpha, CD=p.CD, CLdelta=p.CLdelta,
                      l=p.l_m, CMalpha=p.CMalpha, lc=p.lc_m,
                      lcp_q=p.lcp_m if bp.alpha_q_sign == "+" else -p.lcp_m,
                      ne=p.ne, m=p.m_kg, Iy=p.Iy_kg_m2, g=p.g_m_s2 if bp.gravity else 0.0,
                      thrust_N=drag_trim_N if bp.thrust == "trim" else 0.0)


def state_derivative(x, delta, c: _Constants, lib=math, rho: float | None = None):
    """dx/dt of eq. (1)-(8) at state ``x`` = (u, w, Q, Theta) and fin deflection ``delta`` [rad].

    ``lib`` is ``math`` for the simulation and ``cmath`` for the complex-step Jacobian
    (one implementation serves both). ``rho`` [kg/m^3] overrides the constants' density
    (a body flown along a profile, ``core.trajectory``).
    """
    u, w, Q, Theta = x
    q = 0.5 * (c.rho if rho is None else rho) * (u * u + w * w)   # eq. (2)
    alpha = lib.atan((w + Q * c.lcp_q) / u)                 # eq. (2), arctan form
    ca, sa = lib.cos(alpha), lib.sin(alpha)
    qS = q * c.S
    FL = qS * c.CLalpha * alpha                             # eq. (2)
    FD = qS * c.CD
    FXB = -FD * ca + FL * sa                                # eq. (3)
    FZB = -FL * ca - FD * sa
    MB = qS * c.l * c.CMalpha * alpha                       # eq. (4), CMalpha by eq. (5)
    FC = qS * c.CLdelta * delta                             # eq. (6)
    FZC = c.ne * FC * ca                                    # eq. (7)
    FXC = c.ne * FC * sa
    MC = FZC * c.lc
    FX = FXB + FXC + c.thrust_N                             # eq. (8), plus the trim thrust
    FZ = FZB + FZC                                          # eq. (8), "FYB" read as FZB
    M = MB + MC
    du = FX / c.m - c.g * lib.sin(Theta) - Q * w            # eq. (1)
    dw = FZ / c.m + c.g * lib.cos(Theta) + Q * u
    dQ = M / c.Iy
    return du, dw, dQ, Q


def rk4(f, x, h, u0, um, u1, c):
    """One classic RK4 step of length ``h`` [s] of dx/dt = ``f(x, u, c)`` (x a tuple), the
    input ``u`` being ``u0`` at the start of the step, ``um`` at its middle, ``u1`` at its end.

    The one integrator of the bodies (``NonlinearBody`` here, ``trajectory.TrajectoryBody``).
    """
    k1 = f(x, u0, c)
    k2 = f(tuple(xi + 0.5 * h * ki for xi, ki in zip(x, k1, strict=True)), um, c)
    k3 = f(tuple(xi + 0.5 * h * ki for xi, ki in zip(x, k2, strict=True)), um, c)
    k4 = f(tuple(xi + h * ki for xi, ki in zip(x, k3, strict=True)), u1, c)
    h6 = h / 6.0
    return tuple(xi + h6 * (a + 2.0 * b + 2.0 * cc + d)
                 for xi, a, b, cc, d in zip(x, k1, k2, k3, k4, strict=True))


class NonlinearBody:
    """Eq. (1)-(8) as a block: ``step(t_ns, deflection_rad) -> (Q rad/s, Theta rad)``.

    Same interface as LinearBody. Across a step the fin deflection moves linearly from
    the previous sample's value to this one's (FOH); the step is split into equal RK4
    substeps of at most ``max_substep_s``, so the result does not depend on the physics
    step (only on the input the steps describe).
    """

    def __init__(self, p: RocketParams, params: NonlinearBodyParams | None = None):
        self.p = p
        self.params = params or NonlinearBodyParams()
        self.c = constants(p, self.params)
        self._h_max_ns = int(round(self.params.max_substep_s * 1e9))
        self.reset()

    def reset(self, t_ns: int = 0, pitch_rad: float = 0.0) -> None:
        """Trim state (u = u_m_s, w = Q = 0) with Theta = ``pitch_rad``, fin at 0."""
        self.x = (self.p.u_m_s, 0.0, 0.0, float(pitch_rad))
        self.t_ns = int(t_ns)
        self.delta = 0.0

    def step(self, t_ns: int, deflection_rad: float) -> tuple[float, float]:
        dt_ns = int(t_ns) - self.t_ns
        if dt_ns < 0:
            raise ValueError(f"body: time went backwards ({self.t_ns} -> {t_ns} ns)")
        d1 = float(deflection_rad)
        if dt_ns > 0:
            n = -(-dt_ns // self._h_max_ns)
            h = dt_ns * 1e-9 / n
            d0, x = self.delta, self.x
            for i in range(n):       # the deflection linear across the substep (FOH)
                da, db = d0 + (d1 - d0) * i / n, d0 + (d1 - d0) * (i + 1) / n
                x = rk4(state_derivative, x, h, da, 0.5 * (da + db), db, self.c)
            if not (x[0] > 0.0 and all(math.isfinite(v) for v in x)):
                raise FloatingPointError(f"body: state {x} left the model's domain (needs u > 0)")
            self.x = x
        self.t_ns = int(t_ns)
        self.delta = d1
        return self.output()

    def output(self) -> tuple[float, float]:
        """Deviations from trim: pitch rate Q [rad/s] and pitch Theta [rad]."""
        return self.x[2], self.x[3]

    @property
    def alpha_rad(self) -> float:
        """Angle of attack, eq. (2) [rad]."""
        u, w, Q, _ = self.x
        return math.atan((w + Q * self.c.lcp_q) / u)


# --------------------------------------------------------------------------------------
# Numerical linearization at the trim point, compared with eq. (9)-(10)
# --------------------------------------------------------------------------------------
def trim_state(p: RocketParams) -> np.ndarray:
    """The paper's linearization point: u = u_m_s, w = 0, Q = 0, Theta = 0."""
    return np.array([p.u_m_s, 0.0, 0.0, 0.0])


def linearize(p: RocketParams, bp: NonlinearBodyParams | None = None, x0=None, delta0: float = 0.0,
              h: float = 1e-30):
    """Jacobians (A 4x4, B 4) of eq. (1)-(8) at (x0, delta0) by complex step.

    df/dx_j = Im f(x0 + i h e_j) / h is exact to rounding (no subtraction), so the
    comparison with eq. (10) can be tight. Also returns f(x0, delta0), the trim imbalance.
    """
    c = constants(p, bp or NonlinearBodyParams())
    x0 = trim_state(p) if x0 is None else np.asarray(x0, dtype=float)
    A = np.empty((4, 4))
    for j in range(4):
        xc = x0.astype(complex)
        xc[j] += 1j * h
        A[:, j] = np.imag(state_derivative(tuple(xc), complex(delta0), c, lib=cmath)) / h
    B = np.imag(state_derivative(tuple(x0.astype(complex)), delta0 + 1j * h, c, lib=cmath)) / h
    f0 = np.array(state_derivative(tuple(x0), delta0, c))
    return A, B, f0


def short_period_coefficients(p: RocketParams, bp: NonlinearBodyParams | None = None) -> BodyCoefficients:
    """Q/delta of the (w, Q) block of the Jacobian, in eq. (9)'s form ne (b1 s + b0)/(s^2 + a1 s + a0)."""
    A, B, _ = linearize(p, bp)
    num, den = ss2tf(A[1:3, 1:3], B[1:3, None], np.array([[0.0, 1.0]]), np.zeros((1, 1)))
    num, den = num[0] / den[0], den / den[0]
    return BodyCoefficients(a1=den[1], a0=den[2], b1=num[1] / p.ne, b0=num[2] / p.ne, ne=p.ne)


def full_vs_short_period(p: RocketParams, bp: NonlinearBodyParams | None = None,
                         omega_rad_s=None) -> float:
    """Largest relative difference of Q/delta between the 4-state and the (w, Q) Jacobian.

    Measures the u-dynamics (phugoid) and Theta coupling the short-period model drops.
    """
    A, B, _ = linearize(p, bp)
    omega = np.logspace(-3, 2, 200) if omega_rad_s is None else np.asarray(omega_rad_s)

    def response(Am, Bm, row):
        n = Am.shape[0]
        return np.array([np.linalg.solve(1j * w * np.eye(n) - Am, Bm)[row] for w in omega])

    full = response(A, B, 2)
    short = response(A[1:3, 1:3], B[1:3], 1)
    return float(np.max(np.abs(full - short) / np.abs(short)))


def drag_corrected_coefficients(p: RocketParams, alpha_q_sign: str = "+") -> BodyCoefficients:
    """Eq. (10) with the terms it drops put back (closed form of the short-period Jacobian).

    Drag tilts with alpha (FZB has -FD sin alpha), so the lift slope in the w-equation is
    CLalpha + CD: Za = q S (CLalpha + CD)/(m u0). With alpha = (w + s Q lcp)/u0 (s = +-1),
    Ma = q S l CMalpha/(Iy u0), Zd = ne q S CLdelta/m, Md = ne q S CLdelta lc/Iy:
    a1 = Za - s Ma lcp, a0 = -Ma u0, ne b1 = Md, ne b0 = Za Md + Ma Zd
    (the -Za s lcp Q term of w' cancels out of Q/delta). Gravity and u do not enter.
    """
    qS, u0 = p.q_Pa * p.S_m2, p.u_m_s
    s = 1.0 if alpha_q_sign == "+" else -1.0
    Za = qS * (p.CLalpha + p.CD) / (p.m_kg * u0)
    Ma = qS * p.l_m * p.CMalpha / (p.Iy_kg_m2 * u0)
    Zd = p.ne * qS * p.CLdelta / p.m_kg
    Md = p.ne * qS * p.CLdelta * p.lc_m / p.Iy_kg_m2
    return BodyCoefficients(a1=Za - s * Ma * p.lcp_m, a0=-Ma * u0, b1=Md / p.ne,
                            b0=(Za * Md + Ma * Zd) / p.ne, ne=p.ne)


_WHY = {
    ("a1", "printed"): "printed '+' on the lcp term; eq. (2)'s alpha = (w + Q lcp)/u gives '-' "
                       "(the '+' is what alpha = (w - Q lcp)/u gives); plus drag CD in Za",
    ("a1", "linearized"): "drag: FZB's -FD sin(alpha) adds q S CD/(m u0) to the lift-slope term",
    ("a0", "-"): "none: drag and the lcp term cancel out of a0 = -Ma u0",
    ("b1", "CLalpha"): "printed CLalpha: the control derivative is ne q S CLdelta lc/Iy, "
                       "ratio CLalpha/CLdelta",
    ("b1", "CLdelta"): "none",
    ("b0", "-"): "drag: the CLalpha lc term becomes (CLalpha + CD) lc",
}


def linearization_report(p: RocketParams, bp: NonlinearBodyParams | None = None) -> list[dict]:
    """Rows comparing eq. (10), each printed/derived reading, with the numerical linearization.

    Each row: coefficient, reading, unit, eq10 (body_linear.coefficients), numerical
    (complex-step Jacobian of eq. (1)-(8)), rel_diff = numerical/eq10 - 1, the same two
    with CD = 0 (numerical_CD0, rel_diff_CD0), explained (closed form with the dropped
    terms, drag_corrected_coefficients) and why (what makes the difference).
    """
    bp = bp or NonlinearBodyParams()
    num = short_period_coefficients(p, bp)
    num_cd0 = short_period_coefficients(p.replace(CD=0.0), bp)
    fix = drag_corrected_coefficients(p, bp.alpha_q_sign)
    cases = [("a1", "a1_sign", "printed", "1/s"), ("a1", "a1_sign", "linearized", "1/s"),
             ("a0", None, "-", "1/s^2"), ("b1", "b1_reading", "CLalpha", "1/s"),
             ("b1", "b1_reading", "CLdelta", "1/s"), ("b0", None, "-", "1/s^2")]
    rows = []
    for name, field_name, reading, unit in cases:
        q = p.replace(**{field_name: reading}) if field_name else p
        eq10 = getattr(coefficients(q), name)
        value = getattr(num, name)
        why = _WHY[(name, reading)]
        if name == "a1" and bp.alpha_q_sign == "-":
            why = {"printed": "drag CD in Za (alpha read with -Q lcp gives the printed '+')",
                   "linearized": "'-' sign is what alpha = (w + Q lcp)/u gives; plus drag"}[reading]
        cd0 = getattr(num_cd0, name)
        rows.append(dict(coefficient=name, reading=reading, unit=unit, eq10=eq10, numerical=value,
                         rel_diff=value / eq10 - 1.0, numerical_CD0=cd0, rel_diff_CD0=cd0 / eq10 - 1.0,
                         explained=getattr(fix, name), why=why))
    return rows


def format_report(rows: list[dict]) -> str:
    """Markdown table of linearization_report rows."""
    lines = ["| coefficient | eq. (10) reading | eq. (10) | numerical | numerical/eq10 - 1 | "
             "numerical, CD = 0 | (CD = 0)/eq10 - 1 | closed form with dropped terms | difference |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        lines.append(f"| {r['coefficient']} [{r['unit']}] | {r['reading']} | {r['eq10']:.6g} | "
                     f"{r['numerical']:.6g} | {r['rel_diff']:+.2e} | {r['numerical_CD0']:.6g} | "
                     f"{r['rel_diff_CD0']:+.2e} | {r['explained']:.6g} | {r['why']} |")
    return "\n".join(lines)


def level_trim_with_gravity(p: RocketParams) -> tuple[float, float]:
    """(alpha, delta) [rad] with w' = Q' = 0 at u = u_m_s, Q = Theta = 0, gravity on (eq. (1)-(8))."""
    import scipy.optimize

    c = constants(p, NonlinearBodyParams(gravity=True))

    def residual(z):
        w, delta = z
        _, dw, dQ, _ = state_derivative((p.u_m_s, w, 0.0, 0.0), delta, c)
        return [dw, dQ]

    w, delta = scipy.optimize.fsolve(residual, [0.0, 0.0], xtol=1e-12)
    return math.atan(w / p.u_m_s), float(delta)


def doublet_departure(p: RocketParams, amplitude_rad: float, bp: NonlinearBodyParams | None = None,
                      dt_s: float = 0.001, duration_s: float = 10.0) -> dict:
    """NonlinearBody vs LinearBody (same p) for a fin doublet: +A on [0.5, 1.5) s, -A on [1.5, 2.5) s.

    Returns the largest |difference| of Q and Theta relative to the linear peak, and the
    peak |alpha| [rad] and the lowest u [m/s] of the nonlinear run.
    """
    from .body_linear import LinearBody

    nb, lb = NonlinearBody(p, bp), LinearBody(p)
    dt_ns, n = int(round(dt_s * 1e9)), int(round(duration_s / dt_s))
    yn, yl = np.empty((n, 2)), np.empty((n, 2))
    alpha_max, u_min = 0.0, p.u_m_s
    for k in range(1, n + 1):
        t = k * dt_s
        d = amplitude_rad if 0.5 <= t < 1.5 else (-amplitude_rad if 1.5 <= t < 2.5 else 0.0)
        yn[k - 1] = nb.step(k * dt_ns, d)
        yl[k - 1] = lb.step(k * dt_ns, d)
        alpha_max, u_min = max(alpha_max, abs(nb.alpha_rad)), min(u_min, nb.x[0])
    rel = np.max(np.abs(yn - yl), axis=0) / np.max(np.abs(yl), axis=0)
    return dict(rate=float(rel[0]), pitch=float(rel[1]), alpha_max_rad=alpha_max, u_min_m_s=u_min)


def _main() -> None:
    p = RocketParams()
    print(f"RocketParams defaults: rho = {p.rho_kg_m3} kg/m^3, CD = {p.CD}, u0 = {p.u_m_s} m/s\n")
    print(format_report(linearization_report(p)))
    num = short_period_coefficients(p)
    for label, c in (("numerical", num), ("eq10 a1 printed", coefficients(p.replace(a1_sign="printed"))),
                     ("eq10 a1 linearized", coefficients(p.replace(a1_sign="linearized")))):
        zero = -c.b0 / c.b1
        print(f"{label}: wn = {c.natural_frequency_rad_s:.5f} rad/s, zeta = {c.damping:.5f}, "
              f"zero = {zero:.5f} rad/s (b1 with CLdelta)")
    print("\nfin doublet, NonlinearBody vs LinearBody(a1_sign='linearized'), 1 ms, 10 s "
          "(max |diff| / linear peak):")
    for CD in (0.0, p.CD):
        q = p.replace(CD=CD, a1_sign="linearized")
        for A in (1e-4, 1e-3, 1e-2, 0.05, 0.2):
            r = doublet_departure(q, A)
            print(f"  CD = {CD}, A = {A:g} rad: rate {r['rate']:.2e}, pitch {r['pitch']:.2e}, "
                  f"max |alpha| = {r['alpha_max_rad']:.4f} rad, min u = {r['u_min_m_s']:.3f} m/s")
    for bp in (NonlinearBodyParams(), NonlinearBodyParams(gravity=True)):
        A, B, f0 = linearize(p, bp)
        print(f"\ngravity={bp.gravity} thrust={bp.thrust}: f(trim) = {np.array2string(f0, precision=4)}")
        print("A =\n" + np.array2string(A, precision=5, suppress_small=True))
        print("B = " + np.array2string(B, precision=5))
        print(f"max |Q/delta 4-state - short period| / |short period| = {full_vs_short_period(p, bp):.2e}")
    qS = p.q_Pa * p.S_m2
    alpha_w, delta_w = level_trim_with_gravity(p)
    print(f"\nlevel trim with gravity (w' = Q' = 0 at u0, Theta = 0): alpha = {alpha_w:.4f} rad, "
          f"fin = {delta_w:.4f} rad; drag at trim = {qS * p.CD:.2f} N "
          f"(u' = {-qS * p.CD / p.m_kg:.4f} m/s^2 without thrust); g/u0 = {p.g_m_s2 / p.u_m_s:.4f} rad/s")

if __name__ == "__main__":
    _main()

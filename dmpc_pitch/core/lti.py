"""Continuous LTI blocks stepped exactly between samples (ZOH or FOH input hold).

A continuous block ``dx/dt = A x + B u, y = C x + D u`` is advanced from one sample
instant to the next by the exact discretization of the chosen input hold:

- ``zoh``: the input keeps the value given at the start of the interval;
- ``foh``: the input moves linearly from the start value to the end value.

Discretizations come from scipy (``scipy.linalg.expm`` of the augmented matrix, the same
construction as ``scipy.signal.cont2discrete``) and are cached per step length in
integer nanoseconds, so a fixed-rate loop computes them once. A step itself is done on
Python floats, not numpy arrays: the blocks have two to four states, where each numpy
call costs more than the arithmetic (with numpy arrays the offline loop of the default
scenario took twice the CPU).

The single-input conversions ``tf2ss``, ``ss2tf`` and ``cont2discrete`` are
scipy.signal's own formulas (scipy 1.17, ``signal._lti_conversion``), written out here
because importing ``scipy.signal`` (it imports ``scipy.stats``) takes about 1.2 s of CPU,
more than half of every node process's start-up; the tests check them against
scipy.signal on random systems. Only scipy.linalg and numpy are imported.
"""

from __future__ import annotations

from dataclasses import dataclass
from operator import mul

import numpy as np
import scipy.linalg

HOLDS = ("zoh", "foh")
C2D_METHODS = ("zoh", "foh", "tustin", "bilinear")


# --------------------------------------------------------------------------------------
# Conversions (single input; scipy.signal's formulas, see the module docstring)
# --------------------------------------------------------------------------------------
def _normalize(num, den):
    """scipy.signal.normalize for one numerator: leading zeros off, den monic."""
    den = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=float)), "f")
    if den.size == 0:
        raise ValueError("denominator: expected at least one nonzero coefficient")
    num = np.atleast_1d(np.asarray(num, dtype=float)) / den[0]
    den = den / den[0]
    lead = 0
    while lead < num.size - 1 and abs(num[lead]) <= 1e-14:
        lead += 1
    return num[lead:], den


def tf2ss(num, den):
    """Controllable canonical (A, B, C, D) of num/den (``scipy.signal.tf2ss``)."""
    num, den = _normalize(num, den)
    M, K = num.size, den.size
    if M > K:
        raise ValueError(f"improper transfer function: numerator degree {M - 1} > "
                         f"denominator degree {K - 1}")
    num = np.concatenate([np.zeros(K - M), num])[None, :]
    D = num[:, :1].copy()
    if K == 1:
        return np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)), D
    A = np.vstack([-den[None, 1:], np.eye(K - 2, K - 1)])
    B = np.eye(K - 1, 1)
    C = num[:, 1:] - np.outer(num[:, 0], den[1:])
    return A, B, C, D


def ss2tf(A, B, C, D):
    """(num, den) of a single-input, single-output (A, B, C, D) (``scipy.signal.ss2tf``):
    num is 2-D (one row), den = det(sI - A)."""
    A, B = np.atleast_2d(A), np.atleast_2d(B)
    C, D = np.atleast_2d(C), np.atleast_2d(D)
    den = np.poly(A)
    num = np.empty((C.shape[0], A.shape[0] + 1))
    for k in range(C.shape[0]):
        num[k] = np.poly(A - B[:, :1] @ C[k:k + 1, :]) + (D[k, 0] - 1.0) * den
    return num, den


def cont2discrete(system, dt_s: float, method: str = "zoh"):
    """(Ad, Bd, Cd, Dd, dt) of a continuous (A, B, C, D) (``scipy.signal.cont2discrete``
    for zoh, foh and tustin/bilinear)."""
    A, B, C, D = (np.atleast_2d(np.asarray(x, dtype=float)) for x in system)
    n, m = A.shape[0], B.shape[1]
    if method == "zoh":
        M = np.zeros((n + m, n + m))
        M[:n, :n], M[:n, n:] = A * dt_s, B * dt_s
        E = scipy.linalg.expm(M)
        return E[:n, :n], E[:n, n:], C, D, dt_s
    if method == "foh":
        M = np.zeros((n + 2 * m, n + 2 * m))
        M[:n, :n], M[:n, n:n + m] = A * dt_s, B * dt_s
        M[n:n + m, n + m:] = np.eye(m)
        E = scipy.linalg.expm(M)
        ms11, ms12, ms13 = E[:n, :n], E[:n, n:n + m], E[:n, n + m:]
        return ms11, ms12 - ms13 + ms11 @ ms13, C, D + C @ ms13, dt_s
    if method in ("tustin", "bilinear"):
        ima = np.eye(n) - 0.5 * dt_s * A
        Ad = np.linalg.solve(ima, np.eye(n) + 0.5 * dt_s * A)
        Bd = np.linalg.solve(ima, dt_s * B)
        Cd = np.linalg.solve(ima.T, C.T).T
        return Ad, Bd, Cd, D + 0.5 * (C @ Bd), dt_s
    raise ValueError(f"method = {method!r}: expected one of {C2D_METHODS}")


@dataclass(frozen=True)
class StateSpace:
    """Continuous state space (A, B, C, D) of a single-input block."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray

    @classmethod
    def from_tf(cls, num, den) -> StateSpace:
        A, B, C, D = tf2ss(num, den)
        return cls(A, B, C, D)

    @property
    def n(self) -> int:
        return self.A.shape[0]

    def series(self, other: StateSpace) -> StateSpace:
        """``other`` after ``self`` (self's first output drives other's input)."""
        n1, n2 = self.n, other.n
        A = np.block([[self.A, np.zeros((n1, n2))],
                      [other.B @ self.C[:1], other.A]])
        B = np.vstack([self.B, other.B @ self.D[:1]])
        C = np.hstack([other.D @ self.C[:1], other.C])
        D = other.D @ self.D[:1]
        return StateSpace(A, B, C, D)

    def with_integrated_output(self, row: int = 0) -> StateSpace:
        """Append a state integrating output ``row`` and an output row reading it."""
        n = self.n
        A = np.block([[self.A, np.zeros((n, 1))], [self.C[row:row + 1], np.zeros((1, 1))]])
        B = np.vstack([self.B, self.D[row:row + 1]])
        C = np.block([[self.C, np.zeros((self.C.shape[0], 1))],
                      [np.zeros((1, n)), np.ones((1, 1))]])
        D = np.vstack([self.D, np.zeros((1, 1))])
        return StateSpace(A, B, C, D)


def discretize(ss: StateSpace, dt_s: float, hold: str = "zoh"):
    """Exact discretization of ``ss`` for an input hold over a step of ``dt_s``.

    Returns ``(Phi, G0, G1)`` with ``x(t+dt) = Phi x(t) + G0 u(t) + G1 u(t+dt)``;
    for ZOH, ``G1`` is zero. FOH uses the triangle-hold integrals of the augmented
    matrix exponential (Franklin, Powell & Workman, Sec. 6.3.2).
    """
    if hold not in HOLDS:
        raise ValueError(f"hold = {hold!r}: expected one of {HOLDS}")
    n, m = ss.n, ss.B.shape[1]
    if hold == "zoh":
        M = np.zeros((n + m, n + m))
        M[:n, :n] = ss.A
        M[:n, n:] = ss.B
        E = scipy.linalg.expm(M * dt_s)
        return E[:n, :n], E[:n, n:], np.zeros((n, m))
    M = np.zeros((n + 2 * m, n + 2 * m))
    M[:n, :n] = ss.A * dt_s
    M[:n, n:n + m] = ss.B * dt_s
    M[n:n + m, n + m:] = np.eye(m)
    E = scipy.linalg.expm(M)
    Phi, Gam1, Gam2 = E[:n, :n], E[:n, n:n + m], E[:n, n + m:]
    # u(t) = u0 + (u1 - u0) tau/dt:  x+ = Phi x + (Gam1 - Gam2) u0 + Gam2 u1
    return Phi, Gam1 - Gam2, Gam2


class LTIBlock:
    """A continuous single-input block advanced sample to sample.

    ``step(t_ns, u)`` says "the input is ``u`` at time ``t_ns``": the state is advanced
    from the previous sample time with the block's hold and the output at ``t_ns`` is
    returned. Times are integer nanoseconds so that event order is exact.
    """

    def __init__(self, ss: StateSpace, hold: str = "zoh", name: str = "block"):
        if hold not in HOLDS:
            raise ValueError(f"{name}: hold = {hold!r}: expected one of {HOLDS}")
        self.ss = ss
        self.hold = hold
        self.name = name
        self._cache: dict[int, tuple] = {}
        # y = C x + D u as rows of Python floats (see the module docstring)
        self._out_rows = tuple((tuple(float(c) for c in crow), float(d))
                               for crow, d in zip(ss.C, ss.D[:, 0], strict=True))
        self.reset()

    def reset(self, t_ns: int = 0, u0: float = 0.0, steady: bool = False) -> None:
        """Set time ``t_ns`` and input ``u0``; ``steady`` puts x at equilibrium for u0."""
        n = self.ss.n
        if steady and u0 != 0.0:
            self.x = [float(v) for v in -np.linalg.solve(self.ss.A, self.ss.B[:, 0] * u0)]
        else:
            self.x = [0.0] * n
        self.t_ns = int(t_ns)
        self.u = float(u0)

    def matrices(self, dt_ns: int):
        """(Phi, G0, G1) of a step of ``dt_ns`` as numpy arrays (G0, G1 as vectors)."""
        return self._matrices(dt_ns)[0]

    def _matrices(self, dt_ns: int):
        mats = self._cache.get(dt_ns)
        if mats is None:
            Phi, G0, G1 = discretize(self.ss, dt_ns * 1e-9, self.hold)
            arrays = (Phi, G0[:, 0].copy(), G1[:, 0].copy())
            rows = tuple((tuple(float(v) for v in prow), float(g0), float(g1))
                         for prow, g0, g1 in zip(*arrays, strict=True))
            mats = (arrays, rows)
            if len(self._cache) > 64:
                self._cache.clear()
            self._cache[dt_ns] = mats
        return mats

    def step_matrices(self, dt_ns: int):
        """(Phi, G0, G1, C, D) of a step of ``dt_ns``: x+ = Phi x + G0 u0 + G1 u1, y = C x + D u
        (D as a column of the outputs; the batch simulator lifts these over a tick)."""
        Phi, G0, G1 = self.matrices(dt_ns)
        return Phi, G0, G1, self.ss.C, self.ss.D[:, 0]

    def step(self, t_ns: int, u: float) -> tuple[float, ...]:
        """The input is ``u`` at ``t_ns``: advance the state to it; the outputs there."""
        dt_ns = int(t_ns) - self.t_ns
        if dt_ns < 0:
            raise ValueError(f"{self.name}: time went backwards ({self.t_ns} -> {t_ns} ns)")
        u = float(u)
        if dt_ns > 0:
            x, u0 = self.x, self.u
            # x+ = Phi x + G0 u0 + G1 u1, row by row on floats
            self.x = [sum(map(mul, prow, x)) + g0 * u0 + g1 * u for prow, g0, g1 in self._matrices(dt_ns)[1]]
        self.t_ns = int(t_ns)
        self.u = u
        return self.output()

    def output(self) -> tuple[float, ...]:
        """Outputs at the current time, ``C x + D u``."""
        x, u = self.x, self.u
        return tuple([sum(map(mul, crow, x)) + d * u for crow, d in self._out_rows])

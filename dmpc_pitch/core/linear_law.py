"""The one linear form both control laws share, and its fast step.

Up to the fin limit the DMPC (eq. (19)-(20)) and the compensator (eq. (23)-(24)) are
linear systems from the sample v = [w, yp, q] (reference, measured pitch, measured rate)
to the fin command u:

    u_law = L z + d . v          (then limited: u = clamp(u_law), ``core.limits``)
    z+    = M z + N u + E v      (the state sees the limited, applied input)

- DMPC (``core.dmpc.linear_form``): z = [xm1; delayed-model state; past inputs],
  d = [Kd, -Kd, 0], E = 0: the models are driven by u only.
- compensator (``core.compensator.linear_form``): z = the rate filter's state, N = 0,
  d = [Kp, -Kp, -Kr Df], E drives the filter with q.

One form, many users: the laws' step (a straight-line kernel compiled from it;
``compile_kernel`` also writes the scheduled laws' step, whose entries move with the flight
condition, ``core.scheduling``), the batch simulator (the same matrices over many runs),
the margin analysis (the controller as a state-space system) and the benchmarks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .limits import check_limit


class LawInputError(ValueError):
    """A control law was given a non-finite input (reference, pitch or rate)."""


@dataclass(frozen=True)
class LinearForm:
    """u_law = L z + d . v,  z+ = M z + N u + E v  with v = [w, yp, q] (module doc)."""

    L: np.ndarray        # (p,)
    d: np.ndarray        # (3,)
    M: np.ndarray        # (p, p)
    N: np.ndarray        # (p,)
    E: np.ndarray        # (p, 3)
    Ts_s: float

    @property
    def p(self) -> int:
        return int(self.L.size)

    def rest_state(self, u_rad: float, v=(0.0, 0.0, 0.0)) -> np.ndarray:
        """The state at rest for a constant applied input u and constant inputs v:
        z = (I - M)^-1 (N u + E v). M must have no eigenvalue at 1 (both laws: stable)."""
        rhs = self.N * float(u_rad) + self.E @ np.asarray(v, float)
        if not np.any(rhs):
            return np.zeros(self.p)
        return np.linalg.solve(np.eye(self.p) - self.M, rhs)

    def flat(self) -> np.ndarray:
        """The entries as one vector [L, d, M (row-major), N, E (row-major)] (``flat_offsets``)."""
        return np.concatenate([self.L, self.d, self.M.ravel(), self.N, self.E.ravel()])

    @classmethod
    def from_flat(cls, v: np.ndarray, p: int, Ts_s: float) -> LinearForm:
        """The form of ``flat()``'s vector ``v`` with ``p`` states."""
        i = 0
        parts = []
        for size in (p, 3, p * p, p, 3 * p):
            parts.append(np.array(v[i:i + size]))
            i += size
        L, d, M, N, E = parts
        return cls(L=L, d=d, M=M.reshape(p, p), N=N, E=E.reshape(p, 3), Ts_s=Ts_s)

    def state_space(self):
        """(A, B, C, D) of the unlimited law from v = [w, yp, q] to u (margins, tests):
        z+ = (M + N L) z + (N d + E) v,  u = L z + d v."""
        A = self.M + np.outer(self.N, self.L)
        B = np.outer(self.N, self.d) + self.E
        return A, B, self.L[None, :].copy(), self.d[None, :].copy()


def flat_offsets(p: int) -> tuple[int, int, int, int, int]:
    """Where L, d, M, N and E start in the flat vector of a form with ``p`` states."""
    return 0, p, p + 3, p + 3 + p * p, p + 3 + p * p + p


def compile_kernel(p: int, entry, limit_rad: float, args: str = "", prelude: tuple | list = (),
                   scope: dict | None = None, name: str = "<control-law-kernel>"):
    """Straight-line float code of the form, zeros skipped: ``kernel(z, w, yp, q[, args]) -> u``.

    The law is a linear map plus a clip; unrolling it once at design time into plain float
    arithmetic makes a step cost about half a microsecond in CPython instead of several
    numpy calls. ``entry(k)`` is the k-th entry of the form's flat vector
    (``LinearForm.flat``, ``flat_offsets``): a float (a constant: 0 is skipped, 1 leaves
    the variable alone) or an expression string, computed by the ``prelude`` lines from
    the extra arguments ``args`` (an entry that moves with the flight condition: the
    scheduled laws of ``core.scheduling``; ``scope`` holds the names the prelude uses).
    A fixed law is the case where every entry is a constant (``_compile_kernel``). A
    non-finite input raises LawInputError (the law gives no command from it); the limit
    is the clamp of ``core.limits`` written inline.
    """
    limit = float(limit_rad)
    offL, offd, offM, offN, offE = flat_offsets(p)

    def term(k, var):
        e = entry(k)
        if isinstance(e, str):
            return f"{e} * {var}"
        if e == 0.0:
            return None
        return var if e == 1.0 else f"{e!r} * {var}"

    lines = [f"def kernel(z, w, yp, q{', ' + args if args else ''}):"]
    if p:
        lines.append(f"    {', '.join(f'z{i}' for i in range(p))}, = z")
    lines += [f"    {ln}" for ln in prelude]
    d0, d1 = entry(offd), entry(offd + 1)
    if isinstance(d0, float) and isinstance(d1, float) and d0 != 0.0 and d1 == -d0:
        terms = [f"{d0!r} * (w - yp)", term(offd + 2, "q")]     # the DMPC's Kd (w - yp), eq. (20)
    else:
        terms = [term(offd + j, v) for j, v in enumerate(("w", "yp", "q"))]
    terms += [term(offL + i, f"z{i}") for i in range(p)]
    terms = [t for t in terms if t]
    lines += [
        "    u = " + (" + ".join(terms) if terms else "0.0"),
        "    if u - u != 0.0:",                        # NaN or inf (w, yp, q or the state)
        "        raise LawInputError('control law input is not finite (w, yp, q)')",
        f"    if u > {limit!r}:",
        f"        u = {limit!r}",
        f"    elif u < {-limit!r}:",
        f"        u = {-limit!r}",
    ]
    for i in range(p):
        ts = [term(offM + i * p + j, f"z{j}") for j in range(p)]
        ts.append(term(offN + i, "u"))
        ts += [term(offE + 3 * i + j, v) for j, v in enumerate(("w", "yp", "q"))]
        ts = [t for t in ts if t]
        lines.append(f"    z[{i}] = " + (" + ".join(ts) if ts else "0.0"))
    lines.append("    return u")
    names: dict = {"LawInputError": LawInputError, **(scope or {})}
    exec(compile("\n".join(lines), name, "exec"), names)  # noqa: S102
    return names["kernel"]


def _compile_kernel(f: LinearForm, limit_rad: float):
    """The kernel of a fixed form: ``kernel(z, w, yp, q) -> u`` (every entry a constant)."""
    entries = [float(v) for v in f.flat()]
    return compile_kernel(f.p, entries.__getitem__, limit_rad)


def rest_point(form: LinearForm, limit_rad: float, u_rad: float, pitch_rad: float,
               rate_rad_s: float) -> tuple[list[float], float]:
    """(state z, applied u) at rest for a constant past input ``u_rad`` (limited; 0 if not
    finite) and constant measurements (non-finite ones read as 0): a bumpless restart."""
    u = min(max(float(u_rad), -limit_rad), limit_rad) if math.isfinite(u_rad) else 0.0
    v = (0.0, pitch_rad if math.isfinite(pitch_rad) else 0.0,
         rate_rad_s if math.isfinite(rate_rad_s) else 0.0)
    return [float(x) for x in form.rest_state(u, v)], u


class LinearLawBase:
    """What every law given by a LinearForm shares, fixed (``LinearLaw``) or moving with the
    flight condition (``core.scheduling``): the applied input and the bumpless restart.

    A subclass holds ``limit_rad``, ``u_rad`` (the last command), the state ``_z`` and a
    ``form`` (its current LinearForm), and says what N the correction of ``applied`` uses.
    """

    limit_rad: float
    u_rad: float
    _z: list[float]
    form: LinearForm

    def _input_column(self) -> list[float] | None:
        """N of the current form as floats (None: nothing to correct, N is zero)."""
        raise NotImplementedError

    def applied(self, u_rad: float) -> None:
        """The input applied at the last step was ``u_rad``, not the law's command (a
        limit downstream, a held or slewed command): the state is made to have seen it.
        The update is linear in u, so the correction is N (u_applied - u_law)."""
        u = min(max(float(u_rad), -self.limit_rad), self.limit_rad)
        du = u - self.u_rad
        if du != 0.0 and math.isfinite(du):
            N = self._input_column()
            if N is not None:
                self._z = [z + n * du for z, n in zip(self._z, N, strict=True)]
            self.u_rad = u

    def restart(self, u_rad: float = 0.0, pitch_rad: float = 0.0, rate_rad_s: float = 0.0) -> None:
        """Bumpless re-initialisation: the state at rest for a constant past applied
        input ``u_rad`` and constant measurements (DMPC: models at the equilibrium of u,
        the input history full of it; compensator: the rate filter at rest for the rate),
        at the current form (a scheduled law: at the current schedule point)."""
        self._z, self.u_rad = rest_point(self.form, self.limit_rad, u_rad, pitch_rad, rate_rad_s)

    def state(self) -> list[float]:
        """A copy of the state z (layout of the form)."""
        return list(self._z)


class LinearLaw(LinearLawBase):
    """A control law given by its LinearForm: step, applied input, bumpless restart.

    ``step(t_ns, ref_rad, pitch_rad, rate_rad_s) -> u_rad`` runs one sample (the time
    is accepted for the common block shape; the law is designed for a fixed Ts and the
    caller runs it once per Ts). ``applied(u)`` tells it the input actually applied
    after the last step, ``restart(u, pitch, rate)`` puts it at rest for a constant
    past input. Subclasses (``DMPC``, ``Compensator``) add the design and ``retune``.
    """

    def __init__(self, form: LinearForm, limit_rad: float):
        self.limit_rad = check_limit(limit_rad)
        self._set_form(form)
        self.restart(0.0)

    def _set_form(self, form: LinearForm) -> None:
        """A new form with the same state layout (run-time retuning keeps the state)."""
        self.form = form
        self._N = [float(v) for v in form.N]
        self._kernel = _compile_kernel(form, self.limit_rad)

    def _input_column(self) -> list[float]:
        return self._N

    @property
    def Ts_s(self) -> float:
        return self.form.Ts_s

    def step(self, t_ns: int, ref_rad: float, pitch_rad: float, rate_rad_s: float) -> float:
        """One sample -> the limited command u(k) [rad]; LawInputError on a non-finite input."""
        u = self._kernel(self._z, ref_rad, pitch_rad, rate_rad_s)
        self.u_rad = u
        return u

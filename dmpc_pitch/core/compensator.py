"""Classical compensator, eq. (23)-(24), discretized at Ts.

    delta(s) = Kp (Theta_r(s) - Theta(s)) - Kr Gf(s) Omega_s(s)                 eq. (23)
    Gf(s) = wf^2 / (s^2 + 2 zf wf s + wf^2)                                     eq. (24)

Eq. (24) prints w_s^2 in the denominator; with w_f^2 Gf has unit DC gain, which is the
only reading that makes it a filter (docs/paper_gaps.md, gap 6). Gf is discretized with
core.lti.cont2discrete (method from CompensatorParams.discretization). Eq. (23) is
written once, as the shared linear form (``linear_form``), which the law's step, the
batch simulator and the margin analysis all use.
"""

from __future__ import annotations

import numpy as np

from .linear_law import LinearForm, LinearLaw
from .lti import cont2discrete, tf2ss
from .params import CompensatorParams


def rate_filter_tf(p: CompensatorParams):
    """(num, den) of Gf(s), eq. (24) with w_f^2 in the denominator."""
    w, z = p.omega_f_rad_s, p.zeta_f
    return np.array([w * w]), np.array([1.0, 2.0 * z * w, w * w])


def rate_filter_discrete(p: CompensatorParams, Ts_s: float):
    """Discrete (A, B, C, D) of Gf at ``Ts_s`` [s]."""
    A, B, C, D, _ = cont2discrete(
        tf2ss(*rate_filter_tf(p)), Ts_s, method=p.discretization)
    return A, B[:, 0], C[0], float(D[0, 0])


def linear_form(p: CompensatorParams, Ts_s: float) -> LinearForm:
    """Eq. (23) with the discrete Gf as the shared form: z = the filter state,
    u = Kp (w - yp) - Kr (Cf z + Df q),  z+ = Af z + Bf q."""
    Af, Bf, Cf, Df = rate_filter_discrete(p, Ts_s)
    E = np.zeros((Af.shape[0], 3))
    E[:, 2] = Bf
    return LinearForm(L=-p.Kr * Cf, d=np.array([p.Kp, -p.Kp, -p.Kr * Df]), M=Af,
                      N=np.zeros(Af.shape[0]), E=E, Ts_s=float(Ts_s))


class Compensator(LinearLaw):
    """The compensator behind the common interface (``core.laws.ControlLaw``)."""

    def __init__(self, p: CompensatorParams, Ts_s: float, limit_rad: float):
        self.p = p
        super().__init__(linear_form(p, Ts_s), limit_rad)

    def set_gains(self, Kp: float, Kr: float) -> None:
        """Change Kp, Kr at run time; the filter state is kept (no bump from the filter)."""
        self.p = self.p.replace(Kp=Kp, Kr=Kr)
        self._set_form(linear_form(self.p, self.Ts_s))

    def retune(self, p: CompensatorParams) -> None:
        """Take the run-time fields of ``p`` (Kp, Kr); any other change is refused."""
        self.p.check_runtime_change(p)
        self.set_gains(p.Kp, p.Kr)

    def internals(self) -> dict:
        return dict(filter_state=list(self._z))

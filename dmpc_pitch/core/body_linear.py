"""Linearized rocket body, eq. (9)-(10).

    Grb(s) = Omega(s) / delta_a(s) = ne (b1 s + b0) / (s^2 + a1 s + a0)

Derivation from eq. (1)-(8) at u = u0, w = 0, alpha = 0, Q = 0, Theta = 0, dropping
gravity and drag (they enter only through cos/sin(alpha) products that vanish to first
order, docs/paper_gaps.md, gap 5). With alpha = (w + Q lcp)/u0 and the coefficients

    Za = q S CLalpha / (m u0),  Ma = q S l CMalpha / (Iy u0),
    Zd = ne q S CLdelta / m,    Md = ne q S CLdelta lc / Iy,

the short-period equations are  w' = -Za w + (u0 - Za lcp) Q + Zd delta  and
Q' = Ma w + Ma lcp Q + Md delta, whose transfer function Q/delta has

    a1 = Za - Ma lcp,   a0 = -Ma u0,
    ne b1 = Md = ne q S CLdelta lc / Iy,
    ne b0 = Za Md + Ma Zd = ne q^2 S^2 CLdelta (CLalpha lc + CMalpha l) / (m u0 Iy).

The paper prints b1 with CLalpha and a1 with "+" (docs/paper_gaps.md, gaps 2, 6); both readings are
selectable through RocketParams.b1_reading and RocketParams.a1_sign.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .lti import StateSpace
from .params import RocketParams


@dataclass(frozen=True)
class BodyCoefficients:
    """Coefficients of eq. (10) [a1 1/s, a0 1/s^2, b1 1/s, b0 1/s^2] and ne."""

    a1: float
    a0: float
    b1: float
    b0: float
    ne: float

    @property
    def num(self) -> np.ndarray:
        """Numerator of Omega/delta_a, eq. (9) [rad/s per rad]."""
        return np.array([self.ne * self.b1, self.ne * self.b0])

    @property
    def den(self) -> np.ndarray:
        return np.array([1.0, self.a1, self.a0])

    @property
    def natural_frequency_rad_s(self) -> float:
        return float(np.sqrt(self.a0))

    @property
    def damping(self) -> float:
        return float(self.a1 / (2.0 * np.sqrt(self.a0)))


def coefficients(p: RocketParams) -> BodyCoefficients:
    """Eq. (10) from the physical parameters (with variation factors applied)."""
    qS = p.q_Pa * p.S_m2
    u0 = p.u_m_s
    second = qS * p.CMalpha * p.l_m * p.lcp_m / (p.Iy_kg_m2 * u0)
    a1 = qS * p.CLalpha / (p.m_kg * u0) + (second if p.a1_sign == "printed" else -second)
    a0 = -qS * p.CMalpha * p.l_m / p.Iy_kg_m2
    cl_b1 = p.CLdelta if p.b1_reading == "CLdelta" else p.CLalpha
    b1 = qS * cl_b1 * p.lc_m / p.Iy_kg_m2
    b0 = qS ** 2 * p.CLdelta / (p.m_kg * u0 * p.Iy_kg_m2) * (p.CLalpha * p.lc_m + p.CMalpha * p.l_m)
    return BodyCoefficients(a1=a1, a0=a0, b1=b1, b0=b0, ne=p.ne)


def body_rate_tf(p: RocketParams):
    """(num, den) of Grb(s) = Omega/delta_a, eq. (9)."""
    c = coefficients(p)
    return c.num, c.den


def body_pitch_tf(p: RocketParams):
    """(num, den) of Theta/delta_a = Grb(s)/s: the model the DMPC uses (Sec. 3.1)."""
    c = coefficients(p)
    return c.num, np.append(c.den, 0.0)


def body_state_space(p: RocketParams) -> StateSpace:
    """Body as a block: input delta_a [rad], outputs [Q rad/s, Theta rad].

    States are the modal-free controllable form of eq. (9) plus the pitch integrator
    Theta' = Q (eq. (1), last line).
    """
    num, den = body_rate_tf(p)
    return StateSpace.from_tf(num, den).with_integrated_output(0)


class LinearBody:
    """The linearized body as a block: ``step(t_ns, deflection_rad) -> (Q, Theta)``.

    The fin deflection is interpolated linearly between samples (FOH): the actuator
    output is smooth, so this is exact to second order in the physics step. Outputs are
    deviations from the trim point: pitch rate Q [rad/s] and pitch Theta [rad].
    """

    def __init__(self, p: RocketParams, hold: str = "foh"):
        from .lti import LTIBlock

        self.p = p
        self.block = LTIBlock(body_state_space(p), hold=hold, name="body")
        self.reset()

    def reset(self, t_ns: int = 0, pitch_rad: float = 0.0) -> None:
        self.block.reset(t_ns, 0.0)
        self.block.x[-1] = pitch_rad

    def step(self, t_ns: int, deflection_rad: float) -> tuple[float, float]:
        y = self.block.step(t_ns, deflection_rad)
        return float(y[0]), float(y[1])

    def output(self) -> tuple[float, float]:
        y = self.block.output()
        return float(y[0]), float(y[1])

    def step_matrices(self, dt_ns: int):
        """``LTIBlock.step_matrices`` of the block (the batch simulator)."""
        return self.block.step_matrices(dt_ns)

"""Fin actuator Ga(s), eq. (11), fin limit and computational delay, eq. (12).

    Ga(s) = delta_a / delta = w1^2 / (s^2 + 2 z1 w1 s + w1^2) * (tau_a1 s + 1)/(tau_a2 s + 1)

The fin command delta is limited to +-limit_rad before it enters the actuator (the
controller's output contract; ``core.limits``: a non-finite command counts as 0 rad);
the delay Td sits between the command and the actuator.
"""

from __future__ import annotations

import numpy as np

from .delay import TransportDelay
from .limits import clamp_fin
from .lti import LTIBlock, StateSpace
from .params import ActuatorParams


def actuator_tf(p: ActuatorParams):
    """(num, den) of Ga(s), eq. (11)."""
    w, z = p.omega_rad_s, p.zeta
    num = np.polymul([w * w], [p.tau_lead_s, 1.0])
    den = np.polymul([1.0, 2.0 * z * w, w * w], [p.tau_lag_s, 1.0])
    return num, den


class Actuator:
    """Delay Td, then Ga(s): ``step(t_ns, command_rad) -> deflection_rad``.

    The command is a staircase that changes at controller samples; it is delayed by
    ``delay_s`` exactly (TransportDelay) and held (ZOH) into Ga, so a physics step that
    divides both Ts and Td sees it exactly. The command is limited to the fin limit.
    """

    def __init__(self, p: ActuatorParams):
        self.p = p
        self.block = LTIBlock(StateSpace.from_tf(*actuator_tf(p)), hold="zoh", name="actuator")
        self.delay = TransportDelay(int(round(p.delay_s * 1e9)))
        self.reset()

    def reset(self, t_ns: int = 0, deflection_rad: float = 0.0) -> None:
        d = clamp_fin(deflection_rad, self.p.limit_rad)
        self.delay.reset(t_ns, d)
        self.block.reset(t_ns, d, steady=True)

    def command(self, t_ns: int, command_rad: float) -> float:
        """Record a fin command issued at ``t_ns``; returns the limited value."""
        c = clamp_fin(command_rad, self.p.limit_rad)
        self.delay.push(t_ns, c)
        return c

    def step(self, t_ns: int) -> float:
        """Advance to ``t_ns`` and return the achieved deflection delta_a [rad]."""
        return float(self.block.step(t_ns, self.delay.value_at(t_ns))[0])

    def deflection_rad(self) -> float:
        return float(self.block.output()[0])

    @property
    def t_ns(self) -> int:
        """Time [ns] up to which the deflection has been computed."""
        return self.block.t_ns

    def step_matrices(self, dt_ns: int):
        """(P, G0, G1, C, D) of Ga's ZOH step of ``dt_ns`` (``LTIBlock.step_matrices``; one
        output: C a row, D a number)."""
        P, G0, G1, C, D = self.block.step_matrices(dt_ns)
        return P, G0, G1, C[0], float(D[0])

    @property
    def state_space(self):
        """The block's continuous state space (``core.lti.StateSpace``)."""
        return self.block.ss

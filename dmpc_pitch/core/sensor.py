"""Rate sensor Gs(s), eq. (11), with the pitch it integrates (docs/paper_gaps.md, gap 8).

    Gs(s) = Omega_s / Omega = w2^2 / (s^2 + 2 z2 w2 s + w2^2) * (-tau s + 1)/(tau s + 1)

The paper does not say where the controllers' pitch comes from. This package's sensor
integrates its own measured rate: Theta_s = int Omega_s dt = Gs(s) Theta(s) (Gs(0) = 1),
as an IMU's attitude output would without drift. The integration is part of the
continuous block, so it is exact, not a sum of samples.
"""

from __future__ import annotations

import numpy as np

from .lti import LTIBlock, StateSpace
from .params import SensorParams


def sensor_tf(p: SensorParams):
    """(num, den) of Gs(s), eq. (11)."""
    w, z = p.omega_rad_s, p.zeta
    num = np.polymul([w * w], [-p.tau_s, 1.0])
    den = np.polymul([1.0, 2.0 * z * w, w * w], [p.tau_s, 1.0])
    return num, den


class RateSensor:
    """``step(t_ns, rate_rad_s) -> (measured_rate_rad_s, measured_pitch_rad)``.

    The true rate is interpolated linearly between samples (FOH), which is what the
    continuous chain sees to second order in the physics step.
    """

    def __init__(self, p: SensorParams, hold: str = "foh"):
        self.p = p
        ss = StateSpace.from_tf(*sensor_tf(p)).with_integrated_output(0)
        self.block = LTIBlock(ss, hold=hold, name="sensor")
        self.reset()

    def reset(self, t_ns: int = 0, rate_rad_s: float = 0.0, pitch_rad: float = 0.0) -> None:
        self.block.reset(t_ns, rate_rad_s, steady=rate_rad_s != 0.0)
        self.block.x[-1] = pitch_rad

    def step(self, t_ns: int, rate_rad_s: float) -> tuple[float, float]:
        y = self.block.step(t_ns, rate_rad_s)
        return float(y[0]), float(y[1])

    def output(self) -> tuple[float, float]:
        y = self.block.output()
        return float(y[0]), float(y[1])

    def step_matrices(self, dt_ns: int):
        """``LTIBlock.step_matrices`` of the block (the batch simulator)."""
        return self.block.step_matrices(dt_ns)

    @property
    def state_space(self):
        """The block's continuous state space (``core.lti.StateSpace``)."""
        return self.block.ss

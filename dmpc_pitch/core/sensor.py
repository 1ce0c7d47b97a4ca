"""Rate sensor Gs(s), eq. (11), with the pitch it integrates (docs/paper_gaps.md, gap 8).

    Gs(s) = Omega_s / Omega = w2^2 / (s^2 + 2 z2 w2 s + w2^2) * (-tau s + 1)/(tau s + 1)

The paper does not say where the controllers' pitch comes from. This package's sensor
integrates its own measured rate: Theta_s = int Omega_s dt = Gs(s) Theta(s) (Gs(0) = 1),
as an IMU's attitude output would without drift. The integration is part of the
continuous block, so it is exact, not a sum of samples.

Noise (not in the paper; ``SensorNoise``, off by default): each sample of the measured
rate gets a constant bias and white noise of density n [rad/s/sqrt(Hz)], standard
deviation n sqrt(fs / 2) at the sample rate fs (the noise in the sampled band); each sample
of the pitch gets white noise of its own standard deviation. The pitch is not given the
rate's bias: an attitude output is the work of a filter that removes the gyro's drift.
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


class SensorNoise:
    """``apply(rate_rad_s, pitch_rad) -> (rate, pitch)`` with the noise of ``p`` (module doc),
    one call per sample at ``sample_rate_hz``; without noise the inputs come back unchanged."""

    def __init__(self, p: SensorParams, sample_rate_hz: float):
        self.bias = float(p.rate_bias_rad_s)
        self.sigma_rate = float(p.rate_noise_density) * float(np.sqrt(sample_rate_hz / 2.0))
        self.sigma_pitch = float(p.pitch_noise_rad)
        self.active = self.bias != 0.0 or self.sigma_rate > 0.0 or self.sigma_pitch > 0.0
        self.rng = np.random.default_rng(p.noise_seed)

    def apply(self, rate_rad_s: float, pitch_rad: float) -> tuple[float, float]:
        if not self.active:
            return rate_rad_s, pitch_rad
        r, p = self.rng.standard_normal(2)
        return (rate_rad_s + self.bias + self.sigma_rate * float(r), pitch_rad + self.sigma_pitch * float(p))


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

"""The safety limits on the pitch reference (docs/telemetry.md): envelope, then rate.

    w = clamp(requested, ref_min_rad, ref_max_rad)
    w = w_prev + sign(w - w_prev) ref_rate_max_rad_s dt   if |w - w_prev| > ref_rate_max_rad_s dt

dt is the law's time step of the sample (its ticks times Ts). After a (re)start the rate
limit starts from the measured pitch (clamped to the envelope), not from the last value.
A non-finite request is refused and the last accepted one kept. Each call says what it
did, so the caller can count it. Pure: numbers in, numbers out.
"""

from __future__ import annotations

import math
from typing import NamedTuple


class Shaped(NamedTuple):
    """One shaped reference and what the limits did to it."""

    value_rad: float
    clamped: bool          # the requested value was outside the envelope
    rate_limited: bool     # the change from the last value was limited


class ReferenceShaper:
    """Envelope [lo_rad, hi_rad] and rate limit rate_max_rad_s on a requested reference."""

    def __init__(self, lo_rad: float, hi_rad: float, rate_max_rad_s: float):
        self.lo_rad = lo_rad
        self.hi_rad = hi_rad
        self.rate_max_rad_s = rate_max_rad_s
        self.requested_rad = 0.0                  # the last accepted request
        self.last_rad: float | None = None        # the last shaped value; None: (re)start

    def request(self, value_rad: float) -> bool:
        """A new requested value; False (refused, the last one kept) unless a finite number."""
        if not (isinstance(value_rad, (int, float)) and math.isfinite(value_rad)):
            return False
        self.requested_rad = float(value_rad)
        return True

    def restart(self) -> None:
        """The next value's rate limit starts from the measured pitch."""
        self.last_rad = None

    def shape(self, pitch_rad: float, dt_ns: int) -> Shaped:
        """The reference for a law step of ``dt_ns``: the envelope, then the rate limit."""
        lo, hi = self.lo_rad, self.hi_rad
        w = min(max(self.requested_rad, lo), hi)
        clamped = w != self.requested_rad
        if self.last_rad is None:
            self.last_rad = min(max(pitch_rad, lo), hi)
        step = self.rate_max_rad_s * dt_ns * 1e-9
        delta = w - self.last_rad
        rate_limited = abs(delta) > step
        if rate_limited:
            w = self.last_rad + math.copysign(step, delta)
        self.last_rad = w
        return Shaped(w, clamped, rate_limited)

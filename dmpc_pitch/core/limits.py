"""The fin limit: the one clamp every command passes, with one rule for a non-finite value.

    clamp_fin(u, limit_rad, nan_rad) = min(max(u, -limit_rad), limit_rad),  nan_rad if u is not finite

Rule (everywhere in the package): a NaN or an infinity never leaves a clamp. The control
laws refuse non-finite inputs (they raise ``LawInputError``, see ``core.laws``), and a
clamp that still meets a non-finite value gives ``nan_rad``: the supervisor's safe fin
command (``safety.safe_command_rad``), 0 rad where no safe value is configured (the
actuator model, the batch simulator).
"""

from __future__ import annotations

import math

import numpy as np


def check_limit(limit_rad: float) -> float:
    """The fin limit as a float; ValueError unless finite and > 0 [rad]."""
    if not (isinstance(limit_rad, (int, float)) and math.isfinite(limit_rad) and limit_rad > 0.0):
        raise ValueError(f"limit_rad = {limit_rad!r}: expected a finite value > 0 rad")
    return float(limit_rad)


def clamp_fin(u: float, limit_rad: float, nan_rad: float = 0.0) -> float:
    """``u`` limited to +-``limit_rad`` [rad]; a non-finite ``u`` gives ``nan_rad``."""
    if u != u or u in (math.inf, -math.inf):
        return nan_rad
    return -limit_rad if u < -limit_rad else (limit_rad if u > limit_rad else float(u))


def clamp_fin_array(u: np.ndarray, limit_rad: float, nan_rad: float = 0.0) -> np.ndarray:
    """``clamp_fin`` elementwise, in place on a float array; returns it."""
    bad = ~np.isfinite(u)
    np.clip(u, -limit_rad, limit_rad, out=u)
    if bad.any():
        u[bad] = nan_rad
    return u

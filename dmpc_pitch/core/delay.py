"""Exact transport delay of a staircase signal.

The fin command changes only at controller samples t_k = k Ts and keeps its value in
between. Delaying a staircase by Td gives a staircase whose steps fall at t_k + Td; with
Td = 15 ms and Ts = 10 ms they fall half-way between samples. Storing the change times in
integer nanoseconds and answering "which value is in effect at t - Td" represents the
delay exactly at any physics step; a step that divides gcd(Ts, Td) = 5 ms never straddles
a change, so the ZOH discretization downstream is exact too. At the controller rate
itself the same delay is represented exactly by splitting each interval in two
(``split_delay_matrices``, the modified z-transform).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from .lti import StateSpace, discretize
from .params import ParameterError


class TransportDelay:
    """Piecewise-constant signal delayed by ``delay_ns``."""

    def __init__(self, delay_ns: int):
        if delay_ns < 0:
            raise ValueError(f"delay_ns = {delay_ns}: expected >= 0")
        self.delay_ns = int(delay_ns)
        self.reset()

    def reset(self, t_ns: int = 0, value: float = 0.0) -> None:
        self._changes: deque[tuple[int, float]] = deque([(int(t_ns) - 1 - self.delay_ns, value)])

    def push(self, t_ns: int, value: float) -> None:
        """The input takes ``value`` from ``t_ns`` on (times must not decrease)."""
        if t_ns < self._changes[-1][0]:
            raise ValueError(f"delay input time went backwards ({self._changes[-1][0]} -> {t_ns})")
        self._changes.append((int(t_ns), float(value)))

    def value_at(self, t_ns: int) -> float:
        """Output at ``t_ns``: the input in effect at ``t_ns - delay_ns``."""
        when = int(t_ns) - self.delay_ns
        ch = self._changes
        while len(ch) > 1 and ch[1][0] <= when:
            ch.popleft()
        return ch[0][1]


def split_delay_matrices(ss: StateSpace, Ts_s: float, delay_s: float):
    """Exact discretization of ``ss`` driven by a ZOH input delayed by ``delay_s``.

    With delay = m Ts + f (0 <= f < Ts) the input on [t_k, t_k + f) is u(k-m-1) and on
    [t_k + f, t_{k+1}) it is u(k-m), so

        x(k+1) = Phi x(k) + G_old u(k-m-1) + G_new u(k-m),
        G_new = Gamma(Ts - f),  G_old = Gamma(Ts) - Gamma(Ts - f),

    with Gamma(T) = int_0^T e^{A s} ds B. Returns ``(Phi, G_old, G_new, m)``.
    """
    steps = delay_s / Ts_s
    m = int(np.floor(steps + 1e-9))
    f = max(0.0, delay_s - m * Ts_s)
    if f < 1e-12 * Ts_s:
        f = 0.0
    Phi, Gam_full, _ = discretize(ss, Ts_s, "zoh")
    if f == 0.0:
        return Phi, np.zeros_like(Gam_full), Gam_full, m
    _, Gam_new, _ = discretize(ss, Ts_s - f, "zoh")
    return Phi, Gam_full - Gam_new, Gam_new, m


def check_delay_grid(delay_s: float, physics_dt_s: float) -> None:
    """The delayed command changes at t_k + Td: the physics step must land on those times.

    Otherwise a ZOH step straddles a change and the delay is off by part of a step
    (2 ms steps with Td = 15 ms visibly change the compensator's response).
    """
    ratio = delay_s / physics_dt_s
    if abs(ratio - round(ratio)) > 1e-9:
        raise ParameterError(f"physics step {physics_dt_s!r} s: expected a step that divides the "
                             f"actuator delay_s = {delay_s!r} (e.g. 0.0025, 0.001, 0.0005)")

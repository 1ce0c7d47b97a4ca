"""The body flown along a flight profile: eq. (1)-(8) at a flight condition that moves.

A profile is a table of airspeed and altitude over time (``FlightProfileParams``),
linear between its rows. It prescribes the flight, not the attitude:

- the axial speed u(t) is the profile's airspeed: the engine (boost), drag (coast) and
  whatever else acts along the body axis are taken to be what makes u follow the table,
  so the first line of eq. (1) is replaced by u' = d(profile)/dt; the axial force that
  takes is reported (``TrajectoryBody.axial_force_N``: thrust minus drag and the
  terms of eq. (1), the "thrust" of the profile);
- the altitude h(t) gives the air density by the ISA model (``core.atmosphere``), so the
  dynamic pressure q = rho V^2 / 2 of eq. (2) follows the profile;
- w, Q and Theta obey eq. (1)-(8) (``body_nonlinear.state_derivative``) at that u and
  rho, with the fin deflection as input. Theta is the pitch about the trajectory's own
  attitude, as in eq. (9)-(10) at every point; gravity follows
  ``NonlinearBodyParams.gravity`` (off by default: docs/nonlinear_model.md).

The flight condition the body flies, ``flight_condition()`` = (true airspeed
V = sqrt(u^2 + w^2) [m/s], density [kg/m^3]), is what the plant publishes.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from itertools import pairwise

from .atmosphere import H_MAX_M, H_MIN_M, density_kg_m3, dynamic_pressure_Pa
from .body_nonlinear import NonlinearBodyParams, constants, rk4, state_derivative
from .params import ParameterError, Params, RocketParams, spec

#: the default profile (docs/envelope.md): launch exit, boost, coast, descent
PROFILE_TIME_S = (0.0, 6.0, 30.0, 50.0, 70.0, 100.0)
PROFILE_AIRSPEED_M_S = (45.0, 150.0, 105.0, 70.0, 62.0, 68.0)
PROFILE_ALTITUDE_M = (50.0, 600.0, 2500.0, 3400.0, 3000.0, 1000.0)


@dataclass(frozen=True)
class FlightProfileParams(Params):
    """A flight profile: airspeed and altitude over time (rows of one table)."""

    enabled: bool = spec(False, "", "docs/envelope.md", "fly the profile (the body is then eq. (1)-(8) "
                         "along it); false: the fixed flight condition of RocketParams (the paper's)")
    time_s: tuple = spec(PROFILE_TIME_S, "s", "docs/envelope.md", "times of the rows (increasing, "
                         "from 0; after the last the last row holds)", lo=0.0)
    airspeed_m_s: tuple = spec(PROFILE_AIRSPEED_M_S, "m/s", "docs/envelope.md",
                               "axial airspeed u at each row (linear in between)", lo=1.0, hi=340.0)
    altitude_m: tuple = spec(PROFILE_ALTITUDE_M, "m", "docs/envelope.md, ISA (core/atmosphere.py)",
                             "geopotential altitude at each row (linear in between); density by ISA",
                             lo=H_MIN_M, hi=H_MAX_M)

    def _check_relations(self) -> None:
        t, v, h = self.time_s, self.airspeed_m_s, self.altitude_m
        if not (len(t) == len(v) == len(h)) or not t:
            raise ParameterError(f"FlightProfileParams.time_s / airspeed_m_s / altitude_m: expected "
                                 f"three non-empty lists of the same length (got {len(t)}, {len(v)}, "
                                 f"{len(h)})")
        if t[0] != 0.0 or any(b <= a for a, b in pairwise(t)):
            raise ParameterError(f"FlightProfileParams.time_s = {list(t)!r}: expected increasing times "
                                 "starting at 0")


class FlightProfile:
    """Airspeed [m/s] and altitude [m] of a ``FlightProfileParams`` table at any time."""

    def __init__(self, p: FlightProfileParams):
        self.p = p
        self.t_s = [float(x) for x in p.time_s]
        self.v = [float(x) for x in p.airspeed_m_s]
        self.h = [float(x) for x in p.altitude_m]
        dt = [b - a for a, b in pairwise(self.t_s)]
        # per segment: slopes of u and h (the last row holds: slope 0)
        self.dv = [(b - a) / d for (a, b), d in zip(pairwise(self.v), dt, strict=True)] + [0.0]
        self.dh = [(b - a) / d for (a, b), d in zip(pairwise(self.h), dt, strict=True)] + [0.0]

    @property
    def duration_s(self) -> float:
        return self.t_s[-1]

    def _segment(self, t_s: float) -> int:
        return max(0, bisect.bisect_right(self.t_s, t_s) - 1)

    def at(self, t_s: float) -> tuple[float, float, float]:
        """(u [m/s], u' [m/s^2], altitude [m]) at ``t_s`` (the first row before 0, the last after)."""
        i = self._segment(t_s)
        dt = max(0.0, t_s - self.t_s[i]) if i < len(self.t_s) - 1 else 0.0
        return self.v[i] + self.dv[i] * dt, self.dv[i], self.h[i] + self.dh[i] * dt

    def condition(self, t_s: float) -> tuple[float, float]:
        """(airspeed [m/s], ISA density [kg/m^3]) of the profile at ``t_s``."""
        u, _, h = self.at(t_s)
        return u, density_kg_m3(h)

    def dynamic_pressure_Pa(self, t_s: float) -> float:
        u, rho = self.condition(t_s)
        return dynamic_pressure_Pa(rho, u)

    def breakpoints_ns(self) -> list[int]:
        return [int(round(t * 1e9)) for t in self.t_s]


def _stage_derivative(x, stage, c):
    """(w', Q', Theta') at one RK4 stage, ``stage`` = ((u, u', rho), delta) (module doc)."""
    (u, _du, rho), delta = stage
    w, Q, Theta = x
    _, dw, dQ, dTheta = state_derivative((u, w, Q, Theta), delta, c, rho=rho)
    return dw, dQ, dTheta


class TrajectoryBody:
    """Eq. (1)-(8) along a profile as a block: ``step(t_ns, deflection_rad) -> (Q, Theta)``.

    Same interface as ``NonlinearBody`` (module doc for what the profile prescribes).
    State (w, Q, Theta) [m/s, rad/s, rad]; RK4 substeps of at most ``max_substep_s``,
    the fin deflection linear across a step (FOH), u and rho evaluated at each stage's time.
    """

    def __init__(self, p: RocketParams, profile: FlightProfileParams,
                 params: NonlinearBodyParams | None = None):
        self.p = p
        self.params = params or NonlinearBodyParams()
        self.profile = FlightProfile(profile)
        # the profile replaces the thrust: eq. (1)'s u-line is evaluated without it
        self.c = constants(p, self.params.replace(thrust="none"))
        self._h_max_ns = int(round(self.params.max_substep_s * 1e9))
        self._breaks = self.profile.breakpoints_ns()
        self.reset()

    def reset(self, t_ns: int = 0, pitch_rad: float = 0.0) -> None:
        """w = Q = 0, Theta = ``pitch_rad``, fin at 0, at time ``t_ns``: the profile's time 0
        (a real-time plant starts at a clock time far from 0)."""
        self.x = (0.0, 0.0, float(pitch_rad))
        self.t_ns = self.start_ns = int(t_ns)
        self.delta = 0.0
        self.axial_force_N = 0.0

    def _air(self, t_s: float) -> tuple[float, float, float]:
        """(u, u', rho) of the profile at ``t_s``."""
        u, du, h = self.profile.at(t_s)
        return u, du, density_kg_m3(h)

    def _deriv(self, air, x, delta: float):
        """(w', Q', Theta') and the axial force the profile takes [N] (module doc)."""
        u, du, rho = air
        w, Q, Theta = x
        du_free, dw, dQ, dTheta = state_derivative((u, w, Q, Theta), delta, self.c, rho=rho)
        return (dw, dQ, dTheta), self.c.m * (du - du_free)

    def _rk4(self, t_s: float, x, d0: float, d1: float, h: float):
        """One RK4 step: u and rho at the stages' times, the deflection linear (FOH)."""
        stages = ((self._air(t_s), d0), (self._air(t_s + 0.5 * h), 0.5 * (d0 + d1)), (self._air(t_s + h), d1))
        return rk4(_stage_derivative, x, h, *stages, self.c)

    def step(self, t_ns: int, deflection_rad: float) -> tuple[float, float]:
        dt_ns = int(t_ns) - self.t_ns
        if dt_ns < 0:
            raise ValueError(f"body: time went backwards ({self.t_ns} -> {t_ns} ns)")
        d1 = float(deflection_rad)
        if dt_ns > 0:
            # substeps never straddle a row of the profile (u' jumps there)
            cuts = [b + self.start_ns for b in self._breaks if self.t_ns < b + self.start_ns < t_ns]
            x, t0, d0 = self.x, self.t_ns, self.delta
            for a, b in pairwise([self.t_ns, *cuts, int(t_ns)]):
                n = -(-(b - a) // self._h_max_ns)
                h = (b - a) * 1e-9 / n
                for i in range(n):
                    ta = a + (b - a) * i // n
                    f0 = (ta - t0) / dt_ns
                    f1 = (a + (b - a) * (i + 1) // n - t0) / dt_ns
                    x = self._rk4((ta - self.start_ns) * 1e-9, x, d0 + (d1 - d0) * f0, d0 + (d1 - d0) * f1, h)
            if not all(math.isfinite(v) for v in x):
                raise FloatingPointError(f"body: state {x} is not finite")
            self.x = x
        self.t_ns = int(t_ns)
        self.delta = d1
        _, self.axial_force_N = self._deriv(self._air(self.flight_time_s), self.x, d1)
        return self.output()

    @property
    def flight_time_s(self) -> float:
        """Time since the start of the profile (the last reset) [s]."""
        return (self.t_ns - self.start_ns) * 1e-9

    def output(self) -> tuple[float, float]:
        """Pitch rate Q [rad/s] and pitch Theta [rad] (about the trajectory's attitude)."""
        return self.x[1], self.x[2]

    def flight_condition(self) -> tuple[float, float]:
        """(true airspeed V = sqrt(u^2 + w^2) [m/s], ISA density [kg/m^3]) now."""
        u, _, h = self.profile.at(self.flight_time_s)
        w = self.x[0]
        return math.sqrt(u * u + w * w), density_kg_m3(h)

    @property
    def alpha_rad(self) -> float:
        u, _, _ = self.profile.at(self.flight_time_s)
        w, Q, _ = self.x
        return math.atan((w + Q * self.c.lcp_q) / u)

"""The uncertainty set a design must hold over: ranges, box corners, Monte Carlo samples.

Every range multiplies (factors) or adds to (extra delay) the value of the user's rocket
model (the plant section of the params files):

- ``CLalpha_factor``, ``CLdelta_factor``: on CLalpha, CLdelta (the paper's +-40 % box);
- ``rho_factor``, ``u_factor``: on the air density and the airspeed (flight condition);
- ``extra_delay_s``: loop delay added to the actuator's Td, unknown to the controllers
  (their internal models keep their own); rounded to the physics step (the simulator
  needs the delayed command to change on its grid);
- ``actuator_bandwidth_factor``: Ga(s) -> Ga(s / k): w1 times k, both time constants
  divided by k (the whole actuator k times faster or slower).

The set is the box's corners (every combination of the ends of the ranges that are not
a single value), the nominal point (every factor 1 and no extra delay, or the middle of a
range that excludes it) and ``samples`` Monte Carlo points, each range drawn
independently and uniformly with ``numpy.random.default_rng(seed)`` in the order of the
fields (CLalpha first, then CLdelta: with the default box and seed 20050704 the CLalpha
and CLdelta samples are those of docs/paper_reproduction.md section 6).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from ..core.params import UNCERTAINTY_BOX, ActuatorParams, ParameterError, Params, RocketParams, spec

#: the varied quantities, in the order of the Monte Carlo draws
DIMENSIONS = ("CLalpha_factor", "CLdelta_factor", "rho_factor", "u_factor", "extra_delay_s",
              "actuator_bandwidth_factor")


def _range(default, unit, doc, lo=0.0, lo_open=True, hi=None):
    return spec(default, unit, "dmpc-pitch tune (docs/tuning.md)", doc, lo=lo, lo_open=lo_open, hi=hi)


@dataclass(frozen=True)
class UncertaintyParams(Params):
    """The uncertainty set (module doc): each range is [low, high]; low = high: not varied."""

    CLalpha_factor: tuple = _range(UNCERTAINTY_BOX, "1", "range of the factor on CLalpha", hi=10.0)
    CLdelta_factor: tuple = _range(UNCERTAINTY_BOX, "1", "range of the factor on CLdelta", hi=10.0)
    rho_factor: tuple = _range((1.0, 1.0), "1", "range of the factor on the air density", hi=10.0)
    u_factor: tuple = _range((1.0, 1.0), "1", "range of the factor on the airspeed", hi=10.0)
    extra_delay_s: tuple = _range((0.0, 0.0), "s", "range of the loop delay added to Td (rounded "
                                  "to the physics step)", lo=0.0, lo_open=False, hi=1.0)
    actuator_bandwidth_factor: tuple = _range((1.0, 1.0), "1", "range of the factor on the "
                                              "actuator's bandwidth (Ga(s/k))", hi=100.0)
    samples: int = spec(1000, "samples", "dmpc-pitch tune", "Monte Carlo samples of the box "
                        "(besides its corners and the nominal point)", lo=0, hi=10_000_000)
    seed: int = spec(20050704, "", "dmpc-pitch tune", "seed of the Monte Carlo draws "
                     "(numpy default_rng)", lo=0)
    corners: bool = spec(True, "", "dmpc-pitch tune", "include the box's corners in the set")

    def _check_relations(self) -> None:
        for name in DIMENSIONS:
            r = getattr(self, name)
            if len(r) != 2 or r[0] > r[1]:
                raise ParameterError(f"UncertaintyParams.{name} = {list(r)!r}: expected [low, high] "
                                     "with low <= high")

    def varied(self) -> list[str]:
        """The dimensions whose range is not a single value."""
        return [n for n in DIMENSIONS if getattr(self, n)[0] < getattr(self, n)[1]]

    def nominal(self) -> dict[str, float]:
        """The nominal point: factor 1 / no extra delay, or the middle of a range without it."""
        out = {}
        for n in DIMENSIONS:
            lo, hi = getattr(self, n)
            v = 0.0 if n == "extra_delay_s" else 1.0
            out[n] = v if lo <= v <= hi else 0.5 * (lo + hi)
        return out


@dataclass
class SampleSet:
    """Points of the set, one row per run: ``values[name][b]``; ``kind[b]`` says which
    of 'nominal', 'corner', 'mc' the point is."""

    values: dict[str, np.ndarray]
    kind: np.ndarray

    def __len__(self) -> int:
        return int(self.kind.size)

    def take(self, idx) -> SampleSet:
        idx = np.asarray(idx)
        return SampleSet({k: v[idx] for k, v in self.values.items()}, self.kind[idx])

    def concat(self, other: SampleSet) -> SampleSet:
        return SampleSet({k: np.concatenate([v, other.values[k]]) for k, v in self.values.items()},
                         np.concatenate([self.kind, other.kind]))

    def point(self, b: int) -> dict[str, float]:
        return {k: float(v[b]) for k, v in self.values.items()}

    @property
    def nominal_index(self) -> int:
        hits = np.flatnonzero(self.kind == "nominal")
        return int(hits[0]) if hits.size else -1


def sample_set(u: UncertaintyParams, samples: int | None = None, corners: bool | None = None) -> SampleSet:
    """Nominal point, corners, then Monte Carlo samples (module doc)."""
    n = u.samples if samples is None else int(samples)
    corners = u.corners if corners is None else corners
    nom = u.nominal()
    rows, kinds = [dict(nom)], ["nominal"]
    if corners:
        varied = u.varied()
        for ends in itertools.product(*[getattr(u, v) for v in varied]):
            p = dict(nom)
            p.update(zip(varied, ends, strict=True))
            rows.append(p)
            kinds.append("corner")
    values = {k: np.array([r[k] for r in rows], float) for k in DIMENSIONS}
    if n:
        rng = np.random.default_rng(u.seed)
        draws = {k: rng.uniform(*getattr(u, k), n) for k in DIMENSIONS}
        values = {k: np.concatenate([values[k], draws[k]]) for k in DIMENSIONS}
        kinds += ["mc"] * n
    return SampleSet(values, np.array(kinds))


def plant_of(point: dict[str, float], rocket: RocketParams, actuator: ActuatorParams,
             physics_dt_s: float) -> tuple[RocketParams, ActuatorParams]:
    """The rocket and actuator of one point of the set (module doc); ParameterError if the
    point leaves a parameter's range (e.g. rho above 2 kg/m^3)."""
    r = rocket.replace(CLalpha_factor=rocket.CLalpha_factor * point["CLalpha_factor"],
                       CLdelta_factor=rocket.CLdelta_factor * point["CLdelta_factor"],
                       rho_kg_m3=rocket.rho_kg_m3 * point["rho_factor"],
                       u_m_s=rocket.u_m_s * point["u_factor"])
    k = point["actuator_bandwidth_factor"]
    steps = round(point["extra_delay_s"] / physics_dt_s)
    delay = round((actuator.delay_s + steps * physics_dt_s) / physics_dt_s) * physics_dt_s
    a = actuator.replace(omega_rad_s=actuator.omega_rad_s * k, tau_lead_s=actuator.tau_lead_s / k,
                         tau_lag_s=actuator.tau_lag_s / k, delay_s=float(round(delay, 12)))
    return r, a


def plants(s: SampleSet, rocket: RocketParams, actuator: ActuatorParams, physics_dt_s: float):
    """(rockets, actuators) of every point; ParameterError names the first bad point."""
    rockets, acts = [], []
    for b in range(len(s)):
        try:
            r, a = plant_of(s.point(b), rocket, actuator, physics_dt_s)
        except ParameterError as exc:
            raise ParameterError(f"uncertainty set, point {b} ({s.kind[b]}): {exc}") from None
        rockets.append(r)
        acts.append(a)
    return rockets, acts

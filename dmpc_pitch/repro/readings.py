"""The paper's printed numbers against the readings of its gaps (docs/paper_gaps.md, gaps 1-4, 6).

A reading fixes what the paper leaves open: b1 with CLdelta (linearization) or CLalpha
(as printed), the sign of a1's second term, ar = exp(-Ts/Tr) or exp(-3 Ts/Tr); the air
density rho is swept and fitted. Each printed number (Kd, Kxm1, the resonance) is solved
for the rho that reproduces it under each reading, together with the interval of rho that
rounds to the printed digits: a reading is consistent when these agree.
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass

import numpy as np
import scipy.optimize

from ..analysis.margins import (
    closed_loop_spectral_radius,
    compensator_feedback,
    dmpc_feedback,
    loop_transfer,
    margins,
    plant_discrete,
)
from ..core.body_linear import coefficients
from ..core.laws import design_for_rocket
from ..core.params import (
    ActuatorParams,
    CompensatorParams,
    DMPCParams,
    RocketParams,
    SensorParams,
    TimingParams,
)
from ..core.process import resonance_rad_s

#: The numbers printed in the paper (Sec. 2, 3.1, 4) and the half unit of their last digit.
PAPER = dict(Kd=-0.9297, Kxm1=(-0.3959, 0.3967), resonance_rad_s=2.1, Kp=-2.2383, Kr=-0.7967,
             omega_f_rad_s=20 * math.pi, zeta_f=0.8, Tr_s=7.0, H=5, Ts_s=0.01)
HALF_DIGIT = 5e-5
TS_S = TimingParams().Ts_s        # the loop's Ts (the paper's 10 ms)
RHO_RANGE = (0.05, 2.0)           # kg/m^3, the range RocketParams accepts


@dataclass(frozen=True)
class Reading:
    """One way of filling the paper's gaps."""

    b1: str = "CLdelta"
    a1: str = "printed"
    ar: str = "exp(-Ts/Tr)"

    @property
    def label(self) -> str:
        return f"b1 {self.b1}, a1 {self.a1}, ar = {self.ar}"

    def rocket(self, rho: float, base: RocketParams | None = None) -> RocketParams:
        return (base or RocketParams()).replace(rho_kg_m3=float(rho), b1_reading=self.b1,
                                                a1_sign=self.a1)

    def dmpc(self, base: DMPCParams | None = None, realization: str = "companion") -> DMPCParams:
        return (base or DMPCParams()).replace(ar_reading=self.ar, realization=realization)


READINGS = tuple(Reading(b1, a1, ar) for b1, a1, ar in itertools.product(
    ("CLdelta", "CLalpha"), ("printed", "linearized"), ("exp(-Ts/Tr)", "exp(-3Ts/Tr)")))


@functools.lru_cache(maxsize=4096)
def _gains(reading: Reading, rho: float, realization: str, H: int):
    # the internal model's delay does not enter Kd, Kxm1, g0 (eq. (20)): leave it out here
    d = design_for_rocket(reading.rocket(rho), reading.dmpc(DMPCParams(H=H, model_delay_s=0.0), realization),
                          TS_S)
    return d.Kd, tuple(float(v) for v in d.Kxm1), d.g0, d.ar


@functools.lru_cache(maxsize=4096)
def _resonance(b1: str, a1: str, rho: float) -> float:
    return resonance_rad_s(Reading(b1, a1).rocket(rho), ActuatorParams(), SensorParams())


def values(reading: Reading, rho: float, realization: str = "companion", H: int = 5) -> dict:
    """Eq. (10) coefficients, resonance and DMPC gains under ``reading`` at ``rho``."""
    c = coefficients(reading.rocket(rho))
    Kd, Kxm1, g0, ar = _gains(reading, float(rho), realization, H)
    return dict(a1=c.a1, a0=c.a0, b1=c.b1, b0=c.b0, Kd=Kd, Kxm1=Kxm1, g0=g0, ar=ar,
                resonance_rad_s=_resonance(reading.b1, reading.a1, float(rho)))


def fit_rho(fn, target: float, n_scan: int = 16) -> float:
    """rho in RHO_RANGE with fn(rho) = target (first sign change on a scan, then brentq); NaN if none."""
    grid = np.linspace(*RHO_RANGE, n_scan)
    err = np.array([fn(r) - target for r in grid])
    idx = np.flatnonzero(np.sign(err[:-1]) != np.sign(err[1:]))
    if not idx.size:
        return math.nan
    i = int(idx[0])
    return float(scipy.optimize.brentq(lambda r: fn(r) - target, grid[i], grid[i + 1], xtol=1e-4))


def fit_interval(fn, target: float, half: float = HALF_DIGIT, n_scan: int = 16):
    """(rho_lo, rho_hi): the rhos whose fn rounds to the printed ``target`` (NaN ends if none)."""
    ends = sorted(fit_rho(fn, target + s, n_scan) for s in (-half, half))
    return tuple(ends)


def _fn(reading: Reading, key: str):
    if key == "Kd":
        return lambda r: values(reading, r)["Kd"]
    if key == "resonance_rad_s":
        return lambda r: values(reading, r)["resonance_rad_s"]
    i = int(key[-1])
    return lambda r: values(reading, r)["Kxm1"][i]


def compensator_margins(reading: Reading, rho: float) -> dict:
    """Nominal loop margins of the paper's compensator on the plant of ``reading`` at ``rho``."""
    act, sens, comp = ActuatorParams(), SensorParams(), CompensatorParams()
    L = loop_transfer(plant_discrete(reading.rocket(rho), act, sens, TS_S), compensator_feedback(comp, TS_S))
    return margins(L)


def compensator_stability_rho(reading: Reading = Reading()) -> float:
    """rho at which the paper's compensator loses nominal stability (closed-loop |pole| = 1)."""
    act, sens, comp = ActuatorParams(), SensorParams(), CompensatorParams()
    C = compensator_feedback(comp, TS_S)

    def radius(r):
        return closed_loop_spectral_radius(loop_transfer(plant_discrete(reading.rocket(r), act, sens,
                                                                        TS_S), C))
    return fit_rho(radius, 1.0, n_scan=12)


def consistency_table(readings=READINGS, n_scan: int = 16) -> list[dict]:
    """Per reading: the rho that reproduces each printed number (and its rounding interval),
    the values at rho(Kd), and the compensator's nominal margins there."""
    rows = []
    for rd in readings:
        targets = dict(Kd=PAPER["Kd"], Kxm1_0=PAPER["Kxm1"][0], Kxm1_1=PAPER["Kxm1"][1],
                       resonance_rad_s=PAPER["resonance_rad_s"])
        row = dict(reading=rd, at_sea_level=values(rd, 1.225))
        for key, target in targets.items():
            row[f"rho_{key}"] = fit_rho(_fn(rd, key), target, n_scan)
        row["rho_Kxm1_1_interval"] = fit_interval(_fn(rd, "Kxm1_1"), targets["Kxm1_1"], n_scan=n_scan)
        rho_kd = row["rho_Kd"]
        row["at_rho_Kd"] = values(rd, rho_kd) if math.isfinite(rho_kd) else None
        row["compensator_at_rho_Kd"] = compensator_margins(rd, rho_kd) if math.isfinite(rho_kd) else None
        rows.append(row)
    return rows


def rho_sweep(rhos, readings=READINGS) -> dict:
    """Kd, Kxm1 and the resonance over ``rhos`` for each reading (figure and table)."""
    out = {}
    for rd in readings:
        vals = [values(rd, r) for r in rhos]
        out[rd] = dict(Kd=np.array([v["Kd"] for v in vals]),
                       Kxm1=np.array([v["Kxm1"] for v in vals]),
                       resonance_rad_s=np.array([v["resonance_rad_s"] for v in vals]))
    return out


def realization_check(rocket: RocketParams, dmpc: DMPCParams, n_freq: int = 400) -> dict:
    """Item 4: Kd, Kxm1 and the controller's frequency response in both realizations."""
    designs = {r: design_for_rocket(rocket, dmpc.replace(realization=r), TS_S)
               for r in ("companion", "observable")}
    w = np.logspace(-3, np.log10(0.999 * np.pi / TS_S), n_freq)
    z = np.exp(1j * w * TS_S)
    resp = {r: np.squeeze(dmpc_feedback(d)(z))[0] for r, d in designs.items()}   # pitch -> u
    rel = np.max(np.abs(resp["companion"] - resp["observable"]) / np.abs(resp["companion"]))
    return dict(designs=designs, max_rel_freq_diff=float(rel))

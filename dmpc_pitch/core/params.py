"""Typed parameter descriptions: one table drives validation, YAML and ROS descriptors.

Every tunable of the core is a dataclass field whose metadata says its unit, the
equation or source it comes from, its allowed range and a one-line description.
``validate()`` checks a whole set at construction, so a bad value fails where it is
made, with one readable line naming the field and what was expected.

Paper: Skrjanc et al., "Pitch angle control of a winged body using decomposed-model
predictive control", IFAC 2005 (``docs/paper_reproduction.md`` for the readings).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

PI = math.pi


class ParameterError(ValueError):
    """A parameter is missing, of the wrong type, non-finite or out of range."""


def spec(default, unit: str, source: str, doc: str, lo=None, hi=None,
         lo_open: bool = False, hi_open: bool = False, choices: tuple = (),
         runtime: bool = False, items: type = float):
    """A dataclass field carrying its description.

    ``lo``/``hi`` bound the value (open bounds exclude the end point); ``choices``
    lists the allowed strings of an enumerated field; ``runtime`` marks a field that a
    running node may change (see docs/parameters.md for what happens to the state);
    ``items`` is the element type of a list field (a tuple default): float or str.
    """
    meta = dict(unit=unit, source=source, doc=doc, lo=lo, hi=hi, lo_open=lo_open,
                hi_open=hi_open, choices=tuple(choices), runtime=runtime, items=items)
    return field(default=default, metadata=meta)


def range_text(f: dataclasses.Field) -> str:
    """Human text of the allowed values of a field, e.g. ``(0, inf) s``."""
    m = f.metadata
    if m["choices"]:
        return "one of " + ", ".join(repr(c) for c in m["choices"])
    if isinstance(f.default, tuple):
        if m.get("items", float) is str:
            return "a list of strings"
        return "a list of numbers, each in " + range_text_bounds(m)
    if isinstance(f.default, bool):
        return "true or false"
    if isinstance(f.default, str):
        return "any text"
    return range_text_bounds(m)


def range_text_bounds(m) -> str:
    """``[lo, hi] unit`` of a field's metadata (open ends in parentheses)."""
    lo = "-inf" if m["lo"] is None else repr(m["lo"])
    hi = "inf" if m["hi"] is None else repr(m["hi"])
    left = "(" if (m["lo"] is None or m["lo_open"]) else "["
    right = ")" if (m["hi"] is None or m["hi_open"]) else "]"
    unit = f" {m['unit']}" if m["unit"] not in ("", "1") else ""
    return f"{left}{lo}, {hi}{right}{unit}"


def _check_bounds(name: str, m, value: float, expected: str) -> None:
    lo, hi = m["lo"], m["hi"]
    if lo is not None and (value < lo or (m["lo_open"] and value == lo)):
        raise ParameterError(f"{name} = {value!r}: expected a value in {expected}")
    if hi is not None and (value > hi or (m["hi_open"] and value == hi)):
        raise ParameterError(f"{name} = {value!r}: expected a value in {expected}")


def check_value(owner: str, f: dataclasses.Field, value: Any) -> Any:
    """Return ``value`` converted to the field's type, or raise ParameterError."""
    m = f.metadata
    name = f"{owner}.{f.name}"
    expected = range_text(f)
    default = f.default
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ParameterError(f"{name} = {value!r}: expected {expected}")
        return value
    if isinstance(default, tuple):
        if not isinstance(value, (list, tuple)):
            raise ParameterError(f"{name} = {value!r}: expected {expected}")
        if m.get("items", float) is str:
            if not all(isinstance(v, str) for v in value):
                raise ParameterError(f"{name} = {list(value)!r}: expected {expected}")
            return tuple(value)
        items = []
        for v in value:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ParameterError(f"{name} = {list(value)!r}: expected {expected}")
            try:
                _check_bounds(name, m, float(v), expected)
            except ParameterError:
                raise ParameterError(f"{name} = {list(value)!r}: expected {expected}") from None
            items.append(float(v))
        return tuple(items)
    if isinstance(default, str):
        if not isinstance(value, str) or (m["choices"] and value not in m["choices"]):
            raise ParameterError(f"{name} = {value!r}: expected {expected}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            else:
                raise ParameterError(f"{name} = {value!r}: expected an integer in {expected}")
    else:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(f"{name} = {value!r}: expected a number in {expected}")
        value = float(value)
        if not math.isfinite(value):
            raise ParameterError(f"{name} = {value!r}: expected a finite number in {expected}")
    _check_bounds(name, m, value, expected)
    return value


class Params:
    """Mixin for frozen dataclasses of described fields: validation and conversion."""

    def __post_init__(self):
        owner = type(self).__name__
        for f in dataclasses.fields(self):
            if "unit" not in f.metadata:
                continue
            object.__setattr__(self, f.name, check_value(owner, f, getattr(self, f.name)))
        self._check_relations()

    def _check_relations(self) -> None:
        """Cross-field checks; subclasses override."""

    def check_runtime_change(self, new: Params) -> None:
        """ParameterError (one line) if ``new`` differs from this in a field that is not
        marked ``runtime`` (those are fixed while a law runs)."""
        fixed = [f.name for f in dataclasses.fields(self) if not f.metadata.get("runtime")
                 and getattr(new, f.name) != getattr(self, f.name)]
        if fixed:
            raise ParameterError(f"{', '.join(fixed)}: fixed at start (restart the node)")

    @classmethod
    def from_dict(cls, values: dict[str, Any]):
        """Build from a plain mapping; unknown keys raise instead of being ignored."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise ParameterError(
                f"{cls.__name__}: unknown parameter(s) {', '.join(unknown)}; "
                f"known: {', '.join(sorted(names))}")
        return cls(**values)

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def replace(self, **changes):
        unknown = sorted(set(changes) - {f.name for f in dataclasses.fields(self)})
        if unknown:
            raise ParameterError(f"{type(self).__name__}: unknown parameter(s) {', '.join(unknown)}")
        return dataclasses.replace(self, **changes)

    @classmethod
    def describe(cls) -> list[dict[str, Any]]:
        """Rows (name, default, unit, source, range, description) for docs and ROS."""
        rows = []
        for f in dataclasses.fields(cls):
            m = f.metadata
            rows.append(dict(name=f.name, default=f.default, unit=m["unit"], source=m["source"],
                             range=range_text(f), doc=m["doc"], runtime=m["runtime"]))
        return rows


#: the +-40 % uncertainty box of Sec. 4: (low, high) of the factors on CLalpha and CLdelta
UNCERTAINTY_BOX = (0.6, 1.4)


# --------------------------------------------------------------------------------------
# The rocket body, eq. (1)-(10)
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RocketParams(Params):
    """Physical parameters of the winged body at the trim point (paper, Sec. 2)."""

    ne: float = spec(2.0 * math.sqrt(2.0), "1", "eq. (7)", "fin effectiveness factor ne (X fins)",
                     lo=0.0, lo_open=True)
    l_m: float = spec(3.386, "m", "eq. (4)", "reference length l", lo=0.0, lo_open=True)
    m_kg: float = spec(260.0, "kg", "eq. (1)", "mass m", lo=0.0, lo_open=True)
    S_m2: float = spec(0.12566, "m^2", "eq. (2)", "reference area S", lo=0.0, lo_open=True)
    Iy_kg_m2: float = spec(253.1, "kg m^2", "eq. (1)", "pitch moment of inertia Iy",
                           lo=0.0, lo_open=True)
    CLalpha_nominal: float = spec(23.5, "1/rad", "eq. (2)", "nominal lift slope CLalpha",
                                  lo=0.0, lo_open=True)
    CLdelta_nominal: float = spec(3.0197, "1/rad", "eq. (6)", "nominal control-force slope CLdelta",
                                  lo=0.0, lo_open=True)
    lc_m: float = spec(-0.8285, "m", "eq. (7)", "control-force arm lc (negative: behind cg)")
    lcp_m: float = spec(-0.0921, "m", "eq. (2), (5)", "centre-of-pressure arm lcp")
    u_m_s: float = spec(75.0, "m/s", "Sec. 2 trim", "airspeed at the trim point", lo=0.0, lo_open=True)
    rho_kg_m3: float = spec(1.225, "kg/m^3", "not in paper (docs/paper_gaps.md, gap 1)",
                            "air density; ISA sea level", lo=0.0, lo_open=True, hi=2.0)
    CD: float = spec(0.3, "1", "not in paper (docs/paper_gaps.md, gap 5)",
                     "drag coefficient (nonlinear plant only)", lo=0.0)
    g_m_s2: float = spec(9.80665, "m/s^2", "eq. (1)", "gravity (nonlinear plant only)", lo=0.0)
    CLalpha_factor: float = spec(1.0, "1", "Sec. 4", "variation factor on CLalpha "
                                 f"({UNCERTAINTY_BOX[0]:g}..{UNCERTAINTY_BOX[1]:g} in paper)",
                                 lo=0.0, lo_open=True, hi=10.0)
    CLdelta_factor: float = spec(1.0, "1", "Sec. 4", "variation factor on CLdelta "
                                 f"({UNCERTAINTY_BOX[0]:g}..{UNCERTAINTY_BOX[1]:g} in paper)",
                                 lo=0.0, lo_open=True, hi=10.0)
    b1_reading: str = spec("CLdelta", "", "eq. (10), docs/paper_gaps.md, gap 2",
                           "coefficient in b1: 'CLdelta' (linearization) or 'CLalpha' (as printed)",
                           choices=("CLdelta", "CLalpha"))
    a1_sign: str = spec("printed", "", "eq. (10), docs/paper_gaps.md, gap 6",
                        "sign of a1's second term: 'printed' (+) or 'linearized' (-)",
                        choices=("printed", "linearized"))

    @property
    def CLalpha(self) -> float:
        """Lift slope with its variation factor [1/rad]."""
        return self.CLalpha_nominal * self.CLalpha_factor

    @property
    def CLdelta(self) -> float:
        """Control-force slope with its variation factor [1/rad]."""
        return self.CLdelta_nominal * self.CLdelta_factor

    @property
    def CMalpha(self) -> float:
        """Pitch-moment slope, eq. (5): CMalpha = CLalpha lcp / l [1/rad]."""
        return self.CLalpha * self.lcp_m / self.l_m

    @property
    def q_Pa(self) -> float:
        """Dynamic pressure, eq. (2): q = rho V^2 / 2 [Pa]."""
        return 0.5 * self.rho_kg_m3 * self.u_m_s ** 2

    def varied(self, CLalpha_factor: float, CLdelta_factor: float) -> RocketParams:
        return self.replace(CLalpha_factor=CLalpha_factor, CLdelta_factor=CLdelta_factor)


# --------------------------------------------------------------------------------------
# Actuator, sensor, delay and limits, eq. (11)-(12)
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ActuatorParams(Params):
    """Fin actuator Ga(s), eq. (11), the fin limit and the computational delay, eq. (12)."""

    omega_rad_s: float = spec(28.0 * PI, "rad/s", "eq. (11)", "actuator natural frequency w1",
                              lo=0.0, lo_open=True)
    zeta: float = spec(0.5, "1", "eq. (11)", "actuator damping z1", lo=0.0, lo_open=True)
    tau_lead_s: float = spec(1.0 / (40.0 * PI), "s", "eq. (11)", "lead time constant tau_a1",
                             lo=0.0)
    tau_lag_s: float = spec(1.0 / (5.0 * PI), "s", "eq. (11)", "lag time constant tau_a2", lo=0.0)
    limit_rad: float = spec(0.05, "rad", "Sec. 2", "fin deflection limit (symmetric)",
                            lo=0.0, lo_open=True, hi=1.0)
    delay_s: float = spec(0.015, "s", "eq. (12)", "computational delay Td", lo=0.0, hi=1.0)


@dataclass(frozen=True)
class SensorParams(Params):
    """Rate sensor Gs(s), eq. (11); pitch is its rate integrated (docs/paper_gaps.md, gap 8)."""

    omega_rad_s: float = spec(54.0 * PI, "rad/s", "eq. (11)", "sensor natural frequency w2",
                              lo=0.0, lo_open=True)
    zeta: float = spec(0.5, "1", "eq. (11)", "sensor damping z2", lo=0.0, lo_open=True)
    tau_s: float = spec(0.0085, "s", "eq. (11)", "all-pass time constant tau", lo=0.0)
    rate_noise_density: float = spec(0.0, "rad/s/sqrt(Hz)", "not in paper (core/sensor.py)",
                                     "white noise density of the measured rate (0: none; a BMI088 "
                                     "gyro: 2.44e-4, docs/sensor_noise.md)", lo=0.0, hi=1.0)
    rate_bias_rad_s: float = spec(0.0, "rad/s", "not in paper (core/sensor.py)",
                                  "constant bias of the measured rate (a BMI088's zero-rate offset: "
                                  "up to 0.0175)", lo=-1.0, hi=1.0)
    pitch_noise_rad: float = spec(0.0, "rad", "not in paper (core/sensor.py)",
                                  "standard deviation of white noise on the measured pitch, per sample",
                                  lo=0.0, hi=1.0)
    noise_seed: int = spec(1, "", "not in paper (core/sensor.py)",
                           "seed of the sensor noise (numpy default_rng)", lo=0)


# --------------------------------------------------------------------------------------
# Controllers, eq. (13)-(24)
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DMPCParams(Params):
    """DMPC tuning (Sec. 3.1): coincidence horizon, reference-model time, model readings.

    The sampling time is the loop's (``TimingParams``), given to the design.
    """

    H: int = spec(5, "samples", "eq. (14)", "coincidence horizon H", lo=1, hi=10000)
    Tr_s: float = spec(7.0, "s", "Sec. 3.1", "reference-model time Tr (at least the sampling "
                       "time Ts: checked where the design gets Ts)", lo=0.0, lo_open=True,
                       runtime=True)
    ar_reading: str = spec("exp(-Ts/Tr)", "", "eq. (17), docs/paper_gaps.md, gap 3",
                           "how Tr gives the reference pole ar",
                           choices=("exp(-Ts/Tr)", "exp(-3Ts/Tr)"))
    model_delay_s: float = spec(0.015, "s", "eq. (19)", "delay of the internal delayed model",
                                lo=0.0, hi=1.0)
    realization: str = spec("companion", "", "docs/paper_gaps.md, gap 4",
                            "state-space form of Gmp(z): 'companion' (MATLAB tf2ss) or 'observable'",
                            choices=("companion", "observable"))
    model_error_filter_s: float = spec(0.0, "s", "not in paper (core/dmpc.py, IMC robustness filter)",
                                       "time constant Tf of a first-order low-pass on the model error "
                                       "yp - ym_d of eq. (19) (0: off, the paper's law)", lo=0.0, hi=100.0)
    estimator: str = spec("none", "", "not in paper (core/estimator.py, docs/dmpc.md)",
                          "correct the internal models from the measured pitch rate: 'none' (the "
                          "paper's law), 'poles' (placed estimator poles) or 'kalman' (steady-state "
                          "Kalman gain)", choices=("none", "poles", "kalman"), runtime=True)
    estimator_omega_rad_s: float = spec(20.0, "rad/s", "not in paper (core/estimator.py)",
                                        "natural frequency of the estimator's poles (estimator: poles)",
                                        lo=0.0, lo_open=True, hi=1000.0, runtime=True)
    estimator_zeta: float = spec(0.7, "1", "not in paper (core/estimator.py)",
                                 "damping of the estimator's poles (estimator: poles)",
                                 lo=0.0, lo_open=True, hi=10.0, runtime=True)
    estimator_ratio_s2: float = spec(100.0, "s^2", "not in paper (core/estimator.py)",
                                     "fin-input disturbance variance over rate-noise variance "
                                     "(estimator: kalman)", lo=0.0, lo_open=True, hi=1e12, runtime=True)

    def ar(self, Ts_s: float) -> float:
        """Reference-model pole ar from Tr at the sampling time Ts (docs/paper_gaps.md, gap 3)."""
        if not self.Tr_s >= Ts_s:
            raise ParameterError(f"DMPCParams.Tr_s = {self.Tr_s!r}: expected at least the sampling time "
                                 f"Ts = {Ts_s:g} s (a reference model faster than one sample is "
                                 f"no trajectory: ar = 0 and gains without bound)")
        k = 1.0 if self.ar_reading == "exp(-Ts/Tr)" else 3.0
        return math.exp(-k * Ts_s / self.Tr_s)

    def filter_pole(self, Ts_s: float) -> float:
        """Pole af = exp(-Ts/Tf) of the model-error filter (0: no filter)."""
        Tf = self.model_error_filter_s
        return math.exp(-Ts_s / Tf) if Tf > 0.0 else 0.0


@dataclass(frozen=True)
class CompensatorParams(Params):
    """Classical compensator eq. (23)-(24) (discretized at the loop's Ts, ``TimingParams``)."""

    Kp: float = spec(-2.2383, "rad/rad", "eq. (23)", "pitch error gain Kp", runtime=True)
    Kr: float = spec(-0.7967, "rad/(rad/s)", "eq. (23)", "rate feedback gain Kr", runtime=True)
    omega_f_rad_s: float = spec(20.0 * PI, "rad/s", "eq. (24)", "rate filter frequency wf",
                                lo=0.0, lo_open=True)
    zeta_f: float = spec(0.8, "1", "eq. (24)", "rate filter damping zf", lo=0.0, lo_open=True)
    discretization: str = spec("tustin", "", "eq. (24) at Ts",
                               "c2d method of Gf (scipy cont2discrete); tustin keeps the "
                               "continuous filter's phase, zoh adds half a sample of lag",
                               choices=("zoh", "tustin", "foh"))


# --------------------------------------------------------------------------------------
# Timing: the sample time and the physics step (one owner for both)
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TimingParams(Params):
    """The loop's rates. Ts = 1 / rate_hz is the controllers' sampling time everywhere
    (design, law, offline simulator, node graph); the physics step exchanges the
    actuator -> body -> sensor signals (offline and in the graph)."""

    rate_hz: float = spec(100.0, "Hz", "Sec. 3.1 (Ts = 10 ms)",
                          "control-law rate; Ts = 1/rate_hz", lo=0.0, lo_open=True, hi=10000.0)
    physics_rate_hz: float = spec(400.0, "Hz", "docs/architecture.md",
                                  "actuator -> plant -> sensor exchange rate; its step must divide "
                                  "Ts and the actuator delay", lo=0.0, lo_open=True, hi=100000.0)

    def _check_relations(self) -> None:
        for name in ("rate_hz", "physics_rate_hz"):
            period_ns = 1e9 / getattr(self, name)
            if abs(period_ns - round(period_ns)) > 1e-3 or round(period_ns) < 1:
                raise ParameterError(f"TimingParams.{name} = {getattr(self, name)!r}: expected a rate "
                                     "whose period is a whole number of nanoseconds")
        if self.Ts_ns % self.dt_ns:
            raise ParameterError(f"TimingParams.physics_rate_hz = {self.physics_rate_hz!r}: expected a "
                                 f"multiple of rate_hz = {self.rate_hz!r} (the step must divide Ts)")

    @property
    def Ts_ns(self) -> int:
        return int(round(1e9 / self.rate_hz))

    @property
    def Ts_s(self) -> float:
        return self.Ts_ns * 1e-9

    @property
    def dt_ns(self) -> int:
        return int(round(1e9 / self.physics_rate_hz))

    @property
    def dt_s(self) -> float:
        return self.dt_ns * 1e-9

    @property
    def steps_per_tick(self) -> int:
        return self.Ts_ns // self.dt_ns

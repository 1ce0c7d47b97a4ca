"""Offline simulator of the closed pitch loop, built from the core blocks.

Order of events in one controller tick k (t_k = k Ts); the ROS graph follows the same
order (docs/architecture.md):

1. the sensor output at t_k (measured rate, measured pitch) is the sample;
2. the reference w(t_k) is read;
3. the controller computes the fin command u(k), limited to the fin limit;
4. the actuator's delay line takes u(k) at t_k; it reaches Ga at t_k + Td;
5. the physics runs from t_k to t_{k+1} in steps of physics_dt: at each step the
   actuator output at the step's end is computed first (its input is the delayed
   command, known in advance because Td > 0), then the body is advanced with the fin
   deflection interpolated linearly across the step, then the sensor with the body
   rate interpolated the same way.

With physics_dt = 1 ms this is the "fine-step" reference of the continuous loop
(tests compare it with the exact series discretization of the linear chain).

Along a flight profile (``Scenario.profile.enabled``) the body is eq. (1)-(8) flown along
it (``core.trajectory.TrajectoryBody``), and a scheduled law (``Scenario.schedule``) is
given the flight condition the body flies (airspeed, density) before each tick, stamped
with the tick's time, as the plant's air-data topics give it in the graph. ``air_data``
replaces that feed (faults: stale, NaN, out of envelope): ``air_data(t_ns, V, rho)``
returns the (stamp_ns, airspeed, density) samples to deliver at that tick (any number).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..config.scenario import Scenario
from ..core.actuator import Actuator
from ..core.body_linear import LinearBody
from ..core.delay import check_delay_grid
from ..core.params import ParameterError
from ..core.reference import Reference
from ..core.sensor import RateSensor, SensorNoise


@dataclass
class SimResult:
    """Samples at the controller rate (index k at t_k)."""

    t_s: np.ndarray
    ref_rad: np.ndarray
    pitch_rad: np.ndarray          # true Theta
    rate_rad_s: np.ndarray         # true Q
    pitch_meas_rad: np.ndarray     # sensor's pitch
    rate_meas_rad_s: np.ndarray    # sensor's rate
    command_rad: np.ndarray        # controller output (limited)
    deflection_rad: np.ndarray     # actuator output delta_a at t_k
    Ts_s: float
    limit_rad: float
    #: along a profile: the flight condition flown at t_k and the law's schedule point
    airspeed_m_s: np.ndarray | None = None
    density_kg_m3: np.ndarray | None = None
    schedule_airspeed_m_s: np.ndarray | None = None
    schedule_density_kg_m3: np.ndarray | None = None
    #: the scheduled law's counters at the end (core.flight_condition.FlightConditionMonitor)
    schedule_counts: dict = field(default_factory=dict)

    @property
    def dynamic_pressure_Pa(self) -> np.ndarray | None:
        if self.airspeed_m_s is None:
            return None
        return 0.5 * self.density_kg_m3 * self.airspeed_m_s ** 2

    def as_dict(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if isinstance(v, np.ndarray)}


def make_body(sc: Scenario):
    if sc.profile.enabled:
        from ..core.trajectory import TrajectoryBody

        return TrajectoryBody(sc.rocket, sc.profile, sc.nonlinear_body)
    if sc.loop.body == "linear":
        return LinearBody(sc.rocket)
    from ..core.body_nonlinear import NonlinearBody

    return NonlinearBody(sc.rocket, sc.nonlinear_body)


AirData = Callable[[int, float, float], list[tuple[int, float, float]]]


def simulate(sc: Scenario, duration_s: float | None = None, controller=None,
             air_data: AirData | None = None) -> SimResult:
    """Run one closed loop; ``duration_s`` defaults to the reference profile's length.

    ``air_data``: the flight-condition feed of a scheduled law (module doc)."""
    timing = sc.timing
    duration_s = sc.reference.duration_s if duration_s is None else duration_s
    if not duration_s > 0:
        raise ParameterError(f"duration_s = {duration_s!r}: expected > 0")
    Ts_ns, dt_ns, per_tick = timing.Ts_ns, timing.dt_ns, timing.steps_per_tick
    check_delay_grid(sc.actuator.delay_s, timing.dt_s)
    n = int(round(duration_s * 1e9 / Ts_ns)) + 1

    ctrl = controller if controller is not None else sc.law()
    act = Actuator(sc.actuator)
    body = make_body(sc)
    sens = RateSensor(sc.sensor)
    noise = SensorNoise(sc.sensor, timing.rate_hz)
    ref = Reference(sc.reference)

    out = {k: np.empty(n) for k in ("t", "ref", "pitch", "rate", "pm", "rm", "cmd", "defl")}
    flown = getattr(body, "flight_condition", None)          # along a profile
    flight = getattr(ctrl, "flight", None)                   # a scheduled law's monitor
    if flown is not None:
        air = {k: np.empty(n) for k in ("V", "rho", "sV", "srho")}
    rate, pitch = body.output()
    rate_m, pitch_m = sens.output()
    defl = act.deflection_rad()
    for k in range(n):
        t_k = k * Ts_ns
        w = ref.value_rad(t_k)                                       # 2
        if flown is not None:
            V, rho = flown()
            if flight is not None:
                samples = [(t_k, V, rho)] if air_data is None else air_data(t_k, V, rho)
                for stamp, sv, srho in samples:
                    flight.airspeed(stamp, sv)
                    flight.density(stamp, srho)
        rate_m, pitch_m = noise.apply(rate_m, pitch_m)                # 1: the sample's noise
        u = ctrl.step(t_k, w, pitch_m, rate_m)                       # 3
        if flown is not None:
            air["V"][k], air["rho"][k] = V, rho
            air["sV"][k], air["srho"][k] = flight.current if flight is not None else (np.nan, np.nan)
        act.command(t_k, u)                                          # 4
        o = out
        o["t"][k], o["ref"][k], o["pitch"][k], o["rate"][k] = t_k * 1e-9, w, pitch, rate
        o["pm"][k], o["rm"][k], o["cmd"][k], o["defl"][k] = pitch_m, rate_m, u, defl
        for j in range(1, per_tick + 1):                             # 5
            t = t_k + j * dt_ns
            defl = act.step(t)
            rate, pitch = body.step(t, defl)
            rate_m, pitch_m = sens.step(t, rate)
    extra = {}
    if flown is not None:
        extra = dict(airspeed_m_s=air["V"], density_kg_m3=air["rho"], schedule_airspeed_m_s=air["sV"],
                     schedule_density_kg_m3=air["srho"])
    if flight is not None:
        extra["schedule_counts"] = dict(flight.counts)
    return SimResult(t_s=out["t"], ref_rad=out["ref"], pitch_rad=out["pitch"], rate_rad_s=out["rate"],
                     pitch_meas_rad=out["pm"], rate_meas_rad_s=out["rm"], command_rad=out["cmd"],
                     deflection_rad=out["defl"], Ts_s=timing.Ts_s, limit_rad=sc.actuator.limit_rad,
                     **extra)

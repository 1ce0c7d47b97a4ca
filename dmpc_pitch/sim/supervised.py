"""The offline closed loop with the controller node's path: telemetry at its own rate,
through the Supervisor (validation, law ticks, reference limits, watchdog, recovery).

    simulate_supervised(scenario, imu_rate_hz=1000.0)     # a 1 kHz IMU on a 100 Hz law

The loop of ``sim.closed_loop.simulate`` stepped physics step by physics step: the rate
sensor is sampled every Imu period (a multiple of the physics step) into a REP-103 Imu
sample (``core.telemetry.imu_sample``), which goes to ``Supervisor.on_imu`` as the node
gives it; a command it returns is issued at the time of the law tick it completes (the
sim-time graph's rule: the k-th command stands for t_k), and the watchdog timer runs at
every tick (real time only: ``timer``). At 100 Hz with clean telemetry this is
``simulate`` to rounding (the Imu quaternion's sin/cos/asin; the supervisor is
transparent: a test checks it).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..config.scenario import Scenario
from ..core.actuator import Actuator
from ..core.delay import check_delay_grid
from ..core.params import ParameterError
from ..core.reference import Reference
from ..core.sensor import RateSensor, SensorNoise
from ..core.supervisor import Supervisor, SupervisorParams
from ..core.telemetry import TelemetryParams, imu_sample
from .closed_loop import SimResult, make_body


def imu_period_ns(scenario: Scenario, imu_rate_hz: float) -> int:
    """The Imu period for ``imu_rate_hz``; ParameterError unless a multiple of the physics step."""
    if not imu_rate_hz > 0:
        raise ParameterError(f"imu_rate_hz = {imu_rate_hz!r}: expected > 0")
    period = int(round(1e9 / imu_rate_hz))
    dt = scenario.timing.dt_ns
    if period % dt or abs(1e9 / imu_rate_hz - period) > 1e-3:
        raise ParameterError(f"imu_rate_hz = {imu_rate_hz!r}: expected a period that is a multiple of "
                             f"the physics step {dt * 1e-6:g} ms")
    return period


def simulate_supervised(sc: Scenario, imu_rate_hz: float | None = None, duration_s: float | None = None,
                        supervisor: SupervisorParams | None = None, telemetry: TelemetryParams | None = None,
                        drop: Callable[[int], bool] | None = None, timer: bool = False,
                        lockstep: bool = True, sup: Supervisor | None = None) -> tuple[SimResult, Supervisor]:
    """One closed loop through the Supervisor; returns the samples at the law's ticks and it.

    ``imu_rate_hz`` (default: the law rate): the telemetry rate. ``drop(t_ns)``: True for
    a sample that is lost. ``timer``: run the watchdog at every tick (real-time node);
    ``lockstep``: the sim-time node's rule for refused samples. ``sup``: a ready Supervisor
    (else one is built from the scenario's law and the parameters given).
    """
    timing = sc.timing
    duration_s = sc.reference.duration_s if duration_s is None else duration_s
    if not duration_s > 0:
        raise ParameterError(f"duration_s = {duration_s!r}: expected > 0")
    Ts_ns, dt_ns = timing.Ts_ns, timing.dt_ns
    check_delay_grid(sc.actuator.delay_s, timing.dt_s)
    P = imu_period_ns(sc, imu_rate_hz if imu_rate_hz is not None else timing.rate_hz)
    n = int(round(duration_s * 1e9 / Ts_ns)) + 1
    if sup is None:
        sup = Supervisor(sc.law(), sc.limit_rad, timing.Ts_s, supervisor, telemetry, lockstep=lockstep)
    act, body, sens = Actuator(sc.actuator), make_body(sc), RateSensor(sc.sensor)
    noise = SensorNoise(sc.sensor, 1e9 / P)
    ref = Reference(sc.reference)
    out = {k: np.empty(n) for k in ("t", "ref", "pitch", "rate", "pm", "rm", "cmd", "defl")}
    rate, pitch = body.output()
    rate_m, pitch_m = sens.output()
    defl = act.deflection_rad()
    u = 0.0                                       # the command in force (the actuator holds it)
    end = (n - 1) * Ts_ns
    t = 0
    while True:
        if t % P == 0 and not (drop is not None and drop(t)):                   # a sample
            tick = sup.tick_due(t)
            if tick is not None:
                sup.set_reference(ref.value_rad(tick))
            rate_m, pitch_m = noise.apply(rate_m, pitch_m)
            cmd = sup.on_imu(imu_sample(t, pitch_m, rate_m), t)
            if cmd is not None:                   # issued at its tick, or at the sample if later
                u = cmd
                act.command(max(tick, t) if tick is not None else t, u)
        if t % Ts_ns == 0:
            if timer:
                safe = sup.on_timer(t)
                if safe is not None:
                    u = safe
                    act.command(t, u)
            k = t // Ts_ns
            o = out
            o["t"][k], o["ref"][k], o["pitch"][k], o["rate"][k] = t * 1e-9, ref.value_rad(t), pitch, rate
            o["pm"][k], o["rm"][k], o["cmd"][k], o["defl"][k] = pitch_m, rate_m, u, defl
        if t >= end:
            break
        t += dt_ns
        defl = act.step(t)
        rate, pitch = body.step(t, defl)
        rate_m, pitch_m = sens.step(t, rate)
    res = SimResult(t_s=out["t"], ref_rad=out["ref"], pitch_rad=out["pitch"], rate_rad_s=out["rate"],
                    pitch_meas_rad=out["pm"], rate_meas_rad_s=out["rm"], command_rad=out["cmd"],
                    deflection_rad=out["defl"], Ts_s=timing.Ts_s, limit_rad=sc.limit_rad)
    return res, sup

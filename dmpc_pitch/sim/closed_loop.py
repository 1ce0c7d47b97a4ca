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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config.scenario import Scenario
from ..core.actuator import Actuator
from ..core.body_linear import LinearBody
from ..core.delay import check_delay_grid
from ..core.params import ParameterError
from ..core.reference import Reference
from ..core.sensor import RateSensor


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

    def as_dict(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if isinstance(v, np.ndarray)}


def make_body(sc: Scenario):
    if sc.loop.body == "linear":
        return LinearBody(sc.rocket)
    from ..core.body_nonlinear import NonlinearBody

    return NonlinearBody(sc.rocket, sc.nonlinear_body)


def simulate(sc: Scenario, duration_s: float | None = None, controller=None) -> SimResult:
    """Run one closed loop; ``duration_s`` defaults to the reference profile's length."""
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
    ref = Reference(sc.reference)

    out = {k: np.empty(n) for k in ("t", "ref", "pitch", "rate", "pm", "rm", "cmd", "defl")}
    rate, pitch = body.output()
    rate_m, pitch_m = sens.output()
    defl = act.deflection_rad()
    for k in range(n):
        t_k = k * Ts_ns
        w = ref.value_rad(t_k)                                       # 2
        u = ctrl.step(t_k, w, pitch_m, rate_m)                       # 3
        act.command(t_k, u)                                          # 4
        o = out
        o["t"][k], o["ref"][k], o["pitch"][k], o["rate"][k] = t_k * 1e-9, w, pitch, rate
        o["pm"][k], o["rm"][k], o["cmd"][k], o["defl"][k] = pitch_m, rate_m, u, defl
        for j in range(1, per_tick + 1):                             # 5
            t = t_k + j * dt_ns
            defl = act.step(t)
            rate, pitch = body.step(t, defl)
            rate_m, pitch_m = sens.step(t, rate)
    return SimResult(t_s=out["t"], ref_rad=out["ref"], pitch_rad=out["pitch"], rate_rad_s=out["rate"],
                     pitch_meas_rad=out["pm"], rate_meas_rad_s=out["rm"], command_rad=out["cmd"],
                     deflection_rad=out["defl"], Ts_s=timing.Ts_s, limit_rad=sc.actuator.limit_rad)

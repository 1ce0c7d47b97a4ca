"""Control laws scheduled on the measured flight condition (airspeed V, air density rho).

Every coefficient of eq. (10) moves with the dynamic pressure q = rho V^2 / 2 (and with
V: a1 and b0 carry 1/u0), so a law designed at one point flies the others with a wrong
model. Two scheduled laws, both ``core.laws.ControlLaw``:

- ``ScheduledDMPC``: the DMPC of eq. (13)-(22) redesigned on the body model at the
  measured (V, rho). The design is precomputed on a grid of ln V x ln rho
  (``DMPCSchedule``: ``design_dmpc`` at every node, the exact design of ``core.dmpc``)
  and its linear form (eq. (19)-(20), ``core.dmpc.linear_form``) is interpolated
  bilinearly between the nodes at every law tick. Why a table: the exact redesign
  (scipy's tf2ss, c2d, the split-delay matrices) costs milliseconds per tick, the
  interpolation microseconds (``dmpc-pitch bench --only core`` prints both); the
  interpolation error is below 1e-3 of each coefficient on the default grid
  (``test_scheduling.py`` checks it against the exact design off the nodes).
  ``ScheduleParams.method = 'exact'`` redesigns at every tick instead (for checks).
  The internal model states carry across: the form's state layout (xm1, the delayed
  model's state, the past inputs) is the same at every point, only L, d, M, N move, so a
  redesign changes the command only as much as the coefficients move (no bump).
- ``ScheduledCompensator``: eq. (23) with the classical airspeed scaling of flight
  stacks: the command (the rate loop's output) is multiplied by q_ref / q, clamped to
  [scale_min, scale_max]; the ratio Kp / Kr (the attitude loop) is unchanged. This is
  PX4's fixed-wing rate-controller rule (FW_AIRSPD_TRIM / airspeed)^2 on the feedback
  terms and ArduPilot Plane's speed scaler (SCALING_SPEED / airspeed, applied squared
  to the rate-loop terms): both use an indicated (equivalent) airspeed, whose square is
  proportional to q, so their rule is q_ref / q. The compensator has no feedforward term
  (PX4 scales that with the first power). The rate filter's state does not depend on the
  gains, so nothing else changes.

Both take the condition from a ``FlightConditionMonitor`` (``law.flight``,
``core.flight_condition``: the envelope box, hold, fallback and slew rules).
"""

from __future__ import annotations

import dataclasses
import math
from math import exp

import numpy as np

from .atmosphere import dynamic_pressure_Pa
from .body_linear import body_pitch_tf
from .compensator import linear_form as compensator_form
from .dmpc import DMPCDesign, design_dmpc, estimator_changed, linear_form, with_estimator, with_reference_pole
from .flight_condition import FlightConditionMonitor, ScheduleParams
from .limits import check_limit
from .linear_law import LawInputError, LinearForm, LinearLawBase, compile_kernel, flat_offsets
from .params import CompensatorParams, DMPCParams, ParameterError, RocketParams


# --------------------------------------------------------------------------------------
# Linear-parameter-varying laws: the shared form with coefficients that move
# --------------------------------------------------------------------------------------
class _ScheduledLaw(LinearLawBase):
    """What both scheduled laws share: the ControlLaw interface around a moving form
    (``applied``, ``restart`` and ``state`` are ``LinearLawBase``'s, at the current point)."""

    flight: FlightConditionMonitor

    def __init__(self, limit_rad: float, Ts_s: float):
        self.limit_rad = check_limit(limit_rad)
        self._Ts_s = float(Ts_s)
        self.u_rad = 0.0
        self._z: list[float] = []

    @property
    def Ts_s(self) -> float:
        return self._Ts_s

    def form_at(self, airspeed_m_s: float, density_kg_m3: float) -> LinearForm:
        raise NotImplementedError

    @property
    def form(self) -> LinearForm:
        """The linear form at the current schedule point."""
        return self.form_at(*self.flight.current)

    def _N_now(self) -> np.ndarray:
        return self.form.N

    def _input_column(self) -> list[float] | None:
        N = self._N_now()
        return N.tolist() if np.any(N) else None


# --------------------------------------------------------------------------------------
# The DMPC on a grid of designs
# --------------------------------------------------------------------------------------
def rocket_at(rocket: RocketParams, airspeed_m_s: float, density_kg_m3: float) -> RocketParams:
    """The body's parameters at another flight condition (eq. (10) moves with q and u0)."""
    return rocket.replace(u_m_s=float(airspeed_m_s), rho_kg_m3=float(density_kg_m3))


def design_at(rocket: RocketParams, p: DMPCParams, Ts_s: float, airspeed_m_s: float,
              density_kg_m3: float) -> DMPCDesign:
    """The exact DMPC design (eq. (13)-(22)) on the body model at (V, rho), Sec. 3.1."""
    return design_dmpc(*body_pitch_tf(rocket_at(rocket, airspeed_m_s, density_kg_m3)), p, Ts_s)


def _axis(design: float, lo: float, hi: float, points: int) -> np.ndarray:
    """Nodes of ln(x), uniform, covering [lo, hi], one of them at the design value."""
    h = math.log(hi / lo) / (points - 1)
    c = math.log(design)
    k0, k1 = math.floor((math.log(lo) - c) / h + 1e-9), math.ceil((math.log(hi) - c) / h - 1e-9)
    return c + h * np.arange(k0, k1 + 1)


class DMPCSchedule:
    """The DMPC's linear form designed at every node of a ln V x ln rho grid (module doc).

    Interpolation: each moving entry F of the form is written F = G rho^a V^b with the
    integer exponents (a, b) that fit its dependence best (Kd ~ 1/q: (-1, -2); the
    delayed model's Ad[0, 1] ~ q: (1, 2); the integrating part's terms ~ 1/V: (0, -1);
    the rest (0, 0)), and G, which varies slowly, is interpolated linearly on the two
    triangles of each grid cell (continuous across cells, exact at the nodes).
    """

    def __init__(self, rocket: RocketParams, p: DMPCParams, Ts_s: float, sp: ScheduleParams,
                 designs: list | None = None):
        self.rocket, self.p, self.Ts_s, self.sp = rocket, p, float(Ts_s), sp
        self.lv = _axis(rocket.u_m_s, sp.airspeed_min_m_s, sp.airspeed_max_m_s, sp.airspeed_points)
        self.lr = _axis(rocket.rho_kg_m3, sp.density_min_kg_m3, sp.density_max_kg_m3, sp.density_points)
        self.designs = designs or [[design_at(rocket, p, Ts_s, math.exp(a), math.exp(b)) for b in self.lr]
                                   for a in self.lv]
        self._tabulate()

    def retuned(self, p: DMPCParams) -> DMPCSchedule:
        """The same grid with another Tr (only Kd changes, eq. (20)) and estimator (only its
        gains change): no redesign of the models."""
        designs = [[with_reference_pole(d, p.ar(self.Ts_s)) for d in row] for row in self.designs]
        if estimator_changed(self.p, p):
            designs = [[with_estimator(d, p) for d in row] for row in designs]
        return DMPCSchedule(self.rocket, p, self.Ts_s, self.sp, designs)

    def _tabulate(self) -> None:
        forms = [[linear_form(d) for d in row] for row in self.designs]
        p = forms[0][0].p
        if any(f.p != p for row in forms for f in row):
            raise ParameterError("schedule: the DMPC's state layout differs across the envelope "
                                 "(model order or delay); narrow the envelope")
        F = np.array([[f.flat() for f in row] for row in forms])        # (nv, nr, K)
        self.p_states = p
        self.F = F
        span = F.max(axis=(0, 1)) - F.min(axis=(0, 1))
        scale = np.maximum(np.abs(F).max(axis=(0, 1)), 1e-300)
        moving = np.flatnonzero(span > 1e-15 * scale)
        # an entry that is minus an earlier one everywhere (the DMPC's -Kd) is not interpolated
        self.negated = {int(k): int(k0) for i, k in enumerate(moving) for k0 in moving[:i]
                        if np.array_equal(F[:, :, k], -F[:, :, k0])}
        self.varying = np.array([k for k in moving if int(k) not in self.negated], dtype=int)
        self.constant = F[0, 0].copy()
        LV, LR = np.meshgrid(self.lv, self.lr, indexing="ij")
        self.exponents = [self._exponents(F[:, :, k], LV, LR) for k in self.varying]
        G = np.stack([F[:, :, k] * np.exp(-a * LR - b * LV) for k, (a, b) in
                      zip(self.varying, self.exponents, strict=True)], axis=-1)
        # per cell, lower triangle (f00, f10 - f00, f01 - f00) in (fx, fy) and upper
        # (f11, f01 - f11, f10 - f11) in (1 - fx, 1 - fy); interleaved per entry
        f00, f10, f01, f11 = G[:-1, :-1], G[1:, :-1], G[:-1, 1:], G[1:, 1:]
        low = np.stack([f00, f10 - f00, f01 - f00], axis=-1).reshape(*f00.shape[:2], -1)
        up = np.stack([f11, f01 - f11, f10 - f11], axis=-1).reshape(*f00.shape[:2], -1)
        self.cells = [[(tuple(low[i, j].tolist()), tuple(up[i, j].tolist())) for j in range(low.shape[1])]
                      for i in range(low.shape[0])]
        self.hv, self.hr = float(self.lv[1] - self.lv[0]), float(self.lr[1] - self.lr[0])
        self.lv0, self.lr0 = float(self.lv[0]), float(self.lr[0])
        self.nv, self.nr = len(self.lv), len(self.lr)

    @staticmethod
    def _exponents(Fk, LV, LR) -> tuple[int, int]:
        """Integer (a, b) with F ~ rho^a V^b (least squares on ln|F|); (0, 0) if F changes sign."""
        if not (np.all(Fk > 0) or np.all(Fk < 0)):
            return 0, 0
        A = np.column_stack([LR.ravel(), LV.ravel(), np.ones(LR.size)])
        coef = np.linalg.lstsq(A, np.log(np.abs(Fk)).ravel(), rcond=None)[0]
        return int(np.clip(np.round(coef[0]), -3, 3)), int(np.clip(np.round(coef[1]), -3, 3))

    def locate(self, lv: float, lr: float):
        """(triangle coefficients, gx, gy) of the point (ln V, ln rho), clamped to the grid."""
        x = (lv - self.lv0) / self.hv
        y = (lr - self.lr0) / self.hr
        i = int(x) if x > 0.0 else 0
        j = int(y) if y > 0.0 else 0
        i = min(i, self.nv - 2)
        j = min(j, self.nr - 2)
        fx, fy = x - i, y - j
        fx = 0.0 if fx < 0.0 else (1.0 if fx > 1.0 else fx)
        fy = 0.0 if fy < 0.0 else (1.0 if fy > 1.0 else fy)
        low, up = self.cells[i][j]
        if fx + fy <= 1.0:
            return low, fx, fy
        return up, 1.0 - fx, 1.0 - fy

    def interpolated(self, airspeed_m_s: float, density_kg_m3: float) -> LinearForm:
        """The interpolated form at (V, rho) (numpy; the kernel computes the same inline)."""
        lv, lr = math.log(airspeed_m_s), math.log(density_kg_m3)
        a, gx, gy = self.locate(lv, lr)
        c = np.asarray(a).reshape(-1, 3)
        g = c[:, 0] + gx * c[:, 1] + gy * c[:, 2]
        factors = np.array([math.exp(ea * lr + eb * lv) for ea, eb in self.exponents])
        v = self.constant.copy()
        v[self.varying] = g * factors
        for k, k0 in self.negated.items():
            v[k] = -v[k0]
        return LinearForm.from_flat(v, self.p_states, self.Ts_s)

    def exact(self, airspeed_m_s: float, density_kg_m3: float) -> LinearForm:
        return linear_form(design_at(self.rocket, self.p, self.Ts_s, airspeed_m_s, density_kg_m3))


class ScheduledDMPC(_ScheduledLaw):
    """The DMPC redesigned from the measured flight condition at every law tick (module doc).

    ``design`` is the design at the design point (the fixed law's; logs, margins).
    """

    def __init__(self, rocket: RocketParams, p: DMPCParams, Ts_s: float, limit_rad: float,
                 sp: ScheduleParams, schedule: DMPCSchedule | None = None):
        super().__init__(limit_rad, Ts_s)
        self.params, self.sp, self.rocket = p, sp, rocket
        self.flight = FlightConditionMonitor(sp, (rocket.u_m_s, rocket.rho_kg_m3))
        self.design = design_at(rocket, p, Ts_s, rocket.u_m_s, rocket.rho_kg_m3)
        self._set_schedule(schedule or DMPCSchedule(rocket, p, Ts_s, sp))
        self.restart(0.0)

    def _set_schedule(self, s: DMPCSchedule) -> None:
        self.schedule = s
        nv = len(s.varying)
        where = {int(k): j for j, k in enumerate(s.varying)}
        const = s.constant.tolist()

        def entry(k):
            if k in s.negated:
                return f"(-c{where[s.negated[k]]})"
            return f"c{where[k]}" if k in where else const[k]

        pairs = sorted({e for e in s.exponents if e != (0, 0)})
        factor = {e: f"g{n}" for n, e in enumerate(pairs)}
        # the cell and triangle of (ln V, ln rho), as DMPCSchedule.locate, written inline
        prelude = [f"x = (lv - {s.lv0!r}) * {1.0 / s.hv!r}", f"y = (lr - {s.lr0!r}) * {1.0 / s.hr!r}",
                   "i = int(x) if x > 0.0 else 0", "j = int(y) if y > 0.0 else 0",
                   f"if i > {s.nv - 2}:", f"    i = {s.nv - 2}", f"if j > {s.nr - 2}:", f"    j = {s.nr - 2}",
                   "fx = x - i", "fy = y - j",
                   "fx = 0.0 if fx < 0.0 else (1.0 if fx > 1.0 else fx)",
                   "fy = 0.0 if fy < 0.0 else (1.0 if fy > 1.0 else fy)",
                   "if fx + fy <= 1.0:", f"    a = LOW[i * {s.nr - 1} + j]", "    gx, gy = fx, fy",
                   "else:", f"    a = UP[i * {s.nr - 1} + j]", "    gx, gy = 1.0 - fx, 1.0 - fy"]
        prelude += [f"{', '.join(f'a{i}' for i in range(3 * nv))}, = a"] if nv else []
        prelude += [f"g{n} = exp({ea!r} * lr + {eb!r} * lv)" for n, (ea, eb) in enumerate(pairs)]
        for j, e in enumerate(s.exponents):
            g = f"a{3 * j} + gx * a{3 * j + 1} + gy * a{3 * j + 2}"
            prelude.append(f"c{j} = ({g}) * {factor[e]}" if e in factor else f"c{j} = {g}")
        low = [c[0] for row in s.cells for c in row]
        up = [c[1] for row in s.cells for c in row]
        self._kernel = compile_kernel(s.p_states, entry, self.limit_rad, "lv, lr", prelude,
                                      scope={"exp": math.exp, "LOW": low, "UP": up},
                                      name="<scheduled-law-kernel>")
        offN = flat_offsets(s.p_states)[3]
        self._N_const = not np.any((s.varying >= offN) & (s.varying < offN + s.p_states))
        self._N = s.constant[offN:offN + s.p_states].copy()

    def form_at(self, airspeed_m_s: float, density_kg_m3: float) -> LinearForm:
        if self.sp.method == "exact":
            return self.schedule.exact(airspeed_m_s, density_kg_m3)
        return self.schedule.interpolated(airspeed_m_s, density_kg_m3)

    def _N_now(self) -> np.ndarray:
        return self._N if self._N_const else self.form.N

    def step(self, t_ns: int, ref_rad: float, pitch_rad: float, rate_rad_s: float) -> float:
        """One law tick at the schedule point of ``t_ns`` -> the limited command [rad]."""
        lv, lr = self.flight.point_log(t_ns)
        if self.sp.method == "exact":
            return self._step_exact(math.exp(lv), math.exp(lr), ref_rad, pitch_rad, rate_rad_s)
        u = self._kernel(self._z, ref_rad, pitch_rad, rate_rad_s, lv, lr)
        self.u_rad = u
        return u

    def _step_exact(self, V, rho, w, yp, q) -> float:
        f = self.schedule.exact(V, rho)
        v = np.array([w, yp, q], float)
        if not np.all(np.isfinite(v)):
            raise LawInputError("control law input is not finite (w, yp, q)")
        z = np.asarray(self._z)
        u = float(np.clip(f.L @ z + f.d @ v, -self.limit_rad, self.limit_rad))
        self._z = (f.M @ z + f.N * u + f.E @ v).tolist()
        self.u_rad = u
        return u

    def set_reference_time(self, Tr_s: float) -> None:
        """Run-time change of Tr: Kd of every node recomputed (eq. (20)), the state kept."""
        p = self.params.replace(Tr_s=Tr_s)
        self._set_schedule(self.schedule.retuned(p))
        self.design = with_reference_pole(self.design, p.ar(self.Ts_s))
        self.params = p

    def retune(self, p: DMPCParams) -> None:
        """Take the run-time fields of ``p`` (Tr_s); any other change is refused."""
        self.params.check_runtime_change(p)
        if p.Tr_s != self.params.Tr_s:
            self.set_reference_time(p.Tr_s)

    def internals(self) -> dict:
        n = self.design.n
        V, rho = self.flight.current
        return dict(xm1=self._z[:n], xd=self._z[n:2 * n], u_hist=self._z[2 * n:], airspeed_m_s=V,
                    density_kg_m3=rho, schedule_state=self.flight.state)


# --------------------------------------------------------------------------------------
# The compensator with the airspeed scaling
# --------------------------------------------------------------------------------------
class ScheduledCompensator(_ScheduledLaw):
    """Eq. (23)-(24) with the command scaled by q_ref / q, clamped (module doc)."""

    def __init__(self, p: CompensatorParams, Ts_s: float, limit_rad: float, sp: ScheduleParams):
        super().__init__(limit_rad, Ts_s)
        self.p, self.sp = p, sp
        self.flight = FlightConditionMonitor(sp, (sp.reference_airspeed_m_s, sp.reference_density_kg_m3))
        self.q_ref_Pa = dynamic_pressure_Pa(sp.reference_density_kg_m3, sp.reference_airspeed_m_s)
        self._lq_ref = math.log(sp.reference_density_kg_m3) + 2.0 * math.log(sp.reference_airspeed_m_s)
        self._smin, self._smax = sp.scale_min, sp.scale_max
        self._build()
        self.restart(0.0)

    def _build(self) -> None:
        f = compensator_form(self.p, self.Ts_s)
        self._base = f
        v = f.flat().tolist()
        p = f.p
        gains = set(range(flat_offsets(p)[2]))                # L and d: the gains (scaled)

        def entry(k):
            if k in gains and v[k] != 0.0:
                return f"({v[k]!r} * s)"
            return v[k]

        self._kernel = compile_kernel(p, entry, self.limit_rad, "s", name="<scheduled-law-kernel>")

    def scale(self, airspeed_m_s: float, density_kg_m3: float) -> float:
        """q_ref / q at (V, rho), clamped to [scale_min, scale_max]."""
        s = self.q_ref_Pa / dynamic_pressure_Pa(density_kg_m3, airspeed_m_s)
        return min(max(s, self.sp.scale_min), self.sp.scale_max)

    def form_at(self, airspeed_m_s: float, density_kg_m3: float) -> LinearForm:
        s = self.scale(airspeed_m_s, density_kg_m3)
        f = self._base
        return dataclasses.replace(f, L=f.L * s, d=f.d * s)

    def _N_now(self) -> np.ndarray:
        return self._base.N

    def step(self, t_ns: int, ref_rad: float, pitch_rad: float, rate_rad_s: float) -> float:
        lv, lr = self.flight.point_log(t_ns)
        s = exp(self._lq_ref - lr - 2.0 * lv)                 # q_ref / q
        s = self._smin if s < self._smin else (self._smax if s > self._smax else s)
        u = self._kernel(self._z, ref_rad, pitch_rad, rate_rad_s, s)
        self.u_rad = u
        return u

    def set_gains(self, Kp: float, Kr: float) -> None:
        self.p = self.p.replace(Kp=Kp, Kr=Kr)
        self._build()

    def retune(self, p: CompensatorParams) -> None:
        """Take the run-time fields of ``p`` (Kp, Kr); any other change is refused."""
        self.p.check_runtime_change(p)
        self.set_gains(p.Kp, p.Kr)

    def internals(self) -> dict:
        V, rho = self.flight.current
        return dict(filter_state=list(self._z), airspeed_m_s=V, density_kg_m3=rho,
                    scale=self.scale(V, rho), schedule_state=self.flight.state)


def build_scheduled_law(kind: str, Ts_s: float, limit_rad: float, sp: ScheduleParams, *,
                        design_rocket: RocketParams | None = None, dmpc: DMPCParams | None = None,
                        compensator: CompensatorParams | None = None):
    """The scheduled law of ``kind`` ('dmpc' designed on ``design_rocket`` at its flight
    condition and scheduled over the envelope of ``sp``; 'compensator' scaled)."""
    if kind == "dmpc":
        return ScheduledDMPC(design_rocket or RocketParams(), dmpc or DMPCParams(), Ts_s, limit_rad, sp)
    if kind == "compensator":
        return ScheduledCompensator(compensator or CompensatorParams(), Ts_s, limit_rad, sp)
    raise ValueError(f"controller = {kind!r}: expected 'dmpc' or 'compensator'")

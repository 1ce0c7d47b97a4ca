"""Batch closed loop: many parameter sets at once, numpy over the batch (Monte Carlo).

The discrete semantics are exactly those of ``sim.closed_loop.simulate`` (the same blocks'
exact discretizations from ``core.lti.discretize``, the same FOH coupling, the same delay
staircase, event order and fin limit), with the B runs in the last axis of every array:

- the controller is designed once, on ``scenario.design_rocket`` (or the nominal rocket),
  and runs as the linear form both laws share (``core.linear_law``):
  ``u = clamp(L z + d . [w, yp, q]), z+ = M z + N u + E [w, yp, q]``;
- the plant is varied per run: ``simulate_batch`` takes CLalpha / CLdelta factors
  (``RocketParams.varied``); ``simulate_plants`` takes any rocket per run (density,
  airspeed, ... too) and optionally an actuator per run (bandwidth, delay Td: the loop
  delay the controller does not know of). Only the linear body (eq. (9)-(10)) is
  batched; the nonlinear body is refused (run ``simulate`` per run for it).

How one tick is computed (same numbers as the scalar loop, to rounding):

- actuator (shared by all runs): its input over the tick is a known selection of past
  commands (the delay staircase), so its P = Ts/physics_dt step outputs are one matrix
  product ``(P+1, n+R) @ (n+R, B)`` of the ZOH step matrices composed over the tick;
  with an actuator per run the same lifted matrices are built per run (each with its own
  delay staircase in a common ring of R past commands) and applied by one
  ``einsum('ijb,jb->ib')``;
- body (per run): its rate part's FOH steps over the tick (its own matrices) are composed
  too: its state at t_{k+1}, its rates at the P steps and its pitch increment are linear in
  its state at t_k and the P+1 deflections, one ``einsum('ijb,jb->ib')`` per tick (the
  pitch integrator feeds nothing back);
- sensor (shared): its FOH steps over the tick, driven by the P+1 body rates, composed
  into one matrix product (two: state and rates), which also gives the measured rate
  and pitch at t_{k+1}.

Memory: every kept field is a (B, n_samples) array; 1000 runs of 50 s at Ts = 10 ms take
40 MB per float64 field. By default all fields are kept in float64 (about 240 MB for that
batch; ``ref_rad`` is the same for every run and is stored once, as a broadcast view).
``fields=`` keeps only some (the others are None) and ``dtype=np.float32`` halves the
storage; the simulation itself always runs in float64.

Set-up discretizes each run's body (one ``scipy.linalg.expm``, about 0.2 ms per run).
On a loaded machine OpenBLAS threads can make each of those take milliseconds; run
with ``OPENBLAS_NUM_THREADS=1`` (``dmpc-pitch bench`` sets it) for large batches.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ..config.scenario import Scenario
from ..core.actuator import Actuator
from ..core.body_linear import LinearBody
from ..core.delay import check_delay_grid
from ..core.limits import clamp_fin_array
from ..core.params import ActuatorParams, ParameterError, RocketParams
from ..core.reference import Reference
from ..core.sensor import RateSensor
from .closed_loop import SimResult

#: per-run fields of SimResult (t_s is shared)
FIELDS = ("ref_rad", "pitch_rad", "rate_rad_s", "pitch_meas_rad", "rate_meas_rad_s",
          "command_rad", "deflection_rad")
_CHUNK = 64      # ticks buffered (runs contiguous) before one transposed copy to the output


@dataclass
class BatchResult:
    """Samples at the controller rate: ``field[b, k]`` is run b at t_k; None if not kept."""

    t_s: np.ndarray
    ref_rad: np.ndarray | None
    pitch_rad: np.ndarray | None
    rate_rad_s: np.ndarray | None
    pitch_meas_rad: np.ndarray | None
    rate_meas_rad_s: np.ndarray | None
    command_rad: np.ndarray | None
    deflection_rad: np.ndarray | None
    Ts_s: float
    limit_rad: float
    CLalpha_factors: np.ndarray
    CLdelta_factors: np.ndarray
    controller: str
    wall_s: float = 0.0      # whole call
    setup_s: float = 0.0     # of which: design, per-run discretizations, lifting

    @property
    def runs(self) -> int:
        return int(self.CLalpha_factors.size)

    @property
    def fields(self) -> tuple[str, ...]:
        return tuple(f for f in FIELDS if getattr(self, f) is not None)

    def as_dict(self) -> dict:
        return {f: getattr(self, f) for f in ("t_s", *self.fields)}

    def run(self, b: int) -> SimResult:
        """Run ``b`` as a SimResult (fields not kept are NaN)."""
        def row(f):
            a = getattr(self, f)
            return np.full(self.t_s.size, np.nan) if a is None else np.asarray(a[b], float)
        return SimResult(t_s=self.t_s, **{f: row(f) for f in FIELDS}, Ts_s=self.Ts_s,
                         limit_rad=self.limit_rad)


# --------------------------------------------------------------------------------------
# Set-up: checks, per-run body matrices, the delay staircase, shared blocks over a tick
# --------------------------------------------------------------------------------------
def _factors(name: str, values) -> np.ndarray:
    a = np.atleast_1d(np.asarray(values, dtype=float))
    if a.ndim != 1 or a.size == 0:
        raise ParameterError(f"{name}: expected a non-empty 1-D sequence of factors")
    return a


def _varied_rockets(scenario: Scenario, a: np.ndarray, d: np.ndarray) -> list[RocketParams]:
    out = []
    for b in range(a.size):
        try:
            out.append(scenario.rocket.varied(float(a[b]), float(d[b])))
        except ParameterError as exc:
            raise ParameterError(f"run {b} of the batch: {exc}") from None
    return out


def _body_matrices(rockets: Sequence[RocketParams], dt_ns: int):
    """Per-run body step matrices (FOH), runs in the last axis.

    Each run's matrices come from the ``LinearBody`` block the scalar simulator uses
    (``LTIBlock.matrices`` -> ``core.lti.discretize``). Its state is [x_q; Theta]: the
    rate part of eq. (9) and the pitch integrator (``with_integrated_output``), which
    feeds nothing back, so the last column of the step matrix is (0, ..., 0, 1) and the
    outputs are Q = C_q x_q + D_q delta, Theta = last state. Over the window
    [delta(j-1), x_q(j-1), Q(j-1), delta(j)] of physics step j this returns

    - Wb (nq+1, nq+3, B): [x_q(j); Q(j)] (Q(j-1) has weight 0; it is in the window
      only because the rate is stored next to the state it comes from);
    - W2 (nq+3, B): Theta(j) - Theta(j-1).
    """
    B = len(rockets)
    Wb = W2 = None
    for b, rocket in enumerate(rockets):
        P, g0, g1, C, D = LinearBody(rocket).step_matrices(dt_ns)
        nq = P.shape[0] - 1
        if (np.max(np.abs(P[:nq, nq])) > 1e-12 or abs(P[nq, nq] - 1.0) > 1e-12
                or C[0, nq] != 0.0 or np.any(C[1] != np.eye(nq + 1)[nq]) or D[1] != 0.0):
            raise ValueError("body block: expected states [rate part; pitch integrator]")
        if Wb is None:
            Wb, W2 = np.zeros((nq + 1, nq + 3, B)), np.zeros((nq + 3, B))
        Xq = np.column_stack([g0[:nq], P[:nq, :nq], np.zeros(nq), g1[:nq]])
        Wb[:nq, :, b] = Xq
        Wb[nq, :, b] = C[0, :nq] @ Xq
        Wb[nq, -1, b] += D[0]
        W2[:, b] = np.concatenate([[g0[nq]], P[nq, :nq], [0.0, g1[nq]]])
    return Wb, W2


def _lift_body(Wb: np.ndarray, W2: np.ndarray, P: int) -> np.ndarray:
    """The body's P physics steps of a tick as one map, per run (runs in the last axis).

    From V = [x_q(0); delta(0), ..., delta(P)] (the rate part's state at t_k, the
    deflections at t_k + j dt) to [x_q(P); Q(1), ..., Q(P); Theta(P) - Theta(0)]: the
    step recursion of ``_body_matrices`` (window [delta(j-1), x_q(j-1), Q(j-1), delta(j)],
    Q(j-1) of weight 0) applied to each unit vector of V. Shape (nq+P+1, nq+P+1, B).
    """
    nq, B = Wb.shape[0] - 1, Wb.shape[2]
    nv = nq + P + 1
    K = np.zeros((nv, nv, B))
    for i in range(nv):
        e = np.zeros(nv)
        e[i] = 1.0
        x, d = np.repeat(e[:nq, None], B, axis=1), e[nq:]
        q_prev = np.zeros(B)
        dtheta = np.zeros(B)
        for j in range(1, P + 1):
            w = np.vstack([np.full(B, d[j - 1]), x, q_prev, np.full(B, d[j])])
            xq = np.einsum("ijb,jb->ib", Wb, w)
            dtheta += np.einsum("ib,ib->b", W2, w)
            x, q_prev = xq[:nq], xq[nq]
            K[nq + j - 1, i] = q_prev
        K[:nq, i] = x
        K[-1, i] = dtheta
    return K


def _delay_offsets(per_tick: int, dt_ns: int, Ts_ns: int, delay_ns: int) -> list[int]:
    """o_j such that the actuator input at t_k + j dt is u(k - o_j), j = 0..per_tick.

    ``TransportDelay.value_at(t)`` is the command issued at the latest t_i <= t - Td,
    i = floor((t_k + j dt - Td) / Ts), never beyond what is issued: u(k) for j >= 1, and
    u(k-1) for j = 0 (the value set at the end of the previous tick, before u(k) exists).
    Before t = 0 the delay line holds 0, as the scalar Actuator after reset.
    """
    offs = [max(1, -((-delay_ns) // Ts_ns))]
    offs += [max(0, -((j * dt_ns - delay_ns) // Ts_ns)) for j in range(1, per_tick + 1)]
    return offs


def _lift_actuator(Pa, Ga0, Ga1, Ca, Da: float, offs: list[int], R: int, slot: int):
    """The actuator over one tick as matrices on q = [x_a(t_k) (n); ring of R commands].

    The ring holds u(k - o) in row (slot - o) mod R. Stepping ZOH (eq. (11),
    x+ = Pa x + Ga0 v(j-1) + Ga1 v(j)) symbolically gives the deflections at t_k + j dt,
    j = 0..P, as rows of ``D`` and the state at t_{k+1} as ``X``.
    """
    n = Pa.shape[0]
    cols = [n + (slot - o) % R for o in offs]
    X = np.hstack([np.eye(n), np.zeros((n, R))])
    rows = []
    for j, c in enumerate(cols):
        if j:
            X = Pa @ X
            X[:, cols[j - 1]] += Ga0
            X[:, c] += Ga1
        row = Ca @ X
        row[c] += Da
        rows.append(row)
    return np.array(rows), X


def _lift_sensor(Ps, Gs0, Gs1, Cs, Ds, P: int):
    """The sensor over one tick on s = [x_s(t_k) (n); Q_0..Q_P], FOH steps (eq. (11)).

    Returns one matrix whose rows give x_s(t_{k+1}) and then the outputs at t_{k+1}
    (measured rate, measured pitch).
    """
    n = Ps.shape[0]
    X = np.hstack([np.eye(n), np.zeros((n, P + 1))])
    for j in range(1, P + 1):
        X = Ps @ X
        X[:, n + j - 1] += Gs0
        X[:, n + j] += Gs1
    Y = Cs @ X
    Y[:, n + P] += Ds
    return np.vstack([X, Y])


def _actuator_lifts(actuators: Sequence[ActuatorParams], P: int, dt_ns: int, Ts_ns: int):
    """Lifted actuator matrices per ring slot: ``(lifts, na, R, shared)``.

    One actuator for every run (``shared``): per slot (D (P+1, na+R), X (na, na+R)) as
    before; one per run: per slot (D (P+1, na+R, B), X (na, na+R, B)), every run's own
    delay staircase in a common ring of R = max offset + 1 past commands.
    """
    if len(actuators) == 1:
        act = Actuator(actuators[0])
        Pa, Ga0, Ga1, Ca, Da = act.step_matrices(dt_ns)
        offs = _delay_offsets(P, dt_ns, Ts_ns, act.delay.delay_ns)
        R = max(offs) + 1
        return [_lift_actuator(Pa, Ga0, Ga1, Ca, Da, offs, R, slot) for slot in range(R)], \
            Pa.shape[0], R, True
    blocks = []
    for b, p in enumerate(actuators):
        act = Actuator(p)
        mats = act.step_matrices(dt_ns)
        if b and mats[0].shape != blocks[0][0][0].shape:
            raise ParameterError(f"run {b} of the batch: its actuator has {mats[0].shape[0]} states, "
                                 f"run 0's {blocks[0][0][0].shape[0]} (per-run actuators must have "
                                 "the same order: tau_lead_s / tau_lag_s both zero or both not)")
        blocks.append((mats, _delay_offsets(P, dt_ns, Ts_ns, act.delay.delay_ns)))
    na = blocks[0][0][0].shape[0]
    R = max(max(offs) for _m, offs in blocks) + 1
    lifts = []
    for slot in range(R):
        per = [_lift_actuator(*mats, offs, R, slot) for mats, offs in blocks]
        lifts.append((np.stack([D for D, _X in per], axis=-1), np.stack([X for _D, X in per], axis=-1)))
    return lifts, na, R, False


class _Progress:
    def __init__(self, progress, n: int):
        self.cb = progress
        self.n = n
        self.every = max(1, n // (20 if callable(progress) else 10))
        self.t0 = time.perf_counter()

    def __call__(self, k: int) -> None:
        if not self.cb or (k % self.every and k != self.n):
            return
        if callable(self.cb):
            self.cb(k, self.n)
        else:
            print(f"  batch: {k}/{self.n} ticks ({100 * k // self.n} %), "
                  f"{time.perf_counter() - self.t0:.1f} s", file=sys.stderr, flush=True)


# --------------------------------------------------------------------------------------
# The batch loop
# --------------------------------------------------------------------------------------
def simulate_batch(scenario: Scenario, CLalpha_factors: Sequence[float],
                   CLdelta_factors: Sequence[float], duration_s: float | None = None,
                   progress: Callable[[int, int], None] | bool | None = None,
                   fields: Sequence[str] = FIELDS, dtype=np.float64) -> BatchResult:
    """Run B = len(CLalpha_factors) closed loops at once (linear body only).

    Run b uses ``scenario.rocket.varied(CLalpha_factors[b], CLdelta_factors[b])``; the
    controller is the scenario's, designed once. ``duration_s`` defaults to the reference
    profile's length. ``progress``: None, True (print to stderr every 10 %) or a callable
    ``progress(ticks_done, ticks_total)`` called about 20 times. ``fields``: which
    SimResult fields to keep; ``dtype``: their storage type (float64 or float32).
    """
    a = _factors("CLalpha_factors", CLalpha_factors)
    d = _factors("CLdelta_factors", CLdelta_factors)
    if a.size != d.size:
        raise ParameterError(f"CLalpha_factors / CLdelta_factors: expected the same length "
                             f"(got {a.size} and {d.size})")
    _check_body(scenario)
    return simulate_plants(scenario, _varied_rockets(scenario, a, d), None, duration_s=duration_s,
                           progress=progress, fields=fields, dtype=dtype)


def _check_body(sc: Scenario) -> None:
    if sc.loop.body != "linear":
        raise ParameterError(f"LoopParams.body = {sc.loop.body!r}: the batch simulator runs the "
                             "linear body only (per-run coefficients of eq. (9)-(10)); "
                             "use sim.closed_loop.simulate per run for the nonlinear body")


def simulate_plants(scenario: Scenario, rockets: Sequence[RocketParams],
                    actuators: Sequence[ActuatorParams] | None = None, duration_s: float | None = None,
                    progress: Callable[[int, int], None] | bool | None = None,
                    fields: Sequence[str] = FIELDS, dtype=np.float64) -> BatchResult:
    """Run B = len(rockets) closed loops at once (linear body only), any plant per run.

    Run b is ``sim.closed_loop.simulate(scenario.with_(rocket=rockets[b],
    actuator=actuators[b]))`` (``actuators`` None: the scenario's for every run); the
    controller is the scenario's, designed once on its design rocket, so a run's
    actuator delay beyond the controller's model delay is a loop delay it does not know
    of. The other arguments are those of ``simulate_batch``.
    """
    t_start = time.perf_counter()
    sc, timing = scenario, scenario.timing
    _check_body(sc)
    rockets = list(rockets)
    if not rockets:
        raise ParameterError("rockets: expected a non-empty sequence (one per run)")
    if actuators is not None:
        actuators = list(actuators)
        if len(actuators) != len(rockets):
            raise ParameterError(f"actuators: expected one per run ({len(rockets)}), got {len(actuators)}")
        if all(p == actuators[0] for p in actuators):
            actuators = [actuators[0]]
    acts = actuators or [sc.actuator]
    for b, p in enumerate(acts):
        try:
            check_delay_grid(p.delay_s, timing.dt_s)
        except ParameterError as exc:
            raise ParameterError(f"run {b} of the batch: {exc}") from None
        if p.limit_rad != acts[0].limit_rad:
            raise ParameterError(f"run {b} of the batch: limit_rad = {p.limit_rad!r}, run 0's "
                                 f"{acts[0].limit_rad!r} (the controller has one fin limit)")
    a = np.array([r.CLalpha_factor for r in rockets])
    d = np.array([r.CLdelta_factor for r in rockets])
    fields = tuple(fields)
    unknown = sorted(set(fields) - set(FIELDS))
    if unknown:
        raise ParameterError(f"fields: unknown {', '.join(unknown)}; expected some of "
                             f"{', '.join(FIELDS)}")
    dtype = np.dtype(dtype)
    if dtype not in (np.dtype(np.float64), np.dtype(np.float32)):
        raise ParameterError(f"dtype = {dtype}: expected float64 or float32")
    duration_s = sc.reference.duration_s if duration_s is None else duration_s
    if not duration_s > 0:
        raise ParameterError(f"duration_s = {duration_s!r}: expected > 0")
    Ts_ns, dt_ns, P = timing.Ts_ns, timing.dt_ns, timing.steps_per_tick
    n = int(round(duration_s * 1e9 / Ts_ns)) + 1
    B = a.size

    # ---- controller, designed once on the nominal (or design) model: its linear form --
    law = sc.with_(actuator=acts[0]).law()
    limit = float(law.limit_rad)
    form = law.form
    L, dv, M, N, E = form.L, form.d, form.M, form.N, form.E
    z = np.repeat(np.asarray(law.state(), float)[:, None], B, axis=1)    # its rest state
    NB = np.repeat(N[:, None], B, axis=1)
    E_used = bool(np.any(E))

    # ---- plant: actuator(s) and shared sensor lifted over a tick, per-run body -------
    A_lift, na, R, act_shared = _actuator_lifts(acts, P, dt_ns, Ts_ns)
    sens = RateSensor(sc.sensor)
    Ps, Gs0, Gs1, Cs, Ds = sens.step_matrices(dt_ns)
    ns = Ps.shape[0]
    S_lift = _lift_sensor(Ps, Gs0, Gs1, Cs, Ds, P)
    S_x, S_r = S_lift[:, :ns].copy(), S_lift[:, ns:].copy()
    Wb, W2 = _body_matrices(rockets, dt_ns)
    nq = Wb.shape[0] - 1

    ref = Reference(sc.reference)
    w_k = np.array([ref.value_rad(k * Ts_ns) for k in range(n)])

    # ---- state at t = 0: every block at rest, as after simulate's resets ------------
    q = np.zeros((na + R, B))          # [actuator state; ring of past commands]
    K_body = _lift_body(Wb, W2, P)
    V = np.zeros((nq + P + 1, B))      # [body x_q(t_k); deflections at t_k + j dt, j = 0..P]
    body_out = np.empty((nq + P + 1, B))   # [x_q(t_k+1); Q(1..P); pitch increment]
    rates = np.zeros((P + 1, B))       # body rates Q_0..Q_P over the tick
    xs = np.zeros((ns, B))             # sensor state
    rate, pitch, defl = np.zeros(B), np.zeros(B), np.zeros(B)
    rate_m, pitch_m = np.zeros(B), np.zeros(B)

    keep = [f for f in fields if f != "ref_rad"]
    out = {f: np.empty((B, n), dtype) for f in keep}
    buf = np.empty((len(keep), min(_CHUNK, n), B))
    prog = _Progress(progress, n)
    setup_s = time.perf_counter() - t_start
    for k in range(n):
        # 2-3: reference and the controller's command, limited to the fin limit
        w = w_k[k]
        u = L @ z
        u += dv[0] * w + dv[1] * pitch_m + dv[2] * rate_m
        total = u.sum()
        if total - total != 0.0:                             # a NaN or inf in some run
            raise ValueError(f"controller input is not finite in run(s) "
                             f"{np.flatnonzero(~np.isfinite(u))[:5].tolist()} at t = {k * timing.Ts_s:g} s")
        clamp_fin_array(u, limit)
        zn = M @ z
        zn += NB * u
        if E_used:
            zn += np.outer(E[:, 0], np.full(B, w)) + np.outer(E[:, 1], pitch_m) + np.outer(E[:, 2], rate_m)
        z = zn
        # 4: the delay line takes u(k)
        slot = k % R
        q[na + slot] = u
        # samples at t_k (as the scalar loop records them)
        c = k % _CHUNK
        now = {"pitch_rad": pitch, "rate_rad_s": rate, "pitch_meas_rad": pitch_m,
               "rate_meas_rad_s": rate_m, "command_rad": u, "deflection_rad": defl}
        for i, f in enumerate(keep):
            buf[i, c] = now[f]
        if c == _CHUNK - 1 or k == n - 1:
            for i, f in enumerate(keep):
                out[f][:, k - c:k + 1] = buf[i, :c + 1].T
        # 5: physics from t_k to t_{k+1}: actuator, body step by step, sensor
        D_lift, X_lift = A_lift[slot]
        if act_shared:
            np.matmul(D_lift, q, out=V[nq:])                 # deflections at t_k + j dt
            q[:na] = X_lift @ q
        else:
            np.einsum("ijb,jb->ib", D_lift, q, out=V[nq:])
            q[:na] = np.einsum("ijb,jb->ib", X_lift, q)
        np.einsum("ijb,jb->ib", K_body, V, out=body_out)    # body over the tick, FOH in the deflection
        V[:nq] = body_out[:nq]
        rates[1:] = body_out[nq:nq + P]
        pitch = pitch + body_out[-1]                         # pitch integrator over the tick
        defl = V[-1].copy()
        rate = body_out[nq + P - 1].copy()
        ys = S_x @ xs
        ys += S_r @ rates                                   # sensor over the tick
        xs, rate_m, pitch_m = ys[:ns], ys[ns], ys[ns + 1]
        rates[0] = rate
        prog(k + 1)

    t_s = np.arange(n) * Ts_ns * 1e-9
    res = {f: out.get(f) for f in FIELDS}
    if "ref_rad" in fields:
        res["ref_rad"] = np.broadcast_to(w_k.astype(dtype), (B, n))
    return BatchResult(t_s=t_s, **res, Ts_s=timing.Ts_s, limit_rad=limit, CLalpha_factors=a,
                       CLdelta_factors=d, controller=sc.loop.controller,
                       wall_s=time.perf_counter() - t_start, setup_s=setup_s)

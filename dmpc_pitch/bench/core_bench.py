"""Core benchmark: batch closed-loop throughput and the cost of one controller step.

Batch: ``sim.batch.simulate_batch`` on ``runs`` uniform samples of the +-40 % box of
CLalpha, CLdelta (seeded), each ``duration_s`` long at a ``physics_dt_s`` plant step.
Throughput = runs * duration / physics_dt plant steps per second of wall time.

Baseline, in the same process: python-control's ``forced_response`` on the same runs, one
run at a time, each run's closed loop written as one linear discrete system:

- the blocks discretized by ``control.c2d`` at the physics step (actuator ZOH, body and
  sensor FOH: the same coupling as the simulator), the delay Td as a shift register of
  Td/physics_dt samples, connected by ``control.interconnect``;
- at the physics step that loop is not time-invariant (the controller samples every
  Ts/physics_dt steps), so the plant chain is sampled at Ts with its input held
  (A^P, sum A^i B: exact) and closed with the controller's linear form at Ts
  (``core.linear_law``, the same for both laws);
- ``control.forced_response`` then runs the Ts-rate loop over the reference.

It has no fin limit, so it reproduces the batch exactly (to rounding) on runs where the
limit is never active; the report gives that difference and says how many runs
saturate. When ``baseline_runs < runs`` the baseline is timed on the first
``baseline_runs`` runs and its time scaled to all runs (the report says so).

Controller step: each law's ``step`` (the compiled kernel of its linear form) against
the same linear form stepped with numpy matrices, and ``DMPC.step_reference`` (eq. (19)-
(20) written with the design's matrices); best of several ``timeit`` repeats.
"""

from __future__ import annotations

import os
import time
import timeit

import control as ct
import numpy as np

from ..config.scenario import LoopParams, Scenario
from ..core.actuator import Actuator
from ..core.body_linear import body_state_space
from ..core.params import UNCERTAINTY_BOX
from ..core.reference import Reference
from ..core.sensor import RateSensor
from ..sim.batch import FIELDS, simulate_batch

#: what a Monte Carlo study keeps (metrics of pitch, fin command, pitch rate)
KEEP = ("pitch_rad", "rate_rad_s", "command_rad")
AIM_BATCH_S = 10.0           # aim: 1000 runs of 50 s at 1 ms in under 10 s
AIM_RATIO = 20.0             # ... at least 20x faster than the baseline
AIM_DMPC_STEP_US = 2.0       # ... and a DMPC step under 2 us
AIM_SCHEDULED_STEP_US = 5.0  # ... and a scheduled DMPC tick (redesign included) under 5 us
AIM_ESTIMATOR_RATIO = 2.0    # ... and the DMPC with its estimator at most 2x the plain step
SMALL_STEP_RAD = 0.01        # a step small enough that neither controller reaches the limit


# --------------------------------------------------------------------------------------
# Baseline: one run's closed loop as one linear discrete system, python-control
# --------------------------------------------------------------------------------------
def _ss(block_ss, inputs, outputs):
    return ct.ss(block_ss.A, block_ss.B, block_ss.C, block_ss.D, inputs=inputs, outputs=outputs)


def _shift_register(m: int, dt_s: float):
    """z^-m as a state space at dt_s (Td = m physics steps)."""
    if m == 0:
        return ct.ss(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[1.0]], dt_s,
                     inputs="u", outputs="v")
    A = np.eye(m, k=-1)
    B = np.eye(m, 1)
    C = np.eye(1, m, m - 1)
    return ct.ss(A, B, C, [[0.0]], dt_s, inputs="u", outputs="v")


class Baseline:
    """Shared parts built once; ``run(CLalpha_factor, CLdelta_factor)`` -> outputs at Ts."""

    OUT = ("pitch", "rate", "pitch_m", "rate_m", "u", "defl")

    def __init__(self, sc: Scenario, duration_s: float):
        self.sc = sc
        self.dt = sc.timing.dt_s
        self.Ts = sc.Ts_s
        self.P = sc.timing.steps_per_tick
        act, sens = Actuator(sc.actuator), RateSensor(sc.sensor)
        self.act = ct.c2d(_ss(act.state_space, "v", "defl"), self.dt, "zoh")
        self.sens = ct.c2d(_ss(sens.state_space, "rate", ["rate_m", "pitch_m"]), self.dt, "foh")
        self.delay = _shift_register(int(round(sc.actuator.delay_s / self.dt)), self.dt)
        A, B, C, D = sc.law().form.state_space()    # the law's linear form (core.linear_law)
        self.ctrl = ct.ss(A, B, C, D, self.Ts, inputs=["w", "pitch_m", "rate_m"], outputs="u")
        ref = Reference(sc.reference)
        n = int(round(duration_s / self.Ts)) + 1
        self.t_s = np.arange(n) * self.Ts
        self.w = np.array([ref.value_rad(int(round(t * 1e9))) for t in self.t_s])

    def closed_loop(self, a: float, d: float):
        body = ct.c2d(_ss(body_state_space(self.sc.rocket.varied(a, d)), "defl",
                          ["rate", "pitch"]), self.dt, "foh")
        chain = ct.interconnect([self.delay, self.act, body, self.sens], inplist=["u"],
                                outlist=["pitch", "rate", "pitch_m", "rate_m", "defl"])
        # the chain with its input held over a tick, sampled at Ts (exact)
        A, B = chain.A, chain.B
        AP, BP = np.eye(A.shape[0]), np.zeros_like(B)
        for _ in range(self.P):
            BP = A @ BP + B
            AP = A @ AP
        plant = ct.ss(AP, BP, chain.C, chain.D, self.Ts, inputs="u",
                      outputs=["pitch", "rate", "pitch_m", "rate_m", "defl"])
        return ct.interconnect([plant, self.ctrl], inplist=["w"], outlist=list(self.OUT),
                               check_unused=False)

    def run(self, a: float, d: float) -> dict:
        resp = ct.forced_response(self.closed_loop(a, d), T=self.t_s, U=self.w)
        return dict(zip(self.OUT, np.atleast_2d(resp.outputs), strict=True))


def _compare(batch, base_out: list[dict], limit: float) -> dict:
    """Max difference baseline - batch over the compared runs, unsaturated runs only."""
    names = dict(pitch="pitch_rad", rate="rate_rad_s", pitch_m="pitch_meas_rad",
                 rate_m="rate_meas_rad_s", u="command_rad", defl="deflection_rad")
    sat = [bool(np.any(np.abs(batch.command_rad[b]) >= limit)) for b in range(len(base_out))]
    rel = 0.0
    for b, out in enumerate(base_out):
        if sat[b]:
            continue
        for k, f in names.items():
            if getattr(batch, f) is None:
                continue
            ref = getattr(batch, f)[b]
            rel = max(rel, float(np.max(np.abs(out[k] - ref)) / max(np.max(np.abs(ref)), 1e-300)))
    return dict(compared=len(base_out), saturating=int(sum(sat)),
                max_rel_diff=rel if len(base_out) > sum(sat) else float("nan"))


# --------------------------------------------------------------------------------------
# Controller step cost
# --------------------------------------------------------------------------------------
def _best_us(stmt, number: int, repeat: int) -> float:
    """Best of ``repeat`` timings of ``number`` calls, in CPU microseconds per call.

    CPU time (not wall time) so that other processes on the shared cores do not count.
    """
    times = timeit.repeat(stmt, number=number, repeat=repeat, timer=time.process_time)
    return min(times) / number * 1e6


def _numpy_step(law):
    """The law's linear form stepped with numpy matrices: the baseline for ``law.step``."""
    f, lim = law.form, law.limit_rad
    z = np.asarray(law.state(), float)

    def step(t_ns, ref, theta, rate):
        nonlocal z
        v = np.array([ref, theta, rate])
        u = float(np.clip(f.L @ z + f.d @ v, -lim, lim))
        z = f.M @ z + f.N * u + f.E @ v
        return u
    return step


def controller_step_costs(number: int = 20000, repeat: int = 7) -> dict:
    """Microseconds per call of each controller step and of its numpy baseline."""
    sc = Scenario()
    dmpc = sc.with_(loop=LoopParams(controller="dmpc")).law()
    comp = sc.with_(loop=LoopParams(controller="compensator")).law()
    comp_np = _numpy_step(comp)
    dmpc_np = _numpy_step(dmpc)
    out = {}
    out["dmpc_step_us"] = _best_us(lambda: dmpc.step(0, 0.1, 0.02, 0.0), number, repeat)
    dmpc.restart()
    out["dmpc_step_reference_us"] = _best_us(lambda: dmpc.step_reference(0.1, 0.02),
                                             max(number // 10, 1), repeat)
    out["dmpc_numpy_us"] = _best_us(lambda: dmpc_np(0, 0.1, 0.02, 0.0), max(number // 10, 1), repeat)
    est = sc.with_(loop=LoopParams(controller="dmpc"),
                   dmpc=sc.dmpc.replace(estimator="poles", estimator_omega_rad_s=3.0)).law()
    out["dmpc_estimator_step_us"] = _best_us(lambda: est.step(0, 0.1, 0.02, 0.01), number, repeat)
    out["dmpc_plain_again_us"] = _best_us(lambda: dmpc.step(0, 0.1, 0.02, 0.0), number, repeat)
    out["compensator_step_us"] = _best_us(lambda: comp.step(0, 0.1, 0.02, 0.01), number, repeat)
    out["compensator_numpy_us"] = _best_us(lambda: comp_np(0, 0.1, 0.02, 0.01),
                                           max(number // 10, 1), repeat)
    out.update(scheduled_step_costs(number, repeat))
    out["call_overhead_us"] = _best_us(lambda: None, number, repeat)
    return out


def _flying(law, V0: float = 75.0, rho0: float = 1.225):
    """A tick of ``law`` at a flight condition that moves every tick (10 ms apart):
    ``tick()`` steps only (the point moves by the slew), ``fed()`` also takes one airspeed
    and one density sample first, as a node does between ticks."""
    state = {"k": 0}

    def fed():
        k = state["k"] = state["k"] + 1
        t = k * 10_000_000
        law.flight.airspeed(t, V0 * (1.0 + 0.5 * (k % 2)))
        law.flight.density(t, rho0 * (1.0 - 0.2 * (k % 2)))
        return law.step(t, 0.1, 0.02, 0.01)

    def tick():
        k = state["k"] = state["k"] + 1
        return law.step(k * 10_000_000, 0.1, 0.02, 0.01)
    return tick, fed


def scheduled_step_costs(number: int, repeat: int) -> dict:
    """Microseconds per tick of the scheduled laws (``core.scheduling``): the DMPC's table
    redesign (interpolation of its linear form) and step, with and without the two
    flight-condition samples; the exact redesign (scipy) per tick; the scaled compensator."""
    from ..core.flight_condition import ScheduleParams

    sp = ScheduleParams(enabled=True, max_log_rate_per_s=1e6)
    out = {}
    for kind in ("dmpc", "compensator"):
        law = Scenario(loop=LoopParams(controller=kind), schedule=sp).law()
        tick, fed = _flying(law)
        fed()
        out[f"scheduled_{kind}_step_us"] = _best_us(tick, number, repeat)
        out[f"scheduled_{kind}_tick_with_samples_us"] = _best_us(fed, number, repeat)
    exact = Scenario(schedule=sp.replace(method="exact")).law()
    _, fed = _flying(exact)
    out["scheduled_dmpc_exact_tick_us"] = _best_us(fed, max(number // 400, 5), 3)
    return out


# --------------------------------------------------------------------------------------
# The whole benchmark
# --------------------------------------------------------------------------------------
def run_core_bench(runs: int = 1000, duration_s: float = 50.0, physics_dt_s: float = 0.001,
                   baseline_runs: int = 100, controllers=("dmpc", "compensator"),
                   seed: int = 2005, step_number: int = 20000, progress=print) -> dict:
    """Run the batch, the baseline on ``baseline_runs`` of the same runs, and the step costs."""
    if runs < 1 or baseline_runs < 0 or not duration_s > 0:
        raise ValueError(f"runs = {runs}, baseline_runs = {baseline_runs}, duration_s = "
                         f"{duration_s}: expected runs >= 1, baseline_runs >= 0, duration_s > 0")
    baseline_runs = min(baseline_runs, runs)
    rng = np.random.default_rng(seed)
    a, d = rng.uniform(*UNCERTAINTY_BOX, runs), rng.uniform(*UNCERTAINTY_BOX, runs)
    steps = runs * int(round(duration_s / physics_dt_s))
    res = dict(runs=runs, duration_s=duration_s, physics_dt_s=physics_dt_s, seed=seed,
               baseline_runs=baseline_runs, plant_steps=steps,
               blas_threads=os.environ.get("OPENBLAS_NUM_THREADS", "default"), controllers={})
    for kind in controllers:
        sc = Scenario(loop=LoopParams(controller=kind),
                      timing=Scenario().timing.replace(physics_rate_hz=1.0 / physics_dt_s))
        progress(f"[core] batch {kind}: {runs} runs x {duration_s:g} s at {physics_dt_s * 1e3:g} ms ...")
        t0, c0 = time.perf_counter(), time.process_time()
        batch = simulate_batch(sc, a, d, duration_s=duration_s, fields=KEEP)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        r = dict(batch_wall_s=wall, batch_cpu_s=cpu, batch_setup_s=batch.setup_s,
                 batch_steps_per_s=steps / wall)
        if baseline_runs:
            progress(f"[core] baseline {kind}: control.forced_response on {baseline_runs} of "
                     f"the runs ...")
            t0, c0 = time.perf_counter(), time.process_time()
            base = Baseline(sc, duration_s)
            outs = []
            for b in range(baseline_runs):
                outs.append(base.run(a[b], d[b]))
                if (b + 1) % max(1, baseline_runs // 4) == 0 and b + 1 < baseline_runs:
                    progress(f"[core]   {b + 1}/{baseline_runs} baseline runs, "
                             f"{time.perf_counter() - t0:.1f} s")
            bwall, bcpu = time.perf_counter() - t0, time.process_time() - c0
            scaled = bwall * runs / baseline_runs
            r.update(baseline_wall_s=bwall, baseline_scaled_s=scaled,
                     baseline_cpu_scaled_s=bcpu * runs / baseline_runs,
                     baseline_steps_per_s=steps / scaled, ratio=scaled / wall,
                     ratio_cpu=bcpu * runs / baseline_runs / cpu,
                     **_compare(batch, outs, sc.actuator.limit_rad))
            # exactness where the limit is surely inactive: a small step on a few runs
            small = sc.with_(reference=sc.reference.replace(amplitude_rad=SMALL_STEP_RAD))
            m = min(5, runs)
            sb = simulate_batch(small, a[:m], d[:m], duration_s=duration_s)
            sbase = Baseline(small, duration_s)
            r["small_step"] = _compare(sb, [sbase.run(a[b], d[b]) for b in range(m)],
                                       sc.actuator.limit_rad)
        del batch
        if kind == controllers[0]:
            progress(f"[core] batch {kind} again, keeping every field ...")
            t0 = time.perf_counter()
            simulate_batch(sc, a, d, duration_s=duration_s)
            r["batch_all_fields_wall_s"] = time.perf_counter() - t0
        res["controllers"][kind] = r
    progress("[core] controller step costs (timeit) ...")
    res["step"] = controller_step_costs(number=step_number)
    return res


def format_report(res: dict) -> str:
    """The benchmark's printed report."""
    lines = [f"core benchmark: {res['runs']} runs x {res['duration_s']:g} s at a "
             f"{res['physics_dt_s'] * 1e3:g} ms plant step = {res['plant_steps']:.3g} plant "
             f"steps per controller (CLalpha, CLdelta uniform in [{UNCERTAINTY_BOX[0]:g}, "
             f"{UNCERTAINTY_BOX[1]:g}], seed {res['seed']}; "
             f"OPENBLAS_NUM_THREADS={res['blas_threads']})"]
    for kind, r in res["controllers"].items():
        lines.append(f"  {kind}:")
        lines.append(f"    batch      {r['batch_wall_s']:7.2f} s wall ({r['batch_cpu_s']:.2f} s CPU, "
                     f"set-up {r['batch_setup_s']:.2f} s)  {r['batch_steps_per_s']:.3g} plant steps/s"
                     f"   aim < {AIM_BATCH_S:g} s")
        if "batch_all_fields_wall_s" in r:
            lines.append(f"    batch      {r['batch_all_fields_wall_s']:7.2f} s wall keeping all "
                         f"{len(FIELDS)} fields (the line above keeps {', '.join(KEEP)})")
        if "baseline_wall_s" in r:
            scaled = "" if res["baseline_runs"] == res["runs"] else (
                f" timed on {res['baseline_runs']} runs ({r['baseline_wall_s']:.2f} s), "
                f"scaled x{res['runs'] / res['baseline_runs']:g} to {res['runs']}")
            lines.append(f"    baseline   {r['baseline_scaled_s']:7.2f} s wall "
                         f"({r['baseline_cpu_scaled_s']:.2f} s CPU)"
                         f"  {r['baseline_steps_per_s']:.3g} plant steps/s  (control.forced_response"
                         f" per run{scaled})")
            lines.append(f"    speed-up   {r['ratio']:7.1f}x wall, {r['ratio_cpu']:.1f}x CPU   "
                         f"aim >= {AIM_RATIO:g}x")
            unsat = r["compared"] - r["saturating"]
            diff = (f"max relative difference batch vs baseline {r['max_rel_diff']:.1e} on the "
                    f"{unsat} runs where the fin limit is never active" if unsat else
                    "no compared run stays off the fin limit, so no exact comparison")
            lines.append(f"    check      {diff}; {r['saturating']} of {r['compared']} compared "
                         f"runs reach the limit (the baseline ignores it there)")
            sm = r["small_step"]
            lines.append(f"    check      {SMALL_STEP_RAD:g} rad step, {sm['compared']} runs, "
                         f"{sm['saturating']} reaching the limit: max relative difference "
                         f"{sm['max_rel_diff']:.1e}")
    s = res["step"]
    lines.append("  controller step (timeit, CPU time, best of 7; call overhead "
                 f"{s['call_overhead_us']:.2f} us included):")
    ratio = s["dmpc_step_reference_us"] / s["dmpc_step_us"]
    lines.append(f"    DMPC.step           {s['dmpc_step_us']:6.2f} us   DMPC.step_reference (numpy) "
                 f"{s['dmpc_step_reference_us']:6.2f} us   ratio {ratio:.1f}x"
                 f"   aim < {AIM_DMPC_STEP_US:g} us")
    plain = min(s["dmpc_step_us"], s["dmpc_plain_again_us"])
    lines.append(f"    DMPC.step, estimator on {s['dmpc_estimator_step_us']:6.2f} us   plain (best of two "
                 f"timings) {plain:6.2f} us   ratio {s['dmpc_estimator_step_us'] / plain:.2f}x   "
                 f"aim <= {AIM_ESTIMATOR_RATIO:g}x")
    lines.append(f"    Compensator.step    {s['compensator_step_us']:6.2f} us   numpy matrix form "
                 f"          {s['compensator_numpy_us']:6.2f} us   ratio "
                 f"{s['compensator_numpy_us'] / s['compensator_step_us']:.1f}x")
    lines.append("  scheduled on the flight condition (it moves every tick; core/scheduling.py):")
    lines.append(f"    DMPC, table redesign + step  {s['scheduled_dmpc_step_us']:6.2f} us   "
                 f"{s['scheduled_dmpc_step_us'] / s['dmpc_step_us']:.1f}x the fixed DMPC.step   "
                 f"aim < {AIM_SCHEDULED_STEP_US:g} us")
    lines.append(f"      with its 2 air-data samples {s['scheduled_dmpc_tick_with_samples_us']:6.2f} us   "
                 f"exact redesign (scipy) per tick {s['scheduled_dmpc_exact_tick_us']:8.1f} us   ratio "
                 f"{s['scheduled_dmpc_exact_tick_us'] / s['scheduled_dmpc_tick_with_samples_us']:.0f}x")
    lines.append(f"    compensator, q scaling + step {s['scheduled_compensator_step_us']:6.2f} us   "
                 f"{s['scheduled_compensator_step_us'] / s['compensator_step_us']:.1f}x the fixed one; with "
                 f"samples {s['scheduled_compensator_tick_with_samples_us']:.2f} us")
    return "\n".join(lines)


def run(args) -> int:
    """Suite entry point for ``dmpc-pitch bench``."""
    quick = getattr(args, "quick", False)
    runs = args.runs if getattr(args, "runs", None) else (100 if quick else 1000)
    duration = args.duration if getattr(args, "duration", None) else (10.0 if quick else 50.0)
    base = getattr(args, "baseline_runs", None)
    base = base if base is not None else (10 if quick else 100)
    res = run_core_bench(runs=runs, duration_s=duration, baseline_runs=base,
                         step_number=2000 if quick else 20000)
    print(format_report(res), flush=True)
    return 0

"""Tuning benchmark: Monte Carlo throughput in process against a local Dask cluster.

The work is what ``dmpc-pitch tune`` verifies a design with: ``runs`` Monte Carlo runs of
the +-40 % box (``tune.uncertainty``), ``duration_s`` each, with the metrics of every run
and its linear stability (``tune.evaluate.run_chunk``), split into fixed chunks of
``CHUNK`` runs. Timed, in the same process and run:

- in process: every chunk one after the other in this process (``tune.scaleout.InProcess``);
- the serial baseline: 1 plain process (forked, no scheduler) running every chunk in one
  go. This process also hosts the Dask schedulers and clients, whose threads take the GIL
  from work run here, so "in process" understates one core; the efficiency is taken
  against the plain process (and printed against "in process" too);
- a local Dask cluster of 2 worker processes (one thread each, 127.0.0.1), the chunks as
  tasks, as ``dmpc-pitch tune`` starts it (``tune.scaleout.LEAN_WORKER_CONFIG``: no
  statistical profiler on the working thread); the cluster's start-up is timed apart and
  the workers are warmed up (package imported, then one untimed map of the same work)
  before the timed map;
- the same cluster with distributed's default worker configuration (what the lean one buys);
- the machine's own ceiling: 2 plain processes (no scheduler, no per-task traffic) each
  running half of the chunks in one go. What two cores give two processes of this work
  (shared caches and memory bandwidth, clock) bounds any scheduler's efficiency here.

Every pool runs the work once untimed first: a fresh process pays one-time costs on its
first runs (lazy imports, caches), which a long sweep pays once; the figures are the
sustained rates. Then ``ROUNDS`` rounds, each timing every pool one after the other (a
drift of the shared machine hits all alike); each figure is its best round.

Figures: runs per second of each, the speed-up and the parallel efficiency
(speed-up over the serial baseline / workers; aim >= 80 %), whether all give the same
numbers to the bit, and the
projected wall time of 1 000 000 runs for 1 to 64 workers at the measured per-worker rate
and efficiency (a projection: a larger cluster's efficiency is not measured here). The
load average is printed before and after: on a loaded machine both numbers and the
efficiency are low (label them so).
"""

from __future__ import annotations

import os
import time

import numpy as np

CHUNK = 25
ROUNDS = 3
AIM_EFFICIENCY = 0.8


def _problem(runs: int, duration_s: float):
    from ..config.scenario import Scenario
    from ..core.params import TimingParams
    from ..tune.requirements import RequirementParams
    from ..tune.search import make_problem
    from ..tune.uncertainty import UncertaintyParams, sample_set

    base = Scenario(timing=TimingParams(physics_rate_hz=400.0))
    s = sample_set(UncertaintyParams(samples=runs - 1), corners=False)
    return make_problem(base, "dmpc", s, duration_s, RequirementParams(), CHUNK)


def _time_map(pool, problem, params) -> tuple[float, dict]:
    from ..tune.search import verify

    t0 = time.perf_counter()
    _e, table = verify(pool, problem, params)
    return time.perf_counter() - t0, table


def _run_part(fn, shared, items):
    return [fn(shared, x) for x in items]


class _PlainProcesses:
    """A pool of n warmed-up plain processes, each given its share of the items as one task."""

    def __init__(self, n: int):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        self.workers = n
        self.ex = ProcessPoolExecutor(n, mp_context=multiprocessing.get_context("fork"))
        list(self.ex.map(_warm, range(n)))

    def map(self, fn, items, shared=None) -> list:
        items = list(items)
        share = -(-len(items) // self.workers)
        parts = [items[i:i + share] for i in range(0, len(items), share)]
        futs = [self.ex.submit(_run_part, fn, shared, part) for part in parts]
        return [r for f in futs for r in f.result()]

    def close(self) -> None:
        self.ex.shutdown()


def _warm(_i) -> bool:
    import dmpc_pitch.tune.evaluate  # noqa: F401

    return True


def run(args) -> int:
    from ..tune.scaleout import DaskPool, InProcess, quiet_shutdown
    from ..tune.search import base_params

    runs = args.runs or (40 if args.quick else 400)
    duration = args.duration or (6.0 if args.quick else 20.0)
    workers = 2
    load0 = os.getloadavg()
    problem = _problem(runs, duration)
    params = dict(base_params(problem.base, "dmpc"), Tr_s=0.5)
    print(f"  work: {runs} Monte Carlo runs x {duration:g} s (physics 400 Hz), chunks of {CHUNK} "
          f"({len(problem.chunks)} tasks); load average {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f} "
          f"on {os.cpu_count()} cores", flush=True)
    t0 = time.perf_counter()
    pools = {"in process": InProcess(), "1 process": _PlainProcesses(1)}
    try:
        pools["Dask"] = DaskPool(workers=workers)
        pools["Dask"].warm_up()
        t_start = time.perf_counter() - t0
        pools["Dask, defaults"] = DaskPool(workers=workers, lean=False)
        pools["Dask, defaults"].warm_up()
        pools["2 processes"] = _PlainProcesses(2)
        for pool in pools.values():              # untimed: one-time costs of fresh processes
            _time_map(pool, problem, params)
        times: dict[str, list[float]] = {k: [] for k in pools}
        tables = {}
        for r in range(ROUNDS):                  # interleaved: a drift hits all three alike
            for name, pool in pools.items():
                t, tables[name] = _time_map(pool, problem, params)
                times[name].append(t)
            print(f"  round {r + 1}/{ROUNDS}: " + ", ".join(f"{k} {v[-1]:.2f} s" for k, v in times.items()),
                  flush=True)
    finally:
        quiet_shutdown()        # the clusters' own closing chatter
        for pool in pools.values():
            pool.close()
    best = {k: min(v) for k, v in times.items()}
    rate_in, rate_one, rate_dask, rate_two, rate_def = (
        runs / best[k] for k in ("in process", "1 process", "Dask", "2 processes", "Dask, defaults"))
    speedup = rate_dask / rate_one
    eff = speedup / workers
    eff_two = rate_two / rate_one / 2
    table_in = tables["in process"]
    same = all(np.array_equal(table_in[k], tables[name][k], equal_nan=True)
               for name in ("1 process", "Dask", "Dask, defaults", "2 processes") for k in table_in)
    load1 = os.getloadavg()
    print(f"  best of {ROUNDS} (the sustained rate of each; the spread is the machine's):")
    print(f"  in process:        {best['in process']:6.2f} s  {rate_in:8.1f} runs/s  (beside this "
          "process's Dask schedulers)")
    print(f"  1 plain process:   {best['1 process']:6.2f} s  {rate_one:8.1f} runs/s  (the serial baseline)")
    print(f"  Dask, {workers} workers:   {best['Dask']:6.2f} s  {rate_dask:8.1f} runs/s  (cluster start-up "
          f"and warm-up {t_start:.1f} s, not counted)")
    print(f"  Dask, defaults:    {best['Dask, defaults']:6.2f} s  {rate_def:8.1f} runs/s  (distributed's "
          f"default worker configuration: parallel efficiency {100 * rate_def / rate_one / workers:.1f} %)")
    print(f"  2 plain processes: {best['2 processes']:6.2f} s  {rate_two:8.1f} runs/s  (half the chunks "
          "each, no scheduler: the machine's ceiling)")
    print(f"  speed-up {speedup:.2f}x, parallel efficiency {100 * eff:.1f} % (aim >= "
          f"{100 * AIM_EFFICIENCY:.0f} %): {'met' if eff >= AIM_EFFICIENCY else 'NOT met'}; "
          f"the 2 plain processes {100 * eff_two:.0f} %, so Dask reaches {100 * eff / eff_two:.0f} % "
          "of what this machine gives two processes; against in process "
          f"{100 * rate_dask / rate_in / workers:.1f} %")
    print(f"  same results to the bit in process, in the plain processes and on both Dask clusters: "
          f"{'yes' if same else 'NO'}")
    print("  projected wall time of 1 000 000 runs (measured per-worker rate x workers x measured "
          "efficiency):")
    for w in (1, 2, 4, 8, 16, 32, 64):
        e = 1.0 if w == 1 else eff
        t = 1e6 / (rate_one * w * e)
        print(f"    {w:3d} worker(s): {t:9.0f} s = {t / 3600:6.2f} h")
    print(f"  load average after: {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}"
          + ("  (loaded machine: figures are low)" if max(load0[0], load1[0]) > 0.5 * (os.cpu_count() or 1)
             else ""))
    return 0 if same else 1

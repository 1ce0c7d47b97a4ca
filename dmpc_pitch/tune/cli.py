"""``dmpc-pitch tune``: robust tuning of both controllers for the rocket of the params files.

    dmpc-pitch tune                                   # the paper's rocket, +-40 % box, both
    dmpc-pitch tune --config my_rocket.yaml --controller dmpc --samples 200
    dmpc-pitch tune --rho-factor 0.5 1.0 --extra-delay-s 0 0.01 --min-phase-margin-deg 45
    dmpc-pitch tune --scheduler tcp://127.0.0.1:8786  # an existing Dask cluster

Every option of the uncertainty set, the requirements and the search is a described
parameter (``--help`` lists them with unit and range; docs/tuning.md explains them). The
results: ``<out>/dmpc_tuned.yaml``, ``<out>/compensator_tuned.yaml`` (params files for
``dmpc-pitch run --config``), ``<out>/tuning.json`` and the report (``--report``, default
``<out>/tuning.md``, plots in ``figures/`` beside it). Ctrl-C stops the search and writes
what was found so far. Exit status: 0 (a design meets the requirements for every
controller tuned), 1 (some controller has none: the best found is written, marked so),
2 (bad input: one line), 130 (interrupted).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from pathlib import Path

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from ..core.params import ParameterError, range_text  # noqa: E402
from .requirements import RequirementParams  # noqa: E402
from .scaleout import quiet_on_sigint, quiet_shutdown  # noqa: E402
from .search import SearchParams  # noqa: E402
from .uncertainty import UncertaintyParams  # noqa: E402

GROUPS = (("uncertainty set", UncertaintyParams), ("requirements", RequirementParams),
          ("search", SearchParams))
KINDS = ("dmpc", "compensator")


def _option(name: str) -> str:
    return "--" + name.replace("_", "-")


def check_scheduler_address(address: str) -> None:
    """--scheduler: ``[PROTOCOL://]HOST:PORT``; ValueError naming it otherwise."""
    import re

    m = re.fullmatch(r"(?:(?:tcp|tls|ws|wss|ucx)://)?([^\s/:\[\]]+|\[[0-9a-fA-F:]+\]):(\d{1,5})", address)
    if not m or not 0 < int(m.group(2)) < 65536:
        raise ValueError(f"--scheduler {address!r}: expected a Dask scheduler address "
                         f"tcp://HOST:PORT (e.g. tcp://127.0.0.1:8786)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", action="append", default=[], metavar="FILE",
                        help="params file(s) with the rocket model and the loop, as for dmpc-pitch run "
                             "(layered on <controller>_nominal.yaml; a bare name is looked up in config/)")
    parser.add_argument("--controller", choices=(*KINDS, "both"), default="both",
                        help="which controller to tune (default both)")
    parser.add_argument("--compare", action="append", default=[], metavar="FILE",
                        help="a params file whose design (its controller section) is verified on the "
                             "whole set and shown beside the tuned one (repeatable)")
    parser.add_argument("--out", default="out/tune", metavar="DIR",
                        help="where the tuned params files and tuning.json go (default out/tune)")
    parser.add_argument("--report", default=None, metavar="FILE.md",
                        help="the report (default <out>/tuning.md; plots in figures/ beside it)")
    parser.add_argument("--json", default=None, metavar="FILE",
                        help="every evaluated design and the chosen ones (default <out>/tuning.json)")
    parser.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                        help="an existing Dask scheduler (default: a local cluster on 127.0.0.1)")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="worker processes of the local cluster (default: one per core)")
    parser.add_argument("--in-process", action="store_true", help="no Dask: every task in this process")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    for title, cls in GROUPS:
        g = parser.add_argument_group(title)
        for f in dataclasses.fields(cls):
            m = f.metadata
            text = f"{m['doc']} [{range_text(f)}; default {_fmt(f.default)}]".replace("%", "%%")
            if isinstance(f.default, tuple):
                g.add_argument(_option(f.name), nargs=2, type=float, metavar=("LOW", "HIGH"),
                               default=None, dest=f.name, help=text)
            elif isinstance(f.default, bool):
                g.add_argument(_option(f.name), choices=("true", "false"), default=None, dest=f.name,
                               help=text)
            elif m["choices"]:
                g.add_argument(_option(f.name), choices=m["choices"], default=None, dest=f.name, help=text)
            else:
                g.add_argument(_option(f.name), type=type(f.default), default=None, dest=f.name, help=text)


def _fmt(v) -> str:
    return " ".join(f"{x:g}" for x in v) if isinstance(v, tuple) else str(v).lower() \
        if isinstance(v, bool) else f"{v:g}" if isinstance(v, float) else str(v)


def params_of(args, cls):
    """The described parameter set of the options given (the others at their defaults)."""
    vals = {}
    for f in dataclasses.fields(cls):
        v = getattr(args, f.name, None)
        if v is None:
            continue
        if isinstance(f.default, bool):
            v = v == "true"
        vals[f.name] = tuple(v) if isinstance(v, list) else v
    return cls.from_dict(vals)


# --------------------------------------------------------------------------------------
# Input: the loop of the files, checked
# --------------------------------------------------------------------------------------
def loop_files(config: list[str], kind: str) -> list[Path]:
    from ..config.kinds import DEFAULT_CONFIG
    from ..config.paths import resolve_config

    user = [resolve_config(c) for c in config]
    nominal = resolve_config(DEFAULT_CONFIG[kind])
    return [nominal] + [f for f in user if f != nominal]


def base_scenario(files, kind: str):
    from ..config.build import scenario_from_configs
    from ..config.kinds import CONTROLLER_NODE
    from ..config.loading import loop_configs

    sc = scenario_from_configs(loop_configs(files, kind), CONTROLLER_NODE[kind])
    if sc.loop.body != "linear":
        raise ParameterError("body = nonlinear: the tuner runs the batch simulator, linear body only "
                             "(eq. (9)-(10)); set plant body: linear")
    if sc.dmpc_design is not None:
        raise ParameterError("explicit_gains = true: the tuner designs the DMPC's gains; set "
                             "explicit_gains: false")
    return sc


def check_inputs(base, kinds, unc, req, sp) -> None:
    """One ParameterError line for input that cannot work (before any search)."""
    from ..core.decomposition import DecompositionError
    from ..core.dmpc import DMPCDesignError
    from ..repro.studies import SS_WINDOW_S
    from .search import design_scenario
    from .uncertainty import plants, sample_set

    duration = base.reference.duration_s
    if req.all_settled and duration <= SS_WINDOW_S:
        raise ParameterError(f"reference duration_s = {duration:g} s: 'every run settled' needs runs "
                             f"longer than the {SS_WINDOW_S:g} s settled window")
    if base.reference.kind != "step":
        raise ParameterError(f"reference kind = {base.reference.kind!r}: the tuner's metrics are those "
                             "of a step (reference kind: step)")
    plants(sample_set(unc, samples=min(unc.samples, 64)), base.rocket, base.actuator, base.timing.dt_s)
    if "dmpc" in kinds:
        import itertools

        from .search import base_params, space_of

        for H in sp.H:                                  # the files' own design model, then the box's
            p = dict(base_params(base, "dmpc"), H=int(round(H)))
            try:
                design_scenario(base, "dmpc", p).law()
            except (DMPCDesignError, DecompositionError, ParameterError) as exc:
                raise ParameterError(f"DMPC design model of the files, H = {int(round(H))}: {exc}") from None
        space = space_of("dmpc", sp, base.Ts_s, base)
        lo, hi = np.array(space.bounds).T
        for a, d, rf, uf, H in itertools.product(sp.design_CLalpha_factor, sp.design_CLdelta_factor,
                                                 sp.design_rho_factor, sp.design_u_factor, sp.H):
            p = space.params(np.clip([lo[0], H, a, d, rf, uf, lo[6], hi[7], lo[8]], lo, hi))
            try:
                design_scenario(base, "dmpc", p).law()
            except (DMPCDesignError, DecompositionError, ParameterError) as exc:
                raise ParameterError(f"DMPC design model at CLalpha x{a:g}, CLdelta x{d:g}, rho x{rf:g}, "
                                     f"airspeed x{uf:g}, H = {int(H)}: {exc}") from None


# --------------------------------------------------------------------------------------
# The run
# --------------------------------------------------------------------------------------
def run(args) -> int:
    from .scaleout import open_pool

    t0 = time.perf_counter()
    kinds = KINDS if args.controller == "both" else (args.controller,)

    def progress(text: str) -> None:
        if not args.quiet:
            print(f"[tune {time.perf_counter() - t0:6.0f} s] {text}", flush=True)

    try:
        unc, req, sp = (params_of(args, cls) for _t, cls in GROUPS)
        if args.workers is not None and args.workers < 1:
            raise ParameterError(f"--workers {args.workers}: expected at least 1")
        files = {k: loop_files(args.config, k) for k in kinds}
        bases = {k: base_scenario(files[k], k) for k in kinds}
        for k in kinds:
            check_inputs(bases[k], (k,), unc, req, sp)
        compare = compare_designs(args.compare, kinds)
        if args.scheduler is not None:
            check_scheduler_address(args.scheduler)
    except (ParameterError, FileNotFoundError, ValueError) as exc:
        print(f"dmpc-pitch tune: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    report_path = Path(args.report) if args.report else out / "tuning.md"
    results, status = {}, 0
    pool = None
    try:
        with quiet_on_sigint():
            pool = open_pool(args.scheduler, args.workers, args.in_process)
            progress(f"pool: {pool.description}")
            status = _tune_all(pool, kinds, bases, unc, req, sp, progress, results, compare)
    except KeyboardInterrupt:
        status = 130
        progress("interrupted: writing what was found so far")
    except (OSError, ValueError) as exc:          # distributed: unreachable, refused, bad address
        where = f"the Dask scheduler {args.scheduler}" if args.scheduler else "the local Dask cluster"
        print(f"dmpc-pitch tune: cannot use {where}: {str(exc).splitlines()[0] if str(exc) else exc!r}",
              file=sys.stderr)
        return 2
    finally:
        if pool is not None:
            # the work is over (done or interrupted anywhere: in a gather, between two, in
            # the optimiser): what the cluster's internals log while they stop is noise
            quiet_shutdown()
            try:
                pool.close()
            except Exception:        # noqa: BLE001 - closing after an interrupt: best effort
                pass
    if not results:
        print("dmpc-pitch tune: interrupted before any design was evaluated; nothing written",
              file=sys.stderr)
        return 130
    if any(r["history"].interrupted for r in results.values()):
        status = 130
    return _write(args, files, results, unc, req, sp, out, report_path, pool, time.perf_counter() - t0,
                  status, progress)


def compare_designs(paths: list[str], kinds) -> dict[str, list[tuple[str, dict]]]:
    """kind -> [(file name, design parameters)] of the ``--compare`` files: each names the
    controller whose section it has (ParameterError for a file that configures none of ``kinds``)."""
    import yaml

    from ..config.kinds import CONTROLLER_NODE
    from ..config.paths import resolve_config
    from .search import base_params

    out: dict[str, list[tuple[str, dict]]] = {}
    for p in paths:
        path = resolve_config(p)
        doc = yaml.safe_load(path.read_text()) or {}
        found = [k for k in kinds if CONTROLLER_NODE[k] in doc]
        if not found:
            raise ParameterError(f"--compare {p}: expected a params file with a section for "
                                 + " or ".join(CONTROLLER_NODE[k] for k in kinds))
        for k in found:
            sc = base_scenario(loop_files([str(path)], k), k)
            out.setdefault(k, []).append((path.name, base_params(sc, k)))
    return out


def _tune_all(pool, kinds, bases, unc, req, sp, progress, results, compare=None) -> int:
    from .search import base_params, make_problem, tune_controller, verify
    from .uncertainty import sample_set

    full_set = sample_set(unc)
    status = 0
    for k in kinds:
        base = bases[k]
        duration = base.reference.duration_s
        progress(f"{k}: the files' design on the whole set ({len(full_set)} runs x {duration:g} s)")
        full = make_problem(base, k, full_set, duration, req, sp.chunk_runs)
        paper, paper_table = verify(pool, full, base_params(base, k), stage="files")
        results[k] = dict(base=base, paper=paper, paper_table=paper_table, history=None, compare=[])
        for name, params in (compare or {}).get(k, []):
            ev, _ = verify(pool, full, params, stage="compare")
            results[k]["compare"].append((name, ev))
            progress(f"{k}: {name} on the whole set: {'feasible' if ev.feasible else 'NOT feasible'}, "
                     f"worst settling {ev.summary.worst_settling_s:.2f} s")
        h = tune_controller(pool, base, k, unc, req, sp, duration, progress, full_set=full_set)
        results[k]["history"] = h
        ok = h.chosen is not None and h.chosen.feasible and h.chosen.stage == "verify"
        progress(f"{k}: {'chosen' if ok else 'NO design meets the requirements; best found'}: "
                 f"{h.chosen.params if h.chosen else None}")
        if not ok:
            status = 1
        if h.interrupted:
            raise KeyboardInterrupt
    return status


def _write(args, files, results, unc, req, sp, out, report_path, pool, wall_s, status, progress) -> int:
    from .output import write_tuned
    from .report import write_report

    out.mkdir(parents=True, exist_ok=True)
    command = "dmpc-pitch tune " + " ".join(sys.argv[2:] if sys.argv[1:2] == ["tune"] else sys.argv[1:])
    for k, r in results.items():
        h = r["history"]
        if h is None or h.chosen is None:
            continue
        e = h.chosen
        ok = e.feasible and e.stage == "verify"
        s = e.summary
        head = [f"{k} tuned by `{command.strip()}` (docs/tuning.md).",
                ("Meets the requirements" if ok else "DOES NOT meet the requirements (best found)") +
                (f" over {s.runs} runs of the uncertainty set:" if e.stage == "verify" else
                 f" over the {s.runs} runs of the search set only (interrupted before it was verified on "
                 f"the whole uncertainty set):") +
                f" {s.settled} settled, worst 2 % settling "
                f"{_num(s.worst_settling_s)} s, overshoot {_num(s.worst_overshoot_pct)} %, min gain "
                f"margin {_num(s.min_gain_margin)}, phase {_num(s.min_phase_margin_deg)} deg, delay "
                f"{_num(s.min_delay_margin_s)} s.",
                "Use: dmpc-pitch run --config <this>; "
                "ros2 run dmpc_pitch <node> --ros-args --params-file <this>"]
        path = write_tuned(out / f"{k}_tuned.yaml", files[k], k, e.params, head)
        progress(f"wrote {path}")
    data = {k: dict(paper=r["paper"].as_dict(),
                    chosen=r["history"].chosen.as_dict() if r["history"] and r["history"].chosen else None,
                    evaluations=[e.as_dict() for e in r["history"].evaluations] if r["history"] else [],
                    verified=[e.as_dict() for e in r["history"].verified] if r["history"] else [],
                    compared={name: e.as_dict() for name, e in r.get("compare", [])},
                    interrupted=bool(r["history"].interrupted) if r["history"] else True)
            for k, r in results.items()}
    json_path = Path(args.json) if args.json else out / "tuning.json"
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(dict(command=command.strip(), uncertainty=unc.to_dict(),
                                         requirements=req.to_dict(), search=sp.to_dict(), results=data),
                                    default=_json, indent=1))
    progress(f"wrote {json_path}")
    write_report(report_path, results, unc, req, sp, command.strip(), pool.description if pool else "",
                 wall_s, interrupted=status == 130)
    progress(f"wrote {report_path}")
    if status == 1:
        bad = [k for k, r in results.items() if not (r["history"].chosen and r["history"].chosen.feasible)]
        print(f"dmpc-pitch tune: no design of the {', '.join(bad)} meets the requirements over the set; "
              f"the best found is written (see {report_path})", file=sys.stderr)
    return status


def _num(x) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.3g}"


def _json(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def main(argv: list[str] | None = None) -> int:
    """``python -m dmpc_pitch.tune.cli``: the parser of ``dmpc-pitch tune``."""
    parser = argparse.ArgumentParser(prog="dmpc-pitch tune", description=__doc__.splitlines()[0])
    add_arguments(parser)
    return int(run(parser.parse_args(sys.argv[1:] if argv is None else argv)) or 0)


if __name__ == "__main__":
    sys.exit(main())

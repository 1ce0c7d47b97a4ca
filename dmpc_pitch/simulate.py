"""``dmpc-pitch simulate``: one offline closed-loop run (no ROS), metrics and optional plot.

    dmpc-pitch simulate --controller compensator --CLalpha-factor 0.6 --plot out/sim.png
    dmpc-pitch simulate --config config/dmpc_tuned.yaml     # a params file, as dmpc-pitch run takes

With ``--config`` or ``--param NODE:NAME:=VALUE`` (on ``<controller>_nominal.yaml`` when no
``--config`` is given, as ``dmpc-pitch run``) the run is the offline loop the node graph
reproduces for those files (``config.build.scenario_from_configs``: the files' physics
rate, 400 Hz by default); without either, the paper's defaults at a 1 ms physics step.
The factor, density and Tr options apply on top of either.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from .analysis import metrics
from .config.scenario import LoopParams, Scenario
from .core.params import ParameterError
from .core.reference import ReferenceParams
from .sim.closed_loop import simulate


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--controller", choices=("dmpc", "compensator"), default=None,
                        help="default: the one the --config files configure, else dmpc")
    parser.add_argument("--config", action="append", default=[], metavar="FILE",
                        help="params file(s) as for dmpc-pitch run (a bare name is looked up in config/)")
    parser.add_argument("--param", action="append", default=[], metavar="NODE:NAME:=VALUE",
                        help="override one node's parameter, as for dmpc-pitch run (on the --config "
                             "files, else on <controller>_nominal.yaml)")
    parser.add_argument("--body", choices=("linear", "nonlinear"), default=None, help="default linear")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="run length [s] (default: the reference profile's, 50 s)")
    parser.add_argument("--step", type=float, default=None, metavar="RAD",
                        help="pitch step [rad] (default 0.1; not with --config)")
    parser.add_argument("--physics-dt", type=float, default=None, metavar="S",
                        help="physics step [s] (default 0.001, or the files' physics rate)")
    parser.add_argument("--imu-rate", type=float, default=None, metavar="HZ",
                        help="run the controller node's path (telemetry at this rate through the "
                             "supervisor, sim.supervised); the physics step must divide its period")
    parser.add_argument("--CLalpha-factor", type=float, default=1.0, help="plant CLalpha factor")
    parser.add_argument("--CLdelta-factor", type=float, default=1.0, help="plant CLdelta factor")
    parser.add_argument("--rho", type=float, default=None, metavar="KG_M3", help="air density")
    parser.add_argument("--Tr", type=float, default=None, metavar="S", help="DMPC reference-model time")
    parser.add_argument("--csv", metavar="FILE", help="write the samples as CSV")
    parser.add_argument("--plot", metavar="PNG", help="write pitch and fin command plots")


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """The Scenario of the options (ParameterError / FileNotFoundError on bad input)."""
    configs = list(args.config)
    if args.param and not configs:          # as dmpc-pitch run: on the law's nominal params file
        configs = [f"{args.controller or 'dmpc'}_nominal.yaml"]
    if configs:
        from .config.build import scenario_from_configs
        from .config.kinds import CONTROLLER_NODE
        from .config.loading import choose_law, loop_configs, parse_param_option
        from .config.paths import resolve_config

        files = [resolve_config(c) for c in configs]
        law = choose_law(files, args.controller)
        overrides: dict = {}
        for text in args.param:
            node, name, value = parse_param_option(text)
            overrides.setdefault(node, {})[name] = value
        sc = scenario_from_configs(loop_configs(files, law, overrides), CONTROLLER_NODE[law])
        if args.step is not None:
            raise ParameterError("--step: with --config or --param the reference is the params "
                                 "files' (--param reference:amplitude_rad:=X)")
    else:
        sc = Scenario(reference=ReferenceParams(amplitude_rad=0.1 if args.step is None else args.step),
                      loop=LoopParams(controller=args.controller or "dmpc"))
    if args.body is not None:
        sc = sc.with_(loop=sc.loop.replace(body=args.body))
    if args.physics_dt is not None:
        sc = sc.with_(timing=sc.timing.replace(physics_rate_hz=1.0 / args.physics_dt))
    design_rocket = sc.nominal_design_rocket()
    if args.rho is not None:
        design_rocket = design_rocket.replace(rho_kg_m3=args.rho)
        sc = sc.with_(rocket=sc.rocket.replace(rho_kg_m3=args.rho))
    if args.CLalpha_factor != 1.0 or args.CLdelta_factor != 1.0:
        sc = sc.with_(rocket=sc.rocket.varied(args.CLalpha_factor, args.CLdelta_factor))
    sc = sc.with_(design_rocket=design_rocket)
    if args.Tr is not None:
        sc = sc.with_(dmpc=sc.dmpc.replace(Tr_s=args.Tr))
    if args.duration is not None:
        sc = sc.with_(reference=sc.reference.replace(duration_s=args.duration))
    return sc


def run(args: argparse.Namespace) -> int:
    sup = None
    try:
        sc = scenario_from_args(args)
        if args.imu_rate is None:
            r = simulate(sc)
        else:
            from .sim.supervised import simulate_supervised

            r, sup = simulate_supervised(sc, args.imu_rate)
    except (ParameterError, ValueError, FileNotFoundError) as exc:
        print(f"dmpc-pitch simulate: {exc}", file=sys.stderr)
        return 2
    amplitude = sc.reference.amplitude_rad
    step = metrics.step_metrics(r.t_s, r.pitch_rad, amplitude)
    fins = metrics.fin_metrics(r.t_s, r.command_rad, r.limit_rad)
    osc = metrics.oscillation_energy(r.t_s, r.rate_rad_s)
    given = [*(f"--config {c}" for c in args.config), *(f"--param {t}" for t in args.param),
             *([f"Tr = {args.Tr:g} s"] if args.Tr is not None else []),
             *([f"rho = {args.rho:g} kg/m3"] if args.rho is not None else [])]
    print(f"{sc.loop.controller}, {sc.loop.body} body, CLalpha x{sc.rocket.CLalpha_factor:g}, "
          f"CLdelta x{sc.rocket.CLdelta_factor:g}, {r.t_s[-1]:g} s at {sc.timing.dt_s * 1e3:g} ms"
          + (f" ({'; '.join(given)})" if given else ""))
    for k, v in {**step, **fins}.items():
        print(f"  {k:28s} {v:.6g}")
    label = f"rate energy > {metrics.OSCILLATION_CUTOFF_HZ:g} Hz"
    print(f"  {label:28s} {osc:.6g}")
    if sup is not None:
        h = sup.health()
        c = sup.counts
        print(f"  telemetry {args.imu_rate:g} Hz: law ticks {c['law_ticks']}, held {c['held_ticks']}, "
              f"samples between ticks {c['between_ticks']}, failsafe ticks {c['failsafe_ticks']}; "
              f"health {h.level_name}: {h.message}")
    if args.csv:
        cols = r.as_dict()
        np.savetxt(args.csv, np.column_stack(list(cols.values())), delimiter=",",
                   header=",".join(cols), comments="")
        print(f"wrote {args.csv}")
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
        ax[0].plot(r.t_s, r.ref_rad, "k--", lw=0.8, label="reference")
        ax[0].plot(r.t_s, r.pitch_rad, label="pitch (true)")
        ax[0].set_ylabel("pitch [rad]")
        ax[0].legend()
        ax[1].plot(r.t_s, r.command_rad, label="fin command")
        ax[1].plot(r.t_s, r.deflection_rad, lw=0.8, label="deflection")
        for s in (-1, 1):
            ax[1].axhline(s * r.limit_rad, color="r", lw=0.6, ls=":")
        ax[1].set_ylabel("fin [rad]")
        ax[1].set_xlabel("t [s]")
        ax[1].legend()
        fig.tight_layout()
        fig.savefig(args.plot, dpi=90)
        print(f"wrote {args.plot}")
    return 0

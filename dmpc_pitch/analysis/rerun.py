"""``dmpc-pitch rerun``: what would this controller have done on that flight? (open loop)

    dmpc-pitch rerun bags/sample_dmpc.mcap                      # the recorded configuration
    dmpc-pitch rerun bags/sample_dmpc.mcap --controller compensator
    dmpc-pitch rerun bags/sample_dmpc.mcap --param Tr_s:=3.0 -o out/rerun_tr3

Feeds a recording's telemetry (each Imu sample: its stamp, the pitch from the
orientation and the rate, REP-103 signs undone) and the reference into a controller built
from the core blocks, exactly as the controller node builds it (the same YAML files and
``NAME:=VALUE`` overrides of the controller node, ``config.build``), and compares its commands
with the recorded /fin/command, sample by sample. No ROS. It is open loop: the recorded
pitch does not respond to the re-run's commands, so the comparison says what the
controller would have commanded on the recorded states, not how the flight would have
gone. The law runs without the node's Supervisor (telemetry checks, watchdog): on a clean
recording these pass every sample through unchanged.

Pairing: the recorded command of Imu sample k is the first command whose time is at or
after the sample's stamp and before the next one (sample times in a sim-time recording,
send times in real time); the reference is the one in force then.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from ..config.kinds import CONTROLLER_NODE, DEFAULT_CONFIG
from .log import LogError, read_log, recording_files, signal
from .report import AnalysisOptions, sample_times


def build(controller: str, config: list[str] | None, params: dict):
    """(law, Scenario) of a controller node's configuration, as the node builds it."""
    from ..config.build import law_from_config, scenario_from_configs
    from ..config.loading import loop_configs
    from ..config.paths import resolve_config
    from ..core.params import ParameterError

    exe = CONTROLLER_NODE[controller]
    try:
        files = [resolve_config(c) for c in (config or [DEFAULT_CONFIG[controller]])]
        cfgs = loop_configs(files, controller, {exe: params} if params else None)
        sc = scenario_from_configs(cfgs, exe)
        law = law_from_config(cfgs[exe])
    except (ParameterError, OSError, ValueError) as exc:
        raise LogError(str(exc)) from None
    return law, sc


def recorded_controller(path: Path) -> str | None:
    """'dmpc' or 'compensator' from the recording's /diagnostics status names, if any."""
    from mcap.reader import make_reader
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    with open(recording_files(path)[0], "rb") as f:
        for _s, _ch, m in make_reader(f).iter_messages(topics=["/diagnostics"]):
            for st in ts.deserialize_cdr(m.data, "diagnostic_msgs/msg/DiagnosticArray").status:
                if st.name.startswith("compensator"):
                    return "compensator"
                if st.name.startswith("controller"):
                    return "dmpc"
            break
    return None


def rerun(path: Path | str, controller: str | None = None, config: list[str] | None = None,
          params: dict | None = None, imu: str = "/imu", reference: str = "/pitch/reference:data",
          command: str = "/fin/command:data") -> tuple[dict, dict]:
    """``(numbers, arrays)`` of the open-loop re-run (see module doc)."""
    from . import metrics

    path = Path(path)
    ref_topic, cmd_topic = reference.partition(":")[0], command.partition(":")[0]
    log = read_log(path, {imu: (), ref_topic: (), cmd_topic: (), "/pitch/true": ()})
    guessed = recorded_controller(path)
    controller = controller or guessed
    if controller is None:       # re-running the other law would "differ" by whole commands
        raise LogError(f"{path.name}: cannot tell which controller flew it (no /diagnostics report "
                       "in it, e.g. a recording cut before the first one): give --controller dmpc "
                       "or --controller compensator")
    if controller not in CONTROLLER_NODE:
        raise LogError(f"controller = {controller!r}: expected 'dmpc' or 'compensator'")
    law, sc = build(controller, config, dict(params or {}))
    t_imu, pitch = signal(log, f"{imu}:pitch")
    _, rate = signal(log, f"{imu}:rate")
    o = AnalysisOptions(imu=imu)
    t_ref, w = signal(log, reference)
    seq_t = sample_times(log, ref_topic, o)
    t_ref = seq_t if seq_t is not None else t_ref
    t_cmd, u_rec = signal(log, command)
    seq_t = sample_times(log, cmd_topic, o)
    t_cmd = seq_t if seq_t is not None else t_cmd
    order = np.argsort(t_imu, kind="stable")
    t_imu, pitch, rate = t_imu[order], pitch[order], rate[order]
    order = np.argsort(t_ref, kind="stable")
    t_ref, w = t_ref[order], w[order]
    order = np.argsort(t_cmd, kind="stable")
    t_cmd, u_rec = t_cmd[order], u_rec[order]
    # the recorded command of each sample: first command in [t_k, t_{k+1})
    j = np.searchsorted(t_cmd, t_imu, side="left")
    nxt = np.append(t_imu[1:], np.iinfo(np.int64).max)
    has = (j < t_cmd.size) & (t_cmd[np.minimum(j, t_cmd.size - 1)] < nxt)
    u_new = np.empty(t_imu.size)
    w_k = np.empty(t_imu.size)
    t_used = np.where(has, t_cmd[np.minimum(j, t_cmd.size - 1)], t_imu)     # when it was computed
    i_ref = np.searchsorted(t_ref, t_used, side="right") - 1
    for k in range(t_imu.size):
        w_k[k] = w[i_ref[k]] if i_ref[k] >= 0 else 0.0
        u_new[k] = law.step(int(t_imu[k]), float(w_k[k]), float(pitch[k]), float(rate[k]))
    u_old = np.where(has, u_rec[np.minimum(j, u_rec.size - 1)], np.nan)
    d = (u_new - u_old)[has]
    t_s = (t_imu - t_imu[0]) / 1e9
    limit = sc.actuator.limit_rad
    num = dict(file=str(path), controller=controller, recorded_controller=guessed,
               config=config or ["<controller>_nominal.yaml"], params=dict(params or {}),
               samples=int(t_imu.size), paired=int(np.count_nonzero(has)),
               diff_rms_rad=float(np.sqrt(np.mean(d * d))) if d.size else None,
               diff_max_abs_rad=float(np.max(np.abs(d))) if d.size else None,
               rerun_fin=metrics.fin_metrics(t_s, u_new, limit),
               recorded_fin=metrics.fin_metrics(t_s[has], u_old[has], limit) if d.size > 1 else None,
               limit_rad=limit)
    return num, dict(t_s=t_s, recorded=u_old, rerun=u_new, reference=w_k, pitch=pitch)


def plot(num: dict, arr: dict, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True, height_ratios=(3, 1.3))
    t = arr["t_s"]
    axs[0].step(t, arr["recorded"], where="post", lw=1.0, label="recorded /fin/command")
    axs[0].step(t, arr["rerun"], where="post", lw=1.0, ls="--", label=f"re-run: {num['controller']}")
    for s in (1, -1):
        axs[0].axhline(s * num["limit_rad"], color="r", ls=":", lw=0.8)
    axs[0].set(ylabel="fin command [rad]", title=f"Open-loop re-run of {Path(num['file']).name}")
    axs[0].legend(fontsize=8)
    axs[1].plot(t, arr["rerun"] - arr["recorded"], lw=0.8, color="k")
    axs[1].set(xlabel="t [s]", ylabel="re-run - recorded [rad]")
    for ax in axs:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


def _params(items: list[str]) -> dict:
    from ..config.sources import parse_value

    out = {}
    for it in items or []:
        name, sep, value = it.partition(":=")
        if not sep:
            raise LogError(f"--param {it!r}: expected NAME:=VALUE (a parameter of the controller node)")
        out[name] = parse_value(value)
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", help="MCAP recording of a loop")
    parser.add_argument("--controller", choices=sorted(CONTROLLER_NODE),
                        help="law to re-run (default: the recorded one, from /diagnostics)")
    parser.add_argument("--config", action="append", help="params file(s), as for dmpc-pitch run")
    parser.add_argument("--param", action="append", metavar="NAME:=VALUE",
                        help="override a controller parameter, e.g. Tr_s:=3.0 or Kp:=-2.0")
    parser.add_argument("--imu", default="/imu")
    parser.add_argument("--reference", default="/pitch/reference:data")
    parser.add_argument("--command", default="/fin/command:data")
    parser.add_argument("-o", "--out", help="output directory (default: out/rerun_<stem>)")


def run(args: argparse.Namespace) -> int:
    out = Path(args.out) if args.out else Path("out") / f"rerun_{Path(args.recording).stem}"
    try:
        if not Path(args.recording).exists():
            raise LogError(f"{args.recording}: no such file or directory")
        num, arr = rerun(args.recording, args.controller, args.config, _params(args.param),
                         args.imu, args.reference, args.command)
    except LogError as exc:
        print(f"rerun: {exc}", file=sys.stderr)
        return 1
    out.mkdir(parents=True, exist_ok=True)
    (out / "rerun.json").write_text(json.dumps(num, indent=1))
    plot(num, arr, out / "rerun.png")
    rf, rc = num["rerun_fin"], num["recorded_fin"] or {}
    print(f"{num['controller']} on {Path(num['file']).name} (recorded: {num['recorded_controller'] or '?'}): "
          f"{num['paired']} of {num['samples']} samples paired; re-run - recorded: RMS "
          f"{num['diff_rms_rad']:.3g} rad, max {num['diff_max_abs_rad']:.3g} rad; total variation "
          f"{rf['total_variation_rad']:.4g} vs {rc.get('total_variation_rad', float('nan')):.4g} rad, "
          f"time at limit {rf['time_at_limit_s']:.3g} vs {rc.get('time_at_limit_s', float('nan')):.3g} s")
    print(f"wrote {out / 'rerun.json'} and {out / 'rerun.png'}")
    return 0

"""``dmpc-pitch rerun``: what would this controller have done on that flight? (open loop)

    dmpc-pitch rerun bags/sample_dmpc.mcap                      # the recorded configuration
    dmpc-pitch rerun bags/sample_dmpc.mcap --controller compensator
    dmpc-pitch rerun bags/sample_dmpc.mcap --param Tr_s:=3.0 -o out/rerun_tr3
    dmpc-pitch rerun FLIGHT.ulg --reference-rad 0.05            # a PX4 log: telemetry only

Feeds a recording's telemetry (each Imu sample: its stamp, the pitch from the orientation
and the rate, REP-103 signs undone) and a reference into a controller built from the core
blocks, exactly as the controller node builds it (the same YAML files and ``NAME:=VALUE``
overrides of the controller node, ``analysis.controller``). No ROS. It is open loop: the
recorded pitch does not respond to the re-run's commands, so it says what the controller
would have commanded on the recorded states, not how the flight would have gone.

Two runs:
- through the node's Supervisor (``analysis.telemetry_review``: the telemetry rules, law
  ticks at Ts on the sample stamps, held ticks, the watchdog): the commands, the refusals,
  the time at the fin limit. This is the output for a log with telemetry only.
- where the log has the recorded /fin/command: the law alone on every sample, compared
  with the recorded commands sample by sample. Pairing: the recorded command of Imu sample
  k is the first command whose time is at or after the sample's stamp and before the next
  one (sample times in a sim-time recording, send times in real time); the reference is
  the one in force then.

The reference: the recorded topic (``--reference``), else a constant (``--reference-rad``),
else the params files' profile from the first sample (``--reference-profile``), else the
first valid pitch, held (said in one line).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from ..config.kinds import CONTROLLER_NODE
from ..config.topics import TOPICS
from .controller import build_controller
from .log import LogError, parse_spec, read_log, recording_files, signal, storage_of
from .reading import PITCH_TRUE, find_imu, increasing, json_safe, sample_times

DEFAULT_IMU = TOPICS["imu"].absolute
DEFAULT_REFERENCE = f"{TOPICS['reference'].absolute}:data"
DEFAULT_COMMAND = f"{TOPICS['command'].absolute}:data"


def recorded_controller(path: Path) -> str | None:
    """'dmpc' or 'compensator' from the recording's /diagnostics status names, if any
    (MCAP recordings of this package's loop; None for anything else)."""
    from mcap.reader import make_reader
    from rosbags.typesys import Stores, get_typestore

    if storage_of(path) != "mcap":
        return None
    ts = get_typestore(Stores.ROS2_JAZZY)
    try:
        with open(recording_files(path)[0], "rb") as f:
            for _s, _ch, m in make_reader(f).iter_messages(topics=[TOPICS["diagnostics"].absolute]):
                for st in ts.deserialize_cdr(m.data, "diagnostic_msgs/msg/DiagnosticArray").status:
                    if st.name.startswith("compensator"):
                        return "compensator"
                    if st.name.startswith("controller"):
                        return "dmpc"
                break
    except Exception:          # a damaged report or file: the law is not known from it
        return None
    return None


def _read(path: Path, imu: str, reference: str, command: str, allow_truncated: bool, notes: list):
    topics = {imu: (), parse_spec(reference)[0]: (), parse_spec(command)[0]: (), PITCH_TRUE: ()}
    if storage_of(path) == "ulog":
        from .ulog import read_ulog_log

        log = read_ulog_log(path, allow_truncated)
    else:
        log = read_log(path, topics)
    imu_topic = find_imu(log, imu, imu != DEFAULT_IMU, notes)
    if imu_topic is None:
        have = ", ".join(f"{t} ({m}, {n})" for t, (m, n) in sorted(log.available.items()) if n)
        raise LogError(f"{path.name}: no telemetry to re-run on: no sensor_msgs/Imu topic; "
                       + (f"it has {have}" if have else "it has no messages"))
    if imu_topic not in log.series:
        log = read_log(path, {**topics, imu_topic: ()})
    series = log.series[imu_topic]
    if not len(series):
        raise LogError(f"{path.name}: {imu_topic} has no message that decodes "
                       f"({log.undecodable.get(imu_topic, 0)} did not)")
    if "orientation.w" not in series.fields:
        raise LogError(f"{path.name}: {imu_topic}: the Imu fields could not be read")
    if np.all(series.fields.get("orientation_covariance.0", np.zeros(1)) == -1.0):
        raise LogError(f"{path.name}: {imu_topic} carries no orientation (orientation_covariance[0] = -1 "
                       "in every sample): the re-run needs Theta from it (analyze reviews such a log)")
    return log, imu_topic


def _reference(log, path: Path, reference: str, reference_rad: float | None, profile: bool, setup,
               t_first_ns: int, notes: list):
    """((t_ns, w) or None, constant or None, text saying where the reference came from)."""
    ref_topic = parse_spec(reference)[0]
    if reference_rad is not None:
        return None, float(reference_rad), f"constant {reference_rad:g} rad (--reference-rad)"
    if profile:
        from ..core.reference import Reference

        prof = Reference(setup.scenario.reference)
        grid = np.arange(0, int(setup.scenario.reference.duration_s * 1e9) + 1, setup.scenario.timing.Ts_ns)
        t = t_first_ns + grid
        w = np.array([prof.value_rad(int(g)) for g in grid])
        return (t, w), None, (f"the params file's profile ({setup.scenario.reference.kind}, from the "
                              "first sample)")
    if ref_topic in log.series and len(log.series[ref_topic]):
        t_ref, w = signal(log, reference)
        seq_t = sample_times(log, ref_topic)
        t_ref = seq_t if seq_t is not None else t_ref
        order = np.argsort(t_ref, kind="stable")
        return (t_ref[order], w[order]), None, f"recorded {ref_topic}"
    if reference != DEFAULT_REFERENCE:
        log.get(ref_topic)                             # named, absent: one line listing the topics
    notes.append(f"no reference in the log ({ref_topic}): held at the first valid pitch")
    return None, None, "held at the first valid pitch (no reference in the log)"


def rerun(path: Path | str, controller: str | None = None, config: list[str] | None = None,
          params: dict | None = None, imu: str = DEFAULT_IMU, reference: str = DEFAULT_REFERENCE,
          command: str = DEFAULT_COMMAND, reference_rad: float | None = None, profile: bool = False,
          allow_truncated: bool = False) -> tuple[dict, dict]:
    """``(numbers, arrays)`` of the open-loop re-run (see module doc)."""
    from . import metrics
    from .telemetry_review import review

    path = Path(path)
    notes: list[str] = []
    log, imu_topic = _read(path, imu, reference, command, allow_truncated, notes)
    cmd_topic = parse_spec(command)[0]
    if command != DEFAULT_COMMAND:
        log.get(cmd_topic)
    recorded = cmd_topic in log.series and len(log.series[cmd_topic]) > 0
    guessed = recorded_controller(path) if recorded else None
    if controller is None and recorded and guessed is None:
        # re-running the other law would "differ" by whole commands
        raise LogError(f"{path.name}: cannot tell which controller flew it (no /diagnostics report "
                       "in it, e.g. a recording cut before the first one): give --controller dmpc "
                       "or --controller compensator")
    if controller is None and not recorded:
        notes.append("no recorded fin command: the DMPC re-run (--controller to choose)")
    controller = controller or guessed or "dmpc"
    if controller not in CONTROLLER_NODE:
        raise LogError(f"controller = {controller!r}: expected 'dmpc' or 'compensator'")
    setup = build_controller(controller, config, dict(params or {}))
    imu_series = log.series[imu_topic]
    t_imu, pitch = signal(log, f"{imu_topic}:pitch")
    _, rate = signal(log, f"{imu_topic}:rate")
    order = np.argsort(t_imu, kind="stable")
    t_imu, pitch, rate = t_imu[order], pitch[order], rate[order]
    ref, w_const, ref_text = _reference(log, path, reference, reference_rad, profile, setup,
                                        int(t_imu[0]), notes)
    limit = setup.limit_rad
    # the controller node's path: telemetry rules, law ticks, watchdog (telemetry_review)
    rv = review(imu_series, setup.law, limit, setup.Ts_s, setup.supervisor, setup.telemetry,
                reference=ref, reference_rad=w_const, hold_first_pitch=True)
    t0 = int(t_imu[0])
    num = dict(file=str(path), storage=log.storage, imu=imu_topic, controller=controller,
               recorded_controller=guessed, config=config or ["<controller>_nominal.yaml"],
               params=dict(params or {}), reference=ref_text, samples=int(t_imu.size), notes=notes,
               accepted=int(rv.counts.get("accepted", 0)), refused=rv.refused,
               undecodable=int(log.undecodable.get(imu_topic, 0)),
               held_ticks=int(rv.counts.get("held_ticks", 0)),
               watchdog_trips=int(rv.counts.get("watchdog_trips", 0)),
               rate_low_trips=int(rv.counts.get("rate_low_trips", 0)),
               commands=int(rv.u_rad.size), limit_rad=limit)
    t_cmd_s = (np.where(np.isfinite(rv.tick_ns), rv.tick_ns, rv.t_cmd_ns) - t0) / 1e9
    t_f, u_f = increasing((t_cmd_s * 1e9).astype(np.int64), rv.u_rad, "re-run command", notes)
    num["rerun_fin"] = metrics.fin_metrics(t_f / 1e9, u_f, limit) if u_f.size > 1 else None
    arrays = dict(t_imu_s=(t_imu - t0) / 1e9, pitch=pitch, rate=rate, t_cmd_s=t_cmd_s, command=rv.u_rad,
                  reference_at_cmd=rv.reference_rad, refused_t_s=(rv.stamp_ns[rv.reasons != ""] - t0) / 1e9)
    if recorded:                  # a fresh law (the review's has run): the same configuration
        fresh = build_controller(controller, config, dict(params or {}))
        _compare(log, fresh, command, cmd_topic, ref, w_const, rv, t_imu, pitch, rate, num, arrays)
    return num, arrays


def _compare(log, setup, command, cmd_topic, ref, w_const, rv, t_imu, pitch, rate, num, arrays) -> None:
    """The law alone on every sample, command by command against the recorded ones."""
    from . import metrics

    law = setup.law
    if ref is not None:
        t_ref, w = ref
    else:                                        # a constant, or the first accepted pitch
        c = w_const if w_const is not None else (rv.held_reference_rad or 0.0)
        t_ref, w = np.array([np.iinfo(np.int64).min]), np.array([c])
    t_cmd, u_rec = signal(log, command)
    seq_t = sample_times(log, cmd_topic)
    t_cmd = seq_t if seq_t is not None else t_cmd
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
    limit = setup.limit_rad
    num.update(paired=int(np.count_nonzero(has)),
               diff_rms_rad=float(np.sqrt(np.mean(d * d))) if d.size else None,
               diff_max_abs_rad=float(np.max(np.abs(d))) if d.size else None,
               rerun_fin=metrics.fin_metrics(t_s, u_new, limit),
               recorded_fin=metrics.fin_metrics(t_s[has], u_old[has], limit) if d.size > 1 else None)
    arrays.update(t_s=t_s, recorded=u_old, rerun=u_new, reference=w_k)


def plot(num: dict, arr: dict, png: Path) -> None:
    """The re-run's commands against the recorded ones, or (no recorded command) the commands
    with the telemetry and reference they answer."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if "recorded" not in arr:
        _plot_commands(plt, num, arr, png)
        return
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


def _plot_commands(plt, num: dict, arr: dict, png: Path) -> None:
    fig, axs = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True, height_ratios=(3, 2, 3))
    axs[0].plot(arr["t_imu_s"], arr["pitch"], lw=0.9, label="Theta (Imu, nose-up +)")
    ok = np.isfinite(arr["reference_at_cmd"])
    axs[0].step(arr["t_cmd_s"][ok], arr["reference_at_cmd"][ok], where="post", color="k", lw=0.8,
                label=f"reference: {num['reference']}")
    if arr["refused_t_s"].size:
        y = np.interp(arr["refused_t_s"], arr["t_imu_s"], arr["pitch"])
        axs[0].plot(arr["refused_t_s"], y, "x", color="r", ms=4,
                    label=f"refused ({arr['refused_t_s'].size})")
    axs[0].set(ylabel="pitch [rad]")
    axs[0].set_title(f"Re-run of the {num['controller']} on {Path(num['file']).name}\n(open loop: the "
                     "recorded pitch does not answer these commands)", fontsize=10)
    axs[1].plot(arr["t_imu_s"], arr["rate"], lw=0.9, color="tab:green", label="Q (Imu, nose-up +)")
    axs[1].set(ylabel="pitch rate [rad/s]")
    axs[2].step(arr["t_cmd_s"], arr["command"], where="post", lw=1.0, label="fin command of the re-run")
    for s in (1, -1):
        axs[2].axhline(s * num["limit_rad"], color="r", ls=":", lw=0.8)
    lim = num["limit_rad"]
    axs[2].set(xlabel="t [s]", ylabel="fin command [rad]", ylim=(-1.25 * lim, 1.25 * lim))
    for ax in axs:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


def _params(items: list[str]) -> dict:
    """``NAME:=VALUE`` overrides of the controller node; ``controller:NAME:=VALUE`` (or
    ``compensator:``), as ``dmpc-pitch run --param`` writes them, is the same."""
    from ..config.sources import parse_value

    out = {}
    for it in items or []:
        name, sep, value = it.partition(":=")
        if not sep:
            raise LogError(f"--param {it!r}: expected NAME:=VALUE (a parameter of the controller node)")
        node, colon, rest = name.partition(":")
        if colon and node in CONTROLLER_NODE.values():
            name = rest
        out[name] = parse_value(value)
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", help="a recording: .mcap, rosbag2 directory (MCAP or sqlite3), .db3, "
                        "or a PX4 ULog .ulg")
    parser.add_argument("--controller", choices=sorted(CONTROLLER_NODE),
                        help="law to re-run (default: the recorded one, from /diagnostics)")
    parser.add_argument("--config", action="append", help="params file(s), as for dmpc-pitch run")
    parser.add_argument("--param", action="append", metavar="NAME:=VALUE",
                        help="override a controller parameter, e.g. Tr_s:=3.0 or Kp:=-2.0")
    parser.add_argument("--imu", default=DEFAULT_IMU, help="Imu topic (default /imu, else the log's one "
                        "sensor_msgs/Imu topic)")
    ref = parser.add_mutually_exclusive_group()
    ref.add_argument("--reference", default=DEFAULT_REFERENCE, help="reference: a Float64 topic[:field] "
                     "(default /pitch/reference; without it in the log: the first valid pitch, held)")
    ref.add_argument("--reference-rad", type=float, help="reference: this constant [rad, nose-up +]")
    ref.add_argument("--reference-profile", action="store_true",
                     help="reference: the profile of the params files (the reference node's), from the "
                     "first sample")
    parser.add_argument("--command", default=DEFAULT_COMMAND, help="the recorded fin command to compare "
                        "with, if the log has it")
    parser.add_argument("--allow-truncated", action="store_true",
                        help="a PX4 ULog cut short: read its complete messages")
    parser.add_argument("-o", "--out", help="output directory (default: out/rerun_<stem>)")


def run(args: argparse.Namespace) -> int:
    out = Path(args.out) if args.out else Path("out") / f"rerun_{Path(args.recording).stem}"
    try:
        num, arr = rerun(args.recording, args.controller, args.config, _params(args.param),
                         args.imu, args.reference, args.command, args.reference_rad,
                         args.reference_profile, args.allow_truncated)
    except LogError as exc:
        print(f"rerun: {exc}", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    (out / "rerun.json").write_text(json.dumps(json_safe(num), indent=1))
    plot(num, arr, out / "rerun.png")
    for line in summary(num):
        print(line)
    print(f"wrote {out / 'rerun.json'} and {out / 'rerun.png'}")
    return 0


def summary(num: dict) -> list[str]:
    """The terminal lines of a re-run."""
    nan = float("nan")
    rf = num["rerun_fin"] or {}
    refused = ", ".join(f"{k} {v}" for k, v in num["refused"].items()) or "none"
    lines = [f"{num['controller']} on {Path(num['file']).name} "
             f"(recorded: {num['recorded_controller'] or '?'}): {num['samples']} samples, accepted "
             f"{num['accepted']}, refused: {refused}; {num['commands']} commands, held ticks "
             f"{num['held_ticks']}, watchdog trips {num['watchdog_trips']}; reference: {num['reference']}"]
    if "paired" in num:
        rc = num["recorded_fin"] or {}
        lines.append(f"  {num['paired']} of {num['samples']} samples paired with a recorded command; "
                     f"re-run - recorded: RMS {num['diff_rms_rad']:.3g} rad, "
                     f"max {num['diff_max_abs_rad']:.3g} rad; total variation "
                     f"{rf.get('total_variation_rad', nan):.4g} vs {rc.get('total_variation_rad', nan):.4g} "
                     f"rad, time at limit {rf.get('time_at_limit_s', nan):.3g} vs "
                     f"{rc.get('time_at_limit_s', nan):.3g} s")
    else:
        lines.append(f"  no recorded command; the re-run's commands: max |u| "
                     f"{rf.get('max_abs_rad', nan):.3g} rad, time at the fin limit "
                     f"{rf.get('time_at_limit_s', nan):.3g} s, total variation "
                     f"{rf.get('total_variation_rad', nan):.4g} rad")
    return lines
